//! Rerun recordings of pipeline runs: entity paths and timelines (constants here, one place),
//! static data once, per-frame images and poses, long series through the columnar API.

use crate::analysis::ModelMetrics;
use crate::degrade::DegradeConfig;
use crate::geometry::{Pose, quaternion_xyzw};
use crate::pipeline::{FrameResult, ModelRunner};
use std::path::{Path, PathBuf};

/// Timeline of frame indices.
pub const TIMELINE_FRAME: &str = "frame";
/// Timeline of sensor time (seconds since the first frame).
pub const TIMELINE_TIME: &str = "time";
/// Timeline of travelled ground-truth distance, centimetres (a sequence timeline).
pub const TIMELINE_DISTANCE: &str = "distance_cm";
/// Ground-truth trajectory.
pub const WORLD_GROUND_TRUTH: &str = "world/ground_truth";
/// Current ground-truth pose.
pub const WORLD_GROUND_TRUTH_POSE: &str = "world/ground_truth/pose";
/// The (degraded) camera image.
pub const CAMERA_IMAGE: &str = "world/camera/image";
/// Degradation events.
pub const DEGRADATION_EVENTS: &str = "degradations/events";
/// Metrics document.
pub const ANALYSIS_METRICS: &str = "analysis/metrics";

/// `world/<strategy>/trajectory`.
pub fn strategy_trajectory(name: &str) -> String {
    format!("world/{name}/trajectory")
}
/// `world/<strategy>/pose`.
pub fn strategy_pose(name: &str) -> String {
    format!("world/{name}/pose")
}
/// `masks/<strategy>/<modality>` (selection rate series).
pub fn mask_rate(name: &str, modality: &str) -> String {
    format!("masks/{name}/{modality}")
}
/// `errors/<strategy>/translation` or `/rotation`.
pub fn error_series(name: &str, kind: &str) -> String {
    format!("errors/{name}/{kind}")
}
/// `degradations/<type>` (0/1 lane per frame).
pub fn degradation_lane(kind: &str) -> String {
    format!("degradations/{kind}")
}

/// A recording error.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// The Rerun SDK failed.
    #[error("{path}: {message}")]
    Rerun {
        /// The recording.
        path: PathBuf,
        /// What failed.
        message: String,
    },
}

/// Distinct colours per strategy (stable by position).
const COLOURS: [[u8; 3]; 6] = [
    [230, 60, 60],
    [60, 140, 230],
    [250, 170, 30],
    [80, 190, 90],
    [170, 90, 220],
    [120, 120, 120],
];

fn p3(p: &Pose) -> [f32; 3] {
    let t = p.translation.vector;
    [t.x as f32, t.y as f32, t.z as f32]
}

fn transform(p: &Pose) -> rerun::Transform3D {
    let q = quaternion_xyzw(&p.rotation);
    rerun::Transform3D::from_translation_rotation(
        p3(p),
        rerun::Quaternion::from_xyzw(q.map(|v| v as f32)),
    )
}

/// Writes a whole run (results of [`crate::pipeline::run`]) to `path` as an `.rrd`, through a
/// temporary file renamed when complete.
pub fn write_run(
    path: &Path,
    sequence_name: &str,
    results: &[FrameResult],
    models: &[ModelRunner],
    degrade: &DegradeConfig,
    metrics: &[ModelMetrics],
) -> Result<(), RecordError> {
    let tmp = path.with_extension("rrd.tmp");
    let err = |e: &dyn std::fmt::Display| RecordError::Rerun {
        path: path.to_path_buf(),
        message: e.to_string(),
    };
    {
        let rec = rerun::RecordingStreamBuilder::new("selectfusion")
            .save(&tmp)
            .map_err(|e| err(&e))?;
        log_run(&rec, sequence_name, results, models, degrade, metrics).map_err(|e| err(&e))?;
        rec.flush_blocking().map_err(|e| err(&e))?;
    }
    std::fs::rename(&tmp, path).map_err(|e| err(&e))
}

/// The default layout: the 3D world and the camera image on the left; selection rates, errors,
/// degradation lanes and the metrics document on the right.
pub fn default_blueprint() -> rerun::blueprint::Blueprint {
    use rerun::blueprint::{
        Blueprint, Horizontal, Spatial2DView, Spatial3DView, TextDocumentView, TextLogView,
        TimeSeriesView, Vertical,
    };
    Blueprint::new(Horizontal::new([
        Vertical::new([
            Spatial3DView::new("trajectories")
                .with_origin("/world")
                .into(),
            Spatial2DView::new("degraded camera image")
                .with_origin(format!("/{CAMERA_IMAGE}"))
                .into(),
        ])
        .into(),
        Vertical::new([
            TimeSeriesView::new("selection rates")
                .with_origin("/masks")
                .into(),
            TimeSeriesView::new("errors (m, deg)")
                .with_origin("/errors")
                .into(),
            TimeSeriesView::new("degradations")
                .with_origin("/degradations")
                .into(),
            Horizontal::new([
                TextDocumentView::new("metrics")
                    .with_origin(format!("/{ANALYSIS_METRICS}"))
                    .into(),
                TextLogView::new("events")
                    .with_origin(format!("/{DEGRADATION_EVENTS}"))
                    .into(),
            ])
            .into(),
        ])
        .into(),
    ]))
}

fn log_run(
    rec: &rerun::RecordingStream,
    sequence_name: &str,
    results: &[FrameResult],
    models: &[ModelRunner],
    degrade: &DegradeConfig,
    metrics: &[ModelMetrics],
) -> Result<(), Box<dyn std::error::Error>> {
    rec.send_recording_name(format!("selectfusion: {sequence_name}"))?;
    let props = serde_json::json!({
        "tool_version": env!("CARGO_PKG_VERSION"),
        "rerun_version": "0.36.3",
        "sequence": sequence_name,
        "degradation": degrade,
        "models": models.iter().map(|m| serde_json::json!({"name": m.name, "hash": m.hash, "config": m.config()})).collect::<Vec<_>>(),
    });
    rec.send_property(
        "run",
        &rerun::TextDocument::new(serde_json::to_string_pretty(&props)?)
            .with_media_type(rerun::MediaType::markdown()),
    )?;
    rec.log_static("world", &rerun::ViewCoordinates::RIGHT_HAND_Z_UP())?;
    let Some(first) = results.first() else {
        return Ok(());
    };
    let t0 = first.pair.prev.t_ns;
    // Per-frame data: image, current poses, degradation events.
    let mut distance_cm = 0i64;
    let mut last_gt: Option<Pose> = first.pair.world_from_prev;
    for r in results {
        let k = r.pair.curr.index as i64;
        if let (Some(a), Some(b)) = (last_gt, r.pair.world_from_curr) {
            distance_cm += ((b.translation.vector - a.translation.vector).norm() * 100.0) as i64;
        }
        last_gt = r.pair.world_from_curr;
        rec.set_time_sequence(TIMELINE_FRAME, k);
        rec.set_duration_secs(TIMELINE_TIME, (r.pair.curr.t_ns - t0) as f64 * 1e-9);
        rec.set_time_sequence(TIMELINE_DISTANCE, distance_cm);
        if let Some(img) = &r.pair.curr.image {
            let rgb = img.to_rgb();
            rec.log(
                CAMERA_IMAGE,
                &rerun::Image::from_rgb24(rgb.data, [rgb.width, rgb.height]),
            )?;
        }
        if let Some(gt) = &r.pair.world_from_curr {
            rec.log(WORLD_GROUND_TRUTH_POSE, &transform(gt))?;
        }
        for (m, mf) in models.iter().zip(&r.models) {
            rec.log(strategy_pose(&m.name), &transform(&mf.world_from_body))?;
        }
        if !r.applied.is_empty() {
            let text: Vec<String> = r
                .applied
                .iter()
                .map(|a| format!("{} (severity {})", a.kind.name(), a.severity))
                .collect();
            rec.log(
                DEGRADATION_EVENTS,
                &rerun::TextLog::new(format!("frame {k}: {}", text.join(", "))),
            )?;
        }
    }
    // Static trajectories.
    let gt: Vec<[f32; 3]> = crate::analysis::reference_poses(results)
        .unwrap_or_default()
        .iter()
        .map(p3)
        .collect();
    rec.log_static(
        WORLD_GROUND_TRUTH,
        &rerun::LineStrips3D::new([gt]).with_colors([rerun::Color::from_rgb(240, 240, 240)]),
    )?;
    let frames: Vec<i64> = results.iter().map(|r| r.pair.curr.index as i64).collect();
    for (i, m) in models.iter().enumerate() {
        let c = COLOURS[i % COLOURS.len()];
        let strip: Vec<[f32; 3]> = results
            .iter()
            .map(|r| p3(&r.models[i].world_from_body))
            .collect();
        rec.log_static(
            strategy_trajectory(&m.name),
            &rerun::LineStrips3D::new([strip])
                .with_colors([rerun::Color::from_rgb(c[0], c[1], c[2])]),
        )?;
        // Series through the columnar API.
        let times = || {
            [rerun::TimeColumn::new_sequence(
                TIMELINE_FRAME,
                frames.clone(),
            )]
        };
        let (mut terr, mut rerr) = (Vec::new(), Vec::new());
        for r in results {
            let e = match r.pair.world_from_curr {
                Some(g) => g.inverse() * r.models[i].world_from_body,
                None => Pose::identity(),
            };
            terr.push(e.translation.vector.norm());
            rerr.push(crate::geometry::rotation_angle_rad(&e.rotation).to_degrees());
        }
        rec.send_columns(
            error_series(&m.name, "translation"),
            times(),
            rerun::Scalars::new(terr).columns_of_unit_batches()?,
        )?;
        rec.send_columns(
            error_series(&m.name, "rotation"),
            times(),
            rerun::Scalars::new(rerr).columns_of_unit_batches()?,
        )?;
        for (k, md) in m.config().modalities().iter().enumerate() {
            let rates: Vec<f64> = results
                .iter()
                .filter_map(|r| r.models[i].selection_rates.as_ref().map(|v| v[k] as f64))
                .collect();
            if rates.len() == results.len() {
                rec.send_columns(
                    mask_rate(&m.name, md.name()),
                    times(),
                    rerun::Scalars::new(rates).columns_of_unit_batches()?,
                )?;
            }
        }
    }
    let kinds: std::collections::BTreeSet<_> = results
        .iter()
        .flat_map(|r| r.applied.iter().map(|a| a.kind))
        .collect();
    for kind in kinds {
        let lane: Vec<f64> = results
            .iter()
            .map(|r| r.applied.iter().any(|a| a.kind == kind) as u8 as f64)
            .collect();
        rec.send_columns(
            degradation_lane(kind.name()),
            [rerun::TimeColumn::new_sequence(
                TIMELINE_FRAME,
                frames.clone(),
            )],
            rerun::Scalars::new(lane).columns_of_unit_batches()?,
        )?;
    }
    let mut doc = String::from(
        "| model | fusion | t_rel % | r_rel deg/100m | ATE m | selection rates |\n|---|---|---|---|---|---|\n",
    );
    for m in metrics {
        let f = |v: Option<f64>| v.map(|x| format!("{x:.2}")).unwrap_or_else(|| "-".into());
        let rates: Vec<String> = m
            .selection_rate
            .iter()
            .map(|(k, v)| format!("{k} {v:.2}"))
            .collect();
        doc.push_str(&format!(
            "| {} | {} | {} | {} | {:.2} | {} |\n",
            m.name,
            m.fusion,
            f(m.t_rel_percent),
            f(m.r_rel_deg_per_100m),
            m.ate_m,
            rates.join(", ")
        ));
    }
    rec.log_static(
        ANALYSIS_METRICS,
        &rerun::TextDocument::new(doc).with_media_type(rerun::MediaType::markdown()),
    )?;
    Ok(())
}
