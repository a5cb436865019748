//! Rigid-body geometry: SE(3) poses as nalgebra isometries, SO(3) exp/log, Euler ZYX, slerp.
//!
//! Conventions (written once, here):
//! - A pose `a_from_b` maps points in frame `b` to frame `a`: `p_a = a_from_b * p_b`.
//! - The relative pose of a frame pair is `prev_from_curr = inv(world_from_prev) * world_from_curr`,
//!   and integration is `world_from_curr = world_from_prev * prev_from_curr` (PAPER.md section 3).
//! - Euler angles are `[rx, ry, rz]` with `R = Rz(rz) * Ry(ry) * Rx(rx)` (ZYX, the authors' code).
//! - Quaternions on disk are `[qx, qy, qz, qw]` (TUM order) unless a reader says otherwise.

mod euler;
mod interpolate;

pub use euler::{euler_zyx_from_rotation, rotation_from_euler_zyx};
pub use interpolate::{PoseInterpolator, interpolate_pose};

use nalgebra::{Isometry3, Matrix3, Matrix4, Quaternion, Translation3, UnitQuaternion, Vector3};

/// A rigid transform `a_from_b` in f64. Name values after the frames they map between.
pub type Pose = Isometry3<f64>;

/// Relative pose `prev_from_curr = inv(world_from_prev) * world_from_curr`.
pub fn relative_pose(world_from_prev: &Pose, world_from_curr: &Pose) -> Pose {
    world_from_prev.inverse() * world_from_curr
}

/// Chains relative poses from `world_from_start`: `T_k+1 = T_k * prev_from_curr_k`.
/// Returns `relatives.len() + 1` poses, the first being `world_from_start`.
pub fn integrate_relative_poses(world_from_start: &Pose, prev_from_curr: &[Pose]) -> Vec<Pose> {
    let mut out = Vec::with_capacity(prev_from_curr.len() + 1);
    let mut world_from_curr = *world_from_start;
    out.push(world_from_curr);
    for rel in prev_from_curr {
        world_from_curr *= rel;
        out.push(world_from_curr);
    }
    out
}

/// SO(3) exponential: rotation vector (axis * angle, radians) to a unit quaternion.
pub fn so3_exp(rotation_vector_rad: &Vector3<f64>) -> UnitQuaternion<f64> {
    UnitQuaternion::from_scaled_axis(*rotation_vector_rad)
}

/// SO(3) logarithm: unit quaternion to its rotation vector with angle in `[0, pi]`.
pub fn so3_log(rotation: &UnitQuaternion<f64>) -> Vector3<f64> {
    // Take the shortest representative so the angle never exceeds pi.
    let q = if rotation.w < 0.0 {
        UnitQuaternion::new_unchecked(-rotation.into_inner())
    } else {
        *rotation
    };
    let v = q.imag();
    let sin_half = v.norm();
    if sin_half < 1e-12 {
        // First-order expansion: log(q) ~ 2 v for tiny angles.
        return v * 2.0;
    }
    let angle = 2.0 * sin_half.atan2(q.w);
    v * (angle / sin_half)
}

/// Rotation angle of a rotation in radians, in `[0, pi]`.
pub fn rotation_angle_rad(rotation: &UnitQuaternion<f64>) -> f64 {
    so3_log(rotation).norm()
}

/// The error of `estimate` against `reference`: translation (m) and rotation angle (deg) of
/// `inv(reference) * estimate`.
pub fn pose_error(reference: &Pose, estimate: &Pose) -> (f64, f64) {
    let e = reference.inverse() * estimate;
    (
        e.translation.vector.norm(),
        rotation_angle_rad(&e.rotation).to_degrees(),
    )
}

/// Builds a pose from a translation and a quaternion given as `[qx, qy, qz, qw]`.
/// The quaternion is normalised; `None` when it has (near) zero norm or is not finite.
pub fn pose_from_translation_quaternion_xyzw(t: [f64; 3], q_xyzw: [f64; 4]) -> Option<Pose> {
    let q = Quaternion::new(q_xyzw[3], q_xyzw[0], q_xyzw[1], q_xyzw[2]);
    let norm = q.norm();
    if !(norm.is_finite() && norm > 1e-9) || t.iter().any(|v| !v.is_finite()) {
        return None;
    }
    Some(Pose::from_parts(
        Translation3::new(t[0], t[1], t[2]),
        UnitQuaternion::from_quaternion(q),
    ))
}

/// The quaternion of a pose as `[qx, qy, qz, qw]` with `qw >= 0`.
pub fn quaternion_xyzw(rotation: &UnitQuaternion<f64>) -> [f64; 4] {
    let q = rotation.quaternion();
    let s = if q.w < 0.0 { -1.0 } else { 1.0 };
    [s * q.i, s * q.j, s * q.k, s * q.w]
}

/// Builds a pose from a row-major 3x4 `[R | t]` (the KITTI pose line layout).
/// The rotation part is re-orthonormalised (KITTI files carry 6 significant digits).
pub fn pose_from_row_major_3x4(m: &[f64; 12]) -> Pose {
    let r = Matrix3::new(m[0], m[1], m[2], m[4], m[5], m[6], m[8], m[9], m[10]);
    let rotation = UnitQuaternion::from_matrix_eps(&r, 1e-12, 100, UnitQuaternion::identity());
    Pose::from_parts(Translation3::new(m[3], m[7], m[11]), rotation)
}

/// The row-major 3x4 `[R | t]` of a pose (KITTI pose line layout).
pub fn row_major_3x4(pose: &Pose) -> [f64; 12] {
    let r = pose.rotation.to_rotation_matrix();
    let r = r.matrix();
    let t = pose.translation.vector;
    [
        r[(0, 0)],
        r[(0, 1)],
        r[(0, 2)],
        t.x,
        r[(1, 0)],
        r[(1, 1)],
        r[(1, 2)],
        t.y,
        r[(2, 0)],
        r[(2, 1)],
        r[(2, 2)],
        t.z,
    ]
}

/// Builds a pose from a homogeneous 4x4 matrix given row-major (EuRoC `T_BS`, 7-Scenes pose.txt).
pub fn pose_from_row_major_4x4(m: &[f64; 16]) -> Pose {
    let mut m12 = [0.0; 12];
    m12.copy_from_slice(&m[..12]);
    pose_from_row_major_3x4(&m12)
}

/// The homogeneous matrix of a pose.
pub fn homogeneous(pose: &Pose) -> Matrix4<f64> {
    pose.to_homogeneous()
}

/// Camera frame (x right, y down, z forward) expressed in the body frame (x forward, y left,
/// z up): `body_from_camera` rotation for a forward-looking camera.
pub fn body_from_camera_forward_rotation() -> UnitQuaternion<f64> {
    // Columns are the camera axes in body coordinates.
    let m = Matrix3::new(0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0);
    UnitQuaternion::from_matrix(&m)
}

/// The relative pose as the 6-vector `[tx, ty, tz, rx, ry, rz]` the odometry heads regress
/// (translation in metres, Euler ZYX angles in radians).
pub fn pose_to_translation_euler(pose: &Pose) -> [f64; 6] {
    let t = pose.translation.vector;
    let e = euler_zyx_from_rotation(&pose.rotation);
    [t.x, t.y, t.z, e[0], e[1], e[2]]
}

/// Inverse of [`pose_to_translation_euler`].
pub fn pose_from_translation_euler(v: &[f64; 6]) -> Pose {
    Pose::from_parts(
        Translation3::new(v[0], v[1], v[2]),
        rotation_from_euler_zyx([v[3], v[4], v[5]]),
    )
}

#[cfg(test)]
mod tests;
