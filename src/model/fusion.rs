//! The three fusion functions (PAPER.md section 2) and the one mask convention of this crate.
//!
//! **Mask convention.** The fused input is `[a1; a2]` (`n = d1 + d2` features, the task's first
//! modality first, see `Task::modalities`). Every mask is `(B, n)`: entries `0..d1` belong to
//! modality 1, `d1..n` to modality 2; a mask multiplies the features element-wise. For hard
//! fusion the network emits `2n` logits laid out as `(B, n, 2)` (feature `i` owns logits
//! `2i, 2i + 1`, the authors' `view(-1, n, 2)`), and class [`KEEP_CLASS`] = 1 means "keep".

use candle_core::{D, DType, Module, Tensor};
use candle_nn::{Linear, VarBuilder};
use rand::Rng;
use serde::{Deserialize, Serialize};

/// Index of the "keep" class in the hard mask's two logits per feature.
pub const KEEP_CLASS: usize = 1;
/// Clamp of the uniform draw in Gumbel sampling (the authors' eps).
const GUMBEL_EPS: f64 = 1e-20;

/// Fusion function.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Fusion {
    /// `g = [a1; a2]`.
    Direct,
    /// `g = [a1; a2] * sigmoid(Linear([a1; a2]))` (the authors' `Soft_Mask`).
    Soft,
    /// `g = [a1; a2] * s`, `s` a straight-through Gumbel-softmax keep/drop sample per feature
    /// from `ReLU(Linear(ReLU(Linear([a1; a2]))))` logits (the authors' `Hard_Mask`).
    Hard,
}

impl Fusion {
    /// Name in configs, metrics and recordings.
    pub fn name(self) -> &'static str {
        match self {
            Self::Direct => "direct",
            Self::Soft => "soft",
            Self::Hard => "hard",
        }
    }
}

/// Fused features and the mask that produced them.
#[derive(Debug, Clone)]
pub struct FusionOutput {
    /// `(B, n)` fused features.
    pub fused: Tensor,
    /// `(B, n)` mask (`None` for direct fusion): weights in (0, 1) for soft, 0/1 for hard.
    pub mask: Option<Tensor>,
}

/// How the hard mask draws its sample.
pub enum GumbelMode<'a> {
    /// Gumbel noise `-log(-log(u))` with `u` from this generator (training, or the authors'
    /// stochastic inference).
    Sample(&'a mut rand_chacha::ChaCha8Rng),
    /// Given noise `(B, n, 2)` (parity tests).
    Noise(&'a Tensor),
    /// Gumbel-max sample from this generator without the relaxation: the same forward values
    /// as `Sample`, no gradient path (stochastic inference, the authors' behaviour).
    SampleHard(&'a mut rand_chacha::ChaCha8Rng),
    /// No noise: argmax of the logits (deterministic inference).
    Argmax,
}

/// Soft fusion: one `Linear(n, n)` + sigmoid (`fc.0`).
#[derive(Debug, Clone)]
pub struct SoftMask {
    fc: Linear,
}

impl SoftMask {
    /// Builds at `vb` (tensors `fc.0.weight`, `fc.0.bias`).
    pub fn new(n: usize, vb: VarBuilder) -> candle_core::Result<Self> {
        Ok(Self {
            fc: candle_nn::linear(n, n, vb.pp("fc").pp("0"))?,
        })
    }

    /// `(B, n) -> (B, n)` weights.
    pub fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        candle_nn::ops::sigmoid(&self.fc.forward(x)?)
    }
}

/// Hard fusion: `Linear(n, n) -> ReLU -> Linear(n, 2n) -> ReLU` logits (`fc.0`, `fc.2`).
#[derive(Debug, Clone)]
pub struct HardMask {
    fc0: Linear,
    fc2: Linear,
    n: usize,
    logits: super::HardLogits,
}

/// Standard Gumbel noise `(B, n, 2)` from a seeded generator.
pub fn gumbel_noise(
    b: usize,
    n: usize,
    rng: &mut rand_chacha::ChaCha8Rng,
    device: &candle_core::Device,
) -> candle_core::Result<Tensor> {
    let v: Vec<f32> = (0..b * n * 2)
        .map(|_| {
            let u: f64 = rng.random();
            (-(-(u + GUMBEL_EPS).ln() + GUMBEL_EPS).ln()) as f32
        })
        .collect();
    Tensor::from_vec(v, (b, n, 2), device)
}

impl HardMask {
    /// Builds at `vb` with the authors' ReLU class scores.
    pub fn new(n: usize, vb: VarBuilder) -> candle_core::Result<Self> {
        Self::with_logits(n, super::HardLogits::Relu, vb)
    }

    /// Builds at `vb` with the given class scores (same tensors either way).
    pub fn with_logits(
        n: usize,
        logits: super::HardLogits,
        vb: VarBuilder,
    ) -> candle_core::Result<Self> {
        Ok(Self {
            fc0: candle_nn::linear(n, n, vb.pp("fc").pp("0"))?,
            fc2: candle_nn::linear(n, 2 * n, vb.pp("fc").pp("2"))?,
            n,
            logits,
        })
    }

    /// The `(B, n, 2)` logits.
    pub fn logits(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let h = self.fc0.forward(x)?.relu()?;
        let mut l = self.fc2.forward(&h)?;
        if self.logits == super::HardLogits::Relu {
            l = l.relu()?;
        }
        l.reshape((x.dim(0)?, self.n, 2))
    }

    /// The `(B, n)` keep mask. Forward values are exactly 0/1; with noise, gradients flow
    /// through the relaxation `softmax((logits + g) / temperature)` (straight-through).
    pub fn forward(
        &self,
        x: &Tensor,
        temperature: f64,
        mode: GumbelMode,
    ) -> candle_core::Result<Tensor> {
        let logits = self.logits(x)?;
        let y = match mode {
            GumbelMode::Argmax => return keep_of_argmax(&logits),
            GumbelMode::SampleHard(rng) => {
                // argmax softmax((l + g) / tau) = argmax (l + g): the temperature cannot change it.
                let g = gumbel_noise(x.dim(0)?, self.n, rng, x.device())?.to_dtype(x.dtype())?;
                return keep_of_argmax(&(&logits + g)?);
            }
            GumbelMode::Noise(g) => (&logits + g)?,
            GumbelMode::Sample(rng) => {
                let g = gumbel_noise(x.dim(0)?, self.n, rng, x.device())?.to_dtype(x.dtype())?;
                (&logits + g)?
            }
        };
        // candle_nn::ops::softmax has a backward (softmax_last_dim does not).
        let soft = candle_nn::ops::softmax(&(y / temperature)?, D::Minus1)?;
        let hard = one_hot_argmax(&soft)?;
        let st = ((hard - &soft)?.detach() + &soft)?;
        st.narrow(2, KEEP_CLASS, 1)?.squeeze(2)
    }
}

/// One-hot of the argmax over the last (2-class) axis; ties go to class 0, as `max(dim=-1)`.
fn one_hot_argmax(p: &Tensor) -> candle_core::Result<Tensor> {
    let keep = keep_of_argmax(p)?.unsqueeze(2)?;
    let drop = (1.0 - &keep)?;
    Tensor::cat(&[drop, keep], 2)
}

/// 1 where the keep class strictly wins.
fn keep_of_argmax(p: &Tensor) -> candle_core::Result<Tensor> {
    let keep = p.narrow(2, KEEP_CLASS, 1)?.squeeze(2)?;
    let drop = p.narrow(2, 1 - KEEP_CLASS, 1)?.squeeze(2)?;
    keep.gt(&drop)?.to_dtype(p.dtype())
}

/// A fusion function with its weights.
#[derive(Debug, Clone)]
pub enum FusionLayer {
    /// Concatenation.
    Direct,
    /// Sigmoid mask.
    Soft(SoftMask),
    /// Gumbel-softmax mask.
    Hard(HardMask),
}

impl FusionLayer {
    /// Builds the layer for `n` fused features; soft at `vb.pp("soft_mask")`, hard at
    /// `vb.pp("hard_mask")`.
    pub fn new(
        fusion: Fusion,
        n: usize,
        hard_logits: super::HardLogits,
        vb: VarBuilder,
    ) -> candle_core::Result<Self> {
        Ok(match fusion {
            Fusion::Direct => Self::Direct,
            Fusion::Soft => Self::Soft(SoftMask::new(n, vb.pp("soft_mask"))?),
            Fusion::Hard => Self::Hard(HardMask::with_logits(n, hard_logits, vb.pp("hard_mask"))?),
        })
    }

    /// Fuses `(B, n)` concatenated features.
    pub fn forward(
        &self,
        concat: &Tensor,
        temperature: f64,
        mode: GumbelMode,
    ) -> candle_core::Result<FusionOutput> {
        match self {
            Self::Direct => Ok(FusionOutput {
                fused: concat.clone(),
                mask: None,
            }),
            Self::Soft(s) => {
                let m = s.forward(concat)?;
                Ok(FusionOutput {
                    fused: (concat * &m)?,
                    mask: Some(m),
                })
            }
            Self::Hard(h) => {
                let m = h.forward(concat, temperature, mode)?;
                Ok(FusionOutput {
                    fused: (concat * &m)?,
                    mask: Some(m),
                })
            }
        }
    }
}

/// Selection rate of each modality from a `(B, n)` mask: mean over the modality's slice (the
/// fraction kept for hard masks, the mean weight for soft ones), `(B, 2)` as f32 values.
pub fn selection_rates(mask: &Tensor, d1: usize) -> candle_core::Result<Vec<[f32; 2]>> {
    let n = mask.dim(1)?;
    let a = mask
        .narrow(1, 0, d1)?
        .mean(1)?
        .to_dtype(DType::F32)?
        .to_vec1::<f32>()?;
    let b = mask
        .narrow(1, d1, n - d1)?
        .mean(1)?
        .to_dtype(DType::F32)?
        .to_vec1::<f32>()?;
    Ok(a.into_iter().zip(b).map(|(x, y)| [x, y]).collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{DType, Device};
    use candle_nn::VarMap;

    #[test]
    fn relu_scores_are_clipped_and_linear_scores_are_not() {
        let varmap = VarMap::new();
        let vb = VarBuilder::from_varmap(&varmap, DType::F32, &Device::Cpu);
        let relu = HardMask::with_logits(8, super::super::HardLogits::Relu, vb.clone()).unwrap();
        let linear = HardMask::with_logits(8, super::super::HardLogits::Linear, vb).unwrap();
        let x = Tensor::randn(0f32, 1.0, (16, 8), &Device::Cpu).unwrap();
        let (r, l) = (
            relu.logits(&x)
                .unwrap()
                .flatten_all()
                .unwrap()
                .to_vec1::<f32>()
                .unwrap(),
            linear
                .logits(&x)
                .unwrap()
                .flatten_all()
                .unwrap()
                .to_vec1::<f32>()
                .unwrap(),
        );
        // Same weights: the ReLU scores are the linear ones clipped at 0.
        assert!(r.iter().zip(&l).all(|(a, b)| *a == b.max(0.0)));
        assert!(
            l.iter().any(|v| *v < 0.0),
            "some linear scores are negative"
        );
    }
}
