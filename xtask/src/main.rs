//! `cargo xtask`: the project's automation, one module per subcommand.
//!
//! Run `cargo xtask --help` for the list. Each subcommand is a thin driver over the
//! library crates; heavy experiments live here rather than in tests.

mod ci;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(name = "cargo xtask", about = "read-rs project automation")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run the CI checks locally: fmt, clippy, tests and docs, as `.ci/run` does.
    Ci(ci::Args),
}

fn main() -> anyhow::Result<()> {
    match Cli::parse().command {
        Command::Ci(args) => ci::run(args),
    }
}
