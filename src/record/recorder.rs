//! [`RunRecorder`]: a recording written while the run loop runs. Each frame's image, poses,
//! LIDAR points and degradation events go out as the frame passes (nothing per frame is kept
//! but its clock position); trajectories, series, masks and metrics are logged at the end from
//! the light per-frame results.

use super::images::{ImageOptions, RecordedImage, depth_millimetres};
use super::{
    CAMERA_DEPTH, CAMERA_IMAGE, Clock, DEGRADATION_EVENTS, LIDAR_FRAME_STRIDE, LogResult,
    RecordError, RecordSink, TIMELINE_DISTANCE, TIMELINE_FRAME, TIMELINE_TIME, WORLD_CAMERA,
    WORLD_GROUND_TRUTH_POSE, WORLD_LIDAR, WORLD_LIDAR_POINTS, default_blueprint, lidar_points,
    strategy_pose, transform,
};
use crate::analysis::ModelMetrics;
use crate::degrade::DegradeConfig;
use crate::geometry::Pose;
use crate::pipeline::{FrameRecord, FrameResult, FrameSink, ModelFrame, ModelRunner};
use crate::sensors::Calibration;
use std::path::PathBuf;

/// How a file recording batches rows into chunks: by size alone (256 KiB, about three camera
/// images at 1241x376 or nine at 192x64), not by the SDK's 200 ms tick, so a recording holds
/// the same chunks however fast the run goes and the footer's chunk index stays small (a
/// slower run on the tick wrote several chunks per frame pair, each kept in the index until
/// the file closes); back-pressure at 4 MiB in flight instead of 100 MiB. Live viewers keep
/// the SDK's defaults.
pub const FILE_BATCHING: rerun::log::ChunkBatcherConfig = rerun::log::ChunkBatcherConfig {
    flush_tick: std::time::Duration::from_secs(3600),
    flush_num_bytes: 256 * 1024,
    max_bytes_in_flight: 4 * 1024 * 1024,
    ..rerun::log::ChunkBatcherConfig::DEFAULT
};

/// What a run recording shows besides the frames: the sequence's name and calibration, the
/// degradations, the seeds and how images are recorded.
pub struct RunContext<'a> {
    /// Sequence name.
    pub sequence_name: &'a str,
    /// Calibration (camera intrinsics and mounting for the frustum, LIDAR mounting).
    pub calibration: &'a Calibration,
    /// Degradation config.
    pub degrade: &'a DegradeConfig,
    /// Seed of inference-time hard-mask noise (the degradation seed is in `degrade`).
    pub inference_seed: u64,
    /// How camera and depth images are recorded.
    pub images: ImageOptions,
    /// Segment lengths of the KITTI errors per segment length and of the local errors that
    /// colour the trajectories (the run's metrics use the same).
    pub kitti: crate::eval::KittiConfig,
}

/// A recording being written frame by frame. A file sink writes `<path>.tmp`, renamed to the
/// path by [`RunRecorder::finish`]; a recorder dropped unfinished removes its temporary file.
pub struct RunRecorder {
    rec: rerun::RecordingStream,
    sink: RecordSink,
    /// The temporary file of a file sink, until it is renamed.
    tmp: Option<PathBuf>,
    calibration: Calibration,
    images: ImageOptions,
    kitti: crate::eval::KittiConfig,
    model_names: Vec<String>,
    clock: Clock,
    t0_ns: Option<i64>,
    distance_cm: i64,
    last_gt: Option<Pose>,
    pinhole_logged: bool,
}

impl RunRecorder {
    /// Opens the sink and logs what is known before the first frame (properties, coordinates).
    pub fn start(
        sink: &RecordSink,
        ctx: &RunContext,
        models: &[ModelRunner],
    ) -> Result<Self, RecordError> {
        ctx.images.validate().map_err(|e| RecordError::Rerun {
            path: sink.describe(),
            source: e.into(),
        })?;
        let masked: Vec<String> = models
            .iter()
            .filter(|m| m.config().kind.has_mask())
            .map(|m| m.name.clone())
            .collect();
        let builder = rerun::RecordingStreamBuilder::new("selectfusion")
            .with_default_blueprint(default_blueprint(&masked));
        let err = |e: Box<dyn std::error::Error + Send + Sync>| RecordError::Rerun {
            path: sink.describe(),
            source: e,
        };
        let (rec, tmp) = match sink {
            RecordSink::File(path) => {
                let tmp = crate::atomic_file::tmp_path(path);
                let rec = builder
                    .batcher_config(FILE_BATCHING)
                    .save(&tmp)
                    .map_err(|e| err(e.into()))?;
                (rec, Some(tmp))
            }
            RecordSink::Spawn => (builder.spawn().map_err(|e| viewer(sink, e))?, None),
            RecordSink::Connect(url) => (
                builder
                    .connect_grpc_opts(url.clone())
                    .map_err(|e| viewer(sink, e))?,
                None,
            ),
        };
        let recorder = Self {
            rec,
            sink: sink.clone(),
            tmp,
            calibration: ctx.calibration.clone(),
            images: ctx.images,
            kitti: ctx.kitti.clone(),
            model_names: models.iter().map(|m| m.name.clone()).collect(),
            clock: Clock::default(),
            t0_ns: None,
            distance_cm: 0,
            last_gt: None,
            pinhole_logged: false,
        };
        super::log_properties(&recorder.rec, ctx, models).map_err(err)?;
        recorder
            .rec
            .log_static("world", &rerun::ViewCoordinates::RIGHT_HAND_Z_UP())
            .map_err(|e| err(e.into()))?;
        Ok(recorder)
    }

    fn error(&self, source: Box<dyn std::error::Error + Send + Sync>) -> RecordError {
        RecordError::Rerun {
            path: self.sink.describe(),
            source,
        }
    }

    /// Logs one frame pair, encoding its camera image as the options say.
    pub fn log_frame(&mut self, r: &FrameResult) -> Result<(), RecordError> {
        let image = match &r.pair.curr.image {
            Some(img) => {
                Some(RecordedImage::encode(img, &self.images).map_err(|e| self.error(e.into()))?)
            }
            None => None,
        };
        let frame = FrameParts {
            pair: &r.pair.stamps(),
            applied: &r.applied,
            models: &r.models,
            depth: r.pair.curr.depth.as_ref(),
            lidar: r.pair.curr.lidar.as_ref(),
        };
        self.log_frame_inner(&frame, image.as_ref())
            .map_err(|e| self.error(e))
    }

    /// Logs one kept frame pair (no depth or LIDAR left) with its camera image already encoded
    /// (the panel keeps encoded images, not frames).
    pub fn log_record_with_image(
        &mut self,
        r: &FrameRecord,
        image: Option<&RecordedImage>,
    ) -> Result<(), RecordError> {
        let frame = FrameParts {
            pair: &r.pair,
            applied: &r.applied,
            models: &r.models,
            depth: None,
            lidar: None,
        };
        self.log_frame_inner(&frame, image)
            .map_err(|e| self.error(e))
    }

    fn log_frame_inner(&mut self, r: &FrameParts, image: Option<&RecordedImage>) -> LogResult {
        let rec = &self.rec;
        let t0 = *self.t0_ns.get_or_insert(r.pair.prev.t_ns);
        if self.clock.frames.is_empty() {
            self.last_gt = r.pair.world_from_prev;
        }
        if let (Some(a), Some(b)) = (self.last_gt, r.pair.world_from_curr) {
            self.distance_cm +=
                ((b.translation.vector - a.translation.vector).norm() * 100.0) as i64;
        }
        self.last_gt = r.pair.world_from_curr;
        let k = r.pair.curr.index as i64;
        let seconds = (r.pair.curr.t_ns - t0) as f64 * 1e-9;
        rec.set_time_sequence(TIMELINE_FRAME, k);
        rec.set_duration_secs(TIMELINE_TIME, seconds);
        rec.set_time_sequence(TIMELINE_DISTANCE, self.distance_cm);
        self.clock.frames.push(k);
        self.clock.seconds.push(seconds);
        self.clock.distances_cm.push(self.distance_cm);
        if let Some(img) = image {
            if !self.pinhole_logged
                && let Some(k) = &self.calibration.camera
            {
                super::log_pinhole(rec, k, img.size())?;
                self.pinhole_logged = true;
            }
            rec.log(CAMERA_IMAGE, img.to_rerun().as_ref())?;
        }
        if let (Some(depth), Some(scale)) = (r.depth, self.images.depth_scale) {
            let (mm, size) = depth_millimetres(depth, scale);
            rec.log(
                CAMERA_DEPTH,
                &rerun::DepthImage::from_gray16(bytemuck_u16(&mm), size).with_meter(1000.0),
            )?;
        }
        self.log_poses_and_events(r)
    }

    fn log_poses_and_events(&self, r: &FrameParts) -> LogResult {
        let (rec, calib) = (&self.rec, &self.calibration);
        if let Some(gt) = &r.pair.world_from_curr {
            rec.log(WORLD_GROUND_TRUTH_POSE, &transform(gt))?;
            if calib.camera.is_some() {
                rec.log(WORLD_CAMERA, &transform(&(gt * calib.body_from_camera)))?;
            }
            if let (Some(scan), Some(body_from_lidar)) = (r.lidar, calib.body_from_lidar)
                && r.pair.curr.index.is_multiple_of(LIDAR_FRAME_STRIDE)
            {
                rec.log(WORLD_LIDAR, &transform(&(gt * body_from_lidar)))?;
                rec.log(WORLD_LIDAR_POINTS, &lidar_points(scan))?;
            }
        }
        for (name, mf) in self.model_names.iter().zip(r.models) {
            rec.log(strategy_pose(name), &transform(&mf.world_from_body))?;
        }
        if !r.applied.is_empty() {
            let text: Vec<String> = r
                .applied
                .iter()
                .map(|a| format!("{} (severity {})", a.kind.name(), a.severity))
                .collect();
            rec.log(
                DEGRADATION_EVENTS,
                &rerun::TextLog::new(format!("frame {}: {}", r.pair.curr.index, text.join(", "))),
            )?;
        }
        Ok(())
    }

    /// Logs what needs the whole run (trajectories, error and rate series, masks, degradation
    /// lanes, the metrics table) from the run's results (with or without sensor data), flushes,
    /// and renames a file into place.
    pub fn finish(
        mut self,
        results: &[FrameRecord],
        models: &[ModelRunner],
        metrics: &[ModelMetrics],
    ) -> Result<(), RecordError> {
        self.finish_inner(results, models, metrics)
            .map_err(|e| self.error(e))?;
        self.rec
            .flush_blocking()
            .map_err(|e| self.error(e.into()))?;
        if let (Some(tmp), RecordSink::File(path)) = (self.tmp.take(), &self.sink) {
            // The stream holds the file open until it is dropped; dropping it first makes sure
            // every byte is on disk before the rename.
            let rec = std::mem::replace(&mut self.rec, rerun::RecordingStream::disabled());
            drop(rec);
            std::fs::rename(&tmp, path).map_err(|e| self.error(e.into()))?;
        }
        Ok(())
    }

    fn finish_inner(
        &self,
        results: &[FrameRecord],
        models: &[ModelRunner],
        metrics: &[ModelMetrics],
    ) -> LogResult {
        if results.is_empty() {
            return Ok(());
        }
        let clock = self.clock.columns();
        super::log_trajectories_and_series(&self.rec, results, models, &clock)?;
        super::log_segment_errors(&self.rec, results, models, &self.kitti)?;
        super::log_masks(&self.rec, results, models)?;
        super::log_degradation_lanes(&self.rec, results, &clock)?;
        let doc = crate::analysis::metrics_table(metrics).to_markdown();
        self.rec.log_static(
            super::ANALYSIS_METRICS,
            &rerun::TextDocument::new(doc).with_media_type(rerun::MediaType::markdown()),
        )?;
        Ok(())
    }
}

/// What one frame pair's logging reads, from a whole result or a kept record.
struct FrameParts<'a> {
    pair: &'a crate::data::PairStamps,
    applied: &'a [crate::degrade::Applied],
    models: &'a [ModelFrame],
    depth: Option<&'a crate::sensors::DepthImage>,
    lidar: Option<&'a crate::sensors::LidarScan>,
}

impl Drop for RunRecorder {
    fn drop(&mut self) {
        if let Some(tmp) = self.tmp.take() {
            let rec = std::mem::replace(&mut self.rec, rerun::RecordingStream::disabled());
            drop(rec);
            let _ = std::fs::remove_file(tmp);
        }
    }
}

impl FrameSink for RunRecorder {
    fn frame(&mut self, r: &FrameResult) -> Result<(), Box<dyn std::error::Error + Send + Sync>> {
        Ok(self.log_frame(r)?)
    }
}

fn viewer(sink: &RecordSink, source: rerun::RecordingStreamError) -> RecordError {
    RecordError::Viewer {
        path: sink.describe(),
        source,
    }
}

/// Little-endian bytes of 16-bit samples (Rerun's gray16 buffer).
fn bytemuck_u16(v: &[u16]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}
