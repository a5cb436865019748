//! Rerun recordings of pipeline runs: entity paths and timelines (constants here, one place),
//! static data once, per-frame images (JPEG by default, [`images`]) and poses as the run
//! passes ([`RunRecorder`]), long series through the columnar API at the end.

pub mod images;
mod recorder;

pub use images::{ImageOptions, RecordedImage};
pub use recorder::{RunContext, RunRecorder};

use crate::geometry::{Pose, quaternion_xyzw};
use crate::pipeline::{FrameRecord, ModelRunner};
use std::path::PathBuf;

/// Depth image of the camera (recorded on request, [`ImageOptions::depth_scale`]).
pub const CAMERA_DEPTH: &str = "world/camera/depth";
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
/// Camera pose (the frustum: a pinhole with the image under it).
pub const WORLD_CAMERA: &str = "world/camera";
/// LIDAR pose.
pub const WORLD_LIDAR: &str = "world/lidar";
/// The (degraded) LIDAR points, in the LIDAR frame (every `LIDAR_FRAME_STRIDE`-th frame).
pub const WORLD_LIDAR_POINTS: &str = "world/lidar/points";
/// LIDAR scans are logged every this many frames, every `LIDAR_POINT_STRIDE`-th point.
pub const LIDAR_FRAME_STRIDE: usize = 2;
/// See [`LIDAR_FRAME_STRIDE`].
pub const LIDAR_POINT_STRIDE: usize = 4;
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
/// `local_error/<strategy>/trajectory`: the trajectory, each step coloured by the KITTI
/// translation error of the segments starting there (green: none, red: the recording's 95th
/// percentile or more).
pub fn local_error_trajectory(name: &str) -> String {
    format!("{LOCAL_ERROR}/{name}/trajectory")
}
/// Root of the error-coloured trajectories (its own 3D view).
pub const LOCAL_ERROR: &str = "local_error";
/// `segment_errors/<strategy>/t_rel` or `/r_rel`: KITTI errors per segment length (bar chart,
/// abscissa the lengths in metres).
pub fn segment_errors(name: &str, kind: &str) -> String {
    format!("segment_errors/{name}/{kind}")
}
/// `errors/<strategy>/translation` or `/rotation`.
pub fn error_series(name: &str, kind: &str) -> String {
    format!("errors/{name}/{kind}")
}
/// `analysis/<strategy>/mask_heatmap` (features x frames, white = kept / weight 1).
pub fn mask_heatmap(name: &str) -> String {
    format!("analysis/{name}/mask_heatmap")
}
/// `correlation/<strategy>/<motion>/scatter/<modality>`: selection rate against rotation
/// (`rotation`, degrees per frame) or translation (`translation`, metres per frame).
pub fn correlation_scatter(name: &str, motion: &str, modality: &str) -> String {
    format!("correlation/{name}/{motion}/scatter/{modality}")
}
/// `correlation/<strategy>/<motion>/binned/<modality>`: mean rate per motion bin (bar chart).
pub fn correlation_binned(name: &str, motion: &str, modality: &str) -> String {
    format!("correlation/{name}/{motion}/binned/{modality}")
}
/// `degradations/<type>` (0/1 lane per frame).
pub fn degradation_lane(kind: &str) -> String {
    format!("degradations/{kind}")
}

/// A recording error.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// Writing or streaming the recording through the Rerun SDK failed.
    #[error("{path}: {source}", path = path.display())]
    Rerun {
        /// The recording (file, or the viewer's address).
        path: PathBuf,
        /// Why.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// No viewer could be started or reached.
    #[error("{path}: {source} (is a Rerun 0.36 viewer installed / running? `pip install rerun-sdk==0.36.3`)", path = path.display())]
    Viewer {
        /// The viewer's address.
        path: PathBuf,
        /// Why.
        #[source]
        source: rerun::RecordingStreamError,
    },
}

/// Distinct colours per strategy (stable by position), shared with the panel.
pub const COLOURS: [[u8; 3]; 6] = [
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

/// Where a recording goes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum RecordSink {
    /// An `.rrd` file (written to `<path>.tmp`, renamed when complete).
    File(PathBuf),
    /// A new Rerun viewer started from `rerun` on PATH.
    Spawn,
    /// A running viewer's gRPC proxy (`rerun+http://127.0.0.1:9876/proxy`).
    Connect(String),
}

impl RecordSink {
    /// The default viewer address.
    pub const DEFAULT_URL: &'static str = "rerun+http://127.0.0.1:9876/proxy";

    fn describe(&self) -> PathBuf {
        match self {
            Self::File(p) => p.clone(),
            Self::Spawn => "spawned viewer".into(),
            Self::Connect(url) => url.into(),
        }
    }
}

/// The default layout: the 3D world (trajectories, poses, camera frustum with the degraded
/// image, LIDAR points) and the camera image on the left; selection rates, errors and
/// degradation lanes (time series on the frame timeline, so their x axes are linked) on the
/// right, above tabs with the metrics, the events, and per masked model its mask heatmap and
/// correlation plots.
pub fn default_blueprint(masked_models: &[String]) -> rerun::blueprint::Blueprint {
    use rerun::blueprint::{
        BarChartView, Blueprint, Horizontal, Spatial2DView, Spatial3DView, Tabs, TextDocumentView,
        TextLogView, TimeSeriesView, Vertical,
    };
    let mut tabs: Vec<rerun::blueprint::ContainerLike> = vec![
        TextDocumentView::new("metrics")
            .with_origin(format!("/{ANALYSIS_METRICS}"))
            .into(),
        Spatial3DView::new("trajectories by local KITTI error (green low, red high)")
            .with_origin(format!("/{LOCAL_ERROR}"))
            .into(),
        BarChartView::new("KITTI t_rel (%) and r_rel (deg/100 m) per segment length (m)")
            .with_origin("/segment_errors")
            .into(),
        TextLogView::new("events")
            .with_origin(format!("/{DEGRADATION_EVENTS}"))
            .into(),
    ];
    for name in masked_models {
        tabs.push(
            Spatial2DView::new(format!("{name} mask (features x frames)"))
                .with_origin(format!("/{}", mask_heatmap(name)))
                .into(),
        );
        for motion in ["rotation", "translation"] {
            tabs.push(
                Horizontal::new([
                    Spatial2DView::new(format!("{name} rate vs {motion}"))
                        .with_origin(format!("/correlation/{name}/{motion}/scatter"))
                        .into(),
                    BarChartView::new(format!("{name} rate per {motion} bin"))
                        .with_origin(format!("/correlation/{name}/{motion}/binned"))
                        .into(),
                ])
                .into(),
            );
        }
    }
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
            Tabs::new(tabs).into(),
        ])
        .into(),
    ]))
}

type LogResult<T = ()> = Result<T, Box<dyn std::error::Error + Send + Sync>>;

/// A model as the `run` property records it: its descriptor and its whole config.
#[derive(serde::Serialize)]
struct RecordedModel<'a> {
    #[serde(flatten)]
    model: crate::pipeline::ModelDescriptor,
    config: &'a crate::model::ModelConfig,
}

/// The recording's name and its `run` property: versions, sequence, degradation, seeds, models.
fn log_properties(
    rec: &rerun::RecordingStream,
    ctx: &RunContext,
    models: &[ModelRunner],
) -> LogResult {
    let (sequence_name, degrade) = (ctx.sequence_name, ctx.degrade);
    rec.send_recording_name(format!("selectfusion: {sequence_name}"))?;
    let props = serde_json::json!({
        "tool_version": env!("CARGO_PKG_VERSION"),
        "rerun_version": "0.36.3",
        "sequence": sequence_name,
        "degradation": degrade,
        "seeds": {"degradation": degrade.seed, "inference": ctx.inference_seed},
        "images": ctx.images,
        "models": models.iter().map(|m| RecordedModel { model: m.descriptor(), config: m.config() }).collect::<Vec<_>>(),
    });
    rec.send_property(
        "run",
        &rerun::TextDocument::new(serde_json::to_string_pretty(&props)?)
            .with_media_type(rerun::MediaType::markdown()),
    )?;
    Ok(())
}

/// The camera frustum: the image's pinhole, sized to the recorded image (its resolution may
/// differ from the calibration's when frames were rendered, resized or recorded scaled).
fn log_pinhole(
    rec: &rerun::RecordingStream,
    k: &crate::sensors::CameraIntrinsics,
    (w, h): (u32, u32),
) -> LogResult {
    let (w, h) = (w as f32, h as f32);
    let (sx, sy) = (w / k.width as f32, h / k.height as f32);
    rec.log_static(
        WORLD_CAMERA,
        &rerun::Pinhole::from_focal_length_and_resolution(
            [k.fx as f32 * sx, k.fy as f32 * sy],
            [w, h],
        )
        .with_principal_point([k.cx as f32 * sx, k.cy as f32 * sy])
        .with_image_plane_distance(2.0),
    )?;
    Ok(())
}

/// Each frame's position on the three timelines, for the columnar series.
#[derive(Default)]
struct Clock {
    frames: Vec<i64>,
    seconds: Vec<f64>,
    distances_cm: Vec<i64>,
}

impl Clock {
    /// The three timelines' columns; clones share their buffers, so every series logged at the
    /// end of a run reads one copy of the run's times.
    fn columns(&self) -> [rerun::TimeColumn; 3] {
        timelines(&self.frames, &self.seconds, &self.distances_cm)
    }
}

/// Static trajectories (ground truth, each model), and each model's errors and selection
/// rates as columnar series.
fn log_trajectories_and_series(
    rec: &rerun::RecordingStream,
    results: &[FrameRecord],
    models: &[ModelRunner],
    clock: &[rerun::TimeColumn; 3],
) -> LogResult {
    let gt: Vec<[f32; 3]> = crate::analysis::reference_poses(results)
        .unwrap_or_default()
        .iter()
        .map(p3)
        .collect();
    rec.log_static(
        WORLD_GROUND_TRUTH,
        &rerun::LineStrips3D::new([gt]).with_colors([rerun::Color::from_rgb(240, 240, 240)]),
    )?;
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
        let (terr, rerr): (Vec<f64>, Vec<f64>) = results.iter().map(|r| r.pose_error(i)).unzip();
        rec.send_columns(
            error_series(&m.name, "translation"),
            clock.clone(),
            rerun::Scalars::new(terr).columns_of_unit_batches()?,
        )?;
        rec.send_columns(
            error_series(&m.name, "rotation"),
            clock.clone(),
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
                    clock.clone(),
                    rerun::Scalars::new(rates).columns_of_unit_batches()?,
                )?;
            }
        }
    }
    Ok(())
}

/// Per model: the KITTI errors per segment length as bar charts, and the trajectory coloured by
/// the local error (each step by the mean translation error of the segments that start at the
/// last segment start before it). Nothing where no segment of `kitti`'s lengths fits.
pub(crate) fn log_segment_errors(
    rec: &rerun::RecordingStream,
    results: &[FrameRecord],
    models: &[ModelRunner],
    kitti: &crate::eval::KittiConfig,
) -> LogResult {
    let Some(reference) = crate::analysis::reference_poses(results) else {
        return Ok(());
    };
    let mut local: Vec<(usize, Vec<Pose>, Vec<f64>)> = Vec::new();
    for (i, m) in models.iter().enumerate() {
        let estimate = crate::analysis::estimate_poses(results, i, reference[0]);
        let Some(errors) = crate::eval::kitti_errors(&reference, &estimate, kitti) else {
            continue;
        };
        let lengths: Vec<f64> = errors.per_length.iter().map(|p| p.0).collect();
        let c = COLOURS[i % COLOURS.len()];
        for (kind, values) in [
            (
                "t_rel",
                errors.per_length.iter().map(|p| p.1).collect::<Vec<_>>(),
            ),
            ("r_rel", errors.per_length.iter().map(|p| p.2).collect()),
        ] {
            rec.log_static(
                segment_errors(&m.name, kind),
                &rerun::BarChart::new(values)
                    .with_abscissa(lengths.clone())
                    .with_color(rerun::Color::from_rgb(c[0], c[1], c[2])),
            )?;
        }
        // Mean translation error (percent) of the segments starting at each frame.
        let mut by_start: std::collections::BTreeMap<usize, (f64, usize)> = Default::default();
        for s in &errors.all {
            let e = by_start.entry(s.first_frame).or_default();
            e.0 += 100.0 * s.t_err_per_m;
            e.1 += 1;
        }
        let mut per_frame = vec![f64::NAN; estimate.len()];
        let mut current = f64::NAN;
        for (k, v) in per_frame.iter_mut().enumerate() {
            if let Some((sum, n)) = by_start.get(&k) {
                current = sum / *n as f64;
            }
            *v = current;
        }
        local.push((i, estimate, per_frame));
    }
    let mut all: Vec<f64> = local
        .iter()
        .flat_map(|(_, _, v)| v.iter().copied())
        .filter(|v| v.is_finite())
        .collect();
    if all.is_empty() {
        return Ok(());
    }
    all.sort_by(f64::total_cmp);
    let top = all[(all.len() * 95 / 100).min(all.len() - 1)].max(1e-9);
    rec.log_static(LOCAL_ERROR, &rerun::ViewCoordinates::RIGHT_HAND_Z_UP())?;
    for (i, estimate, per_frame) in local {
        let points: Vec<[f32; 3]> = estimate.iter().map(p3).collect();
        let (mut steps, mut colours) = (Vec::new(), Vec::new());
        for (k, w) in points.windows(2).enumerate() {
            let e = per_frame[k];
            if !e.is_finite() {
                continue;
            }
            let t = (e / top).clamp(0.0, 1.0) as f32;
            steps.push([w[0], w[1]]);
            colours.push(rerun::Color::from_rgb(
                (255.0 * t) as u8,
                (255.0 * (1.0 - t)) as u8,
                60,
            ));
        }
        rec.log_static(
            local_error_trajectory(&models[i].name),
            &rerun::LineStrips3D::new(steps).with_colors(colours),
        )?;
    }
    Ok(())
}

/// A 0/1 lane per degradation type that occurred.
fn log_degradation_lanes(
    rec: &rerun::RecordingStream,
    results: &[FrameRecord],
    clock: &[rerun::TimeColumn; 3],
) -> LogResult {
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
            clock.clone(),
            rerun::Scalars::new(lane).columns_of_unit_batches()?,
        )?;
    }
    Ok(())
}

/// Frame, sensor-time and distance columns of per-frame series (so rates and errors plot
/// against any of the three).
fn timelines(frames: &[i64], seconds: &[f64], distances_cm: &[i64]) -> [rerun::TimeColumn; 3] {
    [
        rerun::TimeColumn::new_sequence(TIMELINE_FRAME, frames.to_vec()),
        rerun::TimeColumn::new_duration_secs(TIMELINE_TIME, seconds.to_vec()),
        rerun::TimeColumn::new_sequence(TIMELINE_DISTANCE, distances_cm.to_vec()),
    ]
}

/// Points coloured by range (near: yellow, far: blue), every `LIDAR_POINT_STRIDE`-th point.
fn lidar_points(scan: &crate::sensors::LidarScan) -> rerun::Points3D {
    let pts: Vec<[f32; 3]> = scan
        .points_in_lidar
        .iter()
        .step_by(LIDAR_POINT_STRIDE)
        .copied()
        .collect();
    let colours: Vec<rerun::Color> = pts
        .iter()
        .map(|p| {
            let r = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
            let f = (r / 40.0).clamp(0.0, 1.0);
            rerun::Color::from_rgb(
                (250.0 * (1.0 - f)) as u8,
                (220.0 * (1.0 - f) + 80.0 * f) as u8,
                (40.0 + 200.0 * f) as u8,
            )
        })
        .collect();
    rerun::Points3D::new(pts)
        .with_colors(colours)
        .with_radii([0.05f32])
}

/// A grey image as PNG bytes.
fn png_l8(pixels: &[u8], width: u32, height: u32) -> LogResult<Vec<u8>> {
    use image::ImageEncoder;
    let mut png = Vec::new();
    image::codecs::png::PngEncoder::new(&mut png).write_image(
        pixels,
        width,
        height,
        image::ExtendedColorType::L8,
    )?;
    Ok(png)
}

/// Per masked model: the mask as a features x frames heatmap (a PNG), and the selection rates against
/// rotation and translation per frame as scatter plots (x: motion, y: rate, drawn upwards) and
/// binned bar charts (the paper's correlation figure).
fn log_masks(
    rec: &rerun::RecordingStream,
    results: &[FrameRecord],
    models: &[ModelRunner],
) -> LogResult {
    for (i, m) in models.iter().enumerate() {
        let masks: Vec<&crate::pipeline::MaskLevels> = results
            .iter()
            .filter_map(|r| r.models[i].mask.as_ref())
            .collect();
        if masks.len() != results.len() || masks.is_empty() {
            continue;
        }
        let (frames, features) = (masks.len(), masks[0].len());
        let mut pixels = vec![0u8; frames * features];
        for (x, mask) in masks.iter().enumerate() {
            for (y, level) in mask.iter().enumerate().take(features) {
                pixels[y * frames + x] = level;
            }
        }
        // PNG, lossless: a long run's heatmap is megabytes of raw levels that the recording's
        // encoder would copy several times over; the levels of a hard mask compress to little.
        let png = png_l8(&pixels, frames as u32, features as u32)?;
        drop(pixels);
        rec.log_static(
            mask_heatmap(&m.name),
            &rerun::EncodedImage::from_file_contents(png).with_media_type(rerun::MediaType::png()),
        )?;
        let names: Vec<&str> = m.config().modalities().iter().map(|x| x.name()).collect();
        let Some(corr) = crate::analysis::masks::motion_correlation(results, i, &names) else {
            continue;
        };
        let motion: Vec<(f64, f64, &Vec<f32>)> = results
            .iter()
            .filter_map(|r| {
                let motion = r.pair.motion()?;
                Some((
                    motion.rotation_deg,
                    motion.translation_m,
                    r.models[i].selection_rates.as_ref()?,
                ))
            })
            .collect();
        for (k, md) in names.iter().enumerate() {
            let c = COLOURS[k % COLOURS.len()];
            for (kind, scale, curve) in [
                ("rotation", 100.0 / 5.0, &corr.by_rotation),
                ("translation", 100.0 / 2.0, &corr.by_translation),
            ] {
                // 2D views draw y downwards: a rate r sits at y = 100 (1 - r), so higher rates
                // are higher on screen; x is 20 units per degree or 50 per metre.
                let pts: Vec<[f32; 2]> = motion
                    .iter()
                    .map(|(rot, trans, rates)| {
                        let x = if kind == "rotation" { *rot } else { *trans };
                        [(x * scale) as f32, 100.0 * (1.0 - rates[k])]
                    })
                    .collect();
                rec.log_static(
                    correlation_scatter(&m.name, kind, md),
                    &rerun::Points2D::new(pts)
                        .with_colors([rerun::Color::from_rgb(c[0], c[1], c[2])])
                        .with_radii([0.8f32]),
                )?;
                let bars: Vec<f64> = curve.rates[k].iter().map(|v| v.unwrap_or(0.0)).collect();
                rec.log_static(
                    correlation_binned(&m.name, kind, md),
                    &rerun::BarChart::new(bars)
                        .with_abscissa(curve.bin_lo.clone())
                        .with_color(rerun::Color::from_rgb(c[0], c[1], c[2])),
                )?;
            }
        }
    }
    Ok(())
}
