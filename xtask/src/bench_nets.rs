//! `cargo xtask bench nets`: times read-nets' `small` reverse network and motion VAE in
//! candle against a PyTorch mirror (`xtask/bench/nets_torch.py`), in one run on one
//! machine, and optionally how much each fused kernel buys.
//!
//! Timed operations (medians over `--iters` runs after `--warmup` runs):
//! - a reverse-network training step (forward + backward + AdamW) at `--batch` (32);
//! - one reverse-network forward at batch 1 (the inference step);
//! - a motion-VAE training step at `--batch`;
//! - with `--trainer-shards S,..`: read-planner's own READ training step (`Trainer`, both
//!   phases: the batch drawn from a synthetic 64-episode set, loss, backward and Adam) at
//!   `--batch` in S data-parallel shards (`TrainConfig::shards`), the step `read-cli train`
//!   runs.
//!
//! Threads: candle and rayon read `RAYON_NUM_THREADS` once per process; the same count
//! is passed to PyTorch (`torch.set_num_threads`). Compare settings by running the command
//! once per setting.

use std::path::PathBuf;
use std::process::Command;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use candle_core::{Device, Tensor};
use candle_nn::{AdamW, Optimizer, ParamsAdamW};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use read_nets::ops::{FusedOps, with_fused_ops};
use read_nets::{
    MotionVae, MotionVaeConfig, POSE_DIM, Preset, ReverseNet, ReverseNetConfig, Trainable,
    standard_normal, uniform,
};
use read_planner::{Method, PlannerConfig, synthetic};
use read_train::{Progress, TrainConfig, Trainer};

/// Options of `cargo xtask bench nets`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Network size preset.
    #[arg(long, default_value = "small")]
    preset: String,
    /// Batch size of the training steps.
    #[arg(long, default_value_t = 32)]
    batch: usize,
    /// Timed repetitions (median reported).
    #[arg(long, default_value_t = 10)]
    iters: usize,
    /// Untimed repetitions first.
    #[arg(long, default_value_t = 2)]
    warmup: usize,
    /// Python interpreter with torch installed (default: $READ_TORCH_PYTHON or
    /// /work/venvs/torch/bin/python).
    #[arg(long)]
    python: Option<PathBuf>,
    /// The PyTorch mirror (default: xtask/bench/nets_torch.py).
    #[arg(long)]
    script: Option<PathBuf>,
    /// Skip the PyTorch side.
    #[arg(long)]
    no_torch: bool,
    /// Also time candle with each fused kernel set (none, one at a time, all).
    #[arg(long)]
    ablate: bool,
    /// Also time read-planner's READ training step (VAE and reverse phases) with each of
    /// these shard counts (`read-cli train --shards`).
    #[arg(long, value_delimiter = ',', value_name = "S,..")]
    trainer_shards: Vec<usize>,
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn time_it(warmup: usize, iters: usize, mut f: impl FnMut() -> Result<()>) -> Result<f64> {
    for _ in 0..warmup {
        f()?;
    }
    let mut times = Vec::with_capacity(iters);
    for _ in 0..iters.max(1) {
        let start = Instant::now();
        f()?;
        times.push(start.elapsed().as_secs_f64());
    }
    Ok(median(times))
}

/// Median seconds of the three candle operations.
#[derive(Debug, Clone, Copy)]
struct CandleTimes {
    train: f64,
    infer: f64,
    vae_train: f64,
}

fn candle_times(
    rcfg: &ReverseNetConfig,
    vcfg: &MotionVaeConfig,
    args: &Args,
) -> Result<CandleTimes> {
    let dev = Device::Cpu;
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let b = args.batch;
    let [h, w] = rcfg.image.image_size;
    let s = rcfg.horizon;
    let images = uniform((b, h, w, 4), 0.0, 1.0, &mut rng, &dev)?;
    let poses = uniform((b, s, POSE_DIM), -0.9, 0.9, &mut rng, &dev)?;
    let target = uniform((b, s, POSE_DIM), -0.9, 0.9, &mut rng, &dev)?;
    let t = uniform(b, 0.0, 1.0, &mut rng, &dev)?;
    let net = Trainable::<ReverseNet>::new(rcfg, &dev, 0)?;
    let params = ParamsAdamW { lr: 1e-4, weight_decay: 0.0, ..Default::default() };
    let mut opt = AdamW::new(net.varmap.all_vars(), params.clone())?;
    let train = time_it(args.warmup, args.iters, || {
        let out = net.network.forward(&images, &poses, &t)?;
        let loss = (out - &target)?.sqr()?.mean_all()?;
        opt.backward_step(&loss)?;
        Ok(())
    })?;
    let (i1, p1, t1) = (images.narrow(0, 0, 1)?, poses.narrow(0, 0, 1)?, t.narrow(0, 0, 1)?);
    let infer = time_it(args.warmup, args.iters * 3, || {
        let out: Tensor = net.network.forward(&i1, &p1, &t1)?;
        out.flatten_all()?.to_vec1::<f32>()?;
        Ok(())
    })?;
    let vae = Trainable::<MotionVae>::new(vcfg, &dev, 0)?;
    let mut vopt = AdamW::new(vae.varmap.all_vars(), params)?;
    let noise = standard_normal((b, vcfg.latent_dim), &mut rng, &dev)?;
    let vae_train = time_it(args.warmup, args.iters, || {
        let loss = vae.network.loss(&poses, &noise)?;
        vopt.backward_step(&loss.total)?;
        Ok(())
    })?;
    Ok(CandleTimes { train, infer, vae_train })
}

/// Median seconds of read-planner's READ step in its VAE phase and in its reverse phase,
/// at `args.batch` in `shards` shards.
fn trainer_times(preset: Preset, shards: usize, args: &Args) -> Result<(f64, f64)> {
    let cfg = ReverseNetConfig::preset(preset);
    let set = synthetic::reaching_set(64, cfg.image.image_size, cfg.horizon, 0)?;
    // At least one untimed step per phase: the first reverse step encodes every training
    // motion once.
    let warmup = args.warmup.max(1);
    let steps = (warmup + args.iters.max(1)) as u64;
    let train = TrainConfig {
        vae_steps: steps,
        steps,
        batch_size: args.batch,
        shards,
        checkpoint_every: 0,
        ..TrainConfig::preset(preset)
    };
    let mut trainer = Trainer::new(&set, &PlannerConfig::new(Method::Read, preset), &train)?;
    let phase = |trainer: &mut Trainer<'_>| -> Result<f64> {
        time_it(warmup, args.iters, || {
            let next = trainer.step() + 1;
            Ok(trainer.run(next, None, Progress::Hidden)?)
        })
    };
    let vae = phase(&mut trainer)?;
    let reverse = phase(&mut trainer)?;
    Ok((vae, reverse))
}

#[derive(serde::Deserialize, Debug)]
struct TorchTimes {
    torch_version: String,
    reverse_params: usize,
    vae_params: usize,
    reverse_train_step_s: f64,
    reverse_forward_b1_s: f64,
    vae_train_step_s: f64,
}

fn torch_times(
    rcfg: &ReverseNetConfig,
    vcfg: &MotionVaeConfig,
    args: &Args,
    threads: usize,
) -> Result<TorchTimes> {
    let python = args
        .python
        .clone()
        .or_else(|| std::env::var_os("READ_TORCH_PYTHON").map(PathBuf::from))
        .unwrap_or_else(|| PathBuf::from("/work/venvs/torch/bin/python"));
    let dir = tempfile::tempdir()?;
    let rpath = dir.path().join("reverse.json");
    let vpath = dir.path().join("vae.json");
    std::fs::write(&rpath, serde_json::to_vec(rcfg)?)?;
    std::fs::write(&vpath, serde_json::to_vec(vcfg)?)?;
    let script = args
        .script
        .clone()
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("bench/nets_torch.py"));
    let out = Command::new(&python)
        .arg(&script)
        .args(["--reverse-config".as_ref(), rpath.as_os_str()])
        .args(["--vae-config".as_ref(), vpath.as_os_str()])
        .args(["--threads", &threads.to_string()])
        .args(["--train-batch", &args.batch.to_string()])
        .args(["--warmup", &args.warmup.to_string()])
        .args(["--iters", &args.iters.to_string()])
        .output()
        .with_context(|| {
            format!("running {} (set --python or READ_TORCH_PYTHON)", python.display())
        })?;
    if !out.status.success() {
        bail!("PyTorch benchmark failed:\n{}", String::from_utf8_lossy(&out.stderr));
    }
    let stdout = String::from_utf8_lossy(&out.stdout);
    let line = stdout.lines().last().context("PyTorch benchmark printed nothing")?;
    Ok(serde_json::from_str(line)?)
}

/// Runs the benchmark and prints a markdown report.
pub fn run(args: Args) -> Result<()> {
    let preset: Preset = args.preset.parse()?;
    let rcfg = ReverseNetConfig::preset(preset);
    let vcfg = MotionVaeConfig::preset(preset);
    let threads = candle_core::utils::get_num_threads();
    let dev = Device::Cpu;
    let rparams = Trainable::<ReverseNet>::new(&rcfg, &dev, 0)?.parameter_count();
    let vparams = Trainable::<MotionVae>::new(&vcfg, &dev, 0)?.parameter_count();
    println!(
        "# read-nets `{preset}` on CPU, {threads} thread(s) (RAYON_NUM_THREADS), batch {}",
        args.batch
    );
    println!("reverse network: {rparams} parameters; motion VAE: {vparams} parameters\n");

    let mut rows: Vec<(String, CandleTimes)> = Vec::new();
    if args.ablate {
        // Leave-one-out: what the network loses when one kernel falls back to primitives.
        let kernels = [
            ("layer norm", FusedOps::LAYER_NORM),
            ("group norm", FusedOps::GROUP_NORM),
            ("GELU", FusedOps::GELU),
            ("softmax", FusedOps::SOFTMAX),
            ("im2col", FusedOps::IM2COL),
            ("attention", FusedOps::ATTENTION),
            ("bias add", FusedOps::BIAS),
            ("upsample at the STE taps", FusedOps::UPSAMPLE_SAMPLE),
        ];
        let primitives = with_fused_ops(FusedOps::NONE, || candle_times(&rcfg, &vcfg, &args))?;
        rows.push(("candle, primitives only".into(), primitives));
        for (name, kernel) in kernels {
            let times = with_fused_ops(FusedOps::ALL.without(kernel), || {
                candle_times(&rcfg, &vcfg, &args)
            })?;
            rows.push((format!("candle, all fused but {name}"), times));
        }
    }
    let all = with_fused_ops(FusedOps::ALL, || candle_times(&rcfg, &vcfg, &args))?;
    rows.push(("candle, all fused kernels".into(), all));
    let trainer_rows = args
        .trainer_shards
        .iter()
        .map(|&shards| Ok((shards, trainer_times(preset, shards, &args)?)))
        .collect::<Result<Vec<_>>>()?;

    println!(
        "| implementation | train step b{} (s) | forward b1 (ms) | VAE train step b{} (s) |",
        args.batch, args.batch
    );
    println!("|---|---|---|---|");
    for (name, c) in &rows {
        println!("| {name} | {:.4} | {:.2} | {:.4} |", c.train, c.infer * 1e3, c.vae_train);
    }
    if !args.no_torch {
        let torch = torch_times(&rcfg, &vcfg, &args, threads)?;
        println!(
            "| PyTorch {} | {:.4} | {:.2} | {:.4} |",
            torch.torch_version,
            torch.reverse_train_step_s,
            torch.reverse_forward_b1_s * 1e3,
            torch.vae_train_step_s
        );
        if torch.reverse_params != rparams || torch.vae_params != vparams {
            bail!(
                "the PyTorch mirror has {} / {} parameters, candle {rparams} / {vparams}: the mirror is out of date",
                torch.reverse_params,
                torch.vae_params
            );
        }
        println!(
            "\nthroughput ratios candle / PyTorch (higher is better; targets: train >= 0.5, inference >= 1.0):"
        );
        println!("- reverse train step: {:.2}x", torch.reverse_train_step_s / all.train);
        println!("- reverse forward b1: {:.2}x", torch.reverse_forward_b1_s / all.infer);
        println!("- VAE train step:     {:.2}x", torch.vae_train_step_s / all.vae_train);
    }
    if !trainer_rows.is_empty() {
        println!(
            "\n| read-planner READ step, {threads} thread(s) | VAE phase b{} (s) | reverse phase b{} (s) |",
            args.batch, args.batch
        );
        println!("|---|---|---|");
        for (shards, (vae, reverse)) in &trainer_rows {
            println!("| {shards} shard(s) | {vae:.4} | {reverse:.4} |");
        }
    }
    Ok(())
}
