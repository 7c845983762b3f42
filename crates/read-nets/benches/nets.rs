//! Criterion benchmarks of the `small` networks: a reverse-network training step
//! (forward + backward + AdamW) at batch 32, one reverse-network forward at batch 1, and a
//! motion-VAE training step at batch 32. `cargo xtask bench nets` compares the same
//! operations with PyTorch.

use candle_core::Device;
use candle_nn::{AdamW, Optimizer, ParamsAdamW};
use criterion::{Criterion, criterion_group, criterion_main};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use read_nets::{
    MotionVae, MotionVaeConfig, POSE_DIM, Preset, ReverseNet, ReverseNetConfig, Trainable,
    standard_normal, uniform,
};

fn reverse(c: &mut Criterion) {
    let dev = Device::Cpu;
    let cfg = ReverseNetConfig::preset(Preset::Small);
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let [h, w] = cfg.image.image_size;
    let b = 32;
    let images = uniform((b, h, w, 4), 0.0, 1.0, &mut rng, &dev).unwrap();
    let poses = uniform((b, cfg.horizon, POSE_DIM), -0.9, 0.9, &mut rng, &dev).unwrap();
    let target = uniform((b, cfg.horizon, POSE_DIM), -0.9, 0.9, &mut rng, &dev).unwrap();
    let t = uniform(b, 0.0, 1.0, &mut rng, &dev).unwrap();
    let net = Trainable::<ReverseNet>::new(&cfg, &dev, 0).unwrap();
    let mut opt =
        AdamW::new(net.varmap.all_vars(), ParamsAdamW { lr: 1e-4, ..Default::default() }).unwrap();
    let mut group = c.benchmark_group("reverse_small");
    group.sample_size(10);
    group.bench_function("train_step_b32", |bench| {
        bench.iter(|| {
            let out = net.network.forward(&images, &poses, &t).unwrap();
            let loss = (out - &target).unwrap().sqr().unwrap().mean_all().unwrap();
            opt.backward_step(&loss).unwrap();
        })
    });
    let (i1, p1, t1) = (
        images.narrow(0, 0, 1).unwrap(),
        poses.narrow(0, 0, 1).unwrap(),
        t.narrow(0, 0, 1).unwrap(),
    );
    group.bench_function("forward_b1", |bench| {
        bench.iter(|| net.network.forward(&i1, &p1, &t1).unwrap())
    });
    group.finish();

    let vcfg = MotionVaeConfig::preset(Preset::Small);
    let vae = Trainable::<MotionVae>::new(&vcfg, &dev, 0).unwrap();
    let mut vopt =
        AdamW::new(vae.varmap.all_vars(), ParamsAdamW { lr: 1e-4, ..Default::default() }).unwrap();
    let noise = standard_normal((b, vcfg.latent_dim), &mut rng, &dev).unwrap();
    let mut group = c.benchmark_group("vae_small");
    group.sample_size(10);
    group.bench_function("train_step_b32", |bench| {
        bench.iter(|| {
            let loss = vae.network.loss(&poses, &noise).unwrap();
            vopt.backward_step(&loss.total).unwrap();
        })
    });
    group.finish();
}

criterion_group!(benches, reverse);
criterion_main!(benches);
