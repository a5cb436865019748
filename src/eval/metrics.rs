//! Absolute and relative trajectory errors (as evo computes them) and relocalization errors.

use crate::geometry::{Pose, rotation_angle_rad};
use serde::Serialize;

/// Summary statistics (evo's: population standard deviation, numpy median).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Stats {
    /// Root mean square.
    pub rmse: f64,
    /// Mean.
    pub mean: f64,
    /// Median.
    pub median: f64,
    /// Standard deviation (population).
    pub std: f64,
    /// Minimum.
    pub min: f64,
    /// Maximum.
    pub max: f64,
}

impl Stats {
    /// Statistics of `v` (all zeros for an empty list).
    pub fn of(v: &[f64]) -> Self {
        if v.is_empty() {
            return Self {
                rmse: 0.0,
                mean: 0.0,
                median: 0.0,
                std: 0.0,
                min: 0.0,
                max: 0.0,
            };
        }
        let n = v.len() as f64;
        let mean = v.iter().sum::<f64>() / n;
        let rmse = (v.iter().map(|x| x * x).sum::<f64>() / n).sqrt();
        let std = (v.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / n).sqrt();
        let mut s = v.to_vec();
        s.sort_by(f64::total_cmp);
        let median = if s.len() % 2 == 1 {
            s[s.len() / 2]
        } else {
            0.5 * (s[s.len() / 2 - 1] + s[s.len() / 2])
        };
        Self {
            rmse,
            mean,
            median,
            std,
            min: s[0],
            max: s[s.len() - 1],
        }
    }
}

/// Translation and rotation error statistics with the per-pose values.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrajectoryErrors {
    /// Translation errors, metres.
    pub translation_m: Stats,
    /// Rotation errors, degrees.
    pub rotation_deg: Stats,
    /// Per-pose (or per-pair) translation errors.
    #[serde(skip)]
    pub translation_values: Vec<f64>,
    /// Per-pose (or per-pair) rotation errors.
    #[serde(skip)]
    pub rotation_values: Vec<f64>,
}

fn errors_of(deltas: impl Iterator<Item = Pose>) -> TrajectoryErrors {
    let (mut t, mut r) = (Vec::new(), Vec::new());
    for e in deltas {
        t.push(e.translation.vector.norm());
        r.push(rotation_angle_rad(&e.rotation).to_degrees());
    }
    TrajectoryErrors {
        translation_m: Stats::of(&t),
        rotation_deg: Stats::of(&r),
        translation_values: t,
        rotation_values: r,
    }
}

/// Absolute trajectory error of matched poses: `E_i = inv(ref_i) * est_i` (evo's APE).
pub fn ate(reference: &[Pose], estimate: &[Pose]) -> TrajectoryErrors {
    errors_of(reference.iter().zip(estimate).map(|(r, e)| r.inverse() * e))
}

/// How relative-error pairs are chosen.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(rename_all = "kebab-case", tag = "unit", content = "delta")]
pub enum RpeDelta {
    /// Pairs `(i, i + n)`.
    Frames(usize),
    /// Pairs `(i, j)` with `j` the first pose at least this far along the reference path.
    Metres(f64),
}

/// Relative pose error (evo's RPE): `E = inv(inv(ref_i) ref_j) * (inv(est_i) est_j)`.
pub fn rpe(reference: &[Pose], estimate: &[Pose], delta: RpeDelta) -> TrajectoryErrors {
    let n = reference.len().min(estimate.len());
    let mut pairs = Vec::new();
    match delta {
        RpeDelta::Frames(d) => {
            let d = d.max(1);
            pairs.extend((0..n.saturating_sub(d)).map(|i| (i, i + d)));
        }
        RpeDelta::Metres(m) => {
            let mut dist = vec![0.0; n];
            for i in 1..n {
                dist[i] = dist[i - 1]
                    + (reference[i].translation.vector - reference[i - 1].translation.vector)
                        .norm();
            }
            for i in 0..n {
                let j = dist.partition_point(|&x| x < dist[i] + m);
                if j < n {
                    pairs.push((i, j));
                }
            }
        }
    }
    errors_of(pairs.into_iter().map(|(i, j)| {
        let dr = reference[i].inverse() * reference[j];
        let de = estimate[i].inverse() * estimate[j];
        dr.inverse() * de
    }))
}

/// Relocalization errors per frame and their medians.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RelocErrors {
    /// Median position error, metres.
    pub median_position_m: f64,
    /// Median orientation error, degrees.
    pub median_orientation_deg: f64,
    /// Position error statistics.
    pub position_m: Stats,
    /// Orientation error statistics.
    pub orientation_deg: Stats,
}

/// Position error `|p_est - p_ref|` and orientation error (angle of `inv(R_ref) R_est`).
pub fn relocalization_errors(reference: &[Pose], estimate: &[Pose]) -> RelocErrors {
    let p: Vec<f64> = reference
        .iter()
        .zip(estimate)
        .map(|(r, e)| (r.translation.vector - e.translation.vector).norm())
        .collect();
    let o: Vec<f64> = reference
        .iter()
        .zip(estimate)
        .map(|(r, e)| rotation_angle_rad(&(r.rotation.inverse() * e.rotation)).to_degrees())
        .collect();
    let (ps, os) = (Stats::of(&p), Stats::of(&o));
    RelocErrors {
        median_position_m: ps.median,
        median_orientation_deg: os.median,
        position_m: ps,
        orientation_deg: os,
    }
}
