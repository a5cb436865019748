//! Sensor sequences as streams: the [`Sequence`] trait every source implements, frames, frame
//! pairs with their resampled IMU window, real-format readers and the synthetic worlds.

mod error;
pub mod euroc;
mod image_io;
mod imu_window;
pub mod kitti;
pub mod kitti_raw;
pub mod mcap;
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
pub use pairs::{FramePair, FramePairs, PairMotion, PairingConfig};
pub use summary::SequenceSummary;

use crate::geometry::{Pose, PoseInterpolator};
use crate::sensors::{
    Calibration, DepthImage, Image, ImuSample, LidarScan, PixelFormat, PoseStamped,
};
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

/// What every sequence holds in memory: its description, frame times, IMU and ground truth.
#[derive(Debug, Clone)]
pub struct SequenceStreams {
    /// Static description.
    pub info: SequenceInfo,
    /// Capture times of all frames, strictly increasing.
    pub frame_times_ns: Vec<i64>,
    /// All IMU samples, strictly increasing in time (empty without IMU).
    pub imu: Vec<ImuSample>,
    /// Ground-truth body poses, strictly increasing in time (empty without ground truth).
    pub ground_truth: Vec<PoseStamped>,
}

/// A sensor sequence. Small streams (IMU, ground truth, frame times) are held in memory; frames
/// (images, depth, LIDAR) are produced one by one by [`Sequence::frames_from`], so a long
/// sequence never needs all its images in memory.
pub trait Sequence: Send + Sync {
    /// The small streams held in memory.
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
    /// All IMU samples, strictly increasing in time (empty without IMU).
    fn imu(&self) -> &[ImuSample] {
        &self.streams().imu
    }
    /// Ground-truth body poses, strictly increasing in time (empty without ground truth).
    fn ground_truth(&self) -> &[PoseStamped] {
        &self.streams().ground_truth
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
        PoseInterpolator::stamped(self.ground_truth()).at(t_ns, max_gap_ns)
    }
}
