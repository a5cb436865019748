//! Analysis of pipeline results: per-model odometry metrics, selection rates, trivial
//! baselines.

pub mod bootstrap;
pub mod evaluation;
pub mod masks;
pub mod report;

use crate::eval::{KittiConfig, ate, kitti_errors};
use crate::geometry::Pose;
use crate::model::{ModelKind, Task};
use crate::pipeline::{FrameRecord, ModelRunner};
use serde::Serialize;
use std::collections::BTreeMap;

/// The errors of one model: odometry drift or relocalization accuracy.
#[derive(Debug, Clone, Copy, Serialize, serde::Deserialize)]
#[serde(untagged)]
pub enum TaskErrors {
    /// Odometry (VIO, LVO).
    Odometry {
        /// KITTI t_rel, percent (segments that fit the sequence).
        t_rel_percent: Option<f64>,
        /// KITTI r_rel, degrees per 100 m.
        r_rel_deg_per_100m: Option<f64>,
        /// ATE translation RMSE, metres (the estimate starts at the ground-truth pose; no
        /// alignment).
        ate_m: f64,
    },
    /// Relocalization: median errors of the regressed poses.
    Reloc {
        /// Median position error, metres.
        median_position_m: f64,
        /// Median orientation error, degrees.
        median_orientation_deg: f64,
    },
}

/// Median relocalization errors (JSON: `[position_m, orientation_deg]`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, serde::Deserialize)]
#[serde(into = "(f64, f64)", from = "(f64, f64)")]
pub struct RelocMedians {
    /// Median position error, metres.
    pub position_m: f64,
    /// Median orientation error, degrees.
    pub orientation_deg: f64,
}

impl From<(f64, f64)> for RelocMedians {
    fn from((position_m, orientation_deg): (f64, f64)) -> Self {
        Self {
            position_m,
            orientation_deg,
        }
    }
}

impl From<RelocMedians> for (f64, f64) {
    fn from(r: RelocMedians) -> Self {
        (r.position_m, r.orientation_deg)
    }
}

/// Metrics of one model on one run (the shape of `run --metrics`).
#[derive(Debug, Clone, Serialize, serde::Deserialize)]
pub struct ModelMetrics {
    /// Model name.
    pub name: String,
    /// Task.
    pub task: Task,
    /// Fusion or single modality; JSON key `fusion`, its name (`direct`, `soft`, `hard`,
    /// `vision`, `imu`, `lidar`, `rgb`, `depth`).
    #[serde(
        rename = "fusion",
        serialize_with = "serialize_kind_name",
        deserialize_with = "deserialize_kind_name"
    )]
    pub kind: ModelKind,
    /// Errors (their keys sit at the top level of the JSON object).
    #[serde(flatten)]
    pub errors: TaskErrors,
    /// Mean selection rate per modality (fused models).
    pub selection_rate: BTreeMap<String, f64>,
    /// Weights hash.
    pub hash: String,
}

/// Serializes a model kind as its name (`hard`, `vision`, ...), as metrics files show it.
pub fn serialize_kind_name<S: serde::Serializer>(
    kind: &ModelKind,
    s: S,
) -> Result<S::Ok, S::Error> {
    s.serialize_str(kind.name())
}

/// Reads a model kind from its name, as [`serialize_kind_name`] writes it.
pub fn deserialize_kind_name<'de, D: serde::Deserializer<'de>>(
    d: D,
) -> Result<ModelKind, D::Error> {
    use crate::model::{Fusion, Modality};
    let name = <String as serde::Deserialize>::deserialize(d)?;
    let fusions = [Fusion::Direct, Fusion::Soft, Fusion::Hard].map(ModelKind::Fused);
    let singles = [
        Modality::Visual,
        Modality::Inertial,
        Modality::Lidar,
        Modality::Rgb,
        Modality::Depth,
    ]
    .map(ModelKind::Single);
    fusions
        .into_iter()
        .chain(singles)
        .find(|k| k.name() == name)
        .ok_or_else(|| serde::de::Error::custom(format!("unknown model kind {name:?}")))
}

impl ModelMetrics {
    /// t_rel, percent (odometry with segments that fit).
    pub fn t_rel_percent(&self) -> Option<f64> {
        match self.errors {
            TaskErrors::Odometry { t_rel_percent, .. } => t_rel_percent,
            TaskErrors::Reloc { .. } => None,
        }
    }

    /// r_rel, degrees per 100 m.
    pub fn r_rel_deg_per_100m(&self) -> Option<f64> {
        match self.errors {
            TaskErrors::Odometry {
                r_rel_deg_per_100m, ..
            } => r_rel_deg_per_100m,
            TaskErrors::Reloc { .. } => None,
        }
    }

    /// ATE translation RMSE, metres (odometry).
    pub fn ate_m(&self) -> Option<f64> {
        match self.errors {
            TaskErrors::Odometry { ate_m, .. } => Some(ate_m),
            TaskErrors::Reloc { .. } => None,
        }
    }

    /// Median position and orientation errors (relocalization).
    pub fn reloc_medians(&self) -> Option<RelocMedians> {
        match self.errors {
            TaskErrors::Reloc {
                median_position_m,
                median_orientation_deg,
            } => Some(RelocMedians {
                position_m: median_position_m,
                orientation_deg: median_orientation_deg,
            }),
            TaskErrors::Odometry { .. } => None,
        }
    }
}

/// A metrics table (one row per model) for the terminal and for Markdown documents.
pub fn metrics_table(metrics: &[ModelMetrics]) -> report::Table {
    let f = |v: Option<f64>| v.map(|x| format!("{x:.2}")).unwrap_or_else(|| "-".into());
    let mut t = report::Table::new(&[
        "model",
        "fusion",
        "t_rel %",
        "r_rel deg/100m",
        "ATE m",
        "median pos m",
        "median rot deg",
        "selection rates",
    ]);
    for m in metrics {
        let rates: Vec<String> = m
            .selection_rate
            .iter()
            .map(|(k, v)| format!("{k} {v:.2}"))
            .collect();
        let reloc = m.reloc_medians();
        t.push(vec![
            m.name.clone(),
            m.kind.name().to_string(),
            f(m.t_rel_percent()),
            f(m.r_rel_deg_per_100m()),
            f(m.ate_m()),
            f(reloc.map(|r| r.position_m)),
            f(reloc.map(|r| r.orientation_deg)),
            rates.join(", "),
        ]);
    }
    t
}

/// Ground-truth poses of the later frame of each pair, with the first pair's earlier frame
/// prepended (the reference trajectory of a run).
pub fn reference_poses(results: &[FrameRecord]) -> Option<Vec<Pose>> {
    let mut v = Vec::with_capacity(results.len() + 1);
    v.push(results.first()?.pair.world_from_prev?);
    for r in results {
        v.push(r.pair.world_from_curr?);
    }
    Some(v)
}

/// Model `i`'s trajectory over a run, starting at `start` (the reference's first pose, as the
/// metrics pair an estimate with the reference), then the estimate after each pair.
pub fn estimate_poses(results: &[FrameRecord], i: usize, start: Pose) -> Vec<Pose> {
    let mut poses = Vec::with_capacity(results.len() + 1);
    poses.push(start);
    poses.extend(results.iter().map(|r| r.models[i].world_from_body));
    poses
}

/// The trajectories of a run as files hold them, frame times attached: the ground truth
/// (named `groundtruth`, when the sequence has one), then every model's estimate under its name
/// (models of equal names get `-<position>` appended). Estimates start at the ground-truth
/// pose of the first frame, as the metrics align them; relocalization estimates are the
/// regressed poses.
pub fn run_trajectories(
    results: &[FrameRecord],
    models: &[ModelRunner],
) -> Vec<(String, crate::eval::Trajectory)> {
    let Some(first) = results.first() else {
        return Vec::new();
    };
    let mut times_ns = vec![first.pair.prev.t_ns];
    times_ns.extend(results.iter().map(|r| r.pair.curr.t_ns));
    let traj = |poses: Vec<Pose>| crate::eval::Trajectory {
        times_ns: Some(times_ns.clone()),
        poses,
    };
    let reference = reference_poses(results);
    let start = reference.as_ref().map_or_else(Pose::identity, |r| r[0]);
    let mut out = Vec::new();
    if let Some(reference) = reference {
        out.push(("groundtruth".to_string(), traj(reference)));
    }
    for (i, m) in models.iter().enumerate() {
        let poses = estimate_poses(results, i, start);
        let name = if models.iter().filter(|o| o.name == m.name).count() > 1 {
            format!("{}-{i}", m.name)
        } else {
            m.name.clone()
        };
        out.push((name, traj(poses)));
    }
    out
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
    results: &[FrameRecord],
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
            let est = estimate_poses(results, i, reference[0]);
            let errors = match m.config().task {
                crate::model::Task::Reloc => {
                    let e = crate::eval::relocalization_errors(&reference[1..], &est[1..]);
                    TaskErrors::Reloc {
                        median_position_m: e.median_position_m,
                        median_orientation_deg: e.median_orientation_deg,
                    }
                }
                _ => {
                    let (t, r, a) = trajectory_metrics(&reference, &est, kitti);
                    TaskErrors::Odometry {
                        t_rel_percent: t,
                        r_rel_deg_per_100m: r,
                        ate_m: a,
                    }
                }
            };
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
                task: m.config().task,
                kind: m.config().kind,
                errors,
                selection_rate,
                hash: m.hash.clone(),
            }
        })
        .collect()
}

/// A trivial odometry baseline on a run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct OdometryBaseline {
    /// `zero-motion` or `constant-velocity`.
    pub name: String,
    /// KITTI t_rel, percent (segments that fit the sequence).
    pub t_rel_percent: Option<f64>,
    /// KITTI r_rel, degrees per 100 m.
    pub r_rel_deg_per_100m: Option<f64>,
    /// ATE translation RMSE, metres.
    pub ate_m: f64,
}

/// A trivial relocalization baseline on a run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RelocBaseline {
    /// `first-pose` or `mean-pose`.
    pub name: String,
    /// Median position error, metres.
    pub median_position_m: f64,
    /// Median orientation error, degrees.
    pub median_orientation_deg: f64,
}

/// Trivial baselines on the same run: zero motion, and constant velocity (the first pair's
/// true motion repeated for every pair).
pub fn baseline_metrics(results: &[FrameRecord], kitti: &KittiConfig) -> Vec<OdometryBaseline> {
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
        let (t_rel_percent, r_rel_deg_per_100m, ate_m) =
            trajectory_metrics(&reference, &est, kitti);
        out.push(OdometryBaseline {
            name: name.to_string(),
            t_rel_percent,
            r_rel_deg_per_100m,
            ate_m,
        });
    }
    out
}

/// Trivial relocalization baselines on a run: `first-pose` (the first ground-truth pose for every frame) and `mean-pose` (an oracle
/// that knows the test trajectory: its mean position and mean orientation for every frame). A
/// model that learned from the images beats both.
pub fn reloc_baselines(results: &[FrameRecord]) -> Vec<RelocBaseline> {
    let Some(reference) = reference_poses(results) else {
        return Vec::new();
    };
    let reference = &reference[1..];
    let n = reference.len() as f64;
    let mean_p = reference
        .iter()
        .fold(nalgebra::Vector3::zeros(), |s, p| s + p.translation.vector)
        / n;
    // Chordal mean of unit quaternions (signs aligned to the first).
    let q0 = reference[0].rotation.into_inner();
    let sum = reference.iter().fold(nalgebra::Vector4::zeros(), |s, p| {
        let q = p.rotation.into_inner();
        let v = q.coords;
        if v.dot(&q0.coords) < 0.0 {
            s - v
        } else {
            s + v
        }
    });
    let mean_q = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::from(sum));
    let mean = Pose::from_parts(mean_p.into(), mean_q);
    [
        ("first-pose", vec![reference[0]; reference.len()]),
        ("mean-pose", vec![mean; reference.len()]),
    ]
    .into_iter()
    .map(|(name, est)| {
        let e = crate::eval::relocalization_errors(reference, &est);
        RelocBaseline {
            name: name.to_string(),
            median_position_m: e.median_position_m,
            median_orientation_deg: e.median_orientation_deg,
        }
    })
    .collect()
}
