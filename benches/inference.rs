//! Per-frame inference latency of the SelectFusion networks (run: `cargo bench --bench
//! inference`): vision-only, direct, soft and hard for the compact and paper presets, measured
//! side by side in one run, plus the paper FlowNetS against the f32 roofline.

use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};
use selectfusion::model::conv::ConvImpl;
use selectfusion::model::{
    ForwardContext, Fusion, Modality, ModelConfig, ModelInputs, ModelKind, Preset, SelectFusion,
    Task,
};
use std::time::Instant;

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

fn latency_ms(cfg: &ModelConfig, iters: usize) -> f64 {
    let d = Device::Cpu;
    let varmap = VarMap::new();
    let model = SelectFusion::new(cfg, VarBuilder::from_varmap(&varmap, DType::F32, &d))
        .expect("model builds");
    let f = &cfg.flownet;
    let inputs = ModelInputs {
        visual: Some(
            Tensor::randn(0f32, 1.0, (1, f.in_channels, f.height, f.width), &d).expect("tensor"),
        ),
        inertial: Some(Tensor::randn(0f32, 1.0, (1, cfg.imu.window, 6), &d).expect("tensor")),
        ..Default::default()
    };
    let mut rng = selectfusion::rng::rng_for(0, "bench", 0);
    let mut state = model.zero_state(1).expect("state");
    let mut ctx = ForwardContext {
        train: false,
        temperature: cfg.temperature,
        rng: &mut rng,
    };
    for _ in 0..3 {
        state = model.step(&inputs, &state, &mut ctx).expect("step").state;
    }
    let start = Instant::now();
    for _ in 0..iters {
        let out = model.step(&inputs, &state, &mut ctx).expect("step");
        state = out.state;
    }
    start.elapsed().as_secs_f64() * 1e3 / iters as f64
}

fn main() {
    println!(
        "selectfusion inference benchmark ({} threads), VIO, batch 1, one frame pair per step\n",
        rayon::current_num_threads()
    );
    println!("| preset | model | ms / frame | vs direct | peak RSS so far |");
    println!("|---|---|---|---|---|");
    for (preset, iters) in [(Preset::Compact, 200), (Preset::Paper, 6)] {
        let kinds = [
            ("vio-vision", ModelKind::Single(Modality::Visual)),
            ("vio-direct", ModelKind::Fused(Fusion::Direct)),
            ("vio-soft", ModelKind::Fused(Fusion::Soft)),
            ("vio-hard", ModelKind::Fused(Fusion::Hard)),
        ];
        let times: Vec<f64> = kinds
            .iter()
            .map(|(_, k)| latency_ms(&ModelConfig::preset(preset, Task::Vio, *k), iters))
            .collect();
        for ((name, _), t) in kinds.iter().zip(&times) {
            println!(
                "| {preset:?} | {name} | {t:.2} | {:+.1}% | {:.0} MB |",
                (t / times[1] - 1.0) * 100.0,
                peak_rss_mb()
            );
        }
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
    println!("\n| conv implementation | vio-vision (paper) ms / frame | x roofline |");
    println!("|---|---|---|");
    for imp in [ConvImpl::Candle, ConvImpl::Im2colGemm] {
        paper.flownet.conv_impl = imp;
        let t = latency_ms(&paper, 6);
        println!(
            "| {imp:?} | {t:.0} | {:.2} (vs 250 GFLOP/s) / {:.2} (vs measured gemm) |",
            t / roofline_ms,
            t / (gflop / measured_gflops * 1e3)
        );
    }
}
