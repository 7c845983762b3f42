//! The gradient checks again with every fused kernel switched off, and the network-level
//! comparison of the fused kernels with the primitive formulas. The kernel choice is per
//! thread ([`with_fused_ops`]), so these tests do not race with each other.

mod common;

use candle_core::Device;
use common::*;
use read_nets::ops::{FusedOps, fused_dispatches, with_fused_ops};
use read_nets::{
    LatentReverseConfig, LatentReverseNet, MotionVae, MotionVaeConfig, Preset, ReverseNet,
    ReverseNetConfig, Trainable,
};

#[test]
fn every_parameter_gets_a_gradient_through_the_primitive_ops() {
    let before = fused_dispatches();
    with_fused_ops(FusedOps::NONE, primitive_gradient_checks);
    assert_eq!(fused_dispatches(), before, "a fused kernel ran with every kernel switched off");
}

fn primitive_gradient_checks() {
    let cfg = ReverseNetConfig::preset(Preset::Tiny);
    let t = Trainable::<ReverseNet>::new(&cfg, &Device::Cpu, 11).unwrap();
    let out = t
        .network
        .forward(&images(2, cfg.image.image_size, 13), &poses(2, cfg.horizon, 14), &times(2, 15))
        .unwrap();
    let loss = (out - poses(2, cfg.horizon, 12)).unwrap().sqr().unwrap().mean_all().unwrap();
    assert_every_parameter_learns(&t.varmap, &loss);

    let cfg = MotionVaeConfig::preset(Preset::Tiny);
    let t = Trainable::<MotionVae>::new(&cfg, &Device::Cpu, 21).unwrap();
    let loss =
        t.network.loss(&poses(4, cfg.horizon, 22), &normal((4, cfg.latent_dim), 23)).unwrap();
    assert_every_parameter_learns_except(&t.varmap, &loss.total, &["cross_attn.q."]);

    let cfg = LatentReverseConfig::preset(Preset::Tiny);
    let t = Trainable::<LatentReverseNet>::new(&cfg, &Device::Cpu, 31).unwrap();
    let z = normal((2, cfg.latent_dim), 32);
    let out = t.network.forward(&images(2, cfg.image.image_size, 33), &z, &times(2, 34)).unwrap();
    let loss = (out - normal((2, cfg.latent_dim), 35)).unwrap().sqr().unwrap().mean_all().unwrap();
    assert_every_parameter_learns(&t.varmap, &loss);
}

#[test]
fn fused_and_primitive_networks_agree() {
    // Same weights, same inputs: the network output must not depend on the kernels.
    let cfg = ReverseNetConfig::preset(Preset::Tiny);
    let t = Trainable::<ReverseNet>::new(&cfg, &Device::Cpu, 5).unwrap();
    let x = (images(2, cfg.image.image_size, 1), poses(2, cfg.horizon, 2), times(2, 3));
    let run = || {
        t.network
            .forward(&x.0, &x.1, &x.2)
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1::<f32>()
            .unwrap()
    };
    let before = fused_dispatches();
    let fused = with_fused_ops(FusedOps::ALL, run);
    let fused_kernels = fused_dispatches() - before;
    let primitive = with_fused_ops(FusedOps::NONE, run);
    // Otherwise both sides ran the same code and the comparison would prove nothing.
    assert!(fused_kernels > 0, "the fused forward pass dispatched no fused kernel");
    assert_eq!(fused_dispatches() - before, fused_kernels, "the primitive pass ran a kernel");
    assert_eq!(fused.len(), primitive.len());
    for (a, b) in fused.iter().zip(&primitive) {
        assert!((a - b).abs() < 1e-4, "{a} vs {b}");
    }
}
