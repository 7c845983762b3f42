//! `cargo xtask ci`: the CI checks, run in the same order as `.ci/run`.

use std::process::Command;

use anyhow::{Context, bail};

/// Options of `cargo xtask ci`.
#[derive(clap::Args)]
pub struct Args {
    /// Skip `cargo doc` (the slowest check that CI does not gate on).
    #[arg(long)]
    pub no_doc: bool,
}

/// The checks, each a cargo invocation; the first failure stops the run.
pub fn run(args: Args) -> anyhow::Result<()> {
    let mut steps: Vec<&[&str]> = vec![
        &["fmt", "--all", "--check"],
        &["clippy", "--workspace", "--all-targets", "--", "-D", "warnings"],
        &["test", "--workspace"],
    ];
    if !args.no_doc {
        steps.push(&["doc", "--workspace", "--no-deps"]);
    }
    for step in steps {
        eprintln!("==> cargo {}", step.join(" "));
        let mut cmd = Command::new(env!("CARGO"));
        cmd.args(step);
        if step[0] == "doc" {
            cmd.env("RUSTDOCFLAGS", "-D warnings");
        }
        let status = cmd.status().with_context(|| format!("running cargo {}", step[0]))?;
        if !status.success() {
            bail!("cargo {} failed ({status})", step.join(" "));
        }
    }
    eprintln!("all checks passed");
    Ok(())
}
