//! Continuous body trajectories for the synthetic worlds: a driving route generator, a follower
//! of KITTI pose files, and hand-held camera motion for rooms. All give `world_from_body(t)`.

use super::spline::CubicSpline;
use crate::geometry::{Pose, rotation_from_euler_zyx};
use nalgebra::{Translation3, Vector3};
use rand::Rng;

/// Height of the body (IMU) frame above the road, metres (KITTI's OXTS unit sits about there).
pub const DRIVING_BODY_HEIGHT_M: f64 = 0.93;

/// A smooth 6-DoF trajectory from splines on position and Euler ZYX angles (`[rx, ry, rz]`).
#[derive(Debug, Clone)]
pub struct SplineTrajectory {
    position: [CubicSpline; 3],
    euler: [CubicSpline; 3],
}

impl SplineTrajectory {
    /// Splines through uniformly sampled positions and (unwrapped) Euler angles.
    pub fn new(t0: f64, dt: f64, positions: &[[f64; 3]], euler_rad: &[[f64; 3]]) -> Self {
        let ch =
            |v: &[[f64; 3]], k: usize| CubicSpline::new(t0, dt, v.iter().map(|p| p[k]).collect());
        Self {
            position: [ch(positions, 0), ch(positions, 1), ch(positions, 2)],
            euler: [ch(euler_rad, 0), ch(euler_rad, 1), ch(euler_rad, 2)],
        }
    }

    /// Body pose at `t_secs`.
    pub fn world_from_body(&self, t_secs: f64) -> Pose {
        let p = &self.position;
        let e = &self.euler;
        Pose::from_parts(
            Translation3::new(p[0].eval(t_secs), p[1].eval(t_secs), p[2].eval(t_secs)),
            rotation_from_euler_zyx([e[0].eval(t_secs), e[1].eval(t_secs), e[2].eval(t_secs)]),
        )
    }

    /// Speed at `t_secs`, m/s.
    pub fn speed_m_per_s(&self, t_secs: f64) -> f64 {
        Vector3::new(
            self.position[0].derivative(t_secs),
            self.position[1].derivative(t_secs),
            self.position[2].derivative(t_secs),
        )
        .norm()
    }

    /// Duration covered, seconds.
    pub fn t_end(&self) -> f64 {
        self.position[0].t_end()
    }
}

/// Unwraps a sequence of angles so consecutive values differ by less than pi.
pub fn unwrap_angles(angles: &mut [f64]) {
    for i in 1..angles.len() {
        let mut d = angles[i] - angles[i - 1];
        while d > std::f64::consts::PI {
            d -= std::f64::consts::TAU;
        }
        while d < -std::f64::consts::PI {
            d += std::f64::consts::TAU;
        }
        angles[i] = angles[i - 1] + d;
    }
}

/// Simulation step of the route generator, seconds.
const ROUTE_DT_SECS: f64 = 0.05;

/// A KITTI-like drive: straights at varying speeds, 90-degree turns at junctions, stops.
/// Kinematic car model with bounded acceleration and smoothly ramped curvature.
pub fn generate_route(rng: &mut impl Rng, duration_secs: f64) -> SplineTrajectory {
    let plan = plan_route(rng, duration_secs);
    let (mut x, mut y, mut yaw, mut v) = (0.0f64, 0.0f64, 0.0f64, rng.random_range(4.0..8.0));
    let mut accel = 0.0f64;
    let mut curvature = 0.0f64;
    let mut positions = Vec::new();
    let mut eulers = Vec::new();
    let steps = (duration_secs / ROUTE_DT_SECS).ceil() as usize + 4;
    let mut seg = 0usize;
    let mut progress = 0.0f64; // metres, radians or seconds into the segment
    for _ in 0..steps {
        positions.push([x, y, DRIVING_BODY_HEIGHT_M]);
        eulers.push([0.0, 0.0, yaw]);
        let (target_speed, target_curvature) = route_targets(&plan, seg, progress);
        // Bounded, smoothed acceleration (about 0.3 g at most) and curvature ramps.
        let want_accel = ((target_speed - v) * 0.8).clamp(-2.5, 1.8);
        accel += (want_accel - accel) * (ROUTE_DT_SECS / 0.6).min(1.0);
        curvature += (target_curvature - curvature) * (ROUTE_DT_SECS / 0.5).min(1.0);
        v = (v + accel * ROUTE_DT_SECS).max(0.0);
        if v == 0.0 && accel < 0.0 {
            accel = 0.0;
        }
        let ds = v * ROUTE_DT_SECS;
        yaw += curvature * ds;
        x += ds * yaw.cos();
        y += ds * yaw.sin();
        (seg, progress) = route_progress(&plan, seg, progress, ds, v, curvature);
    }
    SplineTrajectory::new(0.0, ROUTE_DT_SECS, &positions, &eulers)
}

/// One piece of a planned drive.
#[derive(Clone, Copy)]
enum Segment {
    Straight {
        length_m: f64,
        speed: f64,
    },
    Turn {
        angle_rad: f64,
        radius_m: f64,
        speed: f64,
    },
    Stop {
        wait_secs: f64,
    },
}

/// Straights (sometimes followed by a stop) and turns, enough for `duration_secs` at a low
/// average speed.
fn plan_route(rng: &mut impl Rng, duration_secs: f64) -> Vec<Segment> {
    let mut plan = Vec::new();
    let mut planned = 0.0;
    // Enough plan for the duration at a low average speed.
    while planned < duration_secs * 14.0 + 200.0 {
        let length_m = rng.random_range(50.0..180.0);
        let speed = rng.random_range(6.5..12.5);
        plan.push(Segment::Straight { length_m, speed });
        planned += length_m;
        if rng.random_bool(0.2) {
            plan.push(Segment::Stop {
                wait_secs: rng.random_range(1.5..5.0),
            });
        }
        let sign = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
        let angle_rad =
            sign * std::f64::consts::FRAC_PI_2 * if rng.random_bool(0.15) { 0.5 } else { 1.0 };
        let radius_m = rng.random_range(9.0..18.0);
        plan.push(Segment::Turn {
            angle_rad,
            radius_m,
            speed: rng.random_range(4.0..6.5),
        });
        planned += radius_m * angle_rad.abs();
    }
    plan
}

/// The speed and curvature the car aims for in segment `seg`, `progress` into it.
fn route_targets(plan: &[Segment], seg: usize, progress: f64) -> (f64, f64) {
    match plan.get(seg).copied() {
        Some(Segment::Straight { length_m, speed }) => {
            // Slow down ahead of the next turn or stop.
            let remaining = length_m - progress;
            let next_speed = match plan.get(seg + 1) {
                Some(Segment::Turn { speed, .. }) => *speed,
                Some(Segment::Stop { .. }) => 0.0,
                _ => speed,
            };
            let braking = (next_speed * next_speed + 2.0 * 1.5 * remaining.max(0.0)).sqrt();
            (speed.min(braking), 0.0)
        }
        Some(Segment::Turn {
            angle_rad,
            radius_m,
            speed,
        }) => (speed, angle_rad.signum() / radius_m),
        Some(Segment::Stop { .. }) => (0.0, 0.0),
        None => (8.0, 0.0),
    }
}

/// Advances through segment `seg` after moving `ds` metres at speed `v` along `curvature`;
/// returns the segment and the progress into it.
fn route_progress(
    plan: &[Segment],
    mut seg: usize,
    mut progress: f64,
    ds: f64,
    v: f64,
    curvature: f64,
) -> (usize, f64) {
    match plan.get(seg).copied() {
        Some(Segment::Straight { length_m, .. }) => {
            progress += ds;
            if progress >= length_m {
                seg += 1;
                progress = 0.0;
            }
        }
        Some(Segment::Turn { angle_rad, .. }) => {
            progress += (curvature * ds).abs();
            if progress >= angle_rad.abs() {
                seg += 1;
                progress = 0.0;
            }
        }
        Some(Segment::Stop { wait_secs }) => {
            if v < 0.05 {
                progress += ROUTE_DT_SECS;
            }
            if progress >= wait_secs {
                seg += 1;
                progress = 0.0;
            }
        }
        None => {}
    }
    (seg, progress)
}

/// Follows a KITTI pose file (`world_from_camera` of cam0 at 10 Hz) as a planar drive: the
/// camera's ground-plane position (KITTI x right, z forward) and heading become the body's
/// x/y/yaw; height, roll and pitch are dropped because the synthetic town is flat.
pub fn follow_kitti_poses(world_from_camera: &[Pose], frame_dt_secs: f64) -> SplineTrajectory {
    let mut positions = Vec::with_capacity(world_from_camera.len());
    let mut yaws = Vec::with_capacity(world_from_camera.len());
    for p in world_from_camera {
        let t = p.translation.vector;
        // KITTI world (x right, y down, z forward) -> ours (x forward, y left, z up).
        positions.push([t.z, -t.x, DRIVING_BODY_HEIGHT_M]);
        let f = p.rotation * Vector3::z();
        yaws.push((-f.x).atan2(f.z));
    }
    unwrap_angles(&mut yaws);
    let eulers: Vec<[f64; 3]> = yaws.iter().map(|&y| [0.0, 0.0, y]).collect();
    SplineTrajectory::new(0.0, frame_dt_secs, &positions, &eulers)
}

/// Hand-held camera motion inside the box `[position_min, position_max]`, like the 7-Scenes
/// recordings: a bounded random walk of the position (about 0.2-0.5 m/s), of the heading and
/// of a downward-looking pitch, with a little roll; all C2 splines on 1.2 s knots.
pub fn generate_handheld(
    rng: &mut impl Rng,
    duration_secs: f64,
    position_min: [f64; 3],
    position_max: [f64; 3],
) -> SplineTrajectory {
    const KNOT_DT_SECS: f64 = 1.2;
    let n = (duration_secs / KNOT_DT_SECS).ceil() as usize + 3;
    let mut positions = Vec::with_capacity(n);
    let mut eulers = Vec::with_capacity(n);
    let mut p = [0.0; 3];
    for k in 0..3 {
        p[k] = rng.random_range(position_min[k]..position_max[k]);
    }
    let mut yaw = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
    for _ in 0..n {
        positions.push(p);
        let pitch = rng.random_range(-0.05..0.45); // looking slightly down, as people do
        let roll = rng.random_range(-0.08..0.08);
        eulers.push([roll, pitch, yaw]);
        for k in 0..3 {
            let step = rng.random_range(-0.45..0.45) * if k == 2 { 0.3 } else { 1.0 };
            p[k] = (p[k] + step).clamp(position_min[k], position_max[k]);
        }
        yaw += rng.random_range(-0.7..0.7);
    }
    SplineTrajectory::new(0.0, KNOT_DT_SECS, &positions, &eulers)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::rng_for;

    #[test]
    fn generated_route_has_kitti_like_speeds_turns_and_stops() {
        let traj = generate_route(&mut rng_for(1, "route", 0), 80.0);
        let mut length = 0.0;
        let mut last = traj.world_from_body(0.0).translation.vector;
        let mut yaw_change = 0.0f64;
        let mut last_yaw = 0.0;
        for k in 1..=800 {
            let t = k as f64 * 0.1;
            let p = traj.world_from_body(t);
            length += (p.translation.vector - last).norm();
            last = p.translation.vector;
            let yaw = crate::geometry::euler_zyx_from_rotation(&p.rotation)[2];
            let mut d = yaw - last_yaw;
            if d > std::f64::consts::PI {
                d -= std::f64::consts::TAU;
            }
            if d < -std::f64::consts::PI {
                d += std::f64::consts::TAU;
            }
            yaw_change += d.abs();
            last_yaw = yaw;
        }
        let mean_speed = length / 80.0;
        assert!((5.0..12.0).contains(&mean_speed), "mean speed {mean_speed}");
        assert!(
            yaw_change > 1.5,
            "the route turns: total yaw change {yaw_change}"
        );
    }
}
