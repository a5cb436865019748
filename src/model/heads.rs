//! Task heads and losses: relative pose `[t, Euler r]` (the authors' `PoseRegressor`:
//! `tr_pred.0`, `ro_pred.0`) and absolute pose `[p, q]` for relocalization (`p_pred.0`,
//! `q_pred.0`).

use candle_core::{D, Module, Tensor};
use candle_nn::{Linear, VarBuilder};

/// `(.., hidden) -> (.., 6)`: `[tx, ty, tz, rx, ry, rz]`.
#[derive(Debug, Clone)]
pub struct RelativePoseHead {
    tr: Linear,
    ro: Linear,
}

impl RelativePoseHead {
    /// Builds at `vb`.
    pub fn new(hidden: usize, vb: VarBuilder) -> candle_core::Result<Self> {
        Ok(Self {
            tr: candle_nn::linear(hidden, 3, vb.pp("tr_pred").pp("0"))?,
            ro: candle_nn::linear(hidden, 3, vb.pp("ro_pred").pp("0"))?,
        })
    }

    /// Forward.
    pub fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        Tensor::cat(&[self.tr.forward(x)?, self.ro.forward(x)?], D::Minus1)
    }
}

/// `(.., hidden) -> (.., 7)`: `[px, py, pz, qw, qx, qy, qz]` (unnormalised quaternion).
#[derive(Debug, Clone)]
pub struct AbsolutePoseHead {
    p: Linear,
    q: Linear,
}

impl AbsolutePoseHead {
    /// Builds at `vb`.
    pub fn new(hidden: usize, vb: VarBuilder) -> candle_core::Result<Self> {
        Ok(Self {
            p: candle_nn::linear(hidden, 3, vb.pp("p_pred").pp("0"))?,
            q: candle_nn::linear(hidden, 4, vb.pp("q_pred").pp("0"))?,
        })
    }

    /// Forward.
    pub fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        Tensor::cat(&[self.p.forward(x)?, self.q.forward(x)?], D::Minus1)
    }
}

/// Odometry loss `MSE(t) + w * MSE(r)` over `(.., 6)` predictions and targets.
pub fn odometry_loss(
    pred: &Tensor,
    target: &Tensor,
    rotation_weight: f64,
) -> candle_core::Result<Tensor> {
    let n = pred.dim(D::Minus1)?;
    debug_assert_eq!(n, 6);
    let t = candle_nn::loss::mse(
        &pred.narrow(D::Minus1, 0, 3)?,
        &target.narrow(D::Minus1, 0, 3)?,
    )?;
    let r = candle_nn::loss::mse(
        &pred.narrow(D::Minus1, 3, 3)?,
        &target.narrow(D::Minus1, 3, 3)?,
    )?;
    t + (r * rotation_weight)?
}

/// Relocalization loss `L1(p) + w * L1(q_gt - q / |q|)` over `(.., 7)` (mean absolute error).
pub fn relocalization_loss(
    pred: &Tensor,
    target: &Tensor,
    quaternion_weight: f64,
) -> candle_core::Result<Tensor> {
    let p = (pred.narrow(D::Minus1, 0, 3)? - target.narrow(D::Minus1, 0, 3)?)?
        .abs()?
        .mean_all()?;
    let q = pred.narrow(D::Minus1, 3, 4)?;
    let norm = q
        .sqr()?
        .sum_keepdim(D::Minus1)?
        .sqrt()?
        .clamp(1e-12, f64::MAX)?;
    let qn = q.broadcast_div(&norm)?;
    let ql = (target.narrow(D::Minus1, 3, 4)? - qn)?.abs()?.mean_all()?;
    p + (ql * quaternion_weight)?
}
