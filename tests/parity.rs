//! Golden parity with PyTorch for each block type. The fixtures in tests/parity/ were produced
//! by tests/parity/make_golden.py (torch 2.x, seed 0): weights, inputs and outputs of modules
//! built with the authors' names. Agreement is asserted to 1e-4.

use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};
use selectfusion::model::flownet::{FlowNetConfig, FlowNetEncoder};
use selectfusion::model::fusion::{GumbelMode, HardMask, SoftMask};
use selectfusion::model::heads::{AbsolutePoseHead, RelativePoseHead};
use selectfusion::model::imu_lstm::{ImuEncoder, ImuEncoderConfig};
use selectfusion::model::resnet::BasicBlock;
use selectfusion::model::temporal::{TemporalConfig, TemporalLstm};
use std::collections::HashMap;

const TOL: f32 = 1e-4;

struct Golden {
    weights: HashMap<String, Tensor>,
    tensors: HashMap<String, Tensor>,
}

fn golden(name: &str) -> Golden {
    let path = format!(
        "{}/tests/parity/{name}.safetensors",
        env!("CARGO_MANIFEST_DIR")
    );
    let all = candle_core::safetensors::load(&path, &Device::Cpu)
        .unwrap_or_else(|e| panic!("{path}: {e}"));
    let weights = all
        .iter()
        .filter_map(|(k, v)| k.strip_prefix("w.").map(|k| (k.to_string(), v.clone())))
        .collect();
    Golden {
        weights,
        tensors: all,
    }
}

impl Golden {
    fn vb(&self) -> VarBuilder<'static> {
        VarBuilder::from_tensors(self.weights.clone(), DType::F32, &Device::Cpu)
    }
    fn get(&self, k: &str) -> &Tensor {
        self.tensors
            .get(k)
            .unwrap_or_else(|| panic!("fixture lacks {k}"))
    }
}

fn assert_close(a: &Tensor, b: &Tensor, what: &str) {
    assert_eq!(a.dims(), b.dims(), "{what}: shapes");
    let d = selectfusion::model::max_abs_diff(a, b).unwrap();
    assert!(d < TOL, "{what}: max |diff| = {d}");
}

#[test]
fn parity_flownet_conv_stack_and_projection() {
    let g = golden("flownet");
    let cfg = FlowNetConfig {
        in_channels: 6,
        height: 64,
        width: 64,
        widths: vec![4, 8, 16, 16, 32, 32, 32, 32, 64, 64],
        activate_last: false,
        feature_dim: 10,
        conv_impl: Default::default(),
    };
    let vb = g.vb();
    let enc = FlowNetEncoder::new(&cfg, vb.pp("flownet"), vb.pp("fc_flownet")).unwrap();
    let x = g.get("in.x");
    assert_close(
        &enc.conv_features(x).unwrap(),
        g.get("out.conv6_1"),
        "conv6_1",
    );
    assert_close(&enc.forward(x).unwrap(), g.get("out.feature"), "feature");
}

#[test]
fn parity_bilstm_output_at_last_step() {
    let g = golden("bilstm");
    let cfg = ImuEncoderConfig {
        input_dim: 6,
        hidden_dim: 16,
        layers: 2,
        window: 11,
        dropout: 0.2,
        input_scale: [1.0, 1.0],
    };
    let enc = ImuEncoder::new(&cfg, g.vb()).unwrap();
    let x = g.get("in.x");
    assert_close(
        &enc.sequence(x, None).unwrap(),
        g.get("out.sequence"),
        "sequence",
    );
    assert_close(
        &enc.forward(x, None).unwrap(),
        g.get("out.last"),
        "last step",
    );
}

#[test]
fn parity_soft_fusion() {
    let g = golden("soft_mask");
    let soft = SoftMask::new(12, g.vb()).unwrap();
    let x = g.get("in.x");
    let m = soft.forward(x).unwrap();
    assert_close(&m, g.get("out.mask"), "mask");
    assert_close(&(x * &m).unwrap(), g.get("out.fused"), "fused");
}

#[test]
fn parity_hard_fusion_with_fixed_noise_and_its_gradient() {
    let g = golden("hard_mask");
    // Trainable copy of the weights so gradients can be compared.
    let varmap = VarMap::new();
    let vb = VarBuilder::from_varmap(&varmap, DType::F32, &Device::Cpu);
    let hard = HardMask::new(12, vb).unwrap();
    for (name, var) in varmap.data().lock().unwrap().iter() {
        var.set(&g.weights[name]).unwrap();
    }
    let x = g.get("in.x");
    assert_close(&hard.logits(x).unwrap(), g.get("out.logits"), "logits");
    let mask = hard
        .forward(x, 0.7, GumbelMode::Noise(g.get("in.gumbel")))
        .unwrap();
    assert_close(&mask, g.get("out.mask"), "mask");
    // The inference path (Gumbel-max without the relaxation) gives the same forward values.
    let mut rng = selectfusion::rng::rng_for(0, "parity", 0);
    let noise = selectfusion::model::fusion::gumbel_noise(4, 12, &mut rng, &Device::Cpu).unwrap();
    let mut rng = selectfusion::rng::rng_for(0, "parity", 0);
    let hard_path = hard
        .forward(x, 0.7, GumbelMode::SampleHard(&mut rng))
        .unwrap();
    let relaxed = hard.forward(x, 0.7, GumbelMode::Noise(&noise)).unwrap();
    assert_eq!(
        hard_path.to_vec2::<f32>().unwrap(),
        relaxed.to_vec2::<f32>().unwrap()
    );
    let kept = mask.sum_all().unwrap().to_scalar::<f32>().unwrap();
    assert!(
        kept > 0.0 && kept < 48.0,
        "the fixture keeps some features and drops others ({kept} of 48)"
    );
    let fused = (x * &mask).unwrap();
    assert_close(&fused, g.get("out.fused"), "fused");
    // Straight-through: the loss gradient reaches the mask network through the relaxation.
    let loss = fused
        .broadcast_mul(g.get("in.loss_weights"))
        .unwrap()
        .sum_all()
        .unwrap();
    let grads = loss.backward().unwrap();
    let data = varmap.data().lock().unwrap();
    let w0 = grads
        .get(data["fc.0.weight"].as_tensor())
        .expect("fc.0.weight gets a gradient");
    assert_close(w0, g.get("out.grad_fc0_weight"), "d loss / d fc.0.weight");
    let b2 = grads
        .get(data["fc.2.bias"].as_tensor())
        .expect("fc.2.bias gets a gradient");
    assert_close(b2, g.get("out.grad_fc2_bias"), "d loss / d fc.2.bias");
    let norm = w0
        .sqr()
        .unwrap()
        .sum_all()
        .unwrap()
        .to_scalar::<f32>()
        .unwrap();
    assert!(norm > 0.0, "the gradient is not zero");
}

#[test]
fn parity_temporal_lstm_window_and_steps() {
    let g = golden("lstm");
    let cfg = TemporalConfig {
        input_dim: 12,
        hidden_dim: 16,
        layers: 2,
        dropout: 0.2,
        input_dropout: 0.0,
    };
    let lstm = TemporalLstm::new(&cfg, g.vb()).unwrap();
    let x = g.get("in.x");
    let zero = lstm.zero_state(2).unwrap();
    let (seq, state) = lstm.sequence(x, &zero, None).unwrap();
    assert_close(&seq, g.get("out.sequence"), "sequence");
    let h = g.get("out.h");
    let c = g.get("out.c");
    for l in 0..2 {
        assert_close(&state.layers[l].h, &h.get(l).unwrap(), "h");
        assert_close(&state.layers[l].c, &c.get(l).unwrap(), "c");
    }
    // Stepping frame by frame gives the same outputs as the whole window.
    let mut s = zero;
    for t in 0..5 {
        let (y, next) = lstm
            .step(&x.narrow(1, t, 1).unwrap().squeeze(1).unwrap(), &s)
            .unwrap();
        assert_close(
            &y,
            &seq.narrow(1, t, 1).unwrap().squeeze(1).unwrap(),
            "step",
        );
        s = next;
    }
}

#[test]
fn parity_pose_heads() {
    let g = golden("heads");
    let vb = g.vb();
    let x = g.get("in.x");
    let rel = RelativePoseHead::new(16, vb.clone()).unwrap();
    assert_close(&rel.forward(x).unwrap(), g.get("out.relative"), "relative");
    let abs = AbsolutePoseHead::new(16, vb).unwrap();
    assert_close(&abs.forward(x).unwrap(), g.get("out.absolute"), "absolute");
}

#[test]
fn parity_resnet18_basic_block() {
    let g = golden("basic_block");
    let block = BasicBlock::new(8, 16, 2, g.vb()).unwrap();
    assert_close(
        &block.forward_t(g.get("in.x"), false).unwrap(),
        g.get("out.y"),
        "block",
    );
}
