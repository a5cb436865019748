//! Per-frame inference latency of the SelectFusion networks (run: `cargo bench --bench
//! inference`): vision-only, direct, soft and hard for the compact and paper presets, measured
//! side by side in one run, plus the paper FlowNetS against the f32 roofline.

use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};
use selectfusion::model::conv::ConvImpl;
use selectfusion::model::flownet::FlowNetEncoder;
use selectfusion::model::{
    ForwardContext, Fusion, Modality, ModelConfig, ModelInputs, ModelKind, Preset, SelectFusion,
    Task,
};
use std::time::Instant;

#[path = "common/pytorch.rs"]
mod reference;

/// Sustained f32 gemm throughput of candle on this 2-core machine (../shared/docs/CRATES.md).
const ROOFLINE_GFLOPS: f64 = 250.0;

fn peak_rss_mb() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmHWM"))
                .and_then(|l| l.split_whitespace().nth(1)?.parse::<f64>().ok())
        })
        .map(|kb| kb / 1024.0)
        .unwrap_or(f64::NAN)
}

fn gemm_gflops() -> f64 {
    let d = Device::Cpu;
    let a = Tensor::randn(0f32, 1.0, (512, 4608), &d).expect("tensor");
    let b = Tensor::randn(0f32, 1.0, (4608, 512), &d).expect("tensor");
    let _ = a.matmul(&b).expect("matmul");
    let start = Instant::now();
    for _ in 0..5 {
        std::hint::black_box(a.matmul(&b).expect("matmul"));
    }
    2.0 * 512.0 * 4608.0 * 512.0 * 5.0 / start.elapsed().as_secs_f64() / 1e9
}

/// A built model with its inputs and state, timed in interleaved rounds.
struct Case {
    model: SelectFusion,
    inputs: ModelInputs,
    state: selectfusion::model::TemporalState,
    rng: rand_chacha::ChaCha8Rng,
    rounds_ms: Vec<f64>,
}

impl Case {
    fn new(cfg: &ModelConfig) -> Self {
        let d = Device::Cpu;
        let varmap = VarMap::new();
        let model = SelectFusion::new(cfg, VarBuilder::from_varmap(&varmap, DType::F32, &d))
            .expect("model builds");
        let f = &cfg.flownet;
        let inputs = ModelInputs {
            visual: Some(
                Tensor::randn(0f32, 1.0, (1, f.in_channels, f.height, f.width), &d)
                    .expect("tensor"),
            ),
            inertial: Some(Tensor::randn(0f32, 1.0, (1, cfg.imu.window, 6), &d).expect("tensor")),
            ..Default::default()
        };
        let state = model.zero_state(1).expect("state");
        let mut case = Self {
            model,
            inputs,
            state,
            rng: selectfusion::rng::rng_for(0, "bench", 0),
            rounds_ms: Vec::new(),
        };
        case.run(2); // warm-up
        case.rounds_ms.clear();
        case
    }

    /// Times `iters` streaming steps after one untimed step (which brings this model's weights
    /// back into cache after the other cases ran); records the per-step mean of this round.
    fn run(&mut self, iters: usize) {
        let temperature = self.model.config().temperature;
        let mut ctx = ForwardContext {
            train: false,
            temperature,
            rng: &mut self.rng,
        };
        let mut start = Instant::now();
        for i in 0..=iters {
            if i == 1 {
                start = Instant::now();
            }
            let out = self
                .model
                .step(&self.inputs, &self.state, &mut ctx)
                .expect("step");
            self.state = out.state;
        }
        self.rounds_ms
            .push(start.elapsed().as_secs_f64() * 1e3 / iters as f64);
    }

    fn median_ms(&self) -> f64 {
        let mut v = self.rounds_ms.clone();
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    }
}

/// Median per-step latency of each config, measured in `rounds` interleaved rounds.
fn measure(cfgs: &[ModelConfig], rounds: usize, iters: usize) -> Vec<f64> {
    let mut cases: Vec<Case> = cfgs.iter().map(Case::new).collect();
    for _ in 0..rounds {
        for c in cases.iter_mut() {
            c.run(iters);
        }
    }
    cases.iter().map(Case::median_ms).collect()
}

fn main() {
    // As the command line starts.
    selectfusion::threads::pin_thread_counts();
    println!(
        "selectfusion inference benchmark ({} threads), VIO, batch 1, one frame pair per step\n",
        rayon::current_num_threads()
    );
    let mut compact_vision_ms = f64::NAN;
    println!("| preset | model | ms / frame (median of rounds) | vs direct | peak RSS so far |");
    println!("|---|---|---|---|---|");
    for (preset, rounds, iters) in [(Preset::Compact, 9, 40), (Preset::Paper, 5, 3)] {
        let kinds = [
            ("vio-vision", ModelKind::Single(Modality::Visual)),
            ("vio-direct", ModelKind::Fused(Fusion::Direct)),
            ("vio-soft", ModelKind::Fused(Fusion::Soft)),
            ("vio-hard", ModelKind::Fused(Fusion::Hard)),
        ];
        let cfgs: Vec<ModelConfig> = kinds
            .iter()
            .map(|(_, k)| ModelConfig::preset(preset, Task::Vio, *k))
            .collect();
        let times = measure(&cfgs, rounds, iters);
        for ((name, _), t) in kinds.iter().zip(&times) {
            println!(
                "| {preset:?} | {name} | {t:.2} | {:+.1}% | {:.0} MB |",
                (t / times[1] - 1.0) * 100.0,
                peak_rss_mb()
            );
        }
        if preset == Preset::Compact {
            compact_vision_ms = times[0];
        }
    }
    let threads = rayon::current_num_threads();
    match reference::ms("inference", threads) {
        Ok(torch) => println!(
            "\nPyTorch (benches/pytorch_reference.py inference): compact vio-vision {torch:.2} ms / \
             frame; ours / PyTorch = {:.2}",
            compact_vision_ms / torch
        ),
        Err(e) => println!("\nPyTorch reference not run: {e}"),
    }
    let mut paper = ModelConfig::preset(
        Preset::Paper,
        Task::Vio,
        ModelKind::Single(Modality::Visual),
    );
    let gflop = 2.0 * paper.flownet.conv_macs() as f64 / 1e9;
    let roofline_ms = gflop / ROOFLINE_GFLOPS * 1e3;
    println!(
        "\npaper FlowNetS at {}x{}: {gflop:.1} GFLOP per frame pair; f32 roofline at {ROOFLINE_GFLOPS} GFLOP/s = {roofline_ms:.0} ms",
        paper.flownet.height, paper.flownet.width
    );
    let measured_gflops = gemm_gflops();
    println!(
        "measured candle f32 matmul (512x4608 @ 4608x512) on this machine: {measured_gflops:.0} GFLOP/s -> roofline {:.0} ms",
        gflop / measured_gflops * 1e3
    );
    println!(
        "\n| conv implementation | FlowNetS encoder (paper) ms / frame pair | x roofline (250 GFLOP/s / measured gemm) | vio-vision (paper) ms / frame |"
    );
    println!("|---|---|---|---|");
    let imps = [ConvImpl::Candle, ConvImpl::Im2colGemm];
    let encoders: Vec<FlowNetEncoder> = imps
        .iter()
        .map(|imp| {
            let mut cfg = paper.flownet.clone();
            cfg.conv_impl = *imp;
            let varmap = VarMap::new();
            let vb = VarBuilder::from_varmap(&varmap, DType::F32, &Device::Cpu);
            FlowNetEncoder::new(&cfg, vb.pp("flownet"), vb.pp("fc_flownet")).expect("encoder")
        })
        .collect();
    let f = &paper.flownet;
    let x = Tensor::randn(
        0f32,
        1.0,
        (1, f.in_channels, f.height, f.width),
        &Device::Cpu,
    )
    .expect("tensor");
    // Each encoder in its own block of steps (one run, one after the other): steps interleaved
    // with candle's conv, whose buffers and 4x longer steps flush the caches, measured our
    // encoder 108 ms instead of 99 ms.
    let mut encoder_rounds = vec![Vec::new(); imps.len()];
    for (enc, rounds) in encoders.iter().zip(encoder_rounds.iter_mut()) {
        let _ = enc.forward(&x).expect("forward"); // warm-up
        for _ in 0..7 {
            let start = Instant::now();
            std::hint::black_box(enc.forward(&x).expect("forward"));
            rounds.push(start.elapsed().as_secs_f64() * 1e3);
        }
    }
    drop(encoders);
    let cfgs: Vec<ModelConfig> = imps
        .iter()
        .map(|imp| {
            paper.flownet.conv_impl = *imp;
            paper.clone()
        })
        .collect();
    let times = measure(&cfgs, 5, 3);
    let torch_stack = reference::ms("flownet-fc", threads);
    let mut ours_stack = f64::NAN;
    for ((imp, t), mut rounds) in imps.iter().zip(times).zip(encoder_rounds) {
        rounds.sort_by(f64::total_cmp);
        let enc = rounds[rounds.len() / 2];
        if *imp == ConvImpl::Im2colGemm {
            ours_stack = enc;
        }
        let vs = gflop / measured_gflops * 1e3;
        println!(
            "| {imp:?} | {enc:.0} | {:.2} / {:.2} | {t:.0} |",
            enc / roofline_ms,
            enc / vs
        );
    }
    match torch_stack {
        Ok(torch) => println!(
            "\nPyTorch (benches/pytorch_reference.py flownet-fc): paper FlowNetS encoder \
             (convolutions and fc) {torch:.1} ms / frame pair; ours / PyTorch = {:.2}",
            ours_stack / torch
        ),
        Err(e) => println!("\nPyTorch reference not run: {e}"),
    }
}
