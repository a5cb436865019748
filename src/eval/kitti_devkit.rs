//! t_rel / r_rel exactly as the KITTI odometry devkit's `evaluate_odometry.cpp` computes them:
//! segments of 100..800 m starting every 10 frames, `E = inv(inv(est_a) est_b) * inv(gt_a) gt_b`,
//! errors divided by the segment length and averaged over all segments.

use crate::geometry::Pose;
use serde::{Deserialize, Serialize};

/// Devkit parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct KittiConfig {
    /// Segment lengths, metres (devkit: 100, 200, ..., 800).
    pub lengths_m: Vec<f64>,
    /// A segment starts every `step` frames (devkit: 10).
    pub step: usize,
    /// Frame period, seconds (devkit: 0.1), for the speed of a segment.
    pub frame_period_secs: f64,
}

impl Default for KittiConfig {
    fn default() -> Self {
        Self {
            lengths_m: (1..=8).map(|k| k as f64 * 100.0).collect(),
            step: 10,
            frame_period_secs: 0.1,
        }
    }
}

/// One evaluated segment.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SegmentError {
    /// First frame.
    pub first_frame: usize,
    /// Segment length, metres.
    pub length_m: f64,
    /// Rotation error per metre, rad/m.
    pub r_err_rad_per_m: f64,
    /// Translation error per metre (fraction).
    pub t_err_per_m: f64,
    /// Speed over the segment, m/s.
    pub speed_m_per_s: f64,
}

/// The devkit's errors.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct KittiErrors {
    /// Mean translation error, percent.
    pub t_rel_percent: f64,
    /// Mean rotation error, degrees per 100 m.
    pub r_rel_deg_per_100m: f64,
    /// Mean rotation error, rad/m (the devkit's raw unit).
    pub r_rel_rad_per_m: f64,
    /// Segments evaluated.
    pub segments: usize,
    /// Mean errors per segment length: `(length_m, t_rel_percent, r_rel_deg_per_100m, count)`.
    pub per_length: Vec<(f64, f64, f64, usize)>,
    /// Mean errors per speed bin (2 m/s wide): `(bin centre m/s, t_rel_percent, r_rel_deg_per_100m, count)`.
    pub per_speed: Vec<(f64, f64, f64, usize)>,
    /// All segments.
    #[serde(skip)]
    pub all: Vec<SegmentError>,
}

fn rotation_error(e: &Pose) -> f64 {
    let m = e.rotation.to_rotation_matrix();
    let m = m.matrix();
    let d = 0.5 * (m[(0, 0)] + m[(1, 1)] + m[(2, 2)] - 1.0);
    d.clamp(-1.0, 1.0).acos()
}

/// Segment errors of `estimate` against `reference` (same length, paired by index); `None`
/// when no segment fits (trajectory shorter than the shortest length).
pub fn kitti_errors(
    reference: &[Pose],
    estimate: &[Pose],
    cfg: &KittiConfig,
) -> Option<KittiErrors> {
    let n = reference.len().min(estimate.len());
    let mut dist = vec![0.0f64; n];
    for i in 1..n {
        dist[i] = dist[i - 1]
            + (reference[i].translation.vector - reference[i - 1].translation.vector).norm();
    }
    let mut all = Vec::new();
    for first in (0..n).step_by(cfg.step.max(1)) {
        for &len in &cfg.lengths_m {
            // lastFrameFromSegmentLength: first i with dist[i] > dist[first] + len.
            let Some(last) = (first..n).find(|&i| dist[i] > dist[first] + len) else {
                continue;
            };
            let dg = reference[first].inverse() * reference[last];
            let de = estimate[first].inverse() * estimate[last];
            let e = de.inverse() * dg;
            let num_frames = (last - first + 1) as f64;
            all.push(SegmentError {
                first_frame: first,
                length_m: len,
                r_err_rad_per_m: rotation_error(&e) / len,
                t_err_per_m: e.translation.vector.norm() / len,
                speed_m_per_s: len / (cfg.frame_period_secs * num_frames),
            });
        }
    }
    if all.is_empty() {
        return None;
    }
    let mean = |v: &[&SegmentError]| -> (f64, f64) {
        let k = v.len() as f64;
        (
            v.iter().map(|s| s.t_err_per_m).sum::<f64>() / k,
            v.iter().map(|s| s.r_err_rad_per_m).sum::<f64>() / k,
        )
    };
    let refs: Vec<&SegmentError> = all.iter().collect();
    let (t, r) = mean(&refs);
    let per_length = cfg
        .lengths_m
        .iter()
        .filter_map(|&len| {
            let v: Vec<&SegmentError> = all.iter().filter(|s| s.length_m == len).collect();
            (!v.is_empty()).then(|| {
                let (t, r) = mean(&v);
                (len, t * 100.0, r.to_degrees() * 100.0, v.len())
            })
        })
        .collect();
    let per_speed = (0..15)
        .filter_map(|b| {
            let (lo, hi) = (b as f64 * 2.0, b as f64 * 2.0 + 2.0);
            let v: Vec<&SegmentError> = all
                .iter()
                .filter(|s| s.speed_m_per_s >= lo && s.speed_m_per_s < hi)
                .collect();
            (!v.is_empty()).then(|| {
                let (t, r) = mean(&v);
                (lo + 1.0, t * 100.0, r.to_degrees() * 100.0, v.len())
            })
        })
        .collect();
    Some(KittiErrors {
        t_rel_percent: t * 100.0,
        r_rel_deg_per_100m: r.to_degrees() * 100.0,
        r_rel_rad_per_m: r,
        segments: all.len(),
        per_length,
        per_speed,
        all,
    })
}
