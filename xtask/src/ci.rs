//! `cargo xtask ci`: runs `.ci/run`, the one definition of CI (formatting, lints, tests,
//! docs, packaging, the Python package).

use std::path::Path;
use std::process::Command;

use anyhow::{Context, bail};

/// Options of `cargo xtask ci`.
#[derive(clap::Args)]
pub struct Args {
    /// Skip `cargo doc` (sets `CI_SKIP_DOC=1` for `.ci/run`).
    #[arg(long)]
    pub no_doc: bool,
}

/// Runs `.ci/run` from the workspace root; its failure is this command's.
pub fn run(args: Args) -> anyhow::Result<()> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).parent().context("the workspace root")?;
    let mut cmd = Command::new("bash");
    cmd.arg(root.join(".ci/run")).current_dir(root);
    if args.no_doc {
        cmd.env("CI_SKIP_DOC", "1");
    }
    let status = cmd.status().context("running .ci/run")?;
    if !status.success() {
        bail!(".ci/run failed ({status})");
    }
    eprintln!("all checks passed");
    Ok(())
}
