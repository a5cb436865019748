//! Task heads and losses: relative pose `[t, Euler r]` (the authors' `PoseRegressor`:
//! `tr_pred.0`, `ro_pred.0`) and absolute pose `[p, q]` for relocalization (`p_pred.0`,
//! `q_pred.0`).

use candle_core::{D, Module, Tensor};
use candle_nn::{Linear, VarBuilder};

use super::QuaternionLoss;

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

/// Mean squared error of the translation summed over each window, `(b, t, 6)` poses: a
/// per-pair bias adds up over a window where per-pair noise partly cancels, so this weighs a
/// systematic speed error more than the per-pair loss does (an option of ours).
pub fn window_translation_loss(pred: &Tensor, target: &Tensor) -> candle_core::Result<Tensor> {
    let p = pred.narrow(D::Minus1, 0, 3)?.sum(1)?;
    let t = target.narrow(D::Minus1, 0, 3)?.sum(1)?;
    candle_nn::loss::mse(&p, &t)
}

/// Relocalization loss `L1(p) + w * L1(q_gt - q / |q|)` over `(.., 7)` (mean absolute error);
/// [`QuaternionLoss::SignInvariant`] takes, per pose, the smaller of the errors to `q` and `-q`.
pub fn relocalization_loss(
    pred: &Tensor,
    target: &Tensor,
    quaternion_weight: f64,
    quaternion_loss: QuaternionLoss,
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
    let q_target = target.narrow(D::Minus1, 3, 4)?;
    let ql = match quaternion_loss {
        QuaternionLoss::Paper => (q_target - qn)?.abs()?.mean_all()?,
        QuaternionLoss::SignInvariant => {
            let same = (&q_target - &qn)?.abs()?.mean_keepdim(D::Minus1)?;
            let flipped = (&q_target + &qn)?.abs()?.mean_keepdim(D::Minus1)?;
            same.minimum(&flipped)?.mean_all()?
        }
    };
    p + (ql * quaternion_weight)?
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;

    #[test]
    fn window_translation_loss_adds_up_a_bias_over_the_window() {
        let d = Device::Cpu;
        // Two windows of 5 pairs; the prediction is 0.1 m too far forward on every pair of the
        // first window and exact on the second: summed error (0.5, 0, 0) and (0, 0, 0).
        let target = Tensor::rand(-1f32, 1.0, (2, 5, 6), &d).unwrap();
        let mut bias = vec![0f32; 2 * 5 * 6];
        for k in 0..5 {
            bias[k * 6] = 0.1;
        }
        let pred = (&target + Tensor::from_vec(bias, (2, 5, 6), &d).unwrap()).unwrap();
        let window = window_translation_loss(&pred, &target)
            .unwrap()
            .to_scalar::<f32>()
            .unwrap();
        assert!((window - 0.25 / 6.0).abs() < 1e-6, "{window}");
        // The per-pair loss sees 0.01 on one coordinate of half the pairs.
        let pair = odometry_loss(&pred, &target, 100.0)
            .unwrap()
            .to_scalar::<f32>()
            .unwrap();
        assert!((pair - 0.01 / 6.0).abs() < 1e-6, "{pair}");
    }

    #[test]
    fn sign_invariant_quaternion_loss_treats_q_and_minus_q_alike() {
        let d = Device::Cpu;
        // Two poses at the origin; the target quaternions are half a turn about z (qw = 0) and
        // a quarter turn. The prediction is each target's negation, scaled by 2 (unnormalised):
        // the same rotations.
        let h = std::f32::consts::FRAC_1_SQRT_2;
        let target = Tensor::from_vec(
            vec![
                0f32, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, //
                0.0, 0.0, 0.0, h, 0.0, 0.0, h,
            ],
            (2, 7),
            &d,
        )
        .unwrap();
        let pred = Tensor::from_vec(
            vec![
                0f32,
                0.0,
                0.0,
                0.0,
                0.0,
                0.0,
                -2.0, //
                0.0,
                0.0,
                0.0,
                -2.0 * h,
                0.0,
                0.0,
                -2.0 * h,
            ],
            (2, 7),
            &d,
        )
        .unwrap();
        let loss = |mode| {
            relocalization_loss(&pred, &target, 10.0, mode)
                .unwrap()
                .to_scalar::<f32>()
                .unwrap()
        };
        assert!(loss(QuaternionLoss::SignInvariant).abs() < 1e-6);
        // The paper's loss sees |1 - (-1)| = 2 on one of four components of the first pose and
        // 1.414 on two of the second: mean (2 + 2.828) / 8 = 0.604, times 10.
        let paper = loss(QuaternionLoss::Paper);
        assert!((paper - 6.0355).abs() < 1e-3, "{paper}");
    }
}
