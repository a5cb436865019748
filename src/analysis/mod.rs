//! Analysis of pipeline results: per-model odometry metrics, selection rates, trivial
//! baselines.

pub mod masks;

use crate::eval::{KittiConfig, ate, kitti_errors};
use crate::geometry::Pose;
use crate::pipeline::{FrameResult, ModelRunner};
use serde::Serialize;
use std::collections::BTreeMap;

/// Metrics of one model on one run (the shape of `run --metrics`).
#[derive(Debug, Clone, Serialize)]
pub struct ModelMetrics {
    /// Model name.
    pub name: String,
    /// Task name.
    pub task: String,
    /// `direct`, `soft`, `hard` or the single modality (`vision`, `imu`, `lidar`, `rgb`).
    pub fusion: String,
    /// KITTI t_rel, percent (segments that fit the sequence).
    pub t_rel_percent: Option<f64>,
    /// KITTI r_rel, degrees per 100 m.
    pub r_rel_deg_per_100m: Option<f64>,
    /// ATE translation RMSE, metres (the estimate starts at the ground-truth pose; no alignment).
    pub ate_m: f64,
    /// Mean selection rate per modality (fused models).
    pub selection_rate: BTreeMap<String, f64>,
    /// Weights hash.
    pub hash: String,
}

/// Ground-truth poses of the later frame of each pair, with the first pair's earlier frame
/// prepended (the reference trajectory of a run).
pub fn reference_poses(results: &[FrameResult]) -> Option<Vec<Pose>> {
    let mut v = vec![results.first()?.pair.world_from_prev?];
    for r in results {
        v.push(r.pair.world_from_curr?);
    }
    Some(v)
}

/// Trajectory metrics of an estimate (same length as `reference`).
pub fn trajectory_metrics(
    reference: &[Pose],
    estimate: &[Pose],
    kitti: &KittiConfig,
) -> (Option<f64>, Option<f64>, f64) {
    let k = kitti_errors(reference, estimate, kitti);
    let a = ate(reference, estimate);
    (
        k.as_ref().map(|k| k.t_rel_percent),
        k.as_ref().map(|k| k.r_rel_deg_per_100m),
        a.translation_m.rmse,
    )
}

/// Metrics of every model of a run.
pub fn model_metrics(
    results: &[FrameResult],
    models: &[ModelRunner],
    kitti: &KittiConfig,
) -> Vec<ModelMetrics> {
    let Some(reference) = reference_poses(results) else {
        return Vec::new();
    };
    models
        .iter()
        .enumerate()
        .map(|(i, m)| {
            let mut est = vec![reference[0]];
            est.extend(results.iter().map(|r| r.models[i].world_from_body));
            let (t, r, a) = trajectory_metrics(&reference, &est, kitti);
            let mut selection_rate = BTreeMap::new();
            let modalities = m.config().modalities();
            let rates: Vec<&Vec<f32>> = results
                .iter()
                .filter_map(|r| r.models[i].selection_rates.as_ref())
                .collect();
            if !rates.is_empty() {
                for (k, md) in modalities.iter().enumerate() {
                    let mean = rates.iter().map(|v| v[k] as f64).sum::<f64>() / rates.len() as f64;
                    selection_rate.insert(md.name().to_string(), mean);
                }
            }
            ModelMetrics {
                name: m.name.clone(),
                task: m.config().task.name().to_string(),
                fusion: m.config().kind.name().to_string(),
                t_rel_percent: t,
                r_rel_deg_per_100m: r,
                ate_m: a,
                selection_rate,
                hash: m.hash.clone(),
            }
        })
        .collect()
}

/// Trivial baselines on the same run: zero motion, and constant velocity (the first pair's
/// true motion repeated for every pair).
pub fn baseline_metrics(
    results: &[FrameResult],
    kitti: &KittiConfig,
) -> Vec<(String, Option<f64>, Option<f64>, f64)> {
    let Some(reference) = reference_poses(results) else {
        return Vec::new();
    };
    let first = reference[0].inverse() * reference[1];
    let mut out = Vec::new();
    for (name, rel) in [
        ("zero-motion", Pose::identity()),
        ("constant-velocity", first),
    ] {
        let est = crate::geometry::integrate_relative_poses(
            &reference[0],
            &vec![rel; reference.len() - 1],
        );
        let (t, r, a) = trajectory_metrics(&reference, &est, kitti);
        out.push((name.to_string(), t, r, a));
    }
    out
}
