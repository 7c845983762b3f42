//! Which models to train and which evaluations to run for the selected tables.
//!
//! Every table cell is one evaluation ([`EvalSpec`]) of one trained model ([`Training`]) on
//! one task's test split. Specs are normalised (N and READ-O's solver made explicit) so that
//! a cell two tables share, such as READ at the default N in Table 1 and Table 3, is run once.

use std::collections::BTreeSet;
use std::fmt;
use std::str::FromStr;

use anyhow::{Context, bail};
use read_planner::{Method, PlannerConfig, ReferenceKind, ReverseSolver};

/// One of the paper's tables (or sub-tables).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Table {
    /// Success per task and the average, per method.
    T1,
    /// Refinement from the i-th nearest motion to the truth, i = 1, 3, 10.
    T2a,
    /// Retrieval alone (N = 0), the "Cheat" upper bound and the reference planners.
    T2b,
    /// READ-O with Euler-Maruyama against the cold-diffusion loop.
    T2c,
    /// Sweeps of READ's N, K, lambda and theta_max.
    T3,
}

impl Table {
    pub const ALL: [Table; 5] = [Table::T1, Table::T2a, Table::T2b, Table::T2c, Table::T3];

    pub fn name(self) -> &'static str {
        match self {
            Table::T1 => "1",
            Table::T2a => "2a",
            Table::T2b => "2b",
            Table::T2c => "2c",
            Table::T3 => "3",
        }
    }
}

impl FromStr for Table {
    type Err = anyhow::Error;
    fn from_str(s: &str) -> anyhow::Result<Self> {
        Table::ALL
            .into_iter()
            .find(|t| t.name() == s.trim())
            .with_context(|| format!("unknown table `{s}` (1, 2a, 2b, 2c, 3)"))
    }
}

/// A hyper-parameter Table 3 sweeps.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Sweep {
    /// N, the reverse-network calls per plan (inference only).
    N,
    /// K, the motion neighbours of training (retrains).
    K,
    /// lambda, the IR-SDE's stationary std (retrains).
    Lambda,
    /// theta_max (retrains).
    ThetaMax,
    /// Clean starts: a fraction of training samples at t = 1 with the retrieved motion as
    /// input, as the first inference call sees it (retrains; a departure from Alg. 2).
    CleanStart,
    /// The retrieval objective on the image encoder (retrains; a departure from the
    /// paper), evaluated at the default N and at N = 0 beside the default model at N = 0.
    RetrievalLoss,
    /// READ's first call from the VAE's decoding of the retrieved motion instead of the
    /// motion itself (inference only; a departure from Alg. 1), at the default N and at
    /// [`DECODED_START_N`].
    DecodedStart,
}

impl Sweep {
    pub const ALL: [Sweep; 7] = [
        Sweep::N,
        Sweep::K,
        Sweep::Lambda,
        Sweep::ThetaMax,
        Sweep::CleanStart,
        Sweep::RetrievalLoss,
        Sweep::DecodedStart,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Sweep::N => "n",
            Sweep::K => "k",
            Sweep::Lambda => "lambda",
            Sweep::ThetaMax => "theta-max",
            Sweep::CleanStart => "clean-start",
            Sweep::RetrievalLoss => "retrieval-loss",
            Sweep::DecodedStart => "decoded-start",
        }
    }
}

impl FromStr for Sweep {
    type Err = anyhow::Error;
    fn from_str(s: &str) -> anyhow::Result<Self> {
        Sweep::ALL.into_iter().find(|w| w.name() == s.trim()).with_context(|| {
            let names: Vec<&str> = Sweep::ALL.iter().map(|w| w.name()).collect();
            format!("unknown sweep `{s}` ({})", names.join(", "))
        })
    }
}

/// The values Table 3 of the paper tries (besides the defaults N = 10 here, K = 3,
/// lambda = 0.5, theta_max = 2).
pub const SWEEP_N: [usize; 3] = [1, 10, 100];
pub const SWEEP_K: [usize; 2] = [1, 10];
pub const SWEEP_LAMBDA: [f64; 2] = [0.1, 1.0];
pub const SWEEP_THETA_MAX: [f64; 2] = [0.1, 20.0];
/// The clean-start fraction tried, and the N it is evaluated at besides the default.
pub const SWEEP_CLEAN_START: f64 = 0.25;
pub const CLEAN_START_N: [usize; 1] = [1];
/// The retrieval objective's weight tried (`read-cli train --experimental
/// retrieval_loss_weight=W`):
/// chosen on the validation split of the default profile's data (seed 0; its retrieval
/// succeeded on 166 of 300 validation episodes at 0.3, 159 at 1 and 115 without the
/// objective; docs/results/README.md).
pub const SWEEP_RETRIEVAL_LOSS: f64 = 0.3;
/// The N the decoded start is evaluated at besides the default: one call from the decoding
/// was the best refined row on the validation split (docs/results/README.md, "Where the
/// reverse process starts").
pub const DECODED_START_N: [usize; 1] = [1];
/// The ranks of Table 2a.
pub const TRUTH_RANKS: [usize; 3] = [1, 3, 10];

/// A training hyper-parameter changed from the defaults (Table 3's retrained rows).
#[derive(Debug, Clone, Copy, PartialEq, PartialOrd)]
pub enum Variant {
    Default,
    K(usize),
    Lambda(f64),
    ThetaMax(f64),
    CleanStart(f64),
    RetrievalLoss(f64),
}

/// The training hyper-parameters of a variant, for Table 3's columns.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HyperParameters {
    pub k: usize,
    pub lambda: f64,
    pub theta_max: f64,
    pub clean_start: f64,
    pub retrieval_loss: f64,
}

impl Variant {
    /// A file-name-safe name: `default`, `k1`, `lambda0.1`, `theta-max20`.
    pub fn slug(self) -> String {
        match self {
            Variant::Default => "default".into(),
            Variant::K(k) => format!("k{k}"),
            Variant::Lambda(l) => format!("lambda{l}"),
            Variant::ThetaMax(t) => format!("theta-max{t}"),
            Variant::CleanStart(f) => format!("clean-start{f}"),
            Variant::RetrievalLoss(w) => format!("retrieval-loss{w}"),
        }
    }

    /// The `read-cli train` flags that make this variant.
    pub fn train_flags(self) -> Vec<String> {
        match self {
            Variant::Default => Vec::new(),
            Variant::K(k) => vec!["--neighbours".into(), k.to_string()],
            Variant::Lambda(l) => vec!["--lambda".into(), l.to_string()],
            Variant::ThetaMax(t) => vec!["--theta-max".into(), t.to_string()],
            Variant::CleanStart(f) => {
                vec!["--experimental".into(), format!("clean_start_fraction={f}")]
            }
            Variant::RetrievalLoss(w) => {
                vec!["--experimental".into(), format!("retrieval_loss_weight={w}")]
            }
        }
    }

    /// The training hyper-parameters of this variant, for the tables.
    pub fn hyper_parameters(self) -> HyperParameters {
        let default = HyperParameters {
            k: 3,
            lambda: 0.5,
            theta_max: 2.0,
            clean_start: 0.0,
            retrieval_loss: 0.0,
        };
        match self {
            Variant::Default => default,
            Variant::K(k) => HyperParameters { k, ..default },
            Variant::Lambda(lambda) => HyperParameters { lambda, ..default },
            Variant::ThetaMax(theta_max) => HyperParameters { theta_max, ..default },
            Variant::CleanStart(clean_start) => HyperParameters { clean_start, ..default },
            Variant::RetrievalLoss(retrieval_loss) => HyperParameters { retrieval_loss, ..default },
        }
    }
}

impl fmt::Display for Variant {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.slug())
    }
}

/// One model to train per task.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Training {
    pub method: Method,
    pub variant: Variant,
}

impl Training {
    pub fn slug(self) -> String {
        match self.variant {
            Variant::Default => self.method.name().to_string(),
            v => format!("{}-{}", self.method.name(), v.slug()),
        }
    }

    /// Whether this training pretrains the same motion VAE as READ's default one, and so
    /// adopts it when READ is trained in the same run: READ-L, and READ's variants (none
    /// of which touches the VAE's data, seed or schedule).
    pub fn adopts_reads_vae(self) -> bool {
        self.method.uses_vae() && !(self.method == Method::Read && self.variant == Variant::Default)
    }
}

/// Where a plan's starting motion comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Start {
    /// Image retrieval (the method itself).
    Image,
    /// The rank-th nearest database motion to the ground truth.
    TruthNeighbour(usize),
    /// Image retrieval, and READ's first call reads the VAE's decoding `Dec(Enc(MR))` of
    /// the retrieved motion (`read-cli eval --decoded-start`).
    Decoded,
}

/// One evaluation on one task: a trained model, N, READ-O's solver, and the start.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EvalSpec {
    pub training: Training,
    pub steps: usize,
    pub solver: ReverseSolver,
    pub start: Start,
}

impl EvalSpec {
    /// The method's own defaults: image retrieval, default N, Euler-Maruyama for READ-O.
    pub fn standard(method: Method) -> EvalSpec {
        EvalSpec::of(Training { method, variant: Variant::Default })
    }

    /// The defaults for a trained model.
    pub fn of(training: Training) -> EvalSpec {
        let solver = ReverseSolver::EulerMaruyama;
        EvalSpec {
            training,
            steps: PlannerConfig::default_inference_steps(training.method, solver),
            solver,
            start: Start::Image,
        }
    }

    pub fn with_steps(self, steps: usize) -> EvalSpec {
        EvalSpec { steps, ..self }
    }

    pub fn with_start(self, start: Start) -> EvalSpec {
        EvalSpec { start, ..self }
    }

    pub fn with_solver(self, solver: ReverseSolver) -> EvalSpec {
        // Only READ-O has a choice; the others' solver is fixed by the method.
        let solver = if self.training.method == Method::ReadO { solver } else { self.solver };
        EvalSpec { solver, ..self }
    }

    /// A file-name-safe name, unique per spec within a task.
    pub fn slug(self) -> String {
        let mut s = format!("{}-n{}", self.training.slug(), self.steps);
        if self.training.method == Method::ReadO && self.solver == ReverseSolver::ColdDiffusion {
            s.push_str("-cd");
        }
        match self.start {
            Start::TruthNeighbour(rank) => s.push_str(&format!("-truth{rank}")),
            Start::Decoded => s.push_str("-decoded"),
            Start::Image => {}
        }
        s
    }

    /// The `read-cli eval` flags beyond model, data and output.
    pub fn eval_flags(self) -> Vec<String> {
        let mut flags = vec!["--inference-steps".to_string(), self.steps.to_string()];
        if self.training.method == Method::ReadO {
            let solver = match self.solver {
                ReverseSolver::EulerMaruyama => "euler-maruyama",
                ReverseSolver::ColdDiffusion => "cold-diffusion",
            };
            flags.extend(["--solver".to_string(), solver.to_string()]);
        }
        match self.start {
            Start::TruthNeighbour(rank) => {
                flags.extend(["--truth-neighbour".to_string(), rank.to_string()]);
            }
            Start::Decoded => flags.push("--decoded-start".to_string()),
            Start::Image => {}
        }
        flags
    }
}

/// The training seeds of `--seeds` or `--seed` (one seed, the same as `--seeds SEED`):
/// distinct, in the order given; `[0]` when neither is given.
pub fn seeds(seeds: Option<&str>, seed: Option<u64>) -> anyhow::Result<Vec<u64>> {
    let seeds = match (seeds, seed) {
        (Some(_), Some(_)) => bail!("give --seeds or --seed, not both"),
        (Some(text), None) => super::list::<u64, _>(text, "seeds")?,
        (None, Some(seed)) => vec![seed],
        (None, None) => vec![0],
    };
    let mut seen = BTreeSet::new();
    if let Some(twice) = seeds.iter().find(|s| !seen.insert(**s)) {
        bail!("--seeds names seed {twice} twice");
    }
    Ok(seeds)
}

/// What the tables need: the trainings and evaluations for one task (the same for every task).
#[derive(Debug, Default)]
pub struct Requirements {
    pub trainings: Vec<Training>,
    pub evals: Vec<EvalSpec>,
    /// Reference planners evaluated over the task's training set (no model).
    pub references: Vec<ReferenceKind>,
}

/// The file-name-safe name of a reference planner's evaluation, unique beside the
/// [`EvalSpec`] slugs (which start with a method name).
pub fn reference_slug(kind: ReferenceKind) -> String {
    kind.method_name()
}

impl Requirements {
    fn need(&mut self, spec: EvalSpec) {
        if !self.evals.contains(&spec) {
            self.evals.push(spec);
        }
        if !self.trainings.contains(&spec.training) {
            self.trainings.push(spec.training);
        }
    }
}

/// The evaluations behind the cells of `tables` for `methods` (READ's rows of Table 3 and
/// Table 2c's READ-O rows appear only when those methods are selected).
pub fn requirements(
    tables: &BTreeSet<Table>,
    methods: &[Method],
    sweeps: &BTreeSet<Sweep>,
) -> anyhow::Result<Requirements> {
    if methods.is_empty() {
        bail!("no method selected");
    }
    let mut r = Requirements::default();
    for &table in tables {
        match table {
            Table::T1 => methods.iter().for_each(|&m| r.need(EvalSpec::standard(m))),
            Table::T2a => {
                for &m in &retrieval_refiners(methods) {
                    for rank in TRUTH_RANKS {
                        r.need(EvalSpec::standard(m).with_start(Start::TruthNeighbour(rank)));
                    }
                }
            }
            Table::T2b => {
                for &m in &retrieval_refiners(methods) {
                    r.need(EvalSpec::standard(m).with_steps(0));
                }
                // "Cheat": motion-space nearest to the truth, unrefined. The database motions
                // are the same for every method, so one model's evaluation serves.
                if let Some(cheat) = cheat_spec(methods) {
                    r.need(cheat);
                }
                r.references = ReferenceKind::ALL.to_vec();
            }
            Table::T2c => {
                if methods.contains(&Method::ReadO) {
                    let em = EvalSpec::standard(Method::ReadO);
                    r.need(em);
                    r.need(em.with_solver(ReverseSolver::ColdDiffusion));
                }
            }
            Table::T3 => {
                if methods.contains(&Method::Read) {
                    for spec in sweep_specs(sweeps) {
                        r.need(spec);
                    }
                }
            }
        }
    }
    Ok(r)
}

/// The methods of Tables 2a and 2b: READ and its variants, which refine a retrieved motion
/// with N steps (N = 0: the retrieved motion itself). The baselines have no such N (their
/// samplers make a fixed number of calls, or none from a retrieved motion).
pub fn retrieval_refiners(methods: &[Method]) -> Vec<Method> {
    methods.iter().copied().filter(|m| !m.is_baseline()).collect()
}

/// The Cheat evaluation (run on the first selected READ-family model; none without one).
pub fn cheat_spec(methods: &[Method]) -> Option<EvalSpec> {
    let first = *retrieval_refiners(methods).first()?;
    Some(EvalSpec::standard(first).with_steps(0).with_start(Start::TruthNeighbour(1)))
}

/// Table 3's rows: the default first, then each selected sweep's values.
pub fn sweep_specs(sweeps: &BTreeSet<Sweep>) -> Vec<EvalSpec> {
    let read = |variant| EvalSpec::of(Training { method: Method::Read, variant });
    let mut rows = vec![read(Variant::Default)];
    for &sweep in sweeps {
        match sweep {
            Sweep::N => rows.extend(SWEEP_N.map(|n| read(Variant::Default).with_steps(n))),
            Sweep::K => rows.extend(SWEEP_K.map(|k| read(Variant::K(k)))),
            Sweep::Lambda => rows.extend(SWEEP_LAMBDA.map(|l| read(Variant::Lambda(l)))),
            Sweep::ThetaMax => rows.extend(SWEEP_THETA_MAX.map(|t| read(Variant::ThetaMax(t)))),
            Sweep::CleanStart => {
                let clean = read(Variant::CleanStart(SWEEP_CLEAN_START));
                rows.push(clean);
                rows.extend(CLEAN_START_N.map(|n| clean.with_steps(n)));
            }
            Sweep::RetrievalLoss => {
                // Retrieval alone, without and with the objective, beside the refined plan.
                rows.push(read(Variant::Default).with_steps(0));
                let retrieval = read(Variant::RetrievalLoss(SWEEP_RETRIEVAL_LOSS));
                rows.push(retrieval);
                rows.push(retrieval.with_steps(0));
            }
            Sweep::DecodedStart => {
                let decoded = read(Variant::Default).with_start(Start::Decoded);
                rows.push(decoded);
                rows.extend(DECODED_START_N.map(|n| decoded.with_steps(n)));
            }
        }
    }
    let mut unique: Vec<EvalSpec> = Vec::new();
    for spec in rows {
        if !unique.contains(&spec) {
            unique.push(spec);
        }
    }
    unique
}

#[cfg(test)]
mod tests {
    use super::*;

    fn all_tables() -> BTreeSet<Table> {
        Table::ALL.into_iter().collect()
    }

    #[test]
    fn shared_cells_are_evaluated_once() {
        let sweeps: BTreeSet<Sweep> = [Sweep::N].into_iter().collect();
        let r = requirements(&all_tables(), &Method::ALL, &sweeps).unwrap();
        // Table 1's READ (N = 10) is also Table 3's default row and its N = 10 row.
        let read10 = EvalSpec::standard(Method::Read);
        assert_eq!(r.evals.iter().filter(|&&e| e == read10).count(), 1);
        // Table 2c's Euler-Maruyama row is Table 1's READ-O.
        let em = EvalSpec::standard(Method::ReadO);
        assert_eq!(r.evals.iter().filter(|&&e| e == em).count(), 1);
        // 10 (T1: READ's three and the seven baselines) + 9 (T2a) + 3 + 1 (T2b) + 1 (T2c:
        // CD) + 2 (T3: N = 1, 100): Tables 2a and 2b take READ's family only.
        assert_eq!(r.evals.len(), 26);
        assert!(r.evals.iter().all(|e| !e.training.method.is_baseline()
            || (e.start == Start::Image
                && e.steps
                    == PlannerConfig::default_inference_steps(
                        e.training.method,
                        ReverseSolver::EulerMaruyama
                    ))));
        // Table 2b's three reference rows need no model.
        assert_eq!(r.references, ReferenceKind::ALL);
        assert!(slugs_of(&r).iter().all(|s| !s.starts_with("reference")));
        assert_eq!(reference_slug(ReferenceKind::Pixel), "reference-pixel");
        // Only the ten methods' models: the N sweep needs no training.
        assert_eq!(r.trainings.len(), 10);
        let slugs: BTreeSet<String> = r.evals.iter().map(|e| e.slug()).collect();
        assert_eq!(slugs.len(), r.evals.len(), "slugs must be unique: {slugs:?}");
    }

    fn slugs_of(r: &Requirements) -> Vec<String> {
        r.evals.iter().map(|e| e.slug()).collect()
    }

    #[test]
    fn retrained_sweeps_add_one_model_per_value() {
        let sweeps: BTreeSet<Sweep> = Sweep::ALL.into_iter().collect();
        let tables: BTreeSet<Table> = [Table::T3].into_iter().collect();
        let r = requirements(&tables, &[Method::Read], &sweeps).unwrap();
        // Default, K, lambda, theta_max, clean starts, the retrieval objective.
        assert_eq!(r.trainings.len(), 1 + 2 + 2 + 2 + 1 + 1);
        // Default, N = 1 and 100, six retrained rows, clean starts at N = 10 and 1, the
        // default at N = 0, the retrieval objective at N = 10 and 0, the decoded start at
        // N = 10 and 1 (no training).
        assert_eq!(r.evals.len(), 1 + 2 + 6 + 2 + 3 + 2);
        let retrieval =
            r.trainings.iter().find(|t| t.variant == Variant::RetrievalLoss(0.3)).unwrap();
        assert_eq!(retrieval.slug(), "read-retrieval-loss0.3");
        assert_eq!(
            retrieval.variant.train_flags(),
            ["--experimental", "retrieval_loss_weight=0.3"]
        );
        assert_eq!(Variant::RetrievalLoss(1.0).hyper_parameters().retrieval_loss, 1.0);
        let clean = r.trainings.iter().find(|t| t.variant == Variant::CleanStart(0.25)).unwrap();
        assert_eq!(clean.slug(), "read-clean-start0.25");
        assert_eq!(clean.variant.train_flags(), ["--experimental", "clean_start_fraction=0.25"]);
        let k1 = r.trainings.iter().find(|t| t.variant == Variant::K(1)).unwrap();
        assert_eq!(k1.slug(), "read-k1");
        assert_eq!(Variant::ThetaMax(20.0).train_flags(), ["--theta-max", "20"]);
        let lambda = Variant::Lambda(0.1).hyper_parameters();
        assert_eq!((lambda.k, lambda.lambda, lambda.theta_max), (3, 0.1, 2.0));
        assert_eq!((lambda.clean_start, lambda.retrieval_loss), (0.0, 0.0));
    }

    #[test]
    fn eval_flags_name_n_solver_and_start() {
        let cd = EvalSpec::standard(Method::ReadO).with_solver(ReverseSolver::ColdDiffusion);
        assert_eq!(cd.eval_flags(), ["--inference-steps", "100", "--solver", "cold-diffusion"]);
        assert_eq!(cd.slug(), "read-o-n100-cd");
        let cheat = cheat_spec(&[Method::Ddpm, Method::Read]).unwrap();
        assert_eq!(cheat.eval_flags(), ["--inference-steps", "0", "--truth-neighbour", "1"]);
        assert_eq!(cheat.slug(), "read-n0-truth1");
        let decoded = EvalSpec::standard(Method::Read).with_start(Start::Decoded).with_steps(1);
        assert_eq!(decoded.eval_flags(), ["--inference-steps", "1", "--decoded-start"]);
        assert_eq!(decoded.slug(), "read-n1-decoded");
        // READ has no solver choice: asking for one changes nothing.
        let read = EvalSpec::standard(Method::Read);
        assert_eq!(read.with_solver(ReverseSolver::ColdDiffusion), read);
    }

    #[test]
    fn seeds_come_from_seeds_or_seed() {
        assert_eq!(seeds(Some("0,1,2"), None).unwrap(), [0, 1, 2]);
        assert_eq!(seeds(Some(" 7, 3 "), None).unwrap(), [7, 3]);
        assert_eq!(seeds(None, Some(5)).unwrap(), [5]);
        assert_eq!(seeds(None, None).unwrap(), [0]);
        for (text, needle) in
            [("1,1", "seed 1 twice"), ("0,x", "--seeds 0,x"), (",", "selects nothing")]
        {
            let e = format!("{:#}", seeds(Some(text), None).unwrap_err());
            assert!(e.contains(needle), "{text}: {e}");
        }
        assert!(seeds(Some("1"), Some(1)).is_err());
    }

    #[test]
    fn tables_and_sweeps_parse_by_name() {
        assert_eq!("2a".parse::<Table>().unwrap(), Table::T2a);
        assert!("4".parse::<Table>().is_err());
        assert_eq!("theta-max".parse::<Sweep>().unwrap(), Sweep::ThetaMax);
        assert_eq!("decoded-start".parse::<Sweep>().unwrap(), Sweep::DecodedStart);
        let e = "dropout".parse::<Sweep>().unwrap_err().to_string();
        assert!(e.contains("retrieval-loss, decoded-start"), "{e}");
        assert!(requirements(&all_tables(), &[], &BTreeSet::new()).is_err());
    }
}
