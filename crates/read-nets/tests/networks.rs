//! Shapes, gradients and behaviour of the three networks.

mod common;

use candle_core::{Device, Tensor};
use candle_nn::{AdamW, Optimizer, ParamsAdamW};
use common::*;
use read_nets::{
    LatentReverseConfig, LatentReverseNet, MotionVae, MotionVaeConfig, POSE_DIM, Preset,
    ReverseNet, ReverseNetConfig, Trainable,
};

#[test]
fn reverse_net_shapes_tiny_and_small() {
    for preset in [Preset::Tiny, Preset::Small] {
        let cfg = ReverseNetConfig::preset(preset);
        let net = Trainable::<ReverseNet>::new(&cfg, &Device::Cpu, 1).unwrap().network;
        let b = 2;
        let img = images(b, cfg.image.image_size, 2);
        let features = net.encode_image(&img).unwrap();
        let [h, w] = cfg.image.image_size;
        assert_eq!(features.dims(), &[b, h, w, cfg.transformer.d_model]);
        let out = net.forward(&img, &poses(b, cfg.horizon, 3), &times(b, 4)).unwrap();
        assert_eq!(out.dims(), &[b, cfg.horizon, POSE_DIM]);
    }
}

#[test]
fn vae_and_latent_net_shapes_tiny_and_small() {
    for preset in [Preset::Tiny, Preset::Small] {
        let vcfg = MotionVaeConfig::preset(preset);
        let vae = Trainable::<MotionVae>::new(&vcfg, &Device::Cpu, 1).unwrap().network;
        let m = poses(3, vcfg.horizon, 5);
        let (mu, logvar) = vae.encode_distribution(&m).unwrap();
        assert_eq!(mu.dims(), &[3, vcfg.latent_dim]);
        assert_eq!(logvar.dims(), &[3, vcfg.latent_dim]);
        assert_eq!(vae.decode(&mu).unwrap().dims(), &[3, vcfg.horizon, POSE_DIM]);

        let lcfg = LatentReverseConfig::preset(preset);
        let net = Trainable::<LatentReverseNet>::new(&lcfg, &Device::Cpu, 1).unwrap().network;
        let img = images(3, lcfg.image.image_size, 6);
        let tokens = net.image_tokens(&img).unwrap();
        assert_eq!(tokens.dims(), &[3, lcfg.pool_grid * lcfg.pool_grid, lcfg.transformer.d_model]);
        let z = net.forward(&img, &mu, &times(3, 7)).unwrap();
        assert_eq!(z.dims(), &[3, lcfg.latent_dim]);
    }
}

/// Parameter counts of the presets (documented in docs/performance.md). The golden values
/// were counted independently with the PyTorch mirror (`xtask/bench/nets_torch.py`), built
/// from `torch.nn` layers. The paper preset is only constructed, not run.
#[test]
fn parameter_counts_match_the_pytorch_mirror() {
    for (preset, reverse, vae) in [
        (Preset::Tiny, 10_898, 9_614),
        (Preset::Small, 179_482, 99_598),
        (Preset::Paper, 10_761_450, 591_630),
    ] {
        let r = Trainable::<ReverseNet>::new(&ReverseNetConfig::preset(preset), &Device::Cpu, 0)
            .unwrap();
        assert_eq!(r.parameter_count(), reverse, "{preset} reverse network");
        let v =
            Trainable::<MotionVae>::new(&MotionVaeConfig::preset(preset), &Device::Cpu, 0).unwrap();
        assert_eq!(v.parameter_count(), vae, "{preset} motion VAE");
    }
}

#[test]
fn same_seed_same_weights() {
    let cfg = ReverseNetConfig::preset(Preset::Tiny);
    let a = Trainable::<ReverseNet>::new(&cfg, &Device::Cpu, 9).unwrap();
    let b = Trainable::<ReverseNet>::new(&cfg, &Device::Cpu, 9).unwrap();
    let c = Trainable::<ReverseNet>::new(&cfg, &Device::Cpu, 10).unwrap();
    let x = (images(1, cfg.image.image_size, 1), poses(1, cfg.horizon, 2), times(1, 3));
    let run = |n: &ReverseNet| {
        n.forward(&x.0, &x.1, &x.2).unwrap().flatten_all().unwrap().to_vec1::<f32>().unwrap()
    };
    assert_eq!(run(&a.network), run(&b.network));
    assert_ne!(run(&a.network), run(&c.network));
}

/// `forward` evaluates the last up-sampling only at the STE taps; it must equal the
/// forward pass from the full feature map, for the fused kernel and the primitive path.
#[test]
fn reverse_forward_equals_forward_from_features() {
    let cfg = ReverseNetConfig::preset(Preset::Tiny);
    let net = Trainable::<ReverseNet>::new(&cfg, &Device::Cpu, 31).unwrap().network;
    let (img, m, t) =
        (images(3, cfg.image.image_size, 32), poses(3, cfg.horizon, 33), times(3, 34));
    let values = |x: Tensor| x.flatten_all().unwrap().to_vec1::<f32>().unwrap();
    let direct = values(net.forward(&img, &m, &t).unwrap());
    let features = net.encode_image(&img).unwrap();
    let via_features = values(net.forward_with_features(&features, &m, &t).unwrap());
    for (i, (a, b)) in direct.iter().zip(&via_features).enumerate() {
        assert!((a - b).abs() <= 1e-4 * (1.0 + b.abs()), "output {i}: {a} vs {b}");
    }
}

#[test]
fn a_frozen_network_computes_the_same_without_a_graph_and_follows_its_variables() {
    let cfg = ReverseNetConfig::preset(Preset::Tiny);
    let trainable = Trainable::<ReverseNet>::new(&cfg, &Device::Cpu, 35).unwrap();
    let frozen = trainable.frozen(&cfg).unwrap();
    let (img, m, t) =
        (images(2, cfg.image.image_size, 36), poses(2, cfg.horizon, 37), times(2, 38));
    let values = |x: &Tensor| x.flatten_all().unwrap().to_vec1::<f32>().unwrap();
    let live = trainable.network.forward(&img, &m, &t).unwrap();
    let constant = frozen.forward(&img, &m, &t).unwrap();
    assert!(live.track_op() && !constant.track_op(), "only the variables' forward has a graph");
    assert_eq!(values(&live), values(&constant));
    // The frozen network reads the variables' storage: a training step shows in it.
    zero_head_outputs(&trainable.varmap, "heads.");
    assert_eq!(values(&frozen.forward(&img, &m, &t).unwrap()), values(&m));
}

#[test]
fn decoding_from_precomputed_queries_is_decoding() {
    let cfg = MotionVaeConfig::preset(Preset::Tiny);
    let vae = Trainable::<MotionVae>::new(&cfg, &Device::Cpu, 39).unwrap().network;
    let z = normal((3, cfg.latent_dim), 40);
    let queries = vae.decoder_queries().unwrap();
    assert_eq!(queries.tensor().dims(), &[1, cfg.horizon, cfg.latent_dim]);
    let values = |x: Tensor| x.flatten_all().unwrap().to_vec1::<f32>().unwrap();
    assert_eq!(values(vae.decode_from(&queries, &z).unwrap()), values(vae.decode(&z).unwrap()));
    // Queries of another horizon are refused, naming them.
    let longer_cfg = MotionVaeConfig { horizon: cfg.horizon + 1, ..cfg.clone() };
    let longer = Trainable::<MotionVae>::new(&longer_cfg, &Device::Cpu, 39).unwrap().network;
    let e = vae.decode_from(&longer.decoder_queries().unwrap(), &z).unwrap_err().to_string();
    assert!(e.contains("queries"), "{e}");
}

#[test]
fn probed_forward_predicts_as_forward_and_probes_the_feature_map() {
    let cfg = ReverseNetConfig::preset(Preset::Tiny);
    let t = Trainable::<ReverseNet>::new(&cfg, &Device::Cpu, 41).unwrap();
    let net = &t.network;
    let (img, m, time) =
        (images(2, cfg.image.image_size, 42), poses(2, cfg.horizon, 43), times(2, 44));
    let probe = poses(2, 7, 45).narrow(2, 0, 2).unwrap();
    let values = |x: &Tensor| x.flatten_all().unwrap().to_vec1::<f32>().unwrap();
    let (prediction, probed) = net.forward_probed(&img, &m, &time, &probe).unwrap();
    assert_eq!(probed.dims(), &[2, 7, cfg.transformer.d_model]);
    let close = |a: &[f32], b: &[f32], what: &str| {
        for (i, (x, y)) in a.iter().zip(b).enumerate() {
            assert!((x - y).abs() <= 1e-4 * (1.0 + y.abs()), "{what} {i}: {x} vs {y}");
        }
    };
    close(&values(&prediction), &values(&net.forward(&img, &m, &time).unwrap()), "prediction");
    let map = net.encode_image(&img).unwrap();
    let sampled = read_nets::sample_bilinear(&map, &probe).unwrap();
    close(&values(&probed), &values(&sampled), "probe");
    close(
        &values(&net.encode_image_at(&img, &probe).unwrap()),
        &values(&sampled),
        "encode_image_at",
    );
    // A probe of the wrong shape is named.
    let e = net.forward_probed(&img, &m, &time, &poses(1, 7, 46)).unwrap_err().to_string();
    assert!(e.contains("probe_uv"), "{e}");
    // The probe alone trains every image-encoder parameter.
    let loss = probed.sqr().unwrap().mean_all().unwrap();
    let grads = loss.backward().unwrap();
    for (name, var) in t.varmap.data().lock().unwrap().iter() {
        if !name.starts_with("image_encoder") {
            continue;
        }
        let norm = grads
            .get(var.as_tensor())
            .map_or(0.0, |g| g.sqr().unwrap().sum_all().unwrap().to_scalar::<f32>().unwrap());
        assert!(norm > 0.0 && norm.is_finite(), "`{name}`: gradient norm {norm}");
    }
}

#[test]
fn every_reverse_net_parameter_gets_a_gradient() {
    let cfg = ReverseNetConfig::preset(Preset::Tiny);
    let t = Trainable::<ReverseNet>::new(&cfg, &Device::Cpu, 11).unwrap();
    let target = poses(2, cfg.horizon, 12);
    let out = t
        .network
        .forward(&images(2, cfg.image.image_size, 13), &poses(2, cfg.horizon, 14), &times(2, 15))
        .unwrap();
    let loss = (out - target).unwrap().sqr().unwrap().mean_all().unwrap();
    assert_every_parameter_learns(&t.varmap, &loss);
}

#[test]
fn every_vae_parameter_gets_a_gradient() {
    let cfg = MotionVaeConfig::preset(Preset::Tiny);
    let t = Trainable::<MotionVae>::new(&cfg, &Device::Cpu, 21).unwrap();
    let loss =
        t.network.loss(&poses(4, cfg.horizon, 22), &normal((4, cfg.latent_dim), 23)).unwrap();
    assert!(loss.kl > 0.0 && loss.mse.iter().all(|m| *m > 0.0));
    // The decoder's memory is the single latent token, so the cross-attention softmax is
    // over one key and always 1: its query projection cannot influence the output (its
    // gradient is exactly zero in PyTorch too). Every other parameter must learn.
    assert_every_parameter_learns_except(&t.varmap, &loss.total, &["cross_attn.q."]);
}

#[test]
fn every_latent_net_parameter_gets_a_gradient() {
    let cfg = LatentReverseConfig::preset(Preset::Tiny);
    let t = Trainable::<LatentReverseNet>::new(&cfg, &Device::Cpu, 31).unwrap();
    let z = normal((2, cfg.latent_dim), 32);
    let out = t.network.forward(&images(2, cfg.image.image_size, 33), &z, &times(2, 34)).unwrap();
    let loss = (out - normal((2, cfg.latent_dim), 35)).unwrap().sqr().unwrap().mean_all().unwrap();
    assert_every_parameter_learns(&t.varmap, &loss);
}

fn zero_head_outputs(varmap: &candle_nn::VarMap, prefix: &str) {
    let data = varmap.data().lock().unwrap();
    let mut zeroed = 0;
    for (name, var) in data.iter() {
        // The last layer of each head MLP is layer `2` (d -> h -> h -> dim).
        if name.starts_with(prefix) && name.contains(".2.") {
            var.set(&var.as_tensor().zeros_like().unwrap()).unwrap();
            zeroed += 1;
        }
    }
    assert!(zeroed >= 2, "no head layers found under {prefix}");
}

#[test]
fn zero_output_head_returns_the_input_poses() {
    let cfg = ReverseNetConfig::preset(Preset::Tiny);
    let t = Trainable::<ReverseNet>::new(&cfg, &Device::Cpu, 41).unwrap();
    zero_head_outputs(&t.varmap, "heads.");
    let input = poses(3, cfg.horizon, 42);
    let out =
        t.network.forward(&images(3, cfg.image.image_size, 43), &input, &times(3, 44)).unwrap();
    let diff =
        (out - &input).unwrap().abs().unwrap().max_all().unwrap().to_scalar::<f32>().unwrap();
    assert_eq!(diff, 0.0);
    // And with the heads intact the output differs from the input.
    let t = Trainable::<ReverseNet>::new(&cfg, &Device::Cpu, 41).unwrap();
    let out =
        t.network.forward(&images(3, cfg.image.image_size, 43), &input, &times(3, 44)).unwrap();
    assert!(
        (out - &input).unwrap().abs().unwrap().max_all().unwrap().to_scalar::<f32>().unwrap() > 0.0
    );
}

#[test]
fn zero_output_head_returns_the_input_latent() {
    let cfg = LatentReverseConfig::preset(Preset::Tiny);
    let t = Trainable::<LatentReverseNet>::new(&cfg, &Device::Cpu, 45).unwrap();
    zero_head_outputs(&t.varmap, "head.");
    let z = normal((2, cfg.latent_dim), 46);
    let out = t.network.forward(&images(2, cfg.image.image_size, 47), &z, &times(2, 48)).unwrap();
    assert_eq!(
        (out - &z).unwrap().abs().unwrap().max_all().unwrap().to_scalar::<f32>().unwrap(),
        0.0
    );
}

#[test]
fn image_features_condition_the_prediction() {
    // Two different images must give two different predictions (STE tokens reach the output).
    let cfg = ReverseNetConfig::preset(Preset::Tiny);
    let t = Trainable::<ReverseNet>::new(&cfg, &Device::Cpu, 51).unwrap();
    let p = poses(1, cfg.horizon, 52);
    let tt = times(1, 53);
    let a = t.network.forward(&images(1, cfg.image.image_size, 54), &p, &tt).unwrap();
    let b = t.network.forward(&images(1, cfg.image.image_size, 55), &p, &tt).unwrap();
    assert!((a - b).unwrap().abs().unwrap().max_all().unwrap().to_scalar::<f32>().unwrap() > 0.0);
}

/// Smooth synthetic motions: each sample is a random mix of a few slow sinusoids per channel.
fn smooth_motions(n: usize, s: usize, seed: u64) -> Tensor {
    use rand::Rng;
    let mut r = rng(seed);
    let mut v = Vec::with_capacity(n * s * POSE_DIM);
    let params: Vec<[f32; 3]> = (0..n)
        .map(|_| [r.random_range(-0.8..0.8), r.random_range(-0.8..0.8), r.random_range(0.0..1.0)])
        .collect();
    for p in &params {
        for l in 0..s {
            let x = l as f32 / (s - 1) as f32;
            for k in 0..POSE_DIM {
                let phase = k as f32 * 0.7;
                v.push(
                    p[0] * (x * 3.0 + phase).sin()
                        + p[1] * x
                        + 0.3 * p[2] * (phase - x * 2.0).cos(),
                );
            }
        }
    }
    Tensor::from_vec(v, (n, s, POSE_DIM), &Device::Cpu).unwrap()
}

#[test]
fn vae_learns_to_reconstruct_better_than_the_mean_motion() {
    let cfg = MotionVaeConfig::preset(Preset::Tiny);
    let data = smooth_motions(64, cfg.horizon, 61);
    let t = Trainable::<MotionVae>::new(&cfg, &Device::Cpu, 62).unwrap();
    let mut opt = AdamW::new(
        t.varmap.all_vars(),
        ParamsAdamW { lr: 3e-3, weight_decay: 0.0, ..Default::default() },
    )
    .unwrap();
    let mut r = rng(63);
    for step in 0..300 {
        let start = (step * 16) % 64;
        let batch = data.narrow(0, start, 16).unwrap();
        let noise = read_nets::standard_normal((16, cfg.latent_dim), &mut r, &Device::Cpu).unwrap();
        let loss = t.network.loss(&batch, &noise).unwrap();
        opt.backward_step(&loss.total).unwrap();
    }
    let recon = t.network.reconstruct(&data).unwrap();
    let mse = |a: &Tensor| {
        (a - &data).unwrap().sqr().unwrap().mean_all().unwrap().to_scalar::<f32>().unwrap()
    };
    let mean =
        data.mean_keepdim(0).unwrap().broadcast_as(data.shape()).unwrap().contiguous().unwrap();
    let (vae_mse, mean_mse) = (mse(&recon), mse(&mean));
    assert!(vae_mse < 0.5 * mean_mse, "VAE {vae_mse} vs mean motion {mean_mse}");
}

#[test]
fn the_depth_weight_scales_the_depth_term_alone() {
    let cfg = MotionVaeConfig::preset(Preset::Tiny);
    assert_eq!(cfg.depth_weight, 1.0, "the authors' loss");
    let (batch, noise) = (poses(3, cfg.horizon, 31), normal((3, cfg.latent_dim), 32));
    let loss_at = |w: f64| {
        let cfg = MotionVaeConfig { depth_weight: w, ..cfg.clone() };
        let t = Trainable::<MotionVae>::new(&cfg, &Device::Cpu, 33).unwrap();
        t.network.loss(&batch, &noise).unwrap()
    };
    let (one, five) = (loss_at(1.0), loss_at(5.0));
    assert_eq!(one.mse, five.mse, "the weight changes no reconstruction");
    let depth = f64::from(one.mse[1]);
    assert!(depth > 0.0);
    let gap = f64::from(five.total.to_scalar::<f32>().unwrap())
        - f64::from(one.total.to_scalar::<f32>().unwrap());
    assert!((gap - 4.0 * depth).abs() < 1e-5 * (1.0 + gap.abs()), "{gap} vs 4 x {depth}");
    // A model written before the weight existed reads as the authors' loss.
    let mut json = serde_json::to_value(&cfg).unwrap();
    json.as_object_mut().unwrap().remove("depth_weight");
    let old: MotionVaeConfig = serde_json::from_value(json).unwrap();
    assert_eq!(old, cfg);
    let bad = MotionVaeConfig { depth_weight: f64::NAN, ..cfg };
    assert!(read_nets::Validate::validate(&bad).is_err());
}

#[test]
fn every_guided_reverse_net_parameter_gets_a_gradient() {
    use read_nets::{Conditioning, GuidedReverseNet};
    let cfg = ReverseNetConfig::preset(Preset::Tiny);
    let t = Trainable::<GuidedReverseNet>::new(&cfg, &Device::Cpu, 11).unwrap();
    let imgs = images(2, cfg.image.image_size, 13);
    let (noisy, retrieved) = (poses(2, cfg.horizon, 14), poses(2, cfg.horizon, 16));
    let out = t
        .network
        .forward(&imgs, &noisy, &times(2, 15), &retrieved, Conditioning::ImageAndRetrieval)
        .unwrap();
    let target = poses(2, cfg.horizon, 12);
    let loss = (out - &target).unwrap().sqr().unwrap().mean_all().unwrap();
    assert_every_parameter_learns(&t.varmap, &loss);
    // Without the retrieval stream its embedding gets no gradient; without the image, the
    // image encoder none: the streams are really dropped.
    let out =
        t.network.forward(&imgs, &noisy, &times(2, 15), &retrieved, Conditioning::Image).unwrap();
    let loss = (out - &target).unwrap().sqr().unwrap().mean_all().unwrap();
    assert_dropped(&t.varmap, &loss, "retrieval_embed");
    let out = t
        .network
        .forward(&imgs, &noisy, &times(2, 15), &retrieved, Conditioning::Retrieval)
        .unwrap();
    let loss = (out - &target).unwrap().sqr().unwrap().mean_all().unwrap();
    assert_dropped(&t.varmap, &loss, "image_encoder");
}

/// The variables named with `dropped` get no (or an all-zero) gradient, every other one a
/// non-zero one.
fn assert_dropped(varmap: &candle_nn::VarMap, loss: &candle_core::Tensor, dropped: &str) {
    let grads = loss.backward().unwrap();
    let data = varmap.data().lock().unwrap();
    for (name, var) in data.iter() {
        let norm = grads
            .get(var.as_tensor())
            .map_or(0.0, |g| g.sqr().unwrap().sum_all().unwrap().to_scalar::<f32>().unwrap());
        if name.contains(dropped) {
            assert_eq!(norm, 0.0, "`{name}` should get no gradient");
        } else {
            assert!(norm > 0.0 && norm.is_finite(), "`{name}`: gradient norm {norm}");
        }
    }
}

#[test]
fn every_energy_net_parameter_gets_a_gradient_and_candidates_are_independent() {
    use read_nets::EnergyNet;
    let cfg = ReverseNetConfig::preset(Preset::Tiny);
    let t = Trainable::<EnergyNet>::new(&cfg, &Device::Cpu, 21).unwrap();
    let imgs = images(2, cfg.image.image_size, 22);
    let s = cfg.horizon;
    let motions = poses(6, s, 23).reshape((2, 3, s, 10)).unwrap();
    let e = t.network.energy(&imgs, &motions).unwrap();
    assert_eq!(e.dims(), &[2, 3]);
    // An InfoNCE-like objective: the first candidate of each image should win.
    let loss = candle_nn::loss::cross_entropy(
        &e.neg().unwrap(),
        &candle_core::Tensor::new(&[0u32, 0], &Device::Cpu).unwrap(),
    )
    .unwrap();
    assert_every_parameter_learns(&t.varmap, &loss);
    // Each candidate's energy depends on its own motion and its own image only.
    let one = t
        .network
        .energy(
            &imgs.narrow(0, 1, 1).unwrap(),
            &motions.narrow(0, 1, 1).unwrap().narrow(1, 2, 1).unwrap(),
        )
        .unwrap();
    let all = e.to_vec2::<f32>().unwrap();
    let one = one.to_vec2::<f32>().unwrap()[0][0];
    assert!((one - all[1][2]).abs() < 1e-5, "{one} vs {}", all[1][2]);
    assert!((all[1][0] - all[1][1]).abs() > 0.0);
    // Wrong shapes are named.
    let e = t.network.energy(&imgs, &poses(2, s, 3)).unwrap_err().to_string();
    assert!(e.contains("motions"), "{e}");
}

#[test]
fn every_byol_parameter_gets_a_gradient_and_the_loss_is_zero_for_equal_directions() {
    use read_nets::{ByolNet, byol_loss};
    let cfg = ReverseNetConfig::preset(Preset::Tiny);
    let online = Trainable::<ByolNet>::new(&cfg, &Device::Cpu, 31).unwrap();
    let target = Trainable::<ByolNet>::new(&cfg, &Device::Cpu, 32).unwrap();
    let (a, b) = (images(3, cfg.image.image_size, 33), images(3, cfg.image.image_size, 34));
    assert_eq!(online.network.represent(&a).unwrap().dims(), &[3, cfg.image.out_channels]);
    let loss =
        (byol_loss(&online.network.predict(&a).unwrap(), &target.network.project(&b).unwrap())
            .unwrap()
            + byol_loss(
                &online.network.predict(&b).unwrap(),
                &target.network.project(&a).unwrap(),
            )
            .unwrap())
        .unwrap();
    assert_every_parameter_learns(&online.varmap, &loss);
    // The loss is 2 - 2 cos: 0 for parallel vectors, 2 for orthogonal, 4 for opposite.
    let dev = Device::Cpu;
    let x = candle_core::Tensor::new(&[[1.0f32, 0.0], [0.0, 2.0], [3.0, 0.0]], &dev).unwrap();
    let y = candle_core::Tensor::new(&[[2.0f32, 0.0], [1.0, 0.0], [-1.0, 0.0]], &dev).unwrap();
    let l = byol_loss(&x, &y).unwrap().to_scalar::<f32>().unwrap();
    assert!((l - (0.0 + 2.0 + 4.0) / 3.0).abs() < 1e-5, "{l}");
}

#[test]
fn byol_projection_normalises_over_the_batch_so_a_shared_offset_or_scale_changes_nothing() {
    use candle_core::{DType, Tensor};
    use candle_nn::VarMap;
    use read_nets::ProjectionMlp;
    let dev = Device::Cpu;
    let varmap = VarMap::new();
    // Seeded weights, and inputs spread widely enough that every hidden unit's variance
    // over the batch dwarfs the normalisation's epsilon (1e-5): near it, scaling the input
    // is not exactly invisible (3c / sqrt(9v + eps) against c / sqrt(v + eps)), and with
    // candle's unseeded initialisation the test failed one run in a few.
    let vb = read_nets::seeded_var_builder(&varmap, 5, DType::F32, &dev);
    let mlp = ProjectionMlp::new([4, 16, 4], vb).unwrap();
    let x = Tensor::new(
        &[[0.3f32, -1.0, 2.0, 0.5], [1.5, 0.2, -0.7, 0.0], [-0.4, 0.9, 0.1, -1.2]],
        &dev,
    )
    .unwrap()
    .affine(10.0, 0.0)
    .unwrap();
    let offset = Tensor::new(&[[5.0f32, -3.0, 1.0, 2.0]], &dev).unwrap();
    let base = mlp.forward(&x).unwrap();
    let shifted = mlp.forward(&x.broadcast_add(&offset).unwrap()).unwrap();
    let scaled = mlp.forward(&x.affine(3.0, 0.0).unwrap()).unwrap();
    for other in [shifted, scaled] {
        let gap = (&base - &other).unwrap().abs().unwrap().max_all().unwrap();
        assert!(gap.to_scalar::<f32>().unwrap() < 1e-3, "{gap}");
    }
    // Rows still differ: the statistics are the batch's, not one row's.
    let rows = (base.get(0).unwrap() - base.get(1).unwrap()).unwrap().abs().unwrap();
    assert!(rows.max_all().unwrap().to_scalar::<f32>().unwrap() > 1e-3);
}
