//! Checkpoint round trips and the errors for mismatched files.

mod common;

use candle_core::{Device, Tensor};
use common::*;
use read_nets::{
    CheckpointPaths, MotionVae, MotionVaeConfig, NetsError, Preset, ReverseNet, ReverseNetConfig,
    Trainable, load_checkpoint, save_checkpoint,
};

fn outputs(net: &ReverseNet, cfg: &ReverseNetConfig) -> Vec<f32> {
    net.forward(&images(1, cfg.image.image_size, 1), &poses(1, cfg.horizon, 2), &times(1, 3))
        .unwrap()
        .flatten_all()
        .unwrap()
        .to_vec1::<f32>()
        .unwrap()
}

#[test]
fn round_trip_restores_the_outputs() {
    let dir = tempfile::tempdir().unwrap();
    let stem = dir.path().join("reverse");
    let cfg = ReverseNetConfig::preset(Preset::Tiny);
    let saved = Trainable::<ReverseNet>::new(&cfg, &Device::Cpu, 5).unwrap();
    let paths = save_checkpoint::<ReverseNet>(&stem, &cfg, &saved.varmap).unwrap();
    assert_eq!(paths, CheckpointPaths::for_stem(&stem));
    assert!(paths.weights.exists() && paths.config.exists());
    // No temporary files are left behind.
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 2);
    let loaded = load_checkpoint::<ReverseNet>(&stem, &Device::Cpu, Some(&cfg)).unwrap();
    assert_eq!(outputs(&loaded.network, &cfg), outputs(&saved.network, &cfg));
    assert_eq!(loaded.network.config(), &cfg);
}

#[test]
fn config_mismatch_names_the_field() {
    let dir = tempfile::tempdir().unwrap();
    let stem = dir.path().join("reverse");
    let cfg = ReverseNetConfig::preset(Preset::Tiny);
    let saved = Trainable::<ReverseNet>::new(&cfg, &Device::Cpu, 5).unwrap();
    save_checkpoint::<ReverseNet>(&stem, &cfg, &saved.varmap).unwrap();
    let mut other = cfg.clone();
    other.transformer.layers = 2;
    match load_checkpoint::<ReverseNet>(&stem, &Device::Cpu, Some(&other)) {
        Err(NetsError::ConfigMismatch { field, .. }) => assert_eq!(field, "transformer.layers"),
        Err(e) => panic!("unexpected error {e}"),
        Ok(_) => panic!("mismatch accepted"),
    }
    // The wrong kind of network.
    assert!(matches!(
        load_checkpoint::<MotionVae>(&stem, &Device::Cpu, None),
        Err(NetsError::KindMismatch { .. })
    ));
}

fn rewrite_weights(
    stem: &std::path::Path,
    edit: impl FnOnce(&mut std::collections::HashMap<String, Tensor>),
) {
    let path = CheckpointPaths::for_stem(stem).weights;
    let mut tensors = candle_core::safetensors::load(&path, &Device::Cpu).unwrap();
    edit(&mut tensors);
    candle_core::safetensors::save(&tensors, &path).unwrap();
}

#[test]
fn missing_wrong_shape_and_surplus_tensors_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let stem = dir.path().join("vae");
    let cfg = MotionVaeConfig::preset(Preset::Tiny);
    let saved = Trainable::<MotionVae>::new(&cfg, &Device::Cpu, 5).unwrap();
    save_checkpoint::<MotionVae>(&stem, &cfg, &saved.varmap).unwrap();
    let victim = "encoder.mu_token".to_string();

    rewrite_weights(&stem, |t| {
        t.remove(&victim);
    });
    match load_checkpoint::<MotionVae>(&stem, &Device::Cpu, None) {
        Err(NetsError::MissingTensor { name, .. }) => assert_eq!(name, victim),
        other => panic!("expected MissingTensor, got {:?}", other.err()),
    }

    rewrite_weights(&stem, |t| {
        t.insert(victim.clone(), Tensor::zeros(3, candle_core::DType::F32, &Device::Cpu).unwrap());
    });
    match load_checkpoint::<MotionVae>(&stem, &Device::Cpu, None) {
        Err(NetsError::TensorShape { name, expected, found, .. }) => {
            assert_eq!(name, victim);
            assert_eq!(expected, vec![cfg.latent_dim]);
            assert_eq!(found, vec![3]);
        }
        other => panic!("expected TensorShape, got {:?}", other.err()),
    }

    rewrite_weights(&stem, |t| {
        t.insert(
            victim.clone(),
            Tensor::zeros(cfg.latent_dim, candle_core::DType::F32, &Device::Cpu).unwrap(),
        );
        t.insert(
            "extra.weight".into(),
            Tensor::zeros(2, candle_core::DType::F32, &Device::Cpu).unwrap(),
        );
    });
    match load_checkpoint::<MotionVae>(&stem, &Device::Cpu, None) {
        Err(NetsError::UnexpectedTensor { name, .. }) => assert_eq!(name, "extra.weight"),
        other => panic!("expected UnexpectedTensor, got {:?}", other.err()),
    }
}

#[test]
fn invalid_stored_config_is_rejected() {
    let dir = tempfile::tempdir().unwrap();
    let stem = dir.path().join("reverse");
    let cfg = ReverseNetConfig::preset(Preset::Tiny);
    let saved = Trainable::<ReverseNet>::new(&cfg, &Device::Cpu, 5).unwrap();
    let paths = save_checkpoint::<ReverseNet>(&stem, &cfg, &saved.varmap).unwrap();
    let text =
        std::fs::read_to_string(&paths.config).unwrap().replace("\"heads\": 2", "\"heads\": 3");
    std::fs::write(&paths.config, text).unwrap();
    let err = load_checkpoint::<ReverseNet>(&stem, &Device::Cpu, None).err().unwrap().to_string();
    assert!(err.contains("transformer.heads"), "{err}");
    std::fs::write(&paths.config, "{not json").unwrap();
    assert!(matches!(
        load_checkpoint::<ReverseNet>(&stem, &Device::Cpu, None),
        Err(NetsError::Json { .. })
    ));
}
