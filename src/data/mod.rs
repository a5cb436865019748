//! Sensor sequences as streams: the [`Sequence`] trait every source implements, frames, frame
//! pairs with their resampled IMU window, real-format readers and the synthetic worlds.

mod error;
pub mod euroc;
mod image_io;
mod imu_window;
pub mod kitti;
pub mod kitti_raw;
pub mod mcap;
pub mod memo;
mod open;
mod pairs;
pub mod preview;
pub mod range;
pub mod seven_scenes;
mod summary;
pub mod synthetic;
pub mod text;
pub mod tum;

pub use error::{DataError, Result};
pub use image_io::{load_depth_png, load_image};
pub use imu_window::{ImuWindowConfig, WindowEndpoints, resample_imu_window};
pub use open::{OpenOptions, open_sequence};
pub use pairs::{FramePair, FramePairs, FrameStamp, PairMotion, PairStamps, PairingConfig};
pub use summary::SequenceSummary;

use crate::geometry::{Pose, PoseInterpolator};
use crate::sensors::{
    Calibration, DepthImage, Image, ImuSample, LidarScan, PixelFormat, PoseStamped,
};
use std::borrow::Cow;
use std::path::PathBuf;

/// The on-disk (or generated) format a sequence came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SourceFormat {
    /// EuRoC MAV ASL folder (`mav0/...`).
    Euroc,
    /// KITTI odometry sequence folder (`image_2`, `times.txt`, `calib.txt`, `velodyne`).
    KittiOdometry,
    /// KITTI raw drive folder (`oxts`, `image_02`, `velodyne_points`).
    KittiRaw,
    /// TUM RGB-D folder (`rgb.txt`, `depth.txt`, `groundtruth.txt`, `accelerometer.txt`).
    TumRgbd,
    /// 7-Scenes sequence folder (`frame-*.color.png`, `.depth.png`, `.pose.txt`).
    SevenScenes,
    /// MCAP file with ROS 2 CDR messages.
    Mcap,
    /// Rendered by this project from a seed.
    Synthetic,
}

/// What an IMU stream measures.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ImuKind {
    /// No IMU.
    None,
    /// Gyroscope and accelerometer.
    Full,
    /// Accelerometer only (TUM RGB-D's Kinect); gyroscope channels are zero.
    AccelOnly,
}

/// Which sensors a sequence carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct SensorSet {
    /// Camera pixel format, when there is a camera.
    pub camera: Option<PixelFormat>,
    /// Depth images.
    pub depth: bool,
    /// LIDAR scans.
    pub lidar: bool,
    /// IMU stream.
    pub imu: ImuKind,
    /// Ground-truth poses.
    pub ground_truth: bool,
}

/// Static description of a sequence.
#[derive(Debug, Clone)]
pub struct SequenceInfo {
    /// Short name (folder, file stem or synthetic spec).
    pub name: String,
    /// Where it came from (path, or the synthetic spec).
    pub source: PathBuf,
    /// Its format.
    pub format: SourceFormat,
    /// Sensor calibration.
    pub calibration: Calibration,
    /// Sensors present.
    pub sensors: SensorSet,
}

impl SequenceInfo {
    /// A reader's sequence name: the last component of `path` (its folder), or `fallback` when
    /// the path has none (`/`, `..`).
    pub fn name_from_path(path: &std::path::Path, fallback: &str) -> String {
        path.file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| fallback.into())
    }
}

/// One camera frame with whatever was captured with it.
#[derive(Debug, Clone)]
pub struct Frame {
    /// 0-based index in the sequence.
    pub index: usize,
    /// Capture time in nanoseconds.
    pub t_ns: i64,
    /// Camera image.
    pub image: Option<Image>,
    /// Depth image registered to the camera.
    pub depth: Option<DepthImage>,
    /// LIDAR sweep closest to the frame.
    pub lidar: Option<LidarScan>,
}

/// What a sequence holds in memory: its description, frame times and, for a recorded
/// sequence, its IMU and ground truth. A sequence that produces those by window (the synthetic
/// worlds) leaves them empty here and answers [`Sequence`]'s IMU and ground-truth methods itself:
/// read them through those methods, never through these fields.
#[derive(Debug, Clone)]
pub struct SequenceStreams {
    /// Static description.
    pub info: SequenceInfo,
    /// Capture times of all frames, strictly increasing.
    pub frame_times_ns: Vec<i64>,
    /// All IMU samples held in memory, strictly increasing in time.
    pub imu: Vec<ImuSample>,
    /// Ground-truth body poses held in memory, strictly increasing in time.
    pub ground_truth: Vec<PoseStamped>,
}

/// Indices `(lo, hi)` of the samples that cover `[t0_ns, t1_ns]` among `len` samples whose times
/// (strictly increasing) `time_ns` gives: from the last sample at or before `t0_ns` (the first
/// sample when none is) through the first at or after `t1_ns` (the last when none is). What
/// interpolation anywhere inside the interval reads; `None` without samples.
pub fn covering_indices(
    len: usize,
    time_ns: impl Fn(usize) -> i64,
    t0_ns: i64,
    t1_ns: i64,
) -> Option<(usize, usize)> {
    if len == 0 {
        return None;
    }
    // First index whose time is > t (or >= t): a binary search over the indices.
    let first_where = |pred: &dyn Fn(i64) -> bool| {
        let (mut lo, mut hi) = (0usize, len);
        while lo < hi {
            let mid = lo + (hi - lo) / 2;
            if pred(time_ns(mid)) {
                hi = mid;
            } else {
                lo = mid + 1;
            }
        }
        lo
    };
    let lo = first_where(&|t| t > t0_ns).saturating_sub(1);
    let hi = first_where(&|t| t >= t1_ns).min(len - 1);
    Some((lo, hi.max(lo)))
}

/// [`covering_indices`] as a sub-slice of time-ordered samples.
fn covering_slice<T>(samples: &[T], time_ns: impl Fn(&T) -> i64, t0_ns: i64, t1_ns: i64) -> &[T] {
    match covering_indices(samples.len(), |i| time_ns(&samples[i]), t0_ns, t1_ns) {
        Some((lo, hi)) => &samples[lo..=hi],
        None => &[],
    }
}

/// A sensor sequence. Frames (images, depth, LIDAR) are produced one by one by
/// [`Sequence::frames_from`], so a long sequence never needs all its images in memory; the IMU
/// and the ground truth are read by time window ([`Sequence::imu_covering`],
/// [`Sequence::ground_truth_covering`]), which a sequence may produce on demand instead of
/// holding them (the default methods read [`SequenceStreams`]).
pub trait Sequence: Send + Sync {
    /// What the sequence holds in memory.
    fn streams(&self) -> &SequenceStreams;
    /// Streams frames starting at index `start`, loading each lazily.
    fn frames_from(&self, start: usize) -> Box<dyn Iterator<Item = Result<Frame>> + Send + '_>;

    /// Static description.
    fn info(&self) -> &SequenceInfo {
        &self.streams().info
    }
    /// Capture times of all frames, strictly increasing.
    fn frame_times_ns(&self) -> &[i64] {
        &self.streams().frame_times_ns
    }

    /// Number of IMU samples (0 without IMU).
    fn imu_count(&self) -> usize {
        self.streams().imu.len()
    }
    /// Times of the first and the last IMU sample, ns.
    fn imu_span_ns(&self) -> Option<(i64, i64)> {
        let imu = &self.streams().imu;
        Some((imu.first()?.t_ns, imu.last()?.t_ns))
    }
    /// The IMU samples that cover `[t0_ns, t1_ns]` ([`covering_indices`]): everything a window
    /// resampled inside the interval reads. Empty without IMU.
    fn imu_covering(&self, t0_ns: i64, t1_ns: i64) -> Cow<'_, [ImuSample]> {
        Cow::Borrowed(covering_slice(
            &self.streams().imu,
            |s| s.t_ns,
            t0_ns,
            t1_ns,
        ))
    }
    /// All IMU samples, strictly increasing in time (empty without IMU); a sequence that
    /// produces its IMU by window makes them all here, so per-frame work reads
    /// [`Sequence::imu_covering`] instead.
    fn imu_all(&self) -> Cow<'_, [ImuSample]> {
        Cow::Borrowed(&self.streams().imu)
    }

    /// Number of ground-truth poses (0 without ground truth).
    fn ground_truth_count(&self) -> usize {
        self.streams().ground_truth.len()
    }
    /// The ground-truth poses that cover `[t0_ns, t1_ns]` ([`covering_indices`]).
    fn ground_truth_covering(&self, t0_ns: i64, t1_ns: i64) -> Cow<'_, [PoseStamped]> {
        Cow::Borrowed(covering_slice(
            &self.streams().ground_truth,
            |p| p.t_ns,
            t0_ns,
            t1_ns,
        ))
    }
    /// All ground-truth body poses, strictly increasing in time (empty without ground truth);
    /// made on the spot by a sequence that produces them by window.
    fn ground_truth_all(&self) -> Cow<'_, [PoseStamped]> {
        Cow::Borrowed(&self.streams().ground_truth)
    }

    /// Streams all frames.
    fn frames(&self) -> Box<dyn Iterator<Item = Result<Frame>> + Send + '_> {
        self.frames_from(0)
    }

    /// Number of frames.
    fn frame_count(&self) -> usize {
        self.frame_times_ns().len()
    }

    /// Ground-truth body pose interpolated at `t_ns` (slerp), `None` outside the ground truth
    /// or across a gap longer than `max_gap_ns`.
    fn ground_truth_at(&self, t_ns: i64, max_gap_ns: i64) -> Option<Pose> {
        PoseInterpolator::stamped(&self.ground_truth_covering(t_ns, t_ns)).at(t_ns, max_gap_ns)
    }
}
