//! IMU simulation from a continuous trajectory: exact kinematics by central differences on the
//! C2 spline trajectory, plus white noise and bias random walks from a noise model.

use super::trajectory::SplineTrajectory;
use crate::geometry::so3_log;
use crate::sensors::{ImuNoise, ImuSample};
use nalgebra::Vector3;
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};

/// Gravity magnitude, m/s^2 (world z up).
pub const GRAVITY_M_PER_S2: f64 = 9.81;
/// Differentiation step, seconds.
const H_SECS: f64 = 1e-3;

/// Noise-free gyro (rad/s) and specific force (m/s^2) in the body frame at `t_secs`.
pub fn ideal_imu(traj: &SplineTrajectory, t_secs: f64) -> (Vector3<f64>, Vector3<f64>) {
    let a = traj.world_from_body(t_secs - H_SECS);
    let b = traj.world_from_body(t_secs);
    let c = traj.world_from_body(t_secs + H_SECS);
    let gyro = so3_log(&(a.rotation.inverse() * c.rotation)) / (2.0 * H_SECS);
    let accel_world = (c.translation.vector - 2.0 * b.translation.vector + a.translation.vector)
        / (H_SECS * H_SECS);
    let specific_force =
        b.rotation.inverse() * (accel_world + Vector3::new(0.0, 0.0, GRAVITY_M_PER_S2));
    (gyro, specific_force)
}

/// Samples the IMU at `rate_hz` from 0 to `t_end_secs` inclusive: ideal values plus discrete
/// white noise (`density / sqrt(dt)`) and biases that start at a random turn-on value and
/// random-walk (`random_walk * sqrt(dt)` per step).
pub fn simulate_imu(
    traj: &SplineTrajectory,
    t_end_secs: f64,
    rate_hz: f64,
    noise: &ImuNoise,
    rng: &mut impl Rng,
) -> Vec<ImuSample> {
    let dt = 1.0 / rate_hz;
    // Through the first sample at or after `t_end_secs`, so the last frame is covered even when
    // the frame period is not a multiple of the IMU period (30 Hz camera, 100 Hz IMU).
    let n = (t_end_secs * rate_hz - 1e-6).ceil().max(0.0) as usize + 1;
    let normal3 = |rng: &mut dyn rand::RngCore| -> Vector3<f64> {
        Vector3::new(
            StandardNormal.sample(rng),
            StandardNormal.sample(rng),
            StandardNormal.sample(rng),
        )
    };
    // Turn-on biases of a MEMS unit like the ADIS16448 (about 0.1 deg/s and 0.03 m/s^2).
    let mut gyro_bias = normal3(rng) * 2e-3;
    let mut accel_bias = normal3(rng) * 3e-2;
    let (gw, aw) = (
        noise.gyro_noise_density / dt.sqrt(),
        noise.accel_noise_density / dt.sqrt(),
    );
    let (gb, ab) = (
        noise.gyro_random_walk * dt.sqrt(),
        noise.accel_random_walk * dt.sqrt(),
    );
    let period_ns = (1e9 / rate_hz).round() as i64;
    (0..n)
        .map(|k| {
            let t = k as f64 * dt;
            let (gyro, accel) = ideal_imu(traj, t);
            let s = ImuSample {
                t_ns: k as i64 * period_ns,
                gyro_rad_per_s: gyro + gyro_bias + normal3(rng) * gw,
                accel_m_per_s2: accel + accel_bias + normal3(rng) * aw,
            };
            gyro_bias += normal3(rng) * gb;
            accel_bias += normal3(rng) * ab;
            s
        })
        .collect()
}
