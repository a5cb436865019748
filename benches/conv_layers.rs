//! Where the paper FlowNetS's time goes (run: `cargo bench --bench conv_layers`): each of its
//! ten convolutions at 256x512, batch 1, with the im2col + gemm kernel, next to candle's matmul
//! alone at the same gemm shape, measured side by side in one run (best of 5 after a warm-up).

use candle_core::{DType, Device, Module, Tensor};
use candle_nn::{VarBuilder, VarMap};
use selectfusion::model::conv::{Conv2dLayer, ConvImpl, ConvSpec};
use std::time::Instant;

#[path = "common/pytorch.rs"]
mod reference;
use reference::median;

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
    // As the command line starts.
    selectfusion::threads::pin_thread_counts();
    let d = Device::Cpu;
    let torch = reference::run("flownet", rayon::current_num_threads());
    let torch_layer = |i: usize| -> Option<f64> {
        torch
            .as_ref()
            .ok()?
            .get("layer_ms")?
            .as_array()?
            .get(i)?
            .as_f64()
    };
    let show = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.1}"));
    let (mut h, mut w) = (256usize, 512usize);
    let (mut conv_total, mut gemm_total, mut gflop) = (0.0, 0.0, 0.0);
    println!(
        "| layer | output | GFLOP | conv ms | GFLOP/s | gemm alone ms | GFLOP/s | conv / gemm | PyTorch ms | conv / PyTorch |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|");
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
            "| {} {ci}->{co} k{k} s{s} | {oh}x{ow} | {g:.2} | {conv_ms:.1} | {:.0} | {gemm_ms:.1} | {:.0} | {:.2} | {} | {} |",
            i + 1,
            g / conv_ms * 1e3,
            g / gemm_ms * 1e3,
            conv_ms / gemm_ms,
            show(torch_layer(i)),
            torch_layer(i).map_or("-".to_string(), |t| format!("{:.2}", conv_ms / t)),
        );
        (conv_total, gemm_total, gflop) = (conv_total + conv_ms, gemm_total + gemm_ms, gflop + g);
        (h, w) = (oh, ow);
    }
    let torch_total = torch.as_ref().ok().and_then(|t| t.get("ms")?.as_f64());
    let torch_sum: Option<f64> = (0..10).map(torch_layer).sum();
    println!(
        "| all (sum of the layers) | | {gflop:.1} | {conv_total:.1} | {:.0} | {gemm_total:.1} | {:.0} | {:.2} | {} | {} |",
        gflop / conv_total * 1e3,
        gflop / gemm_total * 1e3,
        conv_total / gemm_total,
        show(torch_sum),
        torch_sum.map_or("-".to_string(), |t| format!("{:.2}", conv_total / t)),
    );
    // The whole stack in one call, as the encoder runs it (and as PyTorch's `all` is timed):
    // median of 7 after a warm-up.
    let cfg = selectfusion::model::flownet::FlowNetConfig::paper(6, 256, 512, 256);
    let vm = VarMap::new();
    let vb = VarBuilder::from_varmap(&vm, DType::F32, &d);
    let encoder =
        selectfusion::model::flownet::FlowNetEncoder::new(&cfg, vb.pp("flownet"), vb.pp("fc"))
            .expect("encoder");
    let x = Tensor::randn(0f32, 1.0, (1, 6, 256, 512), &d).expect("input");
    let _ = encoder.conv_features(&x).expect("forward");
    let mut stack: Vec<f64> = (0..7)
        .map(|_| {
            let t = Instant::now();
            std::hint::black_box(encoder.conv_features(&x).expect("forward"));
            t.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    stack.sort_by(f64::total_cmp);
    let stack_ms = stack[3];
    println!(
        "| stack in one call (median of 7) | | {gflop:.1} | {stack_ms:.1} | {:.0} | | | | {} | {} |",
        gflop / stack_ms * 1e3,
        show(torch_total),
        torch_total.map_or("-".to_string(), |t| format!("{:.2}", stack_ms / t)),
    );
    match &torch {
        Ok(_) => println!(
            "\nPyTorch: benches/pytorch_reference.py flownet (each layer alone, and the stack in one \
             call; median of 7)"
        ),
        Err(e) => println!("\nPyTorch reference not run: {e}"),
    }
    // The stack again, its calls in turn with PyTorch's (a server process): the machine's speed
    // drifts within minutes, and calls taken turn about see the same machine.
    let Ok(mut server) = reference::Server::start("flownet", rayon::current_num_threads()) else {
        return;
    };
    let (mut ours, mut theirs, mut ratios) = (Vec::new(), Vec::new(), Vec::new());
    let pause = || std::thread::sleep(std::time::Duration::from_millis(50));
    for _ in 0..TURN_ROUNDS {
        let _ = encoder.conv_features(&x).expect("forward");
        let mine: Vec<f64> = (0..2)
            .map(|_| {
                let t = Instant::now();
                std::hint::black_box(encoder.conv_features(&x).expect("forward"));
                t.elapsed().as_secs_f64() * 1e3
            })
            .collect();
        pause();
        let Ok(t) = server.steps(3) else {
            println!("PyTorch's server stopped");
            return;
        };
        pause();
        ratios.push(median(&mine) / median(&t[1..]));
        ours.extend(mine);
        theirs.extend_from_slice(&t[1..]);
    }
    ratios.sort_by(f64::total_cmp);
    println!(
        "The stack in turn with PyTorch ({TURN_ROUNDS} rounds of an untimed call and two timed \
         ones each): {:.1} ms against {:.1} (medians); ours / PyTorch = {:.2} (per round \
         {:.2}-{:.2})",
        median(&ours),
        median(&theirs),
        median(&ours) / median(&theirs),
        ratios[0],
        ratios[ratios.len() - 1],
    );
}

/// Rounds of the stack taken in turn with PyTorch.
const TURN_ROUNDS: usize = 12;
