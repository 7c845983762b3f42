//! `read-cli diagnose`: where a READ-family model's plans lose precision, on held-out
//! episodes and without the simulator (`read_eval::diagnostics`).

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, bail};
use read_planner::TrainingSet;
use read_eval::diagnostics::{DEFAULT_TIMES, Diagnosis, MotionErrors, diagnose};
use read_fs::write_atomic;

use super::infer::{load_model, open_dataset_for};
use crate::output::outln;

/// Measure a READ, READ-O or READ-L model on a held-out split: the retrieved motions'
/// error, the motion VAE's reconstruction and how many latent dimensions it uses, and at
/// each t the reverse network's prediction against its input `Forward(M0, MR, t)` (MR the
/// retrieved motion). Errors are means over episodes against the split's expert motions:
/// the motion distance, its position and rotation parts, and per-pose RMS of uv, depth (m)
/// and grip.
#[derive(clap::Args)]
pub struct Args {
    /// The model directory (written by `read-cli train`); it retrieves from its database.
    #[arg(long)]
    model: PathBuf,
    /// A held-out split with expert motions (a validation split, say).
    #[arg(long, value_name = "DIR")]
    data: PathBuf,
    /// The times to measure the reverse network at, each in (0, 1], comma-separated
    /// [default: 0.02,0.1,0.2,0.3,0.5,0.7,0.9,1].
    #[arg(long, value_delimiter = ',', value_name = "T,...")]
    times: Option<Vec<f64>>,
    /// Seed of the forward process's noise.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Also write the diagnosis as JSON here (replaced when complete).
    #[arg(long)]
    json: Option<PathBuf>,
}

/// Measures and reports.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let loaded = load_model(&args.model, None, None, None)?;
    let planner = &loaded.planner;
    let dataset = open_dataset_for(&loaded, &args.data)?;
    if dataset.is_empty() {
        bail!("--data {} has no episodes to diagnose", args.data.display());
    }
    let split = TrainingSet::from_dataset(&dataset)
        .with_context(|| format!("cannot read {}", args.data.display()))?;
    let times = args.times.unwrap_or_else(|| DEFAULT_TIMES.to_vec());
    let diagnosis = diagnose(planner, &split, &times, args.seed).context("diagnosis failed")?;
    report(&diagnosis)?;
    if let Some(path) = &args.json {
        let mut json = serde_json::to_vec_pretty(&diagnosis)?;
        json.push(b'\n');
        write_atomic(path, &json).with_context(|| format!("cannot write {}", path.display()))?;
    }
    Ok(ExitCode::SUCCESS)
}

fn row(name: &str, e: &MotionErrors) -> anyhow::Result<()> {
    outln!(
        "{name:<26} {:>8.3} {:>8.3} {:>8.3} {:>7.4} {:>8.4} {:>6.3}",
        e.distance,
        e.position,
        e.rotation,
        e.uv_rms,
        e.depth_rms,
        e.grip_rms
    )
}

fn report(d: &Diagnosis) -> anyhow::Result<()> {
    outln!("{} model, {} episodes, forward noise seed {}", d.method, d.episodes, d.seed)?;
    outln!(
        "{:<26} {:>8} {:>8} {:>8} {:>7} {:>8} {:>6}",
        "against the expert",
        "distance",
        "position",
        "rotation",
        "uv rms",
        "depth m",
        "grip"
    )?;
    row("retrieved (N = 0)", &d.retrieved)?;
    row("first call (t = 1 on MR)", &d.first_call)?;
    if let Some(vae) = &d.vae {
        row("VAE Dec(Enc(M0))", &vae.reconstruction)?;
    }
    for p in &d.denoiser {
        row(&format!("t = {:.2} input", p.t), &p.input)?;
        row(&format!("t = {:.2} prediction", p.t), &p.prediction)?;
    }
    if let Some(vae) = &d.vae {
        let mut ratios = vae.latent.signal_to_noise();
        ratios.sort_by(|a, b| b.total_cmp(a));
        let shown: Vec<String> = ratios.iter().take(8).map(|r| format!("{r:.1}")).collect();
        outln!(
            "VAE latent (KL weight {}): {} of {} dimensions informative (spread across motions \
             >= posterior noise); largest ratios {}",
            vae.kl_weight,
            vae.latent.informative(),
            ratios.len(),
            shown.join(", ")
        )?;
    }
    Ok(())
}
