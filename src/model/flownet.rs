//! FlowNetS contracting encoder (PAPER.md section 1): ten convolutions, LeakyReLU(0.1), then
//! flatten and a linear layer to the feature dimension.
//!
//! Tensor names follow the authors' modules: `conv1.0.weight` ... `conv6_1.0.bias` (each conv
//! is `nn.Sequential(Conv2d, LeakyReLU)`), and the projection `fc.0.weight` (`Fc_Flownet`).

use super::conv::{Conv2dLayer, ConvImpl, ConvSpec};
use candle_core::{Module, Tensor};
use candle_nn::{Linear, VarBuilder};
use serde::{Deserialize, Serialize};

/// Layer names of the contracting part.
pub const LAYER_NAMES: [&str; 10] = [
    "conv1", "conv2", "conv3", "conv3_1", "conv4", "conv4_1", "conv5", "conv5_1", "conv6",
    "conv6_1",
];
const KERNELS: [usize; 10] = [7, 5, 5, 3, 3, 3, 3, 3, 3, 3];
const STRIDES: [usize; 10] = [2, 2, 2, 1, 2, 1, 2, 1, 2, 1];
const PAPER_WIDTHS: [usize; 10] = [64, 128, 256, 256, 512, 512, 512, 512, 1024, 1024];
/// LeakyReLU slope.
pub const LEAKY_SLOPE: f64 = 0.1;

/// FlowNetS encoder configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FlowNetConfig {
    /// Input channels (6 for two RGB frames, 2 for two range images).
    pub in_channels: usize,
    /// Input height.
    pub height: usize,
    /// Input width.
    pub width: usize,
    /// Output channels of the ten convolutions.
    pub widths: Vec<usize>,
    /// LeakyReLU after the last convolution too (the authors' code; the paper has none).
    pub activate_last: bool,
    /// Output feature dimension of the linear projection.
    pub feature_dim: usize,
    /// How the convolutions run.
    #[serde(default)]
    pub conv_impl: ConvImpl,
}

impl FlowNetConfig {
    /// The paper's widths.
    pub fn paper(in_channels: usize, height: usize, width: usize, feature_dim: usize) -> Self {
        Self {
            in_channels,
            height,
            width,
            widths: PAPER_WIDTHS.to_vec(),
            activate_last: false,
            feature_dim,
            conv_impl: ConvImpl::default(),
        }
    }

    /// One eighth of the paper's widths.
    pub fn compact(in_channels: usize, height: usize, width: usize, feature_dim: usize) -> Self {
        Self {
            in_channels,
            height,
            width,
            widths: PAPER_WIDTHS.iter().map(|w| w / 8).collect(),
            activate_last: false,
            feature_dim,
            conv_impl: ConvImpl::default(),
        }
    }

    /// Spatial size after the stack, `(h, w)`.
    pub fn output_hw(&self) -> (usize, usize) {
        let (mut h, mut w) = (self.height, self.width);
        for (k, s) in KERNELS.iter().zip(STRIDES) {
            let p = (k - 1) / 2;
            h = (h + 2 * p - k) / s + 1;
            w = (w + 2 * p - k) / s + 1;
        }
        (h, w)
    }

    /// Length of the flattened conv6_1 output.
    pub fn flat_dim(&self) -> usize {
        let (h, w) = self.output_hw();
        self.widths[9] * h * w
    }

    /// Multiply-accumulates of the convolutions for one input, for roofline estimates.
    pub fn conv_macs(&self) -> u64 {
        let (mut h, mut w) = (self.height, self.width);
        let mut c_in = self.in_channels;
        let mut macs = 0u64;
        for i in 0..10 {
            let (k, s) = (KERNELS[i], STRIDES[i]);
            let p = (k - 1) / 2;
            h = (h + 2 * p - k) / s + 1;
            w = (w + 2 * p - k) / s + 1;
            macs += (h * w * self.widths[i] * c_in * k * k) as u64;
            c_in = self.widths[i];
        }
        macs
    }
}

/// The encoder: `(B, C, H, W) -> (B, feature_dim)`.
#[derive(Debug, Clone)]
pub struct FlowNetEncoder {
    convs: Vec<Conv2dLayer>,
    fc: Linear,
    cfg: FlowNetConfig,
}

impl FlowNetEncoder {
    /// Builds the encoder under `vb` (e.g. `flownet` and `fc_flownet` prefixes are set by the
    /// caller: convs at `vb.pp("flownet")`, projection at `fc_vb`).
    pub fn new(
        cfg: &FlowNetConfig,
        vb: VarBuilder,
        fc_vb: VarBuilder,
    ) -> candle_core::Result<Self> {
        let mut convs = Vec::with_capacity(10);
        let mut c_in = cfg.in_channels;
        for i in 0..10 {
            let (k, st) = (KERNELS[i], STRIDES[i]);
            let vb_i = vb.pp(LAYER_NAMES[i]).pp("0");
            let spec = ConvSpec {
                c_in,
                c_out: cfg.widths[i],
                k,
                stride: st,
                padding: (k - 1) / 2,
                bias: true,
            };
            let conv = Conv2dLayer::new(spec, cfg.conv_impl, vb_i)?;
            // LeakyReLU after every conv but the last unless `activate_last`, fused into it.
            convs.push(if i < 9 || cfg.activate_last {
                conv.with_leaky_relu(LEAKY_SLOPE)
            } else {
                conv
            });
            c_in = cfg.widths[i];
        }
        let fc = candle_nn::linear(cfg.flat_dim(), cfg.feature_dim, fc_vb.pp("fc").pp("0"))?;
        Ok(Self {
            convs,
            fc,
            cfg: cfg.clone(),
        })
    }

    /// The conv stack only: `(B, C, H, W) -> (B, C6, h6, w6)`.
    pub fn conv_features(&self, xs: &Tensor) -> candle_core::Result<Tensor> {
        let mut x = xs.clone();
        for conv in &self.convs {
            x = conv.forward(&x)?;
        }
        Ok(x)
    }

    /// The outputs of the convolutions at `taps` (indices into [`LAYER_NAMES`], ascending),
    /// running the stack only as far as the last of them.
    pub fn conv_taps(&self, xs: &Tensor, taps: &[usize]) -> candle_core::Result<Vec<Tensor>> {
        let last = taps.iter().copied().max().unwrap_or(0);
        let mut out = Vec::with_capacity(taps.len());
        let mut x = xs.clone();
        for (i, conv) in self.convs.iter().enumerate().take(last + 1) {
            x = conv.forward(&x)?;
            if taps.contains(&i) {
                out.push(x.clone());
            }
        }
        Ok(out)
    }

    /// Total stride of the convolutions up to layer `i` (0-based).
    pub fn stride_at(i: usize) -> usize {
        STRIDES.iter().take(i + 1).product()
    }

    /// `(B, C, H, W) -> (B, feature_dim)`.
    pub fn forward(&self, xs: &Tensor) -> candle_core::Result<Tensor> {
        self.project(&self.flat_features(xs)?)
    }

    /// The last convolution's output, flattened: `(B, C, H, W) -> (B, flat_dim)`.
    pub fn flat_features(&self, xs: &Tensor) -> candle_core::Result<Tensor> {
        self.conv_features(xs)?.flatten_from(1)
    }

    /// The projection `fc`: `(B, flat_dim) -> (B, feature_dim)`.
    pub fn project(&self, flat: &Tensor) -> candle_core::Result<Tensor> {
        self.fc.forward(flat)
    }

    /// The config.
    pub fn config(&self) -> &FlowNetConfig {
        &self.cfg
    }
}
