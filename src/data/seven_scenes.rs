//! 7-Scenes sequences: `seq-XX/frame-NNNNNN.{color.png, depth.png, pose.txt}`. Frames are 30 Hz
//! without timestamps; depth is 16-bit millimetres (65535 = invalid) from the Kinect's depth
//! camera (not registered to colour in the original release); `pose.txt` is the 4x4
//! `world_from_camera`, and the body frame is the camera.

use super::text::{read_text, rows};
use super::{
    DataError, Frame, ImuKind, Result, SensorSet, Sequence, SequenceInfo, SequenceStreams,
    SourceFormat, load_depth_png, load_image,
};
use crate::geometry::pose_from_row_major_4x4;
use crate::sensors::{Calibration, CameraIntrinsics, PixelFormat, PoseStamped};
use std::path::{Path, PathBuf};

/// Frame period of 7-Scenes (30 Hz).
pub const SEVEN_SCENES_FRAME_PERIOD_NS: i64 = 33_333_333;
/// Invalid depth marker of 7-Scenes depth PNGs.
pub const SEVEN_SCENES_INVALID_DEPTH: u16 = 65535;

/// A 7-Scenes sequence folder.
pub struct SevenScenesSequence {
    streams: SequenceStreams,
    stems: Vec<PathBuf>,
}

/// Reads a 4x4 pose file (four rows of four numbers).
pub fn read_pose_4x4(path: &Path) -> Result<crate::geometry::Pose> {
    let text = read_text(path)?;
    let mut m = Vec::with_capacity(16);
    for row in rows(&text) {
        for i in 0..row.fields.len() {
            m.push(row.f64(path, i)?);
        }
    }
    let m: [f64; 16] = m.try_into().map_err(|v: Vec<f64>| DataError::Parse {
        path: path.to_path_buf(),
        line: 0,
        message: format!("a 4x4 pose has 16 values, found {}", v.len()),
    })?;
    Ok(pose_from_row_major_4x4(&m))
}

impl SevenScenesSequence {
    /// Opens a `seq-XX` folder.
    pub fn open(dir: &Path) -> Result<Self> {
        let mut stems = Vec::new();
        for i in 0.. {
            let stem = dir.join(format!("frame-{i:06}"));
            if !with_suffix(&stem, ".color.png").is_file() {
                break;
            }
            stems.push(stem);
        }
        if stems.is_empty() {
            return Err(DataError::Missing {
                path: dir.to_path_buf(),
                what: "frame-000000.color.png".into(),
            });
        }
        let mut ground_truth = Vec::with_capacity(stems.len());
        let frame_times_ns: Vec<i64> = (0..stems.len() as i64)
            .map(|i| i * SEVEN_SCENES_FRAME_PERIOD_NS)
            .collect();
        for (stem, &t_ns) in stems.iter().zip(&frame_times_ns) {
            let pose_path = with_suffix(stem, ".pose.txt");
            if pose_path.is_file() {
                ground_truth.push(PoseStamped {
                    t_ns,
                    world_from_body: read_pose_4x4(&pose_path)?,
                });
            }
        }
        let probe = load_image(&with_suffix(&stems[0], ".color.png"))?;
        let camera = CameraIntrinsics {
            width: 640,
            height: 480,
            fx: 585.0,
            fy: 585.0,
            cx: 320.0,
            cy: 240.0,
            distortion: Vec::new(),
        }
        .scaled_to(probe.width, probe.height);
        Ok(Self {
            streams: SequenceStreams {
                info: SequenceInfo {
                    name: SequenceInfo::name_from_path(dir, "7scenes"),
                    source: dir.to_path_buf(),
                    format: SourceFormat::SevenScenes,
                    calibration: Calibration {
                        camera: Some(camera),
                        ..Calibration::default()
                    },
                    sensors: SensorSet {
                        camera: Some(PixelFormat::Rgb8),
                        depth: with_suffix(&stems[0], ".depth.png").is_file(),
                        lidar: false,
                        imu: ImuKind::None,
                        ground_truth: !ground_truth.is_empty(),
                    },
                },
                frame_times_ns,
                imu: Vec::new(),
                ground_truth,
            },
            stems,
        })
    }
}

fn with_suffix(stem: &Path, suffix: &str) -> PathBuf {
    let mut s = stem.as_os_str().to_os_string();
    s.push(suffix);
    PathBuf::from(s)
}

impl Sequence for SevenScenesSequence {
    fn streams(&self) -> &SequenceStreams {
        &self.streams
    }
    fn frames_from(&self, start: usize) -> Box<dyn Iterator<Item = Result<Frame>> + Send + '_> {
        Box::new((start..self.stems.len()).map(move |i| {
            let depth_path = with_suffix(&self.stems[i], ".depth.png");
            let depth = if depth_path.is_file() {
                Some(load_depth_png(
                    &depth_path,
                    1000.0,
                    Some(SEVEN_SCENES_INVALID_DEPTH),
                )?)
            } else {
                None
            };
            Ok(Frame {
                index: i,
                t_ns: self.streams.frame_times_ns[i],
                image: Some(load_image(&with_suffix(&self.stems[i], ".color.png"))?),
                depth,
                lidar: None,
            })
        }))
    }
}
