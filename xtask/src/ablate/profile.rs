//! The three profiles of `cargo xtask ablate`, sized to the 2-core development machine by
//! the time estimate (estimate.rs): every flag given explicitly overrides its profile.

use read_train::Recipe;

/// A run's defaults: which tasks, how much data, which recipe, how many seeds, which tables.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Profile {
    /// The name, also the default work and output folder.
    pub name: &'static str,
    /// Comma-separated task codes.
    pub tasks: &'static str,
    /// Training, validation and test episodes per task.
    pub train: usize,
    pub validation: usize,
    pub test: usize,
    /// The training recipe of every model.
    pub recipe: Recipe,
    /// Comma-separated training seeds.
    pub seeds: &'static str,
    /// Comma-separated tables.
    pub tables: &'static str,
    /// Comma-separated Table 3 sweeps.
    pub sweeps: &'static str,
    /// Validations per training (each plans the whole validation split at the model's N).
    pub validations: u64,
}

impl Profile {
    /// At most 30 minutes: three tasks, one seed, every table (Table 3 sweeps N, clean
    /// starts, the retrieval objective and the decoded start only; 22.5 min measured from
    /// a fresh directory at commit `c8e19ff`, before the decoded start's two evaluations).
    pub const QUICK: Profile = Profile {
        name: "quick",
        tasks: "RT,PB,RW",
        train: 200,
        validation: 50,
        test: 50,
        recipe: Recipe::Quick,
        seeds: "0",
        tables: "1,2a,2b,2c,3",
        sweeps: "n,clean-start,retrieval-loss,decoded-start",
        validations: 10,
    };

    /// At most 2 hours (the default): the six tasks, three seeds, the main comparison
    /// (Table 1) and retrieval with the reference rows (Table 2b), at the standard recipe
    /// (twice the quick recipe's reverse-network steps; the full recipe's three seeds do
    /// not fit two hours on 2 cores).
    pub const STANDARD: Profile = Profile {
        name: "standard",
        tasks: "RT,PB,PC,PR,RW,OD",
        train: 200,
        validation: 50,
        test: 50,
        recipe: Recipe::Standard,
        seeds: "0,1,2",
        tables: "1,2b",
        sweeps: "n",
        // Five, not ten: READ-O's and READ-L's validations plan at N = 100 and would take a
        // quarter of the two hours.
        validations: 5,
    };

    /// For more compute than this machine has: the benchmark's 1000 demonstrations, the
    /// full recipe, three seeds, every table and sweep.
    pub const FULL: Profile = Profile {
        name: "full",
        tasks: "RT,PB,PC,PR,RW,OD",
        train: 1000,
        validation: 100,
        test: 100,
        recipe: Recipe::Full,
        seeds: "0,1,2",
        tables: "1,2a,2b,2c,3",
        sweeps: "n,k,lambda,theta-max,clean-start,retrieval-loss,decoded-start",
        validations: 10,
    };
}
