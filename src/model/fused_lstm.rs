//! A whole LSTM layer over a window as one op with its own backward, for training.
//!
//! candle's `LSTM::step` runs a dozen tensor ops per time step (two products, adds, four
//! chunks, three sigmoids, two tanh, the cell and hidden products), each with its own
//! allocation, dispatch and backward node; on the compact models' `(8, 4 * 128)` gates that
//! bookkeeping, not the arithmetic, is the step's time. Here the input projections of a window
//! are one matrix product (candle's, with autograd) and [`LstmSequence`] runs the recurrence:
//! per step one gemm `h W_hh^T` onto the projections and the cell in one pass (its gate
//! activations kept in the op's output), and in the backward pass the recurrence backwards
//! through time (per step one gemm for the hidden state's gradient and one accumulating
//! `W_hh`'s).
//! Gate order as candle and PyTorch: input, forget, cell, output.
//!
//! [`LstmKernel`] chooses it per thread (the trainer sets it from the recipe): the same
//! arithmetic in another order of operations, so the float sums differ from candle's in the last
//! bits and the shipped recipes name `candle` to give their weights bit for bit. Inference (no
//! dropout generator) always runs candle's step.

use super::conv::f32_slice;
use candle_core::{CpuStorage, CustomOp3, Layout, Shape, Tensor};

/// How a training forward pass runs the LSTMs (the temporal model's and the IMU encoder's).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LstmKernel {
    /// Every LSTM layer as the input projections of a window in one product and the
    /// recurrence as one [`LstmSequence`] op (default; CPU).
    #[default]
    Fused,
    /// The temporal model's layers fused, the IMU encoder's candle's step by step (the
    /// kernels the shipped `vio-imu` trained with).
    FusedTemporal,
    /// candle's `LSTM` step by step, as in inference.
    Candle,
}

impl LstmKernel {
    /// Whether training runs the temporal model's layers fused.
    pub fn fuses_temporal(self) -> bool {
        matches!(self, Self::Fused | Self::FusedTemporal)
    }

    /// Whether training runs the IMU encoder's layers fused.
    pub fn fuses_imu_encoder(self) -> bool {
        self == Self::Fused
    }
}

thread_local! {
    /// This thread's [`LstmKernel`] (the trainer's thread runs the forward pass).
    static LSTM_KERNEL: std::cell::Cell<LstmKernel> =
        const { std::cell::Cell::new(LstmKernel::Fused) };
}

/// Sets how training forward passes on this thread run the temporal LSTM from now on.
pub fn set_lstm_kernel(kernel: LstmKernel) {
    LSTM_KERNEL.set(kernel);
}

/// How training forward passes on this thread run the temporal LSTM ([`set_lstm_kernel`]).
pub fn lstm_kernel() -> LstmKernel {
    LSTM_KERNEL.get()
}

/// The recurrence of one LSTM layer over a window:
/// `(projected (B, T, 4H), W_hh (4H, H), [h0 | c0] (B, 2H)) -> [h_t | c_t | saved] (B, T, 7H)`
/// (`saved`: the step's gate activations and `tanh(c_t)` for the backward pass, which callers
/// do not read and which get no gradient), where
/// `projected` holds each step's `x_t W_ih^T + b_ih + b_hh`. Per step: `z = projected_t +
/// h_{t-1} W_hh^T`; `i, f, o = sigmoid`, `g = tanh` of its four blocks; `c_t = f c_{t-1} + i g`;
/// `h_t = o tanh(c_t)`. CPU only.
#[derive(Debug, Clone, Copy)]
pub struct LstmSequence;

/// Values per unit and step in [`LstmSequence`]'s output: `h`, `c`, then what its backward pass
/// reads instead of recomputing the gates: `i`, `f`, `g`, `o`, `tanh(c)`.
const SAVED: usize = 7;

/// candle's sigmoid, `1 / (1 + exp(-x))`.
#[inline]
fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

/// The four gates of one unit `j` of a row of pre-activations (`h` units per gate).
#[inline]
fn gates(row: &[f32], h: usize, j: usize) -> (f32, f32, f32, f32) {
    (
        sigmoid(row[j]),
        sigmoid(row[h + j]),
        row[2 * h + j].tanh(),
        sigmoid(row[3 * h + j]),
    )
}

/// `(B, T, H)` of the op's inputs, checked against each other.
fn dims(
    pre: &[usize],
    w_hh: &[usize],
    state: &[usize],
) -> candle_core::Result<(usize, usize, usize)> {
    match (pre, w_hh, state) {
        ([b, t, g4], [w4, h], [bs, h2]) if g4 == w4 && *g4 == 4 * h && b == bs && *h2 == 2 * h => {
            Ok((*b, *t, *h))
        }
        _ => candle_core::bail!(
            "lstm sequence: projections {pre:?}, recurrent weights {w_hh:?} and state {state:?} do not fit"
        ),
    }
}

/// `dst (m x n) [+]= lhs (m x k) * rhs (k x n)` on one thread, each operand a slice with its
/// (row, column) strides.
fn product(
    (m, n, k): (usize, usize, usize),
    (dst, dst_strides): (&mut [f32], (usize, usize)),
    accumulate: bool,
    (lhs, lhs_strides): (&[f32], (usize, usize)),
    (rhs, rhs_strides): (&[f32], (usize, usize)),
) {
    let last = |(r, c): (usize, usize), rows: usize, cols: usize| {
        (rows.max(1) - 1) * r + (cols.max(1) - 1) * c
    };
    assert!(
        m * n * k == 0
            || (last(dst_strides, m, n) < dst.len()
                && last(lhs_strides, m, k) < lhs.len()
                && last(rhs_strides, k, n) < rhs.len()),
        "lstm sequence: product operands too short"
    );
    if m * n == 0 {
        return;
    }
    let strides = |(r, c): (usize, usize)| (r as isize, c as isize);
    let (dr, dc) = strides(dst_strides);
    let (lr, lc) = strides(lhs_strides);
    let (rr, rc) = strides(rhs_strides);
    // SAFETY: the assert bounds every element of the three views; dst does not overlap the
    // inputs (a distinct &mut).
    unsafe {
        super::conv::gemm_f32(
            (m, n, k),
            (dst.as_mut_ptr(), dr, dc),
            accumulate,
            (lhs.as_ptr(), lr, lc),
            (rhs.as_ptr(), rr, rc),
            false,
        );
    }
}

impl LstmSequence {
    /// The recurrence of a run of sequences: their projections `pre` `(b, T, 4H)` and initial
    /// state `(b, 2H)` into `out` `(b, T, SAVED * H)` (`b` from the lengths).
    fn forward_rows(
        pre: &[f32],
        w_hh: &[f32],
        state: &[f32],
        (t_len, h): (usize, usize),
        out: &mut [f32],
    ) {
        let w = SAVED * h;
        let b = state.len() / (2 * h);
        let mut z = vec![0f32; b * 4 * h];
        let mut h_prev = vec![0f32; b * h];
        for t in 0..t_len {
            // h_{t-1}: the state's for t = 0, else the previous step's.
            for (r, dst) in h_prev.chunks_exact_mut(h).enumerate() {
                let at = if t == 0 {
                    r * 2 * h
                } else {
                    (r * t_len + t - 1) * w
                };
                dst.copy_from_slice(if t == 0 {
                    &state[at..at + h]
                } else {
                    &out[at..at + h]
                });
            }
            Self::pre_activations(pre, w_hh, (&h_prev, h), (b, t_len, h), t, &mut z);
            for r in 0..b {
                let c_prev_at = if t == 0 {
                    r * 2 * h + h
                } else {
                    (r * t_len + t - 1) * w + h
                };
                let row = &z[r * 4 * h..(r + 1) * 4 * h];
                let at = (r * t_len + t) * w;
                for j in 0..h {
                    let c_prev = if t == 0 {
                        state[c_prev_at + j]
                    } else {
                        out[c_prev_at + j]
                    };
                    let (i, f, g, o) = gates(row, h, j);
                    let c = f * c_prev + i * g;
                    let tanh_c = c.tanh();
                    let slot = &mut out[at..at + w];
                    slot[j] = o * tanh_c;
                    slot[h + j] = c;
                    slot[2 * h + j] = i;
                    slot[3 * h + j] = f;
                    slot[4 * h + j] = g;
                    slot[5 * h + j] = o;
                    slot[6 * h + j] = tanh_c;
                }
            }
        }
    }

    /// Step `t`'s pre-activations `(B, 4H)` into `z`: the projections plus `h_prev W_hh^T`
    /// (`h_prev` rows `h_stride` apart).
    fn pre_activations(
        pre: &[f32],
        w_hh: &[f32],
        (h_prev, h_stride): (&[f32], usize),
        (b, t_len, h): (usize, usize, usize),
        t: usize,
        z: &mut [f32],
    ) {
        for (r, row) in z.chunks_exact_mut(4 * h).enumerate() {
            let at = (r * t_len + t) * 4 * h;
            row.copy_from_slice(&pre[at..at + 4 * h]);
        }
        // z (B x 4H) += h_prev (B x H) * W_hh^T (H x 4H): W_hh is (4H, H) row-major.
        product(
            (b, 4 * h, h),
            (z, (4 * h, 1)),
            true,
            (h_prev, (h_stride, 1)),
            (w_hh, (1, h)),
        );
    }
}

impl CustomOp3 for LstmSequence {
    fn name(&self) -> &'static str {
        "lstm_sequence"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let (b, t_len, h) = dims(l1.dims(), l2.dims(), l3.dims())?;
        let pre = f32_slice(s1, l1, "lstm sequence projections")?;
        let w_hh = f32_slice(s2, l2, "lstm sequence recurrent weights")?;
        let state = f32_slice(s3, l3, "lstm sequence state")?;
        let w = SAVED * h;
        let mut out = vec![0f32; b * t_len * w];
        // The sequences are independent: runs of them side by side on candle's threads, each
        // the same sums as in one pass over the batch (`forward_rows`; tested bit for bit).
        let parts = rayon::current_num_threads().min(b).max(1);
        if parts > 1 {
            let per = b.div_ceil(parts);
            let runs: Vec<_> = out
                .chunks_mut(per * t_len * w)
                .zip(pre.chunks(per * t_len * 4 * h))
                .zip(state.chunks(per * 2 * h))
                .collect();
            crate::threads::on_candle_threads(runs, |((out, pre), state)| {
                Self::forward_rows(pre, w_hh, state, (t_len, h), out)
            });
        } else {
            Self::forward_rows(pre, w_hh, state, (t_len, h), &mut out);
        }
        Ok((CpuStorage::F32(out), Shape::from((b, t_len, w))))
    }

    fn bwd(
        &self,
        pre: &Tensor,
        w_hh: &Tensor,
        state: &Tensor,
        res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let (b, t_len, h) = dims(pre.dims(), w_hh.dims(), state.dims())?;
        let w = SAVED * h;
        let vec = |t: &Tensor| t.flatten_all()?.to_vec1::<f32>();
        let (w_v, state_v, out, grad_v) = (vec(w_hh)?, vec(state)?, vec(res)?, vec(grad)?);
        let mut d_pre = vec![0f32; b * t_len * 4 * h];
        let mut d_w = vec![0f32; 4 * h * h];
        // The gradients flowing into step t from step t + 1: [dh | dc] per row.
        let mut d_next = vec![0f32; b * 2 * h];
        let mut dz = vec![0f32; b * 4 * h];
        let mut h_prev = vec![0f32; b * h];
        for t in (0..t_len).rev() {
            for r in 0..b {
                let at = (r * t_len + t) * w;
                let saved = &out[at..at + w];
                let prev_at = if t == 0 {
                    r * 2 * h
                } else {
                    (r * t_len + t - 1) * w
                };
                let prev: &[f32] = if t == 0 { &state_v } else { &out };
                h_prev[r * h..(r + 1) * h].copy_from_slice(&prev[prev_at..prev_at + h]);
                let (dh_next, dc_next) = d_next[r * 2 * h..(r + 1) * 2 * h].split_at_mut(h);
                let dz_row = &mut dz[r * 4 * h..(r + 1) * 4 * h];
                for j in 0..h {
                    let (i, f, g, o) = (
                        saved[2 * h + j],
                        saved[3 * h + j],
                        saved[4 * h + j],
                        saved[5 * h + j],
                    );
                    let tanh_c = saved[6 * h + j];
                    let c_prev = prev[prev_at + h + j];
                    // Only h and c are the op's outputs; the saved activations get no gradient.
                    let dh = grad_v[at + j] + dh_next[j];
                    let dc = grad_v[at + h + j] + dc_next[j] + dh * o * (1.0 - tanh_c * tanh_c);
                    dz_row[j] = dc * g * i * (1.0 - i);
                    dz_row[h + j] = dc * c_prev * f * (1.0 - f);
                    dz_row[2 * h + j] = dc * i * (1.0 - g * g);
                    dz_row[3 * h + j] = dh * tanh_c * o * (1.0 - o);
                    dc_next[j] = dc * f;
                }
                let d_at = (r * t_len + t) * 4 * h;
                d_pre[d_at..d_at + 4 * h].copy_from_slice(dz_row);
            }
            // dW_hh (4H x H) += dz^T (4H x B) * h_prev (B x H).
            product(
                (4 * h, h, b),
                (&mut d_w, (h, 1)),
                true,
                (&dz, (1, 4 * h)),
                (&h_prev, (h, 1)),
            );
            // dh_{t-1} (B x H) = dz (B x 4H) * W_hh (4H x H), into d_next's dh halves.
            product(
                (b, h, 4 * h),
                (&mut d_next, (2 * h, 1)),
                false,
                (&dz, (4 * h, 1)),
                (&w_v, (h, 1)),
            );
        }
        let device = pre.device();
        Ok((
            Some(Tensor::from_vec(d_pre, (b, t_len, 4 * h), device)?),
            Some(Tensor::from_vec(d_w, (4 * h, h), device)?),
            Some(Tensor::from_vec(d_next, (b, 2 * h), device)?),
        ))
    }
}

/// One LSTM layer's weights as candle_nn stores them (`weight_ih_l{k}`, `weight_hh_l{k}`,
/// `bias_ih_l{k}`, `bias_hh_l{k}`).
#[derive(Debug, Clone)]
pub struct LstmWeights {
    /// `(4H, input)`.
    pub w_ih: Tensor,
    /// `(4H, H)`.
    pub w_hh: Tensor,
    /// `(4H)`.
    pub b_ih: Tensor,
    /// `(4H)`.
    pub b_hh: Tensor,
}

impl LstmWeights {
    /// The tensors of layer `layer` at `vb` (the ones `candle_nn::lstm` made or loaded there;
    /// `direction` picks the `_reverse` names of a bidirectional layer's backward half).
    pub fn new(
        vb: &candle_nn::VarBuilder,
        in_dim: usize,
        hidden: usize,
        layer: usize,
        direction: candle_nn::rnn::Direction,
    ) -> candle_core::Result<Self> {
        let suffix = match direction {
            candle_nn::rnn::Direction::Forward => "",
            candle_nn::rnn::Direction::Backward => "_reverse",
        };
        Ok(Self {
            w_ih: vb.get((4 * hidden, in_dim), &format!("weight_ih_l{layer}{suffix}"))?,
            w_hh: vb.get((4 * hidden, hidden), &format!("weight_hh_l{layer}{suffix}"))?,
            b_ih: vb.get(4 * hidden, &format!("bias_ih_l{layer}{suffix}"))?,
            b_hh: vb.get(4 * hidden, &format!("bias_hh_l{layer}{suffix}"))?,
        })
    }

    /// A window `(B, T, input)` from `(h, c)` through this layer: the input projections of
    /// every step in one product, then [`LstmSequence`]. Returns the hidden states `(B, T, H)`
    /// and the last `(h, c)`. With `bias_in_product` the biases join the product as one more
    /// row (faster to differentiate than a broadcast add; other float sums, so the temporal
    /// model, whose fused training the shipped VIO models used, keeps the add).
    pub fn sequence(
        &self,
        xs: &Tensor,
        state: &candle_nn::rnn::LSTMState,
        bias_in_product: bool,
    ) -> candle_core::Result<(Tensor, candle_nn::rnn::LSTMState)> {
        let (b, t, in_dim) = xs.dims3()?;
        let hidden = self.w_hh.dim(1)?;
        let rows = xs.reshape((b * t, in_dim))?;
        let bias = (&self.b_ih + &self.b_hh)?;
        let projected = if bias_in_product {
            // The biases as one more row of the product (on a column of ones): their gradient
            // is then that product's too, instead of a sum over the rows of a broadcast.
            let ones = Tensor::ones((b * t, 1), xs.dtype(), xs.device())?;
            let weights = Tensor::cat(&[&self.w_ih.t()?, &bias.unsqueeze(0)?], 0)?;
            Tensor::cat(&[&rows, &ones], 1)?.matmul(&weights)?
        } else {
            rows.matmul(&self.w_ih.t()?)?.broadcast_add(&bias)?
        }
        .reshape((b, t, 4 * hidden))?;
        let state0 = Tensor::cat(&[&state.h, &state.c], 1)?;
        let out = projected.apply_op3(
            &self.w_hh.contiguous()?,
            &state0.contiguous()?,
            LstmSequence,
        )?;
        let hs = out.narrow(2, 0, hidden)?.contiguous()?;
        let last = out.narrow(1, t - 1, 1)?.squeeze(1)?;
        let (h, c) = (
            last.narrow(1, 0, hidden)?.contiguous()?,
            last.narrow(1, hidden, hidden)?.contiguous()?,
        );
        Ok((hs, candle_nn::rnn::LSTMState { h, c }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::temporal::{TemporalConfig, TemporalLstm};
    use candle_core::{DType, Device};

    #[test]
    fn sequences_side_by_side_give_the_one_pass_output_bit_for_bit() {
        let (b, t, h) = (5, 3, 4);
        let mut state = 11u64;
        let mut draw = |n: usize| -> Vec<f32> {
            (0..n)
                .map(|_| {
                    state = state
                        .wrapping_mul(6364136223846793005)
                        .wrapping_add(1442695040888963407);
                    ((state >> 40) as f32 / (1u64 << 24) as f32) - 0.5
                })
                .collect()
        };
        let (pre, w_hh, init) = (draw(b * t * 4 * h), draw(4 * h * h), draw(b * 2 * h));
        let mut one_pass = vec![0f32; b * t * SAVED * h];
        LstmSequence::forward_rows(&pre, &w_hh, &init, (t, h), &mut one_pass);
        let d = Device::Cpu;
        let op = Tensor::from_vec(pre, (b, t, 4 * h), &d)
            .unwrap()
            .apply_op3(
                &Tensor::from_vec(w_hh, (4 * h, h), &d).unwrap(),
                &Tensor::from_vec(init, (b, 2 * h), &d).unwrap(),
                LstmSequence,
            )
            .unwrap();
        let got = op.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        assert!(
            got.iter()
                .zip(&one_pass)
                .all(|(a, b)| a.to_bits() == b.to_bits())
        );
    }

    #[test]
    fn fused_layers_match_candles_lstm_and_its_gradients() {
        let d = Device::Cpu;
        let cfg = TemporalConfig {
            input_dim: 6,
            hidden_dim: 5,
            layers: 2,
            dropout: 0.0,
            input_dropout: 0.0,
        };
        let varmap = candle_nn::VarMap::new();
        let lstm = TemporalLstm::new(
            &cfg,
            candle_nn::VarBuilder::from_varmap(&varmap, DType::F32, &d),
        )
        .unwrap();
        let xs = candle_core::Var::from_tensor(&Tensor::randn(0f32, 1.0, (3, 4, 6), &d).unwrap())
            .unwrap();
        let mut state = lstm.zero_state(3).unwrap();
        // A non-zero initial state, as carried across windows.
        let var = |t: Tensor| {
            candle_core::Var::from_tensor(&t)
                .unwrap()
                .as_tensor()
                .clone()
        };
        for s in &mut state.layers {
            s.h = var(Tensor::randn(0f32, 0.5, (3, 5), &d).unwrap());
            s.c = var(Tensor::randn(0f32, 0.5, (3, 5), &d).unwrap());
        }
        let target = Tensor::randn(0f32, 1.0, (3, 4, 5), &d).unwrap();
        let run = |kernel: LstmKernel| {
            set_lstm_kernel(kernel);
            let mut rng = crate::rng::rng_for(0, "lstm cell test", 0);
            let (ys, last) = lstm
                .sequence(xs.as_tensor(), &state, Some(&mut rng))
                .unwrap();
            let loss = ((&ys * &target).unwrap().sum_all().unwrap()
                + last.layers[1].c.sum_all().unwrap())
            .unwrap();
            let grads = loss.backward().unwrap();
            let mut out = vec![ys.flatten_all().unwrap().to_vec1::<f32>().unwrap()];
            out.push(
                last.layers[1]
                    .c
                    .flatten_all()
                    .unwrap()
                    .to_vec1::<f32>()
                    .unwrap(),
            );
            out.push(
                grads
                    .get(xs.as_tensor())
                    .unwrap()
                    .flatten_all()
                    .unwrap()
                    .to_vec1()
                    .unwrap(),
            );
            for s in &state.layers {
                for t in [&s.h, &s.c] {
                    out.push(
                        grads
                            .get(t)
                            .unwrap()
                            .flatten_all()
                            .unwrap()
                            .to_vec1()
                            .unwrap(),
                    );
                }
            }
            // The same map, unchanged between the runs: the same order.
            for v in varmap.all_vars() {
                out.push(
                    grads
                        .get(v.as_tensor())
                        .unwrap()
                        .flatten_all()
                        .unwrap()
                        .to_vec1()
                        .unwrap(),
                );
            }
            out
        };
        let (fused, candle) = (run(LstmKernel::Fused), run(LstmKernel::Candle));
        set_lstm_kernel(LstmKernel::default());
        assert_eq!(fused.len(), candle.len());
        for (i, (a, b)) in fused.iter().zip(&candle).enumerate() {
            assert_eq!(a.len(), b.len());
            for (x, y) in a.iter().zip(b) {
                assert!(
                    (x - y).abs() < 1e-5 * (1.0 + y.abs()),
                    "output {i}: {x} vs {y}"
                );
            }
        }
        // Outputs, last cell state, the gradients of the input, the four initial states and the
        // eight weights and biases (two layers).
        assert_eq!(fused.len(), 3 + 4 + 8);
        // The kernel ran: other operations in another order, other last bits somewhere.
        assert_ne!(
            fused, candle,
            "the fused path gave candle's bits: did it run?"
        );
    }
}
