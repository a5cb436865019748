//! IMU encoder: a 2-layer bidirectional LSTM over the window; the output is the last time
//! step of the top layer (forward final state + backward output at the last step), as the
//! authors' `RecImu`. Tensor names: `lstm.weight_ih_l0`, `lstm.weight_ih_l0_reverse`, ...

use super::fused_lstm::LstmWeights;
use candle_core::{IndexOp, Tensor};
use candle_nn::rnn::Direction;
use candle_nn::{LSTMConfig, RNN, VarBuilder};
use serde::{Deserialize, Serialize};

/// IMU encoder configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ImuEncoderConfig {
    /// Channels per sample (6: ax ay az wx wy wz).
    pub input_dim: usize,
    /// Hidden size per direction (paper 128).
    pub hidden_dim: usize,
    /// Stacked layers (paper 2).
    pub layers: usize,
    /// Samples per window (11 with shared endpoints, or the authors' 10).
    pub window: usize,
    /// Dropout between layers in training (the authors' `nn.LSTM(dropout=0.2)`).
    pub dropout: f64,
    /// Input scaling `[accel, gyro]` applied when windows become tensors (1 = raw SI units,
    /// the authors' code; the compact preset brings both to order one).
    #[serde(default = "unit_scale")]
    pub input_scale: [f64; 2],
}

fn unit_scale() -> [f64; 2] {
    [1.0, 1.0]
}

impl ImuEncoderConfig {
    /// Output width: both directions.
    pub fn output_dim(&self) -> usize {
        2 * self.hidden_dim
    }
}

/// The BiLSTM: `(B, T, 6) -> (B, 2 * hidden)`.
#[derive(Debug, Clone)]
pub struct ImuEncoder {
    layers: Vec<(candle_nn::LSTM, candle_nn::LSTM)>,
    /// The same layers' tensors, for the fused training path ([`super::fused_lstm`]).
    weights: Vec<(LstmWeights, LstmWeights)>,
    cfg: ImuEncoderConfig,
}

fn reverse_time(x: &Tensor) -> candle_core::Result<Tensor> {
    let t = x.dim(1)?;
    let idx =
        Tensor::arange_step(t as i64 - 1, -1, -1, x.device())?.to_dtype(candle_core::DType::U32)?;
    x.index_select(&idx, 1)
}

impl ImuEncoder {
    /// Builds the encoder; `vb` is the module prefix (the LSTM sits at `vb.pp("lstm")`).
    pub fn new(cfg: &ImuEncoderConfig, vb: VarBuilder) -> candle_core::Result<Self> {
        let vb = vb.pp("lstm");
        let mut layers = Vec::with_capacity(cfg.layers);
        let mut weights = Vec::with_capacity(cfg.layers);
        for l in 0..cfg.layers {
            let in_dim = if l == 0 {
                cfg.input_dim
            } else {
                2 * cfg.hidden_dim
            };
            let fwd = candle_nn::lstm(
                in_dim,
                cfg.hidden_dim,
                LSTMConfig {
                    layer_idx: l,
                    ..Default::default()
                },
                vb.clone(),
            )?;
            let bwd = candle_nn::lstm(
                in_dim,
                cfg.hidden_dim,
                LSTMConfig {
                    layer_idx: l,
                    direction: Direction::Backward,
                    ..Default::default()
                },
                vb.clone(),
            )?;
            layers.push((fwd, bwd));
            // The same tensors, which the layers just made or loaded.
            let weights_of =
                |direction| LstmWeights::new(&vb, in_dim, cfg.hidden_dim, l, direction);
            weights.push((
                weights_of(Direction::Forward)?,
                weights_of(Direction::Backward)?,
            ));
        }
        Ok(Self {
            layers,
            weights,
            cfg: cfg.clone(),
        })
    }

    /// All time steps of the top layer: `(B, T, 6) -> (B, T, 2 * hidden)`. With `train`, seeded
    /// dropout is applied between layers, and the cells run as this thread's
    /// [`super::fused_lstm::lstm_kernel`] says (fused by default; without `train`, as in
    /// inference, always candle's).
    pub fn sequence(
        &self,
        xs: &Tensor,
        train: Option<&mut rand_chacha::ChaCha8Rng>,
    ) -> candle_core::Result<Tensor> {
        self.run(xs, train, false)
    }

    /// `(B, T, 6) -> (B, 2 * hidden)`: the top layer's output at the last time step. On the
    /// fused training path the top layer's backward half runs that one step only (its output
    /// there is its first step, from the zero state), which is all the encoder's output reads.
    pub fn forward(
        &self,
        xs: &Tensor,
        train: Option<&mut rand_chacha::ChaCha8Rng>,
    ) -> candle_core::Result<Tensor> {
        self.run(xs, train, true)
    }

    fn run(
        &self,
        xs: &Tensor,
        mut train: Option<&mut rand_chacha::ChaCha8Rng>,
        last_only: bool,
    ) -> candle_core::Result<Tensor> {
        let t = xs.dim(1)?;
        let fused = train.is_some()
            && super::fused_lstm::lstm_kernel().fuses_imu_encoder()
            && xs.device().is_cpu()
            && t > 0;
        let mut x = xs.clone();
        for (l, ((fwd, bwd), (fwd_weights, bwd_weights))) in
            self.layers.iter().zip(&self.weights).enumerate()
        {
            if l > 0
                && let Some(rng) = train.as_deref_mut()
            {
                x = super::dropout(&x, self.cfg.dropout, rng)?;
            }
            if fused {
                let zero = fwd.zero_state(x.dim(0)?)?;
                if last_only && l + 1 == self.layers.len() {
                    let f = fwd_weights.sequence(&x, &zero, true)?.1.h;
                    let b = bwd_weights
                        .sequence(&x.narrow(1, t - 1, 1)?, &zero, true)?
                        .1
                        .h;
                    return Tensor::cat(&[f, b], 1);
                }
                let f = fwd_weights.sequence(&x, &zero, true)?.0;
                let b = bwd_weights.sequence(&reverse_time(&x)?, &zero, true)?.0;
                x = Tensor::cat(&[f, reverse_time(&b)?], 2)?;
            } else {
                let f = fwd.states_to_tensor(&fwd.seq(&x)?)?;
                let b = bwd.states_to_tensor(&bwd.seq(&reverse_time(&x)?)?)?;
                x = Tensor::cat(&[f, reverse_time(&b)?], 2)?;
            }
        }
        if last_only {
            x.i((.., t - 1, ..))
        } else {
            Ok(x)
        }
    }

    /// The config.
    pub fn config(&self) -> &ImuEncoderConfig {
        &self.cfg
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::fused_lstm::{LstmKernel, set_lstm_kernel};
    use candle_core::{DType, Device};

    /// The fused training path gives candle's step-by-step outputs (every step, and the last
    /// one, where the top layer's backward half runs one step) and gradients (input and every
    /// weight of both directions and layers) to float rounding, dropout included.
    #[test]
    fn fused_training_path_matches_candle_steps() {
        let d = Device::Cpu;
        let cfg = ImuEncoderConfig {
            input_dim: 6,
            hidden_dim: 5,
            layers: 2,
            window: 4,
            dropout: 0.3,
            input_scale: [1.0, 1.0],
        };
        let varmap = candle_nn::VarMap::new();
        let encoder =
            ImuEncoder::new(&cfg, VarBuilder::from_varmap(&varmap, DType::F32, &d)).unwrap();
        let xs = candle_core::Var::from_tensor(&Tensor::randn(0f32, 1.0, (3, 4, 6), &d).unwrap())
            .unwrap();
        let target = Tensor::randn(0f32, 1.0, (3, 4, 10), &d).unwrap();
        let run = |kernel: LstmKernel| {
            set_lstm_kernel(kernel);
            let mut rng = crate::rng::rng_for(0, "imu encoder test", 0);
            let ys = encoder.sequence(xs.as_tensor(), Some(&mut rng)).unwrap();
            let last = encoder.forward(xs.as_tensor(), Some(&mut rng)).unwrap();
            let grads = ((&ys * &target).unwrap().sum_all().unwrap()
                + (&last * &target.i((.., 0, ..)).unwrap())
                    .unwrap()
                    .sum_all()
                    .unwrap())
            .unwrap()
            .backward()
            .unwrap();
            let flat = |t: &Tensor| t.flatten_all().unwrap().to_vec1::<f32>().unwrap();
            let mut out = vec![
                flat(&ys),
                flat(&last),
                flat(grads.get(xs.as_tensor()).unwrap()),
            ];
            for v in varmap.all_vars() {
                out.push(flat(grads.get(v.as_tensor()).unwrap()));
            }
            out
        };
        let (fused, candle) = (run(LstmKernel::Fused), run(LstmKernel::FusedTemporal));
        set_lstm_kernel(LstmKernel::default());
        // Outputs, input gradient, 2 layers x 2 directions x 4 tensors.
        assert_eq!(fused.len(), 3 + 16);
        assert_eq!(fused.len(), candle.len());
        for (i, (a, b)) in fused.iter().zip(&candle).enumerate() {
            assert_eq!(a.len(), b.len());
            assert!(a.iter().any(|x| *x != 0.0), "output {i} is all zero");
            for (x, y) in a.iter().zip(b) {
                assert!(
                    (x - y).abs() < 1e-5 * (1.0 + y.abs()),
                    "output {i}: {x} vs {y}"
                );
            }
        }
    }
}
