//! `cargo xtask`: the project's automation, one module per subcommand.
//!
//! Run `cargo xtask --help` for the list. Each subcommand is a thin driver over the
//! library crates; heavy experiments live here rather than in tests.

mod ablate;
mod bench_nets;
mod bench_retrieval;
mod ci;
mod datasets;
mod fixtures;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(name = "cargo xtask", about = "read-rs project automation")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Reproduce READ against READ-O and READ-L (the paper's Tables 1-3) on read-sim.
    Ablate(Box<ablate::Args>),
    /// Benchmarks too heavy for criterion; results go into docs/performance.md.
    #[command(subcommand)]
    Bench(Bench),
    /// Run CI locally: `.ci/run` (fmt, clippy, tests, docs, packaging, the Python package).
    Ci(ci::Args),
    /// Build the benchmark datasets (train and test per task) from the simulator's experts.
    Datasets(datasets::Args),
    /// Rebuild the default model and observation `read-cli infer` uses with no arguments.
    Fixtures(fixtures::Args),
}

#[derive(Subcommand)]
enum Bench {
    /// read-nets in candle against a PyTorch mirror: training step and inference.
    Nets(bench_nets::Args),
    /// HNSW against exact search at scale: build time, query latency, recall@1/@10.
    Retrieval(bench_retrieval::Args),
}

fn main() -> std::process::ExitCode {
    init_logging();
    // As read-cli: the benches and trainings keep freed tensor memory for the next step.
    read_nets::retain_freed_memory();
    // Errors are printed as one line with their causes (`{:#}`), not as `main`'s Debug
    // output, which adds a stack trace when RUST_BACKTRACE is set.
    match run(Cli::parse().command) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(error) => {
            use std::io::Write;
            let _ = writeln!(std::io::stderr(), "error: {error:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn run(command: Command) -> anyhow::Result<()> {
    match command {
        Command::Ablate(args) => ablate::run(*args),
        Command::Bench(Bench::Nets(args)) => bench_nets::run(args),
        Command::Bench(Bench::Retrieval(args)) => bench_retrieval::run(args),
        Command::Ci(args) => ci::run(args),
        Command::Datasets(args) => datasets::run(args),
        Command::Fixtures(args) => fixtures::run(args),
    }
}

/// Sends the libraries' `tracing` events to stderr: warnings and errors by default, more
/// with `RUST_LOG` (`RUST_LOG=info`, `RUST_LOG=read_planner=debug`, ...).
fn init_logging() {
    use tracing_subscriber::EnvFilter;
    let filter = match std::env::var("RUST_LOG") {
        Err(_) => EnvFilter::new("warn"),
        Ok(spec) => EnvFilter::try_new(&spec).unwrap_or_else(|e| {
            eprintln!("warning: RUST_LOG={spec:?} is not a log filter ({e}); logging warnings");
            EnvFilter::new("warn")
        }),
    };
    // Only fails when a subscriber is already installed, which then keeps logging.
    let _ =
        tracing_subscriber::fmt().with_env_filter(filter).with_writer(std::io::stderr).try_init();
}
