//! Training: the loss falls, runs are reproducible by seed, checkpoints resume, and frozen
//! encoders stay untouched.

use selectfusion::model::{Fusion, Modality, ModelKind, Preset, Task};
use selectfusion::train::{DataSpec, Recipe, TemperatureSchedule, train};
use std::sync::atomic::AtomicBool;

fn recipe(kind: ModelKind, out: &std::path::Path, epochs: usize) -> Recipe {
    Recipe {
        name: "t".into(),
        task: Task::Vio,
        kind,
        preset: Preset::Compact,
        data: DataSpec {
            train: vec!["synthetic:driving?seed=31&frames=41&width=192&height=64&lidar=0".into()],
            validation: vec![
                "synthetic:driving?seed=32&frames=21&width=192&height=64&lidar=0".into(),
            ],
            augment: "missing-image=0.2".into(),
        },
        epochs,
        batch: 4,
        sequence_length: 5,
        window_stride: 5,
        learning_rate: 1e-3,
        temperature: TemperatureSchedule::OverTraining {
            start: 1.0,
            end: 0.5,
        },
        seed: 3,
        init_from: None,
        init_also: Vec::new(),
        freeze: Vec::new(),
        out_dir: out.to_path_buf(),
        hard_logits: Default::default(),
        hard_keep_bias: None,
        mask_penalty: None,
        window_translation_weight: None,
        carry_state: None,
        learning_rate_end: None,
    }
}

#[test]
fn imu_model_learns_reproducibly_and_resumes() {
    let dir = tempfile::tempdir().unwrap();
    let stop = AtomicBool::new(false);
    let r = recipe(ModelKind::Single(Modality::Inertial), dir.path(), 6);
    let a = train(&r, false, &stop).unwrap();
    let e = &a.log.epochs;
    assert_eq!(e.len(), 6);
    assert!(
        e[5].train_loss < e[0].train_loss * 0.8,
        "training loss falls: {:?}",
        e.iter().map(|x| x.train_loss).collect::<Vec<_>>()
    );
    assert!(
        dir.path().join("t.safetensors").is_file()
            && dir.path().join("t.json").is_file()
            && dir.path().join("t.log.json").is_file()
    );
    // Same seed, same weights.
    let dir2 = tempfile::tempdir().unwrap();
    let b = train(
        &recipe(ModelKind::Single(Modality::Inertial), dir2.path(), 6),
        false,
        &stop,
    )
    .unwrap();
    assert_eq!(
        std::fs::read(&a.weights).unwrap(),
        std::fs::read(&b.weights).unwrap()
    );
    // Resume: a 3-epoch run continued to 6 epochs logs 6 epochs.
    let dir3 = tempfile::tempdir().unwrap();
    let mut r3 = recipe(ModelKind::Single(Modality::Inertial), dir3.path(), 3);
    train(&r3, false, &stop).unwrap();
    r3.epochs = 6;
    let c = train(&r3, true, &stop).unwrap();
    assert_eq!(c.log.epochs.len(), 6);
    assert_eq!(c.log.epochs[0].train_loss, e[0].train_loss);
}

#[test]
fn interrupted_run_leaves_a_checkpoint_and_frozen_encoders_stay_put() {
    let dir = tempfile::tempdir().unwrap();
    let stop = AtomicBool::new(true); // as if Ctrl-C arrived during the first step
    let r = recipe(ModelKind::Single(Modality::Inertial), dir.path(), 5);
    let out = train(&r, false, &stop).unwrap();
    assert!(out.log.interrupted);
    assert_eq!(out.log.epochs.len(), 1);
    assert!(dir.path().join("t.last.safetensors").is_file());
    // A fused model initialised from a vision checkpoint with the visual encoder frozen keeps it.
    let stop = AtomicBool::new(false);
    let mut v = recipe(ModelKind::Single(Modality::Visual), dir.path(), 1);
    v.name = "v".into();
    let vision = train(&v, false, &stop).unwrap();
    let mut h = recipe(ModelKind::Fused(Fusion::Hard), dir.path(), 2);
    h.name = "h".into();
    h.init_from = Some(vision.weights.clone());
    h.freeze = vec![Modality::Visual];
    let hard = train(&h, false, &stop).unwrap();
    let a = candle_core::safetensors::load(&vision.weights, &candle_core::Device::Cpu).unwrap();
    let b = candle_core::safetensors::load(&hard.weights, &candle_core::Device::Cpu).unwrap();
    for name in ["flownet.conv1.0.weight", "fc_flownet.fc.0.weight"] {
        let d = selectfusion::model::max_abs_diff(&a[name], &b[name]).unwrap();
        assert_eq!(d, 0.0, "{name} is frozen");
    }
}

#[test]
fn cosine_learning_rate_and_keep_bias_initialisation() {
    let stop = AtomicBool::new(false);
    // Cosine decay: the logged rate falls every epoch and ends near `learning_rate_end`.
    let dir = tempfile::tempdir().unwrap();
    let mut r = recipe(ModelKind::Single(Modality::Inertial), dir.path(), 4);
    r.learning_rate_end = Some(1e-5);
    let out = train(&r, false, &stop).unwrap();
    let rates: Vec<f64> = out.log.epochs.iter().map(|e| e.learning_rate).collect();
    assert!(rates.windows(2).all(|w| w[1] < w[0]), "{rates:?}");
    assert!(rates[0] < 1e-3 && rates[0] > 5e-4, "{rates:?}");
    assert!((rates[3] - 1e-5).abs() < 1e-5, "{rates:?}");
    // Keep bias: the hard mask's last layer starts with keep scores at the bias, drop at 0
    // (one epoch at a negligible learning rate leaves them there).
    let dir = tempfile::tempdir().unwrap();
    let mut r = recipe(ModelKind::Fused(Fusion::Hard), dir.path(), 1);
    r.learning_rate = 1e-12;
    r.hard_keep_bias = Some(3.0);
    let out = train(&r, false, &stop).unwrap();
    let tensors = candle_core::safetensors::load(&out.weights, &candle_core::Device::Cpu).unwrap();
    let (_, bias) = tensors
        .iter()
        .find(|(k, _)| k.ends_with("hard_mask.fc.2.bias"))
        .expect("hard mask bias");
    let v: Vec<f32> = bias.to_vec1().unwrap();
    assert!(v.len() >= 2 && v.len().is_multiple_of(2));
    for pair in v.chunks(2) {
        assert!(
            pair[0].abs() < 1e-6 && (pair[1] - 3.0).abs() < 1e-6,
            "{pair:?}"
        );
    }
    // Asking for it without a hard mask is an error naming the option.
    let dir = tempfile::tempdir().unwrap();
    let mut r = recipe(ModelKind::Fused(Fusion::Soft), dir.path(), 1);
    r.hard_keep_bias = Some(1.0);
    let err = train(&r, false, &stop).unwrap_err().to_string();
    assert!(err.contains("hard_keep_bias"), "{err}");
}

#[test]
fn mask_penalty_lowers_the_kept_fraction() {
    let stop = AtomicBool::new(false);
    let kept = |penalty: Option<f64>| {
        let dir = tempfile::tempdir().unwrap();
        let mut r = recipe(ModelKind::Fused(Fusion::Soft), dir.path(), 5);
        r.mask_penalty = penalty;
        let out = train(&r, false, &stop).unwrap();
        let means: Vec<f64> = out
            .log
            .epochs
            .iter()
            .map(|e| e.mask_mean.expect("a soft model logs its mask mean"))
            .collect();
        assert!(means.iter().all(|m| (0.0..=1.0).contains(m)), "{means:?}");
        means[4]
    };
    // The pose loss of this tiny untrained model is ~10: a weight of 100 makes the cost of
    // kept features dominate the mask's gradient.
    let (free, penalised) = (kept(None), kept(Some(100.0)));
    assert!(
        penalised < free - 0.2,
        "mean mask {penalised} with the penalty vs {free} without"
    );
    // A model without a mask has nothing to penalise.
    let dir = tempfile::tempdir().unwrap();
    let mut r = recipe(ModelKind::Fused(Fusion::Direct), dir.path(), 1);
    r.mask_penalty = Some(0.1);
    let err = train(&r, false, &stop).unwrap_err().to_string();
    assert!(err.contains("mask_penalty"), "{err}");
    let out = train(
        &recipe(ModelKind::Fused(Fusion::Direct), dir.path(), 1),
        false,
        &stop,
    )
    .unwrap();
    assert!(out.log.epochs[0].mask_mean.is_none());
}

/// The conv op's backward sums over a batch's images on several threads; the weights still
/// repeat bit for bit.
#[test]
fn vision_training_repeats_exactly() {
    let stop = AtomicBool::new(false);
    let weights = || {
        let dir = tempfile::tempdir().unwrap();
        let r = recipe(ModelKind::Single(Modality::Visual), dir.path(), 2);
        let out = train(&r, false, &stop).unwrap();
        std::fs::read(&out.weights).unwrap()
    };
    assert!(
        weights() == weights(),
        "two runs of one recipe gave different weights"
    );
}

#[test]
fn window_translation_loss_is_added_for_odometry_only() {
    let stop = AtomicBool::new(false);
    let dir = tempfile::tempdir().unwrap();
    let plain = train(
        &recipe(ModelKind::Single(Modality::Inertial), dir.path(), 1),
        false,
        &stop,
    )
    .unwrap();
    let dir = tempfile::tempdir().unwrap();
    let mut r = recipe(ModelKind::Single(Modality::Inertial), dir.path(), 1);
    r.window_translation_weight = Some(1.0);
    let windowed = train(&r, false, &stop).unwrap();
    assert!(
        windowed.log.epochs[0].train_loss > plain.log.epochs[0].train_loss,
        "{} vs {}",
        windowed.log.epochs[0].train_loss,
        plain.log.epochs[0].train_loss
    );
    let dir = tempfile::tempdir().unwrap();
    let mut r = recipe(ModelKind::Single(Modality::Rgb), dir.path(), 1);
    r.task = selectfusion::model::Task::Reloc;
    r.data.train = vec!["synthetic:room?seed=1&take=0&frames=11&width=64&height=64".into()];
    r.data.validation = vec!["synthetic:room?seed=1&take=1&frames=6&width=64&height=64".into()];
    r.data.augment = String::new();
    r.window_translation_weight = Some(1.0);
    let err = train(&r, false, &stop).unwrap_err().to_string();
    assert!(err.contains("window_translation_weight"), "{err}");
}

#[test]
fn carried_state_trains_through_runs_of_windows_reproducibly() {
    let stop = AtomicBool::new(false);
    let weights = |carry: Option<usize>| {
        let dir = tempfile::tempdir().unwrap();
        let mut r = recipe(ModelKind::Single(Modality::Inertial), dir.path(), 2);
        r.carry_state = carry;
        let out = train(&r, false, &stop).unwrap();
        assert!(out.log.epochs.iter().all(|e| e.val_loss.is_finite()));
        std::fs::read(&out.weights).unwrap()
    };
    let carried = weights(Some(2));
    assert_eq!(carried, weights(Some(2)), "same seed, same weights");
    assert_ne!(carried, weights(None), "the carried state changes training");
    // Runs of windows need windows that follow each other.
    let dir = tempfile::tempdir().unwrap();
    let mut r = recipe(ModelKind::Single(Modality::Inertial), dir.path(), 1);
    r.carry_state = Some(2);
    r.window_stride = 1;
    let err = train(&r, false, &stop).unwrap_err().to_string();
    assert!(err.contains("carry_state"), "{err}");
}
