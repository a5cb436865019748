//! ResNet18 encoder for RGB and 1-channel depth (relocalization), with torchvision's tensor
//! names (`conv1`, `bn1`, `layer1.0.conv1`, `layer2.0.downsample.0`, ...); global average
//! pooling and `fc` to the feature dimension. BatchNorm runs with its running statistics.

use super::conv::{Conv2dLayer, ConvImpl, ConvSpec};
use candle_core::{Module, ModuleT, Tensor};
use candle_nn::{BatchNorm, Linear, VarBuilder};
use serde::{Deserialize, Serialize};

/// ResNet configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ResNetConfig {
    /// Input channels (3 RGB, 1 depth).
    pub in_channels: usize,
    /// Input height.
    pub height: usize,
    /// Input width.
    pub width: usize,
    /// Stem width (64 in ResNet18).
    pub stem_width: usize,
    /// Widths of the four stages (64, 128, 256, 512).
    pub stage_widths: [usize; 4],
    /// Basic blocks per stage (2, 2, 2, 2).
    pub blocks: [usize; 4],
    /// Output feature dimension of `fc`.
    pub feature_dim: usize,
}

impl ResNetConfig {
    /// torchvision ResNet18 geometry.
    pub fn resnet18(in_channels: usize, height: usize, width: usize, feature_dim: usize) -> Self {
        Self {
            in_channels,
            height,
            width,
            stem_width: 64,
            stage_widths: [64, 128, 256, 512],
            blocks: [2, 2, 2, 2],
            feature_dim,
        }
    }

    /// ResNet18 at a quarter width.
    pub fn compact(in_channels: usize, height: usize, width: usize, feature_dim: usize) -> Self {
        Self {
            in_channels,
            height,
            width,
            stem_width: 16,
            stage_widths: [16, 32, 64, 128],
            blocks: [2, 2, 2, 2],
            feature_dim,
        }
    }
}

fn conv(
    c_in: usize,
    c_out: usize,
    k: usize,
    stride: usize,
    padding: usize,
    vb: VarBuilder,
) -> candle_core::Result<Conv2dLayer> {
    Conv2dLayer::new(
        ConvSpec {
            c_in,
            c_out,
            k,
            stride,
            padding,
            bias: false,
        },
        ConvImpl::default(),
        vb,
    )
}

fn bn(c: usize, vb: VarBuilder) -> candle_core::Result<BatchNorm> {
    candle_nn::batch_norm(
        c,
        candle_nn::BatchNormConfig {
            eps: 1e-5,
            ..Default::default()
        },
        vb,
    )
}

/// A ResNet basic block: two 3x3 convolutions with BatchNorm and a shortcut.
#[derive(Debug, Clone)]
pub struct BasicBlock {
    conv1: Conv2dLayer,
    bn1: BatchNorm,
    conv2: Conv2dLayer,
    bn2: BatchNorm,
    downsample: Option<(Conv2dLayer, BatchNorm)>,
}

impl BasicBlock {
    /// `c_in -> c_out` with `stride`; a 1x1 projection shortcut when the shape changes.
    pub fn new(
        c_in: usize,
        c_out: usize,
        stride: usize,
        vb: VarBuilder,
    ) -> candle_core::Result<Self> {
        let downsample = if stride != 1 || c_in != c_out {
            Some((
                conv(c_in, c_out, 1, stride, 0, vb.pp("downsample").pp("0"))?,
                bn(c_out, vb.pp("downsample").pp("1"))?,
            ))
        } else {
            None
        };
        Ok(Self {
            conv1: conv(c_in, c_out, 3, stride, 1, vb.pp("conv1"))?,
            bn1: bn(c_out, vb.pp("bn1"))?,
            conv2: conv(c_out, c_out, 3, 1, 1, vb.pp("conv2"))?,
            bn2: bn(c_out, vb.pp("bn2"))?,
            downsample,
        })
    }

    /// `(B, c_in, H, W) -> (B, c_out, H / stride, W / stride)`; `train` uses batch statistics.
    pub fn forward_t(&self, x: &Tensor, train: bool) -> candle_core::Result<Tensor> {
        let y = self.bn1.forward_t(&self.conv1.forward(x)?, train)?.relu()?;
        let y = self.bn2.forward_t(&self.conv2.forward(&y)?, train)?;
        let shortcut = match &self.downsample {
            Some((c, b)) => b.forward_t(&c.forward(x)?, train)?,
            None => x.clone(),
        };
        (y + shortcut)?.relu()
    }
}

/// ResNet18 (or its compact variant) with average pooling and `fc`: `(B, C, H, W) -> (B, d)`.
#[derive(Debug, Clone)]
pub struct ResNetEncoder {
    conv1: Conv2dLayer,
    bn1: BatchNorm,
    stages: Vec<Vec<BasicBlock>>,
    fc: Linear,
}

impl ResNetEncoder {
    /// Builds under `vb` with torchvision names.
    pub fn new(cfg: &ResNetConfig, vb: VarBuilder) -> candle_core::Result<Self> {
        let conv1 = conv(cfg.in_channels, cfg.stem_width, 7, 2, 3, vb.pp("conv1"))?;
        let bn1 = bn(cfg.stem_width, vb.pp("bn1"))?;
        let mut stages = Vec::new();
        let mut c_in = cfg.stem_width;
        for (s, (&w, &n)) in cfg.stage_widths.iter().zip(&cfg.blocks).enumerate() {
            let mut blocks = Vec::new();
            for b in 0..n {
                let stride = if s > 0 && b == 0 { 2 } else { 1 };
                blocks.push(BasicBlock::new(
                    c_in,
                    w,
                    stride,
                    vb.pp(format!("layer{}", s + 1)).pp(b.to_string()),
                )?);
                c_in = w;
            }
            stages.push(blocks);
        }
        let fc = candle_nn::linear(c_in, cfg.feature_dim, vb.pp("fc"))?;
        Ok(Self {
            conv1,
            bn1,
            stages,
            fc,
        })
    }

    /// `(B, C, H, W) -> (B, d)`.
    pub fn forward_t(&self, x: &Tensor, train: bool) -> candle_core::Result<Tensor> {
        self.project(&self.pooled_t(x, train)?)
    }

    /// The average-pooled features before `fc`: `(B, C, H, W) -> (B, c_last)`.
    pub fn pooled_t(&self, x: &Tensor, train: bool) -> candle_core::Result<Tensor> {
        let y = self
            .stage_taps_t(x, &[self.stages.len() - 1], train)?
            .pop()
            .expect("one tap");
        y.mean(candle_core::D::Minus1)?.mean(candle_core::D::Minus1)
    }

    /// The outputs of stages `taps` (0-based: `layer1` is 0, ascending), `(B, c_i, h_i, w_i)`.
    pub fn stage_taps_t(
        &self,
        x: &Tensor,
        taps: &[usize],
        train: bool,
    ) -> candle_core::Result<Vec<Tensor>> {
        let mut y = self.bn1.forward_t(&self.conv1.forward(x)?, train)?.relu()?;
        y = super::pool::MaxPool2d {
            kernel: 3,
            stride: 2,
            padding: 1,
        }
        .forward(&y)?;
        let mut out = Vec::with_capacity(taps.len());
        let last = taps.iter().copied().max().unwrap_or(0);
        for (i, stage) in self.stages.iter().enumerate().take(last + 1) {
            for block in stage {
                y = block.forward_t(&y, train)?;
            }
            if taps.contains(&i) {
                out.push(y.clone());
            }
        }
        Ok(out)
    }

    /// Total stride of stage `i` (0-based): the stem's 4, doubled by every stage after the
    /// first.
    pub fn stride_at(i: usize) -> usize {
        4 << i
    }

    /// `fc`: pooled features to the encoder's output, `(B, c_last) -> (B, d)`.
    pub fn project(&self, pooled: &Tensor) -> candle_core::Result<Tensor> {
        self.fc.forward(pooled)
    }
}
