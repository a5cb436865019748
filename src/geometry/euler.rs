//! Euler ZYX angles as the authors' code uses them: `R = Rz(rz) * Ry(ry) * Rx(rx)`.

use nalgebra::{UnitQuaternion, Vector3};

/// Rotation from Euler angles `[rx, ry, rz]` (radians), composed as `Rz * Ry * Rx`.
pub fn rotation_from_euler_zyx(angles_rad: [f64; 3]) -> UnitQuaternion<f64> {
    let [rx, ry, rz] = angles_rad;
    UnitQuaternion::from_axis_angle(&Vector3::z_axis(), rz)
        * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), ry)
        * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), rx)
}

/// Euler angles `[rx, ry, rz]` (radians) with `R = Rz * Ry * Rx`; `ry` in `[-pi/2, pi/2]`.
/// At gimbal lock (`|ry| = pi/2`) `rx` is set to zero and `rz` absorbs the remaining rotation.
pub fn euler_zyx_from_rotation(rotation: &UnitQuaternion<f64>) -> [f64; 3] {
    let m = rotation.to_rotation_matrix();
    let r = m.matrix();
    // R = Rz Ry Rx gives r20 = -sin(ry), r21 = cos(ry) sin(rx), r22 = cos(ry) cos(rx),
    // r10 = sin(rz) cos(ry), r00 = cos(rz) cos(ry).
    let sy = (-r[(2, 0)]).clamp(-1.0, 1.0);
    let ry = sy.asin();
    if sy.abs() < 1.0 - 1e-12 {
        let rx = r[(2, 1)].atan2(r[(2, 2)]);
        let rz = r[(1, 0)].atan2(r[(0, 0)]);
        [rx, ry, rz]
    } else {
        let rz = (-r[(0, 1)]).atan2(r[(1, 1)]);
        [0.0, ry, rz]
    }
}
