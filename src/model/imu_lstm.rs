//! IMU encoder: a 2-layer bidirectional LSTM over the window; the output is the last time
//! step of the top layer (forward final state + backward output at the last step), as the
//! authors' `RecImu`. Tensor names: `lstm.weight_ih_l0`, `lstm.weight_ih_l0_reverse`, ...

use candle_core::{IndexOp, Tensor};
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
                    direction: candle_nn::rnn::Direction::Backward,
                    ..Default::default()
                },
                vb.clone(),
            )?;
            layers.push((fwd, bwd));
        }
        Ok(Self {
            layers,
            cfg: cfg.clone(),
        })
    }

    /// All time steps of the top layer: `(B, T, 6) -> (B, T, 2 * hidden)`. With `train`, seeded
    /// dropout is applied between layers.
    pub fn sequence(
        &self,
        xs: &Tensor,
        mut train: Option<&mut rand_chacha::ChaCha8Rng>,
    ) -> candle_core::Result<Tensor> {
        let mut x = xs.clone();
        for (l, (fwd, bwd)) in self.layers.iter().enumerate() {
            if l > 0
                && let Some(rng) = train.as_deref_mut()
            {
                x = super::dropout(&x, self.cfg.dropout, rng)?;
            }
            let f = fwd.states_to_tensor(&fwd.seq(&x)?)?;
            let xr = reverse_time(&x)?;
            let b = reverse_time(&bwd.states_to_tensor(&bwd.seq(&xr)?)?)?;
            x = Tensor::cat(&[f, b], 2)?;
        }
        Ok(x)
    }

    /// `(B, T, 6) -> (B, 2 * hidden)`: the top layer's output at the last time step.
    pub fn forward(
        &self,
        xs: &Tensor,
        train: Option<&mut rand_chacha::ChaCha8Rng>,
    ) -> candle_core::Result<Tensor> {
        let t = xs.dim(1)?;
        self.sequence(xs, train)?.i((.., t - 1, ..))
    }

    /// The config.
    pub fn config(&self) -> &ImuEncoderConfig {
        &self.cfg
    }
}
