//! The temporal model: a stacked LSTM with explicit state, stepped frame by frame for streaming
//! inference or run over whole windows for training (the authors' `RecFeat`, names
//! `lstm.weight_ih_l0`, ...).

use candle_core::Tensor;
use candle_nn::{LSTMConfig, RNN, VarBuilder};
use serde::{Deserialize, Serialize};

/// Temporal LSTM configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TemporalConfig {
    /// Input width (the fused feature width).
    pub input_dim: usize,
    /// Hidden size (paper 512).
    pub hidden_dim: usize,
    /// Layers (paper 2).
    pub layers: usize,
    /// Dropout between layers and on the output in training (paper 0.2).
    pub dropout: f64,
    /// Dropout on the input (the fused features) in training; 0: none (the paper's).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub input_dropout: f64,
}

fn is_zero(p: &f64) -> bool {
    *p == 0.0
}

/// Recurrent state: one `(h, c)` per layer, each `(B, hidden)`.
#[derive(Debug, Clone)]
pub struct TemporalState {
    /// Per-layer states.
    pub layers: Vec<candle_nn::rnn::LSTMState>,
}

impl TemporalState {
    /// The same state cut from the autograd graph (streaming inference must not chain the
    /// graph of every past step).
    pub fn detach(&self) -> Self {
        Self {
            layers: self
                .layers
                .iter()
                .map(|s| candle_nn::rnn::LSTMState {
                    h: s.h.detach(),
                    c: s.c.detach(),
                })
                .collect(),
        }
    }
}

/// The stacked LSTM.
#[derive(Debug, Clone)]
pub struct TemporalLstm {
    layers: Vec<candle_nn::LSTM>,
    /// The same layers' tensors, for the fused training path ([`super::fused_lstm`]).
    weights: Vec<super::fused_lstm::LstmWeights>,
    cfg: TemporalConfig,
}

impl TemporalLstm {
    /// Builds at `vb` (the LSTM at `vb.pp("lstm")`).
    pub fn new(cfg: &TemporalConfig, vb: VarBuilder) -> candle_core::Result<Self> {
        let (mut layers, mut weights) = (Vec::new(), Vec::new());
        for l in 0..cfg.layers {
            let in_dim = if l == 0 {
                cfg.input_dim
            } else {
                cfg.hidden_dim
            };
            let config = LSTMConfig {
                layer_idx: l,
                ..Default::default()
            };
            layers.push(candle_nn::lstm(
                in_dim,
                cfg.hidden_dim,
                config,
                vb.pp("lstm"),
            )?);
            // The same tensors, which the layer just made or loaded.
            weights.push(super::fused_lstm::LstmWeights::new(
                &vb.pp("lstm"),
                in_dim,
                cfg.hidden_dim,
                l,
                candle_nn::rnn::Direction::Forward,
            )?);
        }
        Ok(Self {
            layers,
            weights,
            cfg: cfg.clone(),
        })
    }

    /// Zero state for a batch.
    pub fn zero_state(&self, batch: usize) -> candle_core::Result<TemporalState> {
        Ok(TemporalState {
            layers: self
                .layers
                .iter()
                .map(|l| l.zero_state(batch))
                .collect::<candle_core::Result<_>>()?,
        })
    }

    /// One step: `(B, input) -> (B, hidden)` and the next state.
    pub fn step(
        &self,
        x: &Tensor,
        state: &TemporalState,
    ) -> candle_core::Result<(Tensor, TemporalState)> {
        let mut h = x.clone();
        let mut next = Vec::with_capacity(self.layers.len());
        for (layer, s) in self.layers.iter().zip(&state.layers) {
            let ns = layer.step(&h, s)?;
            h = ns.h.clone();
            next.push(ns);
        }
        Ok((h, TemporalState { layers: next }))
    }

    /// A whole window from `state`: `(B, T, input) -> (B, T, hidden)`; with `train`, seeded
    /// dropout on the input (`input_dropout`, none by default), between layers and on the
    /// output, and the cells as this thread's [`super::fused_lstm::lstm_kernel`] says (fused by
    /// default; without `train`, as in inference, always candle's).
    pub fn sequence(
        &self,
        xs: &Tensor,
        state: &TemporalState,
        mut train: Option<&mut rand_chacha::ChaCha8Rng>,
    ) -> candle_core::Result<(Tensor, TemporalState)> {
        let mut x = xs.clone();
        let mut next = Vec::with_capacity(self.layers.len());
        for (l, (layer, s)) in self.layers.iter().zip(&state.layers).enumerate() {
            if let Some(rng) = train.as_deref_mut() {
                let p = if l == 0 {
                    self.cfg.input_dropout
                } else {
                    self.cfg.dropout
                };
                x = super::dropout(&x, p, rng)?;
            }
            let fused = train.is_some()
                && super::fused_lstm::lstm_kernel().fuses_temporal()
                && x.device().is_cpu()
                && x.dim(1)? > 0;
            if fused {
                let (hs, last) = self.weights[l].sequence(&x, s, false)?;
                next.push(last);
                x = hs;
                continue;
            }
            let states = layer.seq_init(&x, s)?;
            next.push(states.last().cloned().unwrap_or_else(|| s.clone()));
            x = layer.states_to_tensor(&states)?;
        }
        if let Some(rng) = train {
            x = super::dropout(&x, self.cfg.dropout, rng)?;
        }
        Ok((x, TemporalState { layers: next }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{DType, Device, Tensor};
    use rand::SeedableRng;

    #[test]
    fn input_dropout_drops_inputs_in_training_only() {
        let d = Device::Cpu;
        let run = |input_dropout: f64, train: bool| {
            let cfg = TemporalConfig {
                input_dim: 6,
                hidden_dim: 5,
                layers: 1,
                dropout: 0.0,
                input_dropout,
            };
            let varmap = candle_nn::VarMap::new();
            let vb = candle_nn::VarBuilder::from_varmap(&varmap, DType::F32, &d);
            let lstm = TemporalLstm::new(&cfg, vb).unwrap();
            // Fixed weights, the same in every run.
            for var in varmap.all_vars() {
                let n = var.elem_count();
                let values: Vec<f32> = (0..n).map(|i| (i as f32 * 0.7).sin() * 0.3).collect();
                var.set(&Tensor::from_vec(values, var.shape(), &d).unwrap())
                    .unwrap();
            }
            let xs = Tensor::ones((2, 3, 6), DType::F32, &d).unwrap();
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
            let state = lstm.zero_state(2).unwrap();
            let (h, _) = lstm
                .sequence(&xs, &state, train.then_some(&mut rng))
                .unwrap();
            h.flatten_all().unwrap().to_vec1::<f32>().unwrap()
        };
        let plain = run(0.0, true);
        assert_ne!(run(0.5, true), plain, "training drops inputs");
        assert_eq!(
            run(0.5, false),
            run(0.0, false),
            "inference keeps every input"
        );
    }
}
