//! Aligning an estimate to the reference: none, origin, SE(3) / Sim(3) Umeyama, position + yaw.

use crate::geometry::Pose;
use nalgebra::{Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};
use serde::Serialize;

/// Alignment of the estimate before absolute errors are computed.
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Default,
    serde::Serialize,
    serde::Deserialize,
    clap::ValueEnum,
)]
#[serde(rename_all = "kebab-case")]
pub enum Alignment {
    /// No alignment.
    #[default]
    None,
    /// The first estimated pose is moved onto the first reference pose.
    Origin,
    /// Rigid Umeyama (rotation + translation) on positions.
    Se3,
    /// Umeyama with scale.
    Sim3,
    /// Position and yaw only (4-DoF, the gauge freedom of visual-inertial odometry).
    Posyaw,
}

/// The transform applied: `aligned = scale * rotation * p + translation` (and rotation on the
/// orientation).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct AlignmentResult {
    /// Rotation (`reference_from_estimate`).
    pub rotation: [[f64; 3]; 3],
    /// Translation, metres.
    pub translation: [f64; 3],
    /// Scale (1 unless Sim(3)).
    pub scale: f64,
}

fn centroid(p: &[Vector3<f64>]) -> Vector3<f64> {
    p.iter().sum::<Vector3<f64>>() / p.len().max(1) as f64
}

/// Umeyama's closed form (1991): rotation, translation and optionally scale taking `src` onto
/// `dst`.
fn umeyama(
    src: &[Vector3<f64>],
    dst: &[Vector3<f64>],
    with_scale: bool,
) -> (Rotation3<f64>, Vector3<f64>, f64) {
    let n = src.len().max(1) as f64;
    let (mu_s, mu_d) = (centroid(src), centroid(dst));
    let mut cov = Matrix3::zeros();
    let mut var_s = 0.0;
    for (s, d) in src.iter().zip(dst) {
        let (a, b) = (s - mu_s, d - mu_d);
        cov += b * a.transpose();
        var_s += a.norm_squared();
    }
    cov /= n;
    var_s /= n;
    let svd = cov.svd(true, true);
    let (u, v_t) = match (svd.u, svd.v_t) {
        (Some(u), Some(v)) => (u, v),
        _ => return (Rotation3::identity(), mu_d - mu_s, 1.0),
    };
    let mut s = Matrix3::identity();
    if u.determinant() * v_t.determinant() < 0.0 {
        s[(2, 2)] = -1.0;
    }
    let r = u * s * v_t;
    let scale = if with_scale && var_s > 0.0 {
        (Matrix3::from_diagonal(&svd.singular_values) * s).trace() / var_s
    } else {
        1.0
    };
    let t = mu_d - scale * r * mu_s;
    (Rotation3::from_matrix_unchecked(r), t, scale)
}

/// Aligns `estimate` to `reference` (matched pose lists of equal length) using the first
/// `first_n` pairs (all when `None`); returns the aligned estimate and the transform.
pub fn align(
    reference: &[Pose],
    estimate: &[Pose],
    method: Alignment,
    first_n: Option<usize>,
) -> (Vec<Pose>, AlignmentResult) {
    let n = first_n
        .unwrap_or(reference.len())
        .min(reference.len())
        .max(1.min(reference.len()));
    let src: Vec<Vector3<f64>> = estimate[..n].iter().map(|p| p.translation.vector).collect();
    let dst: Vec<Vector3<f64>> = reference[..n]
        .iter()
        .map(|p| p.translation.vector)
        .collect();
    let (r, t, s) = match method {
        Alignment::None => (Rotation3::identity(), Vector3::zeros(), 1.0),
        Alignment::Origin => match (reference.first(), estimate.first()) {
            (Some(a), Some(b)) => {
                let d = a * b.inverse();
                (d.rotation.to_rotation_matrix(), d.translation.vector, 1.0)
            }
            _ => (Rotation3::identity(), Vector3::zeros(), 1.0),
        },
        Alignment::Se3 => umeyama(&src, &dst, false),
        Alignment::Sim3 => umeyama(&src, &dst, true),
        Alignment::Posyaw => {
            let (mu_s, mu_d) = (centroid(&src), centroid(&dst));
            let (mut sxx, mut sxy) = (0.0, 0.0);
            for (a, b) in src.iter().zip(&dst) {
                let (a, b) = (a - mu_s, b - mu_d);
                sxx += a.x * b.x + a.y * b.y;
                sxy += a.x * b.y - a.y * b.x;
            }
            let r = Rotation3::from_axis_angle(&Vector3::z_axis(), sxy.atan2(sxx));
            (r, mu_d - r * mu_s, 1.0)
        }
    };
    let q = UnitQuaternion::from_rotation_matrix(&r);
    let aligned = estimate
        .iter()
        .map(|p| {
            Pose::from_parts(
                Translation3::from(s * (r * p.translation.vector) + t),
                q * p.rotation,
            )
        })
        .collect();
    let m = r.matrix();
    let rotation = [
        [m[(0, 0)], m[(0, 1)], m[(0, 2)]],
        [m[(1, 0)], m[(1, 1)], m[(1, 2)]],
        [m[(2, 0)], m[(2, 1)], m[(2, 2)]],
    ];
    (
        aligned,
        AlignmentResult {
            rotation,
            translation: [t.x, t.y, t.z],
            scale: s,
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn poses(points: &[[f64; 3]]) -> Vec<Pose> {
        points
            .iter()
            .map(|p| Pose::translation(p[0], p[1], p[2]))
            .collect()
    }

    #[test]
    fn umeyama_recovers_a_known_similarity() {
        let pts = [
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.0, 2.0, 0.0],
            [0.0, 0.0, 3.0],
            [1.0, 1.0, 1.0],
        ];
        let r = Rotation3::from_euler_angles(0.1, -0.2, 0.7);
        let t = Vector3::new(1.0, -2.0, 0.5);
        let reference: Vec<Pose> = pts
            .iter()
            .map(|p| {
                Pose::translation(0.0, 0.0, 0.0)
                    * Pose::from_parts(
                        Translation3::from(2.0 * (r * Vector3::from(*p)) + t),
                        Default::default(),
                    )
            })
            .collect();
        let est = poses(&pts);
        let (aligned, res) = align(&reference, &est, Alignment::Sim3, None);
        assert!((res.scale - 2.0).abs() < 1e-9);
        for (a, b) in aligned.iter().zip(&reference) {
            assert!((a.translation.vector - b.translation.vector).norm() < 1e-9);
        }
        let (aligned, _) = align(&reference, &est, Alignment::Se3, None);
        let err: f64 = aligned
            .iter()
            .zip(&reference)
            .map(|(a, b)| (a.translation.vector - b.translation.vector).norm())
            .sum();
        assert!(err > 1.0, "without scale the fit is imperfect");
    }

    #[test]
    fn posyaw_only_rotates_about_z() {
        let pts = [
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.2],
            [2.0, 1.0, 0.1],
            [3.0, 3.0, 0.0],
        ];
        let r = Rotation3::from_axis_angle(&Vector3::z_axis(), 0.8);
        let reference: Vec<Pose> = pts
            .iter()
            .map(|p| {
                Pose::translation(0.0, 0.0, 0.0)
                    * Pose::from_parts(
                        Translation3::from(r * Vector3::from(*p) + Vector3::new(5.0, 1.0, 2.0)),
                        Default::default(),
                    )
            })
            .collect();
        let (aligned, res) = align(&reference, &poses(&pts), Alignment::Posyaw, None);
        for (a, b) in aligned.iter().zip(&reference) {
            assert!((a.translation.vector - b.translation.vector).norm() < 1e-9);
        }
        assert!((res.rotation[2][2] - 1.0).abs() < 1e-12);
    }
}
