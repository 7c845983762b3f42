//! `read-cli`: the read-rs command line.
//!
//! Each subcommand lives in its own module under `src/cmd/`, which provides
//! `pub struct Args` (a `clap::Args`) and `pub fn run(args: Args) -> anyhow::Result<ExitCode>`.
//! Adding one is one line in the `subcommands!` list below.
//!
//! Exit status: 0 on success, 1 when the command ran and found a problem (an invalid
//! dataset, say) or failed with an error, 2 for a usage error (from clap).

use std::process::ExitCode;

use clap::Parser;

mod embedded;
mod flags;
mod output;
mod warnings;

/// Declares the modules under `src/cmd/`, the `Command` enum with one variant per
/// module (its doc comment is the help text), and the dispatch to each `run`.
macro_rules! subcommands {
    ($($(#[doc = $doc:literal])* $variant:ident($module:ident)),* $(,)?) => {
        mod cmd {
            $(pub mod $module;)*
        }

        // Parsed once per process: the size of the largest arguments struct costs nothing.
        #[allow(clippy::large_enum_variant)]
        #[derive(clap::Subcommand)]
        enum Command {
            $($(#[doc = $doc])* $variant(cmd::$module::Args),)*
        }

        impl Command {
            fn run(self) -> anyhow::Result<ExitCode> {
                match self {
                    $(Command::$variant(args) => cmd::$module::run(args),)*
                }
            }
        }
    };
}

subcommands! {
    /// Inspect and validate datasets (the format: docs/dataset-format.md).
    Dataset(dataset),
    /// Draw an episode's image with its motion on top (dots coloured by time and grip).
    Viz(viz),
    /// Train READ, READ-O or READ-L on a dataset and write a model directory.
    Train(train),
    /// Plan a motion for one RGB-D observation with a trained model.
    Infer(infer),
    /// Plan every episode of any dataset in batches and write the motions as JSON lines.
    Plan(plan),
    /// Evaluate a model on a read-sim test dataset: plan, execute, report the success rate.
    Eval(eval),
    /// Measure where a READ-family model's plans lose precision on a held-out split: the
    /// retrieval, the motion VAE and the reverse network at each t (no simulator).
    Diagnose(diagnose),
}

#[derive(Parser)]
#[command(name = "read-cli", version, about = "READ: robot motion planning from RGB-D images")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

fn main() -> ExitCode {
    quiet_barrier_pool();
    // Training and planning free and allocate the same tensors every step; keep their
    // memory (docs/performance.md, "The allocator").
    read_nets::retain_freed_memory();
    init_logging();
    if let Some(message) = retired_flag(std::env::args_os().skip(1)) {
        let _ = output::note_line(format_args!("error: {message}"));
        return ExitCode::from(2);
    }
    match Cli::parse().command.run() {
        Ok(code) => code,
        Err(error) => {
            // Nothing more can be reported when stderr itself fails; the status says it.
            let _ = output::note_line(format_args!("error: {error:#}"));
            ExitCode::FAILURE
        }
    }
}

/// candle 0.11 runs its element-wise maps on a barrier pool of `CANDLE_NUM_THREADS - 1`
/// spinning workers (default: `RAYON_NUM_THREADS - 1`), which on two cores takes the core
/// a second rayon thread or a second training shard needs: a two-shard step on two threads
/// took 0.20-0.23 s with the pool's worker and 0.10-0.13 s without it
/// (docs/performance.md, "Sharded steps"). Without an explicit `CANDLE_NUM_THREADS`,
/// read-cli runs with none.
fn quiet_barrier_pool() {
    if std::env::var_os("CANDLE_NUM_THREADS").is_none() {
        // SAFETY: the first statement of `main`, before any thread exists that could read
        // the environment concurrently.
        unsafe { std::env::set_var("CANDLE_NUM_THREADS", "1") };
    }
}

/// Sends the libraries' `tracing` events to stderr: warnings and errors by default, more
/// with `RUST_LOG` (`RUST_LOG=info`, `RUST_LOG=read_planner=debug`, ...).
fn init_logging() {
    use tracing_subscriber::EnvFilter;
    let filter = match std::env::var("RUST_LOG") {
        Err(_) => EnvFilter::new("warn"),
        Ok(spec) => EnvFilter::try_new(&spec).unwrap_or_else(|e| {
            let _ = output::note_line(format_args!(
                "warning: RUST_LOG={spec:?} is not a log filter ({e}); logging warnings"
            ));
            EnvFilter::new("warn")
        }),
    };
    // Only fails when a subscriber is already installed, which then keeps logging.
    let _ =
        tracing_subscriber::fmt().with_env_filter(filter).with_writer(std::io::stderr).try_init();
}

/// The message for the first retired flag among `args` (read-planner's table of retired
/// options), before clap would call it unknown; arguments after `--` are values.
fn retired_flag(args: impl Iterator<Item = std::ffi::OsString>) -> Option<String> {
    args.map_while(|arg| arg.into_string().ok().filter(|a| a != "--")).find_map(|arg| {
        let flag = arg.strip_prefix("--")?;
        let name = flag.split_once('=').map_or(flag, |(name, _)| name);
        if let Some(option) = read_planner::retired::by_flag(name) {
            return Some(option.message(&format!("--{name}")));
        }
        // The experiments had flags of their own before read-train grouped them.
        let key = name.replace('-', "_");
        read_train::Experimental::keys().contains(&key).then(|| {
            format!("--{name} is now `--experimental {key}=VALUE` (read-cli train --help)")
        })
    })
}

#[cfg(test)]
mod tests {
    use clap::{CommandFactory, Parser};

    use super::{Cli, retired_flag};

    fn help(sub: &str) -> String {
        let mut cli = Cli::command();
        cli.find_subcommand_mut(sub).unwrap().render_long_help().to_string()
    }

    #[test]
    fn one_vocabulary_with_the_old_spellings_as_hidden_aliases() {
        // New and old spellings parse alike (scripts and xtask pass the old ones).
        let cases: &[&[&str]] = &[
            &["read-cli", "infer", "--model", "m", "--data", "d", "-n", "3"],
            &["read-cli", "infer", "--model", "m", "--dataset", "d", "--steps", "3"],
            &["read-cli", "infer", "--model", "m", "--data", "d", "--inference-steps", "3"],
            &["read-cli", "eval", "--model", "m", "--data", "d", "--inference-steps", "3"],
            &["read-cli", "eval", "--model", "m", "--data", "d", "--steps", "3"],
            &[
                "read-cli",
                "train",
                "--method",
                "read",
                "--data",
                "d",
                "--out",
                "o",
                "--train-steps",
                "3",
            ],
            &["read-cli", "train", "--method", "read", "--data", "d", "--out", "o", "--steps", "3"],
        ];
        for argv in cases {
            assert!(Cli::try_parse_from(*argv).is_ok(), "{argv:?}");
        }
        // --help shows only the new ones; training steps are never `--steps` alone.
        for sub in ["infer", "eval", "train"] {
            let text = help(sub);
            assert!(text.contains("--data"), "{sub}: {text}");
            assert!(!text.contains("--dataset <") && !text.contains("--steps <"), "{sub}: {text}");
        }
        assert!(help("infer").contains("-n, --inference-steps"));
        assert!(help("eval").contains("-n, --inference-steps"));
        assert!(help("train").contains("--train-steps") && help("train").contains("--vae-steps"));
    }

    #[test]
    fn retired_flags_are_refused_naming_the_option_and_the_commit() {
        let args = |list: &[&str]| list.iter().map(std::ffi::OsString::from).collect::<Vec<_>>();
        for flag in [
            "--residual-decoding",
            "--own-prediction-fraction=0.5",
            "--vae-linear",
            "--vae-standardise",
            "--reverse-standardise",
            "--depth-loss-weight",
            "--contact-loss-weight",
        ] {
            let message = retired_flag(args(&["train", "--data", "d", flag]).into_iter())
                .unwrap_or_else(|| panic!("{flag} passed"));
            let name = flag.split('=').next().unwrap();
            assert!(message.starts_with(&format!("{name} was retired")), "{message}");
            assert!(message.contains(read_planner::retired::LAST_COMMIT), "{message}");
        }
        let moved = retired_flag(args(&["train", "--clean-start-fraction", "0.5"]).into_iter());
        assert!(moved.unwrap().contains("--experimental clean_start_fraction=VALUE"));
        assert!(retired_flag(args(&["train", "--vae-kl-weight", "0.01"]).into_iter()).is_none());
        // After `--` an argument is a value, not a flag.
        assert!(retired_flag(args(&["train", "--", "--vae-linear"]).into_iter()).is_none());
    }
}
