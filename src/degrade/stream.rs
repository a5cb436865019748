//! Applying a [`DegradeConfig`] to a sequence lazily, frame pair by frame pair.

use super::image as img;
use super::sensors_extra as sx;
use super::{BlurModel, Degradation, DegradeConfig, SeverityMode, TemporalModel};
use crate::data::{
    DataError, Frame, FramePair, PairingConfig, Result, Sequence, resample_imu_window,
};
use crate::geometry::Pose;
use crate::rng::rng_for;
use crate::sensors::{ImuSample, RangeProjection};
use nalgebra::Vector3;
use rand::Rng;
use serde::Serialize;
use std::sync::Arc;

/// What a degradation did, with its drawn parameters.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "type", rename_all = "kebab-case")]
pub enum Detail {
    /// Nothing to add (missing image, zeroed window, frozen or dropped frame).
    None,
    /// An occluded rectangle, pixels.
    Patch {
        /// Left.
        x: u32,
        /// Top.
        y: u32,
        /// Width.
        width: u32,
        /// Height.
        height: u32,
    },
    /// Ego-motion blur: exposure fraction of the frame period and the largest displacement.
    Exposure {
        /// Exposure / frame period.
        fraction: f64,
        /// Largest image displacement during the exposure, pixels.
        max_shift_px: f64,
    },
    /// Box blur side, pixels.
    BoxBlur {
        /// Side.
        side_px: usize,
    },
    /// A scalar parameter (noise sigma, gain, fraction, scale...), named by the type's docs.
    Value {
        /// The value.
        value: f64,
    },
    /// The fixed gyroscope bias of the IMU noise, rad/s.
    GyroBias {
        /// Bias per axis.
        bias_rad_per_s: [f64; 3],
    },
    /// A camera-IMU rotation.
    Rotation {
        /// Unit axis.
        axis: [f64; 3],
        /// Angle, degrees.
        angle_deg: f64,
    },
    /// A time shift of the IMU window relative to the images, nanoseconds.
    TimeShift {
        /// Shift (IMU times = image times + shift).
        shift_ns: i64,
    },
    /// Samples or points removed or zeroed.
    Count {
        /// How many.
        count: usize,
    },
}

/// One degradation applied to a frame pair.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Applied {
    /// The type.
    pub kind: Degradation,
    /// The severity used (1-5).
    pub severity: u8,
    /// The frame it was drawn for (the pair's later frame for IMU and stream types).
    pub frame: usize,
    /// Parameters drawn.
    pub detail: Detail,
}

/// A frame pair after degradation, with what was applied to its later frame and its IMU window.
#[derive(Debug, Clone)]
pub struct DegradedPair {
    /// The degraded pair (ground truth is never degraded).
    pub pair: FramePair,
    /// What was applied, in application order.
    pub applied: Vec<Applied>,
}

impl DegradedPair {
    /// Whether a type is active on this pair.
    pub fn has(&self, kind: Degradation) -> bool {
        self.applied.iter().any(|a| a.kind == kind)
    }
}

/// Applies a config to frames and IMU windows of one sequence.
pub struct Degrader<'a> {
    seq: &'a dyn Sequence,
    cfg: DegradeConfig,
    /// Beam layout used by `lidar-beam-dropout`: the sequence's, or the 32-beam layout where
    /// the sequence does not say.
    pub lidar_projection: RangeProjection,
    gyro_drift_dir: Vector3<f64>,
    accel_drift_dir: Vector3<f64>,
}

fn unit_vector(rng: &mut impl Rng) -> Vector3<f64> {
    loop {
        let v = Vector3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        );
        let n = v.norm();
        if n > 0.1 && n <= 1.0 {
            return v / n;
        }
    }
}

impl<'a> Degrader<'a> {
    /// A degrader for `seq` (the config must be valid: see [`DegradeConfig::validate`]).
    pub fn new(seq: &'a dyn Sequence, cfg: DegradeConfig) -> Self {
        let mut r = rng_for(cfg.seed, "imu-bias-drift/direction", 0);
        Self {
            seq,
            lidar_projection: seq.info().calibration.lidar_layout_or_default(),
            gyro_drift_dir: unit_vector(&mut r),
            accel_drift_dir: unit_vector(&mut r),
            cfg,
        }
    }

    /// The config in use.
    pub fn config(&self) -> &DegradeConfig {
        &self.cfg
    }

    /// Replaces the config (takes effect on the next frame processed).
    pub fn set_config(&mut self, cfg: DegradeConfig) {
        self.cfg = cfg;
    }

    /// The severity of `kind` at `frame`, or `None` when it is not drawn there.
    pub fn active(&self, kind: Degradation, frame: usize) -> Option<u8> {
        let spec = self.cfg.spec(kind)?;
        if spec.probability <= 0.0 {
            return None;
        }
        if spec.frames.is_some_and(|[a, b]| frame < a || frame > b) {
            return None;
        }
        let mut r = rng_for(
            self.cfg.seed,
            &format!("schedule/{}", kind.name()),
            frame as u64,
        );
        if r.random::<f64>() >= spec.probability {
            return None;
        }
        Some(match spec.severity_mode {
            SeverityMode::Static => spec.severity,
            SeverityMode::Random => r.random_range(1..=spec.severity),
            SeverityMode::Ramp => {
                let [a, b] = spec.frames.unwrap_or([0, frame]);
                let half = ((b - a) as f64 / 2.0).max(1e-9);
                let x = 1.0 - ((frame as f64 - a as f64 - half).abs() / half).min(1.0);
                (1.0 + x * (spec.severity as f64 - 1.0)).round() as u8
            }
        })
    }

    fn rng(&self, kind: Degradation, frame: usize) -> rand_chacha::ChaCha8Rng {
        rng_for(
            self.cfg.seed,
            &format!("apply/{}", kind.name()),
            frame as u64,
        )
    }

    fn camera_pose_at(&self, t_ns: i64) -> Option<Pose> {
        let world_from_body = self.seq.ground_truth_at(t_ns, 500_000_000)?;
        Some(world_from_body * self.seq.info().calibration.body_from_camera)
    }

    /// Degrades the image, depth and LIDAR of a frame. `prev_image` is the image delivered for
    /// the previous frame (what a frozen camera repeats).
    pub fn degrade_frame(
        &self,
        frame: &Frame,
        prev_image: Option<&crate::sensors::Image>,
    ) -> (Frame, Vec<Applied>) {
        let mut out = frame.clone();
        let mut applied = Vec::new();
        if let Some(image) = out.image.as_mut() {
            self.degrade_image(image, frame, prev_image, &mut applied);
        }
        if let Some(depth) = out.depth.as_mut() {
            self.degrade_depth(depth, frame.index, &mut applied);
        }
        if let Some(scan) = out.lidar.as_mut() {
            self.degrade_scan(scan, frame.index, &mut applied);
        }
        (out, applied)
    }

    /// The camera image's degradations: a frozen frame repeats the previous image; a missing
    /// one is black; otherwise occlusion, blur, noise, brightness, darkness in that order.
    fn degrade_image(
        &self,
        image: &mut crate::sensors::Image,
        frame: &Frame,
        prev_image: Option<&crate::sensors::Image>,
        applied: &mut Vec<Applied>,
    ) {
        let k = frame.index;
        let mut note = noter(applied, k);
        use Degradation::*;
        if let (Some(s), Some(prev)) = (self.active(FrozenFrame, k), prev_image) {
            *image = prev.clone();
            note(FrozenFrame, s, Detail::None);
        }
        if let Some(s) = self.active(MissingImage, k) {
            image.data.fill(0);
            note(MissingImage, s, Detail::None);
        } else {
            if let Some(s) = self.active(Occlusion, k) {
                let (x, y, width, height) =
                    img::occlude(image, Occlusion.magnitude(s), &mut self.rng(Occlusion, k));
                note(
                    Occlusion,
                    s,
                    Detail::Patch {
                        x,
                        y,
                        width,
                        height,
                    },
                );
            }
            if let Some(s) = self.active(Blur, k) {
                let detail = self.blur(image, frame, s);
                note(Blur, s, detail);
            }
            if let Some(s) = self.active(ImageNoise, k) {
                let sigma = ImageNoise.magnitude(s);
                img::add_noise(image, sigma, &mut self.rng(ImageNoise, k));
                note(ImageNoise, s, Detail::Value { value: sigma });
            }
            if let Some(s) = self.active(Brightness, k) {
                let gain = 1.0 + Brightness.magnitude(s);
                img::apply_gain(image, gain, 1.0);
                note(Brightness, s, Detail::Value { value: gain });
            }
            if let Some(s) = self.active(Darkness, k) {
                let gain = 1.0 / (1.0 + Darkness.magnitude(s));
                img::apply_gain(image, gain, 1.0 + Darkness.magnitude(s) * 0.5);
                note(Darkness, s, Detail::Value { value: gain });
            }
        }
    }

    /// Holes and noise in the depth image.
    fn degrade_depth(
        &self,
        depth: &mut crate::sensors::DepthImage,
        k: usize,
        applied: &mut Vec<Applied>,
    ) {
        let mut note = noter(applied, k);
        use Degradation::*;
        if let Some(s) = self.active(DepthHoles, k) {
            let f = sx::depth_holes(depth, DepthHoles.magnitude(s), &mut self.rng(DepthHoles, k));
            note(DepthHoles, s, Detail::Value { value: f });
        }
        if let Some(s) = self.active(DepthNoise, k) {
            sx::depth_noise(depth, DepthNoise.magnitude(s), &mut self.rng(DepthNoise, k));
            note(
                DepthNoise,
                s,
                Detail::Value {
                    value: DepthNoise.magnitude(s),
                },
            );
        }
    }

    /// Point dropout, beam dropout and range noise in the LIDAR scan.
    fn degrade_scan(
        &self,
        scan: &mut crate::sensors::LidarScan,
        k: usize,
        applied: &mut Vec<Applied>,
    ) {
        let mut note = noter(applied, k);
        use Degradation::*;
        if let Some(s) = self.active(LidarPointDropout, k) {
            let before = scan.points_in_lidar.len();
            sx::lidar_point_dropout(
                scan,
                LidarPointDropout.magnitude(s),
                &mut self.rng(LidarPointDropout, k),
            );
            note(
                LidarPointDropout,
                s,
                Detail::Count {
                    count: before - scan.points_in_lidar.len(),
                },
            );
        }
        if let Some(s) = self.active(LidarBeamDropout, k) {
            let n = sx::lidar_beam_dropout(
                scan,
                &self.lidar_projection,
                LidarBeamDropout.magnitude(s),
                &mut self.rng(LidarBeamDropout, k),
            );
            note(LidarBeamDropout, s, Detail::Count { count: n });
        }
        if let Some(s) = self.active(LidarNoise, k) {
            sx::lidar_range_noise(scan, LidarNoise.magnitude(s), &mut self.rng(LidarNoise, k));
            note(
                LidarNoise,
                s,
                Detail::Value {
                    value: LidarNoise.magnitude(s),
                },
            );
        }
    }

    fn blur(&self, image: &mut crate::sensors::Image, frame: &Frame, severity: u8) -> Detail {
        let times = self.seq.frame_times_ns();
        let period = match frame.index {
            0 => times.get(1).map(|t| t - times[0]),
            k => times.get(k).map(|t| t - times[k - 1]),
        }
        .unwrap_or(100_000_000);
        let fraction = Degradation::Blur.magnitude(severity);
        let ego = self.cfg.blur == BlurModel::EgoMotion;
        let cam = self.seq.info().calibration.camera.clone();
        let t_end = frame.t_ns;
        let t_start = t_end - (fraction * period as f64) as i64;
        if let (true, Some(cam), Some(end), Some(start)) = (
            ego,
            cam,
            self.camera_pose_at(t_end),
            self.camera_pose_at(t_start),
        ) {
            let end_from_start = end.inverse() * start;
            let depth = frame
                .depth
                .as_ref()
                .filter(|d| d.width == image.width && d.height == image.height)
                .map(|d| d.depth_m.as_slice());
            let max_shift_px = img::ego_motion_blur(image, &cam, depth, &end_from_start);
            Detail::Exposure {
                fraction,
                max_shift_px,
            }
        } else {
            // The authors' 15x15 at 512 px width, scaled with the image and the severity.
            let side_px =
                ((15.0 * image.width as f64 / 512.0 * fraction / 0.35).round() as usize).max(3) | 1;
            img::box_blur_salt_pepper(
                image,
                side_px,
                0.004,
                &mut self.rng(Degradation::Blur, frame.index),
            );
            Detail::BoxBlur { side_px }
        }
    }

    /// The IMU window between `prev` and `curr` after degradation (keyed on `curr.index`),
    /// resampled from the raw stream so shifts and dropped samples are real.
    pub fn imu_window(
        &self,
        prev: &Frame,
        curr: &Frame,
        pairing: &PairingConfig,
    ) -> Result<(Vec<ImuSample>, Vec<Applied>)> {
        let k = curr.index;
        let mut applied = Vec::new();
        if self.seq.imu_count() == 0 {
            return Ok((Vec::new(), applied));
        }
        let mut times = pairing.imu_window.sample_times_ns(prev.t_ns, curr.t_ns);
        self.shift_window(&mut times, k, &mut applied);
        let mut window = self.resample_window(&times, prev, k, &mut applied)?;
        self.degrade_window(&mut window, k, &mut applied);
        Ok((window, applied))
    }

    /// Temporal misalignment as a real time shift: moves the window's sample times (kept
    /// inside the IMU stream).
    fn shift_window(&self, times: &mut [i64], k: usize, applied: &mut Vec<Applied>) {
        use Degradation::TemporalMisalignment;
        let Some((first, last)) = self.seq.imu_span_ns() else {
            return;
        };
        let Some(s) = self
            .active(TemporalMisalignment, k)
            .filter(|_| self.cfg.temporal == TemporalModel::Shift)
        else {
            return;
        };
        let mut r = self.rng(TemporalMisalignment, k);
        let max_ns = TemporalMisalignment.magnitude(s) * 1e6;
        let sign = if r.random_bool(0.5) { 1.0 } else { -1.0 };
        let mut shift = (sign * r.random_range(0.5..=1.0) * max_ns) as i64;
        shift = shift.clamp(first - times[0], last - times[times.len() - 1]);
        for t in times.iter_mut() {
            *t += shift;
        }
        applied.push(Applied {
            kind: TemporalMisalignment,
            severity: s,
            frame: k,
            detail: Detail::TimeShift { shift_ns: shift },
        });
    }

    /// The IMU resampled at `times`, after dropping samples (IMU dropout) where that is on.
    fn resample_window(
        &self,
        times: &[i64],
        prev: &Frame,
        k: usize,
        applied: &mut Vec<Applied>,
    ) -> Result<Vec<ImuSample>> {
        use Degradation::ImuDropout;
        // Everything resampling at `times` reads: the samples inside and one on each side.
        let imu = self.seq.imu_covering(times[0], times[times.len() - 1]);
        let window = if let Some(s) = self.active(ImuDropout, k) {
            let mut r = self.rng(ImuDropout, k);
            let p = ImuDropout.magnitude(s);
            let (t0, t1) = (times[0], times[times.len() - 1]);
            let mut dropped = 0;
            // Samples strictly inside the window may be dropped; the bracketing ones stay so the
            // window can always be interpolated.
            let kept: Vec<ImuSample> = imu
                .iter()
                .filter(|x| {
                    let inside = x.t_ns > t0 && x.t_ns < t1;
                    let drop = inside && r.random_bool(p);
                    dropped += drop as usize;
                    !drop
                })
                .copied()
                .collect();
            applied.push(Applied {
                kind: ImuDropout,
                severity: s,
                frame: k,
                detail: Detail::Count { count: dropped },
            });
            resample_imu_window(&kept, times)
        } else {
            resample_imu_window(&imu, times)
        };
        window.ok_or_else(|| DataError::Frame {
            sequence: self.seq.info().name.clone(),
            frame: prev.index,
            message: format!(
                "the IMU does not cover the window {} .. {} ns",
                times[0],
                times[times.len() - 1]
            ),
        })
    }

    /// IMU bias drift: a bias growing from the onset of the type's frame window (or the first
    /// frame) along fixed directions; returns the magnitude applied.
    fn bias_drift(&self, window: &mut [ImuSample], s: u8) -> f64 {
        use Degradation::ImuBiasDrift;
        let onset_frame = self
            .cfg
            .spec(ImuBiasDrift)
            .and_then(|sp| sp.frames)
            .map(|[a, _]| a)
            .unwrap_or(0);
        let onset_ns = self
            .seq
            .frame_times_ns()
            .get(onset_frame)
            .copied()
            .unwrap_or(0);
        sx::imu_bias_drift(
            window,
            ImuBiasDrift.magnitude(s),
            onset_ns,
            self.gyro_drift_dir,
            self.accel_drift_dir,
        );
        ImuBiasDrift.magnitude(s)
    }

    /// The degradations that act on the resampled window, in order: a missing window ends
    /// there; then noise, biases, spatial misalignment, per-sample zeroing, scale, bias drift,
    /// saturation.
    fn degrade_window(&self, window: &mut [ImuSample], k: usize, applied: &mut Vec<Applied>) {
        use Degradation::*;
        let mut note = noter(applied, k);
        if let Some(s) = self.active(ImuMissing, k) {
            sx::imu_zero(window);
            note(ImuMissing, s, Detail::None);
            return;
        }
        if let Some(s) = self.active(ImuNoise, k) {
            let b = sx::imu_noise(window, ImuNoise.magnitude(s), &mut self.rng(ImuNoise, k));
            note(
                ImuNoise,
                s,
                Detail::GyroBias {
                    bias_rad_per_s: [b.x, b.y, b.z],
                },
            );
        }
        if let Some(s) = self.active(ImuBias, k) {
            let b = sx::imu_bias(window, ImuBias.magnitude(s), &mut self.rng(ImuBias, k));
            note(
                ImuBias,
                s,
                Detail::GyroBias {
                    bias_rad_per_s: [b.x, b.y, b.z],
                },
            );
        }
        if let Some(s) = self.active(SpatialMisalignment, k) {
            let (axis, angle_deg) = sx::imu_misalign(
                window,
                SpatialMisalignment.magnitude(s),
                &mut self.rng(SpatialMisalignment, k),
            );
            note(SpatialMisalignment, s, Detail::Rotation { axis, angle_deg });
        }
        if let Some(s) = self
            .active(TemporalMisalignment, k)
            .filter(|_| self.cfg.temporal == TemporalModel::ZeroSamples)
        {
            let p = TemporalMisalignment.magnitude(s) / 100.0;
            let n = sx::imu_zero_samples(window, p, &mut self.rng(TemporalMisalignment, k));
            note(TemporalMisalignment, s, Detail::Count { count: n });
        }
        if let Some(s) = self.active(ImuScale, k) {
            sx::imu_scale(window, ImuScale.magnitude(s), &mut self.rng(ImuScale, k));
            note(
                ImuScale,
                s,
                Detail::Value {
                    value: ImuScale.magnitude(s),
                },
            );
        }
        if let Some(s) = self.active(ImuBiasDrift, k) {
            let value = self.bias_drift(window, s);
            note(ImuBiasDrift, s, Detail::Value { value });
        }
        if let Some(s) = self.active(ImuSaturation, k) {
            let g = ImuSaturation.magnitude(s);
            sx::imu_saturate(window, g, (8.0 * g).max(4.0));
            note(ImuSaturation, s, Detail::Value { value: g });
        }
    }
}

/// Records what was applied on frame `frame`: `note(kind, severity, detail)`.
fn noter(applied: &mut Vec<Applied>, frame: usize) -> impl FnMut(Degradation, u8, Detail) + '_ {
    move |kind, severity, detail| {
        applied.push(Applied {
            kind,
            severity,
            frame,
            detail,
        })
    }
}

/// A lazily degraded stream of frame pairs. The config can be replaced between pairs.
pub struct DegradedPairs<'a> {
    degrader: Degrader<'a>,
    frames: Box<dyn Iterator<Item = Result<Frame>> + Send + 'a>,
    pairing: PairingConfig,
    prev: Option<(Arc<Frame>, Option<Pose>)>,
    pending_drop: Vec<Applied>,
    next_index: usize,
}

impl<'a> DegradedPairs<'a> {
    /// Degrades the pairs of `seq` with `cfg`.
    pub fn new(seq: &'a dyn Sequence, cfg: DegradeConfig, pairing: PairingConfig) -> Self {
        let stride = pairing.frame_stride.max(1);
        Self {
            degrader: Degrader::new(seq, cfg),
            frames: Box::new(seq.frames().step_by(stride)),
            pairing,
            prev: None,
            pending_drop: Vec::new(),
            next_index: 0,
        }
    }

    /// Degrades the pairs of `seq` whose earlier frame is `first_frame` or later (pair indices
    /// continue as if the stream had started at frame 0; with a frame stride, `first_frame`
    /// should be a multiple of it).
    pub fn starting_at(
        seq: &'a dyn Sequence,
        cfg: DegradeConfig,
        pairing: PairingConfig,
        first_frame: usize,
    ) -> Self {
        let stride = pairing.frame_stride.max(1);
        Self {
            degrader: Degrader::new(seq, cfg),
            frames: Box::new(seq.frames_from(first_frame).step_by(stride)),
            pairing,
            prev: None,
            pending_drop: Vec::new(),
            next_index: first_frame / stride,
        }
    }

    /// The degrader (schedule queries, current config).
    pub fn degrader(&self) -> &Degrader<'a> {
        &self.degrader
    }

    /// Replaces the config; the next frame read uses it.
    pub fn set_config(&mut self, cfg: DegradeConfig) {
        self.degrader.set_config(cfg);
    }
}

impl Iterator for DegradedPairs<'_> {
    type Item = Result<DegradedPair>;

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            let frame = match self.frames.next()? {
                Ok(f) => f,
                Err(e) => return Some(Err(e)),
            };
            let d = &self.degrader;
            if self.prev.is_some()
                && let Some(s) = d.active(Degradation::FrameDrop, frame.index)
            {
                self.pending_drop.push(Applied {
                    kind: Degradation::FrameDrop,
                    severity: s,
                    frame: frame.index,
                    detail: Detail::None,
                });
                continue;
            }
            let prev_image = self.prev.as_ref().and_then(|(p, _)| p.image.as_ref());
            let (degraded, mut applied) = d.degrade_frame(&frame, prev_image);
            let gt = d
                .seq
                .ground_truth_at(frame.t_ns, self.pairing.ground_truth_max_gap_ns);
            let curr = Arc::new(degraded);
            let Some((prev, prev_gt)) = self.prev.replace((curr.clone(), gt)) else {
                continue;
            };
            let (imu_window, imu_applied) = match d.imu_window(&prev, &curr, &self.pairing) {
                Ok(w) => w,
                Err(e) => return Some(Err(e)),
            };
            let mut all = std::mem::take(&mut self.pending_drop);
            all.append(&mut applied);
            all.extend(imu_applied);
            let index = self.next_index;
            self.next_index += 1;
            return Some(Ok(DegradedPair {
                pair: FramePair {
                    index,
                    prev,
                    curr,
                    imu_window,
                    world_from_prev: prev_gt,
                    world_from_curr: gt,
                },
                applied: all,
            }));
        }
    }
}
