//! Training throughput of the compact vision-only VIO model, the most expensive shipped recipe
//! per pair (run: `cargo bench --bench training`): one optimiser step (forward over windows,
//! the paper's loss, backward, Adam) on a batch of 8 windows of 5 frame pairs at 64x192, with
//! our kernels (the defaults: convolutions straight from the input, the fused LSTM; and the
//! shipped models': convolutions through the im2col columns, candle's LSTM) and with
//! candle's conv2d, side by side in one run (median step over interleaved rounds, each round
//! starting with an untimed step), with PyTorch's reference taking its steps in turn with them.

use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};
use selectfusion::model::conv::{
    ConvForward, ConvImpl, WeightGradient, set_conv_forward, set_weight_gradient,
};
use selectfusion::model::fused_lstm::{LstmKernel, set_lstm_kernel};
use selectfusion::model::heads::odometry_loss;
use selectfusion::model::{
    ForwardContext, Modality, ModelConfig, ModelInputs, ModelKind, Preset, SelectFusion, Task,
};
use std::time::Instant;

/// How a case's convolutions sum their weight gradients and compute their outputs, and how
/// its LSTM runs its cells.
type Kernels = (WeightGradient, ConvForward, LstmKernel);

/// The recipes' default kernels: convolutions straight from the input, fused LSTM cells.
const DEFAULT_KERNELS: Kernels = (
    WeightGradient::Direct,
    ConvForward::Direct,
    LstmKernel::Fused,
);

/// The kernels the shipped models trained with (their recipes name them).
const SHIPPED_KERNELS: Kernels = (
    WeightGradient::Columns,
    ConvForward::Columns,
    LstmKernel::Candle,
);

#[path = "common/pytorch.rs"]
mod reference;
use reference::median;

const BATCH: usize = 8;
const STEPS: usize = 5;

struct Case {
    name: &'static str,
    model: SelectFusion,
    opt: selectfusion::train::Adam,
    inputs: ModelInputs,
    target: Tensor,
    rng: rand_chacha::ChaCha8Rng,
    step_ms: Vec<f64>,
    /// Its kernels, set before each of its steps.
    kernels: Kernels,
}

impl Case {
    fn new(name: &'static str, imp: ConvImpl, kernels: Kernels) -> Self {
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
        // The optimiser `selectfusion train` uses (candle's AdamW update, fused on the CPU).
        let opt = selectfusion::train::Adam::new(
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
            kernels,
        };
        case.step(); // warm-up
        case.step_ms.clear();
        case
    }

    /// The forward pass over the batch and its loss.
    fn loss(&mut self) -> Tensor {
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
        odometry_loss(&out.pose, &self.target, 100.0).expect("loss")
    }

    fn step(&mut self) {
        set_weight_gradient(self.kernels.0);
        set_conv_forward(self.kernels.1);
        set_lstm_kernel(self.kernels.2);
        let start = Instant::now();
        let loss = self.loss();
        self.opt.backward_step(&loss).expect("step");
        self.step_ms.push(start.elapsed().as_secs_f64() * 1e3);
    }

    fn median_ms(&self) -> f64 {
        median(&self.step_ms)
    }
}

fn main() {
    // As `selectfusion train` runs.
    selectfusion::threads::pin_thread_counts();
    selectfusion::allocator::set_allocator_policy(
        selectfusion::allocator::AllocatorPolicy::Training,
    );
    if std::env::args().any(|a| a == "--profile") {
        print_profile();
        return;
    }
    println!(
        "selectfusion training benchmark ({} threads): compact vio-vision, {BATCH} windows x \
         {STEPS} pairs, 64x192\n",
        rayon::current_num_threads()
    );
    // PyTorch's steps taken in turn with ours (a server process): the machine's speed drifts
    // within minutes, and steps taken turn about see the same machine.
    let mut torch = reference::Server::start("training", rayon::current_num_threads());
    let only_ours = std::env::args().any(|a| a == "--ours");
    let mut cases: Vec<Case> = if only_ours {
        vec![Case::new(
            "ours (default)",
            ConvImpl::Im2colGemm,
            DEFAULT_KERNELS,
        )]
    } else {
        vec![
            Case::new("candle's conv2d", ConvImpl::Candle, SHIPPED_KERNELS),
            Case::new(
                "ours, the shipped recipes' kernels (columns, candle's LSTM)",
                ConvImpl::Im2colGemm,
                SHIPPED_KERNELS,
            ),
            Case::new("ours (default)", ConvImpl::Im2colGemm, DEFAULT_KERNELS),
        ]
    };
    // Rounds of one untimed step (the other case's allocations and weights leave this one's
    // memory cold), then three timed steps, per case and for PyTorch.
    let args: Vec<String> = std::env::args().collect();
    let rounds = args
        .iter()
        .position(|a| a == "--rounds")
        .and_then(|i| args.get(i + 1)?.parse().ok())
        .unwrap_or(10);
    let (mut torch_ms, mut round_ratios) = (Vec::new(), Vec::new());
    for _ in 0..rounds {
        for c in cases.iter_mut() {
            c.step();
            c.step_ms.pop();
            for _ in 0..3 {
                c.step();
            }
        }
        let Ok(server) = torch.as_mut() else {
            continue;
        };
        // A pause on either side of PyTorch's turn, so that the other side's threads have
        // stopped spinning and parked (candle's after 25,000 spins, OpenMP's after its own).
        std::thread::sleep(std::time::Duration::from_millis(50));
        match server.steps(4) {
            Ok(t) => {
                let ours = cases
                    .last()
                    .map_or(&[][..], |c| &c.step_ms[c.step_ms.len() - 3..]);
                round_ratios.push(median(ours) / median(&t[1..]));
                torch_ms.extend_from_slice(&t[1..]);
            }
            Err(e) => torch = Err(e),
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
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
    if std::env::var_os("SELECTFUSION_BENCH_STEPS").is_some() {
        for c in &cases {
            let steps: Vec<String> = c.step_ms.iter().map(|t| format!("{t:.0}")).collect();
            println!("{}: {}", c.name, steps.join(" "));
        }
    }
    let ours = cases.last().map(Case::median_ms).unwrap_or(f64::NAN);
    match torch {
        Ok(_) => {
            let torch = median(&torch_ms);
            round_ratios.sort_by(f64::total_cmp);
            println!(
                "\nPyTorch (benches/pytorch_reference.py training, same shapes, loss and AdamW; \
                 its steps in turn with ours, {} rounds): {torch:.1} ms / step ({:.0} pairs / s); \
                 ours (default) / PyTorch = {:.2} (per round {:.2}-{:.2})",
                round_ratios.len(),
                (BATCH * STEPS) as f64 / torch * 1e3,
                ours / torch,
                round_ratios.first().unwrap_or(&f64::NAN),
                round_ratios.last().unwrap_or(&f64::NAN),
            );
        }
        Err(e) => println!("\nPyTorch reference not run: {e}"),
    }
}

/// Median of `rounds` timings of `f` (after one untimed call), milliseconds.
fn median_of(rounds: usize, mut f: impl FnMut() -> f64) -> f64 {
    f();
    let mut v: Vec<f64> = (0..rounds).map(|_| f()).collect();
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn ms_since(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

/// Where a training step's time goes (`cargo bench --bench training -- --profile`): the step's
/// phases (forward, backward, optimiser), then each operation alone at the step's shapes,
/// forward and backward: the ten convolutions, the projection, the two-layer LSTM over the
/// windows, the head with the loss. Rows as [`pytorch_profile`] names them. With `--no-dx`
/// each convolution's backward pass is also timed without its input gradient (the input as
/// data), which shows what the input gradient costs.
fn profile() -> Vec<(String, f64, f64)> {
    const ROUNDS: usize = 9;
    let d = Device::Cpu;
    let mut rows = Vec::new();
    let mut case = Case::new("ours", ConvImpl::Im2colGemm, DEFAULT_KERNELS);
    let (mut fwd, mut bwd, mut opt) = (Vec::new(), Vec::new(), Vec::new());
    let conv_only = std::env::args().any(|a| a == "--conv");
    let lstm_only = std::env::args().any(|a| a == "--lstm");
    let without_dx = std::env::args().any(|a| a == "--no-dx");
    for _ in 0..if conv_only || lstm_only { 1 } else { ROUNDS } {
        let t = Instant::now();
        let loss = case.loss();
        fwd.push(ms_since(t));
        let t = Instant::now();
        let grads = loss.backward().expect("backward");
        bwd.push(ms_since(t));
        let t = Instant::now();
        case.opt.step(&grads).expect("step");
        opt.push(ms_since(t));
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let (f, b) = (median(&mut fwd), median(&mut bwd));
    rows.push(("whole step: forward + loss / backward".into(), f, b));
    rows.push(("whole step: AdamW".into(), median(&mut opt), 0.0));

    let cfg = ModelConfig::preset(
        Preset::Compact,
        Task::Vio,
        ModelKind::Single(Modality::Visual),
    );
    let fl = &cfg.flownet;
    let n = BATCH * STEPS;
    let (mut h, mut w, mut c_in) = (fl.height, fl.width, fl.in_channels);
    const KERNELS: [usize; 10] = [7, 5, 5, 3, 3, 3, 3, 3, 3, 3];
    const STRIDES: [usize; 10] = [2, 2, 2, 1, 2, 1, 2, 1, 2, 1];
    for i in 0..if conv_only {
        4
    } else if lstm_only {
        0
    } else {
        10
    } {
        let varmap = VarMap::new();
        let vb = VarBuilder::from_varmap(&varmap, DType::F32, &d);
        let spec = selectfusion::model::conv::ConvSpec {
            c_in,
            c_out: fl.widths[i],
            k: KERNELS[i],
            stride: STRIDES[i],
            padding: (KERNELS[i] - 1) / 2,
            bias: true,
        };
        let conv = selectfusion::model::conv::Conv2dLayer::new(spec, ConvImpl::Im2colGemm, vb)
            .expect("conv");
        let conv = if i < 9 {
            conv.with_leaky_relu(0.1)
        } else {
            conv
        };
        let x0 = Tensor::rand(-0.5f32, 0.5, (n, c_in, h, w), &d).expect("tensor");
        // The first layer's input is the images (no gradient), the others' a layer's output.
        let x = if i == 0 {
            x0
        } else {
            candle_core::Var::from_tensor(&x0)
                .expect("var")
                .as_tensor()
                .clone()
        };
        let (oh, ow) = conv.output_hw(h, w);
        let g = Tensor::randn(0f32, 1.0, (n, fl.widths[i], oh, ow), &d).expect("tensor");
        let forward = || {
            median_of(ROUNDS, || {
                let t = Instant::now();
                std::hint::black_box(candle_core::Module::forward(&conv, &x).expect("forward"));
                ms_since(t)
            })
        };
        // Both passes through the columns beside the defaults, for the layers where the
        // defaults run the direct kernels.
        set_conv_forward(ConvForward::Columns);
        let f_columns = forward();
        set_conv_forward(ConvForward::Direct);
        let f = forward();
        let backward = || {
            median_of(ROUNDS, || {
                let y = candle_core::Module::forward(&conv, &x).expect("forward");
                let loss = (y * &g).expect("mul").sum_all().expect("sum");
                let t = Instant::now();
                std::hint::black_box(loss.backward().expect("backward"));
                ms_since(t)
            })
        };
        set_weight_gradient(WeightGradient::Columns);
        let b_columns = backward();
        set_weight_gradient(WeightGradient::Direct);
        let b = backward();
        rows.push((
            format!(
                "{} {c_in}->{} k{} s{} at {h}x{w}",
                selectfusion::model::flownet::LAYER_NAMES[i],
                fl.widths[i],
                KERNELS[i],
                STRIDES[i]
            ),
            f,
            b,
        ));
        if oh * ow > 256 || ow >= 16 {
            rows.push((
                "  the same, through the columns".to_string(),
                f_columns,
                b_columns,
            ));
        }
        if without_dx {
            let data = x.detach();
            let b_data = median_of(ROUNDS, || {
                let y = candle_core::Module::forward(&conv, &data).expect("forward");
                let loss = (y * &g).expect("mul").sum_all().expect("sum");
                let t = Instant::now();
                std::hint::black_box(loss.backward().expect("backward"));
                ms_since(t)
            });
            rows.push((
                "  the same, without the input gradient".to_string(),
                f,
                b_data,
            ));
        }
        (h, w, c_in) = (oh, ow, fl.widths[i]);
    }

    if conv_only {
        return rows;
    }
    let vm = VarMap::new();
    let vb = VarBuilder::from_varmap(&vm, DType::F32, &d);
    let flat = fl.flat_dim();
    let fc = candle_nn::linear(flat, fl.feature_dim, vb.pp("fc")).expect("fc");
    let x =
        candle_core::Var::from_tensor(&Tensor::randn(0f32, 1.0, (n, flat), &d).expect("tensor"))
            .expect("var");
    let f = median_of(ROUNDS, || {
        let t = Instant::now();
        std::hint::black_box(candle_core::Module::forward(&fc, x.as_tensor()).expect("fc"));
        ms_since(t)
    });
    let b = median_of(ROUNDS, || {
        let y = candle_core::Module::forward(&fc, x.as_tensor()).expect("fc");
        let loss = y.sum_all().expect("sum");
        let t = Instant::now();
        std::hint::black_box(loss.backward().expect("backward"));
        ms_since(t)
    });
    rows.push((format!("fc {flat}->{}", fl.feature_dim), f, b));

    let lstm = selectfusion::model::temporal::TemporalLstm::new(&cfg.temporal, vb.pp("temporal"))
        .expect("lstm");
    let head =
        selectfusion::model::heads::RelativePoseHead::new(cfg.temporal.hidden_dim, vb.pp("head"))
            .expect("head");
    let feats = candle_core::Var::from_tensor(
        &Tensor::randn(0f32, 1.0, (BATCH, STEPS, cfg.temporal.input_dim), &d).expect("tensor"),
    )
    .expect("var");
    let state = lstm.zero_state(BATCH).expect("state");
    let mut rng = selectfusion::rng::rng_for(0, "bench", 1);
    let mut time_lstm = |kernel: LstmKernel| {
        set_lstm_kernel(kernel);
        let f = median_of(ROUNDS, || {
            let t = Instant::now();
            std::hint::black_box(
                lstm.sequence(feats.as_tensor(), &state, Some(&mut rng))
                    .expect("lstm"),
            );
            ms_since(t)
        });
        let b = median_of(ROUNDS, || {
            let (y, _) = lstm
                .sequence(feats.as_tensor(), &state, Some(&mut rng))
                .expect("lstm");
            let loss = y.sum_all().expect("sum");
            let t = Instant::now();
            std::hint::black_box(loss.backward().expect("backward"));
            ms_since(t)
        });
        (f, b)
    };
    let (f_candle, b_candle) = time_lstm(LstmKernel::Candle);
    let (f, b) = time_lstm(LstmKernel::Fused);
    rows.push((
        format!(
            "LSTM 2x{} over {BATCH}x{STEPS}x{} (dropout)",
            cfg.temporal.hidden_dim, cfg.temporal.input_dim
        ),
        f,
        b,
    ));
    rows.push((
        "  the same, candle's LSTM cells".to_string(),
        f_candle,
        b_candle,
    ));
    let hidden = candle_core::Var::from_tensor(
        &Tensor::randn(0f32, 1.0, (BATCH, STEPS, cfg.temporal.hidden_dim), &d).expect("tensor"),
    )
    .expect("var");
    let target = Tensor::randn(0f32, 0.1, (BATCH, STEPS, 6), &d).expect("tensor");
    let f = median_of(ROUNDS, || {
        let t = Instant::now();
        let pose = head.forward(hidden.as_tensor()).expect("head");
        std::hint::black_box(odometry_loss(&pose, &target, 100.0).expect("loss"));
        ms_since(t)
    });
    let b = median_of(ROUNDS, || {
        let pose = head.forward(hidden.as_tensor()).expect("head");
        let loss = odometry_loss(&pose, &target, 100.0).expect("loss");
        let t = Instant::now();
        std::hint::black_box(loss.backward().expect("backward"));
        ms_since(t)
    });
    rows.push(("pose head + loss".into(), f, b));
    rows
}

fn print_profile() {
    println!(
        "selectfusion training profile ({} threads): compact vio-vision, {BATCH} windows x \
         {STEPS} pairs, 64x192; each row the median of 9 timings\n",
        rayon::current_num_threads()
    );
    let ours = profile();
    let torch = reference::run("profile", rayon::current_num_threads());
    let theirs = |name: &str, i: usize| -> Option<f64> {
        let rows = torch.as_ref().ok()?.get("rows")?.as_array()?;
        let row = rows.iter().find(|r| r[0].as_str() == Some(name))?;
        row[i].as_f64()
    };
    println!("| operation | forward ms | backward ms | PyTorch forward ms | PyTorch backward ms |");
    println!("|---|---|---|---|---|");
    let show = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.2}"));
    for (name, f, b) in &ours {
        println!(
            "| {name} | {f:.2} | {b:.2} | {} | {} |",
            show(theirs(name, 1)),
            show(theirs(name, 2))
        );
    }
    if let Err(e) = &torch {
        println!("\nPyTorch reference not run: {e}");
    }
}
