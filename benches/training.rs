//! Training throughput of the compact vision-only VIO model, the most expensive shipped recipe
//! per pair (run: `cargo bench --bench training`): one optimiser step (forward over windows,
//! the paper's loss, backward, Adam) on a batch of 8 windows of 5 frame pairs at 64x192, with
//! our im2col + gemm convolution and with candle's conv2d, side by side in one run (median step
//! over interleaved rounds, each round starting with an untimed step).

use candle_core::{DType, Device, Tensor};
use candle_nn::{Optimizer, VarBuilder, VarMap};
use selectfusion::model::conv::ConvImpl;
use selectfusion::model::heads::odometry_loss;
use selectfusion::model::{
    ForwardContext, Modality, ModelConfig, ModelInputs, ModelKind, Preset, SelectFusion, Task,
};
use std::time::Instant;

const BATCH: usize = 8;
const STEPS: usize = 5;

struct Case {
    name: &'static str,
    model: SelectFusion,
    opt: candle_nn::AdamW,
    inputs: ModelInputs,
    target: Tensor,
    rng: rand_chacha::ChaCha8Rng,
    step_ms: Vec<f64>,
}

impl Case {
    fn new(name: &'static str, imp: ConvImpl) -> Self {
        let d = Device::Cpu;
        let mut cfg = ModelConfig::preset(
            Preset::Compact,
            Task::Vio,
            ModelKind::Single(Modality::Visual),
        );
        cfg.flownet.conv_impl = imp;
        let varmap = VarMap::new();
        let model = SelectFusion::new(&cfg, VarBuilder::from_varmap(&varmap, DType::F32, &d))
            .expect("model builds");
        let opt = candle_nn::AdamW::new(
            varmap.all_vars(),
            candle_nn::ParamsAdamW {
                lr: 1e-4,
                weight_decay: 0.0,
                ..Default::default()
            },
        )
        .expect("optimiser");
        let f = &cfg.flownet;
        let n = BATCH * STEPS;
        let inputs = ModelInputs {
            visual: Some(
                Tensor::rand(-0.5f32, 0.5, (n, f.in_channels, f.height, f.width), &d)
                    .expect("tensor"),
            ),
            ..Default::default()
        };
        let target = Tensor::randn(0f32, 0.1, (BATCH, STEPS, 6), &d).expect("tensor");
        let mut case = Self {
            name,
            model,
            opt,
            inputs,
            target,
            rng: selectfusion::rng::rng_for(0, "bench", 0),
            step_ms: Vec::new(),
        };
        case.step(); // warm-up
        case.step_ms.clear();
        case
    }

    fn step(&mut self) {
        let start = Instant::now();
        let mut ctx = ForwardContext {
            train: true,
            temperature: 1.0,
            rng: &mut self.rng,
        };
        let state = self.model.zero_state(BATCH).expect("state");
        let out = self
            .model
            .forward_window(&self.inputs, BATCH, STEPS, &state, &mut ctx)
            .expect("forward");
        let loss = odometry_loss(&out.pose, &self.target, 100.0).expect("loss");
        self.opt.backward_step(&loss).expect("step");
        self.step_ms.push(start.elapsed().as_secs_f64() * 1e3);
    }

    fn median_ms(&self) -> f64 {
        let mut v = self.step_ms.clone();
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    }
}

fn main() {
    println!(
        "selectfusion training benchmark ({} threads): compact vio-vision, {BATCH} windows x \
         {STEPS} pairs, 64x192\n",
        rayon::current_num_threads()
    );
    let mut cases = [
        Case::new("candle's conv2d", ConvImpl::Candle),
        Case::new("ours (ConvGemm, default)", ConvImpl::Im2colGemm),
    ];
    // Rounds of one untimed step (the other case's allocations and weights leave this one's
    // memory cold), then three timed steps, per case.
    for _ in 0..5 {
        for c in cases.iter_mut() {
            c.step();
            c.step_ms.pop();
            for _ in 0..3 {
                c.step();
            }
        }
    }
    println!("| conv implementation | ms / step | pairs / s | vs candle |");
    println!("|---|---|---|---|");
    let base = cases[0].median_ms();
    for c in &cases {
        let ms = c.median_ms();
        println!(
            "| {} | {ms:.1} | {:.0} | {:.2}x |",
            c.name,
            (BATCH * STEPS) as f64 / ms * 1e3,
            base / ms
        );
    }
}
