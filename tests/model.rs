//! The assembled networks: shapes, masks per modality, input errors, weights I/O with shape
//! checks, and loading a PyTorch state dict of the same architecture.

use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};
use selectfusion::model::{
    ForwardContext, Fusion, HardInference, Modality, ModelConfig, ModelError, ModelInputs,
    ModelKind, Preset, SelectFusion, Task, load_with_config, max_abs_diff, save_model,
};

fn rng() -> rand_chacha::ChaCha8Rng {
    selectfusion::rng::rng_for(0, "test", 0)
}

fn build(cfg: &ModelConfig) -> (SelectFusion, VarMap) {
    let varmap = VarMap::new();
    let vb = VarBuilder::from_varmap(&varmap, DType::F32, &Device::Cpu);
    (SelectFusion::new(cfg, vb).unwrap(), varmap)
}

fn random_inputs(cfg: &ModelConfig, n: usize) -> ModelInputs {
    let d = Device::Cpu;
    let r = |shape: &[usize]| Some(Tensor::randn(0f32, 1.0, shape, &d).unwrap());
    let f = &cfg.flownet;
    let l = &cfg.lidar_flownet;
    ModelInputs {
        visual: r(&[n, f.in_channels, f.height, f.width]),
        inertial: r(&[n, cfg.imu.window, 6]),
        lidar: r(&[n, l.in_channels, l.height, l.width]),
        rgb: r(&[n, 3, cfg.rgb_resnet.height, cfg.rgb_resnet.width]),
        depth: r(&[n, 1, cfg.depth_resnet.height, cfg.depth_resnet.width]),
        cached: Vec::new(),
        cached_trunk: Vec::new(),
    }
}

#[test]
fn every_task_and_kind_runs_and_reports_its_masks() {
    let kinds = |task: Task| {
        let [a, b] = task.modalities();
        vec![
            ModelKind::Single(a),
            ModelKind::Single(b),
            ModelKind::Fused(Fusion::Direct),
            ModelKind::Fused(Fusion::Soft),
            ModelKind::Fused(Fusion::Hard),
        ]
    };
    for task in [Task::Vio, Task::Lvo, Task::Reloc] {
        for kind in kinds(task) {
            let cfg = ModelConfig::preset(Preset::Compact, task, kind);
            let (model, _) = build(&cfg);
            let inputs = random_inputs(&cfg, 2);
            let mut r = rng();
            let mut ctx = ForwardContext {
                train: false,
                temperature: cfg.temperature,
                rng: &mut r,
            };
            let out = model
                .step(&inputs, &model.zero_state(2).unwrap(), &mut ctx)
                .unwrap();
            let k = if task == Task::Reloc { 7 } else { 6 };
            assert_eq!(out.pose.dims(), &[2, k], "{}", cfg.name());
            match kind {
                ModelKind::Fused(Fusion::Direct) | ModelKind::Single(_) => {
                    assert!(out.masks.is_none())
                }
                ModelKind::Fused(f) => {
                    let masks = out.masks.expect("fused models return masks");
                    let [a, b] = task.modalities();
                    assert_eq!(masks.per_modality[0].0, a);
                    assert_eq!(masks.per_modality[1].0, b);
                    assert_eq!(masks.per_modality[0].1.dims(), &[2, cfg.feature_dim(a)]);
                    assert_eq!(masks.per_modality[1].1.dims(), &[2, cfg.feature_dim(b)]);
                    let v: Vec<f32> = masks.full.flatten_all().unwrap().to_vec1().unwrap();
                    if f == Fusion::Hard {
                        assert!(
                            v.iter().all(|x| *x == 0.0 || *x == 1.0),
                            "hard masks are 0/1"
                        );
                    } else {
                        assert!(
                            v.iter().all(|x| (0.0..=1.0).contains(x)),
                            "soft masks are weights in [0, 1]"
                        );
                        assert!(
                            v.iter().any(|x| *x > 0.0 && *x < 1.0),
                            "soft masks are not binary"
                        );
                    }
                    let rates = masks.selection_rates().unwrap();
                    assert_eq!(rates.len(), 2);
                    assert!(rates.iter().flatten().all(|r| (0.0..=1.0).contains(r)));
                }
            }
        }
    }
}

#[test]
fn windows_match_steps_in_deterministic_mode() {
    let mut cfg = ModelConfig::preset(Preset::Compact, Task::Vio, ModelKind::Fused(Fusion::Hard));
    cfg.hard_inference = HardInference::Argmax;
    let (model, _) = build(&cfg);
    let inputs = random_inputs(&cfg, 3);
    let mut r = rng();
    let mut ctx = ForwardContext {
        train: false,
        temperature: 0.5,
        rng: &mut r,
    };
    let win = model
        .forward_window(&inputs, 1, 3, &model.zero_state(1).unwrap(), &mut ctx)
        .unwrap();
    let mut state = model.zero_state(1).unwrap();
    for t in 0..3 {
        let one = ModelInputs {
            visual: Some(inputs.visual.as_ref().unwrap().narrow(0, t, 1).unwrap()),
            inertial: Some(inputs.inertial.as_ref().unwrap().narrow(0, t, 1).unwrap()),
            ..Default::default()
        };
        let out = model.step(&one, &state, &mut ctx).unwrap();
        let d = max_abs_diff(
            &out.pose,
            &win.pose.narrow(1, t, 1).unwrap().squeeze(1).unwrap(),
        )
        .unwrap();
        assert!(d < 1e-5, "step {t}: {d}");
        state = out.state;
    }
}

#[test]
fn wrong_inputs_are_clear_errors() {
    let cfg = ModelConfig::preset(Preset::Compact, Task::Vio, ModelKind::Fused(Fusion::Soft));
    let (model, _) = build(&cfg);
    let mut inputs = random_inputs(&cfg, 1);
    inputs.visual = Some(Tensor::zeros((1, 6, 128, 416), DType::F32, &Device::Cpu).unwrap());
    let mut r = rng();
    let mut ctx = ForwardContext {
        train: false,
        temperature: 0.5,
        rng: &mut r,
    };
    let e = model
        .step(&inputs, &model.zero_state(1).unwrap(), &mut ctx)
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.contains("visual") && e.contains("128") && e.contains("192"),
        "{e}"
    );
    let mut inputs = random_inputs(&cfg, 1);
    inputs.inertial = Some(Tensor::zeros((1, 10, 6), DType::F32, &Device::Cpu).unwrap());
    let e = model
        .step(&inputs, &model.zero_state(1).unwrap(), &mut ctx)
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.contains("inertial") && e.contains("10") && e.contains("11"),
        "{e}"
    );
    inputs.inertial = None;
    let e = model
        .step(&inputs, &model.zero_state(1).unwrap(), &mut ctx)
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("inertial") && e.contains("vio-soft"), "{e}");
    let window = vec![
        selectfusion::sensors::ImuSample {
            t_ns: 0,
            gyro_rad_per_s: Default::default(),
            accel_m_per_s2: Default::default()
        };
        10
    ];
    let e = selectfusion::model::input::imu_input(&window, &cfg, &Device::Cpu)
        .unwrap_err()
        .to_string();
    assert!(e.contains("10 samples") && e.contains("expects 11"), "{e}");
}

#[test]
fn save_load_round_trip_and_shape_mismatch_names_the_tensor() {
    let mut cfg = ModelConfig::preset(Preset::Compact, Task::Vio, ModelKind::Fused(Fusion::Hard));
    cfg.hard_inference = HardInference::Argmax;
    let (model, varmap) = build(&cfg);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("vio-hard.safetensors");
    save_model(&varmap, &cfg, &path).unwrap();
    assert!(dir.path().join("vio-hard.json").is_file());
    let (loaded, _) = selectfusion::model::load_model(&path, &Device::Cpu).unwrap();
    assert_eq!(loaded.config(), &cfg);
    let inputs = random_inputs(&cfg, 1);
    let mut r = rng();
    let mut ctx = ForwardContext {
        train: false,
        temperature: 0.5,
        rng: &mut r,
    };
    let a = model
        .step(&inputs, &model.zero_state(1).unwrap(), &mut ctx)
        .unwrap()
        .pose;
    let b = loaded
        .step(&inputs, &loaded.zero_state(1).unwrap(), &mut ctx)
        .unwrap()
        .pose;
    assert_eq!(a.to_vec2::<f32>().unwrap(), b.to_vec2::<f32>().unwrap());
    let mut other = cfg.clone();
    other.flownet.feature_dim = 32;
    let e = load_with_config(&other, &path, &Device::Cpu).err().unwrap();
    let ModelError::ShapeMismatch {
        ref tensor,
        ref found,
        ref expected,
        ..
    } = e
    else {
        panic!("{e}")
    };
    let msg = e.to_string();
    assert!(
        msg.contains(tensor.as_str()) && msg.contains("vio-hard.safetensors"),
        "{msg}"
    );
    assert_ne!(found, expected);
    let mut single = cfg.clone();
    single.kind = ModelKind::Fused(Fusion::Soft);
    let e = load_with_config(&single, &path, &Device::Cpu)
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("soft_mask.fc.0") && e.contains("missing"), "{e}");
}

#[test]
fn pytorch_state_dict_of_the_same_architecture_loads_and_agrees() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/parity");
    let mut cfg = ModelConfig::preset(Preset::Compact, Task::Vio, ModelKind::Fused(Fusion::Hard));
    cfg.flownet = selectfusion::model::flownet::FlowNetConfig {
        in_channels: 6,
        height: 64,
        width: 64,
        widths: vec![4, 8, 16, 16, 32, 32, 32, 32, 64, 64],
        activate_last: false,
        feature_dim: 10,
        conv_impl: Default::default(),
    };
    cfg.imu.hidden_dim = 16;
    cfg.temporal.hidden_dim = 16;
    cfg.temporal.input_dim = cfg.fused_dim();
    cfg.hard_inference = HardInference::Argmax;
    let (model, _) = load_with_config(
        &cfg,
        std::path::Path::new(&format!("{dir}/tiny_vio_hard.pth")),
        &Device::Cpu,
    )
    .unwrap();
    let io =
        candle_core::safetensors::load(format!("{dir}/tiny_vio_hard.io.safetensors"), &Device::Cpu)
            .unwrap();
    let inputs = ModelInputs {
        visual: Some(io["in.visual"].clone()),
        inertial: Some(io["in.imu"].clone()),
        ..Default::default()
    };
    let mut r = rng();
    let mut ctx = ForwardContext {
        train: false,
        temperature: 0.5,
        rng: &mut r,
    };
    let out = model
        .forward_window(&inputs, 1, 2, &model.zero_state(1).unwrap(), &mut ctx)
        .unwrap();
    let d = max_abs_diff(&out.pose, &io["out.pose"]).unwrap();
    assert!(d < 1e-4, "pose differs from PyTorch by {d}");
    let masks = out.masks.unwrap();
    assert_eq!(
        masks.full.to_vec2::<f32>().unwrap(),
        io["out.mask"].to_vec2::<f32>().unwrap()
    );
    assert_eq!(masks.per_modality[0].0, Modality::Visual);
}
