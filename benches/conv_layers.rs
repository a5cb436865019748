//! Where the paper FlowNetS's time goes (run: `cargo bench --bench conv_layers`): each of its
//! ten convolutions at 256x512, batch 1, with the im2col + gemm kernel, next to candle's matmul
//! alone at the same gemm shape, measured side by side in one run (best of 5 after a warm-up).

use candle_core::{DType, Device, Module, Tensor};
use candle_nn::{VarBuilder, VarMap};
use selectfusion::model::conv::{Conv2dLayer, ConvImpl, ConvSpec};
use std::time::Instant;

/// `(c_in, c_out, kernel, stride)` of FlowNetS conv1 .. conv6_1.
const LAYERS: [(usize, usize, usize, usize); 10] = [
    (6, 64, 7, 2),
    (64, 128, 5, 2),
    (128, 256, 5, 2),
    (256, 256, 3, 1),
    (256, 512, 3, 2),
    (512, 512, 3, 1),
    (512, 512, 3, 2),
    (512, 512, 3, 1),
    (512, 1024, 3, 2),
    (1024, 1024, 3, 1),
];

fn best_ms(f: impl Fn() -> Tensor) -> f64 {
    let _ = f();
    (0..5)
        .map(|_| {
            let t = Instant::now();
            std::hint::black_box(f());
            t.elapsed().as_secs_f64() * 1e3
        })
        .fold(f64::INFINITY, f64::min)
}

fn main() {
    let d = Device::Cpu;
    let (mut h, mut w) = (256usize, 512usize);
    let (mut conv_total, mut gemm_total, mut gflop) = (0.0, 0.0, 0.0);
    println!(
        "| layer | output | GFLOP | conv ms | GFLOP/s | gemm alone ms | GFLOP/s | conv / gemm |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    for (i, (ci, co, k, s)) in LAYERS.into_iter().enumerate() {
        let vm = VarMap::new();
        let vb = VarBuilder::from_varmap(&vm, DType::F32, &d);
        let spec = ConvSpec {
            c_in: ci,
            c_out: co,
            k,
            stride: s,
            padding: (k - 1) / 2,
            bias: true,
        };
        let conv = Conv2dLayer::new(spec, ConvImpl::Im2colGemm, vb).expect("conv");
        // As in the encoder: LeakyReLU(0.1) fused after every layer but the last.
        let conv = if i < 9 {
            conv.with_leaky_relu(0.1)
        } else {
            conv
        };
        let (oh, ow) = conv.output_hw(h, w);
        let x = Tensor::randn(0f32, 1.0, (1, ci, h, w), &d).expect("input");
        let a = Tensor::randn(0f32, 1.0, (co, ci * k * k), &d).expect("weights");
        let b = Tensor::randn(0f32, 1.0, (ci * k * k, oh * ow), &d).expect("columns");
        let conv_ms = best_ms(|| conv.forward(&x).expect("forward"));
        let gemm_ms = best_ms(|| a.matmul(&b).expect("matmul"));
        let g = 2.0 * (oh * ow * ci * k * k * co) as f64 / 1e9;
        println!(
            "| {} {ci}->{co} k{k} s{s} | {oh}x{ow} | {g:.2} | {conv_ms:.1} | {:.0} | {gemm_ms:.1} | {:.0} | {:.2} |",
            i + 1,
            g / conv_ms * 1e3,
            g / gemm_ms * 1e3,
            conv_ms / gemm_ms
        );
        (conv_total, gemm_total, gflop) = (conv_total + conv_ms, gemm_total + gemm_ms, gflop + g);
        (h, w) = (oh, ow);
    }
    println!(
        "| all | | {gflop:.1} | {conv_total:.1} | {:.0} | {gemm_total:.1} | {:.0} | {:.2} |",
        gflop / conv_total * 1e3,
        gflop / gemm_total * 1e3,
        conv_total / gemm_total
    );
}
