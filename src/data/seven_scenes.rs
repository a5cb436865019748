//! 7-Scenes sequences: `seq-XX/frame-NNNNNN.{color.png, depth.png, pose.txt}`. Frames are 30 Hz
//! without timestamps; depth is 16-bit millimetres (0 and 65535 = no reading) from the Kinect's
//! depth camera (not registered to colour in the original release); `pose.txt` is the 4x4
//! `world_from_camera`, and the body frame is the camera.
//!
//! Copies found in public tools differ in two ways, both accepted: colour as `.color.jpg`
//! instead of `.color.png`, and a `camera-intrinsics.txt` (3x3 K, row-major) beside the frames.
//! Without that file the dataset's nominal intrinsics are used (fx = fy = 585, cx = 320,
//! cy = 240 at 640x480).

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

/// Colour suffixes a 7-Scenes folder may use, in the order they are tried.
pub const SEVEN_SCENES_COLOR_SUFFIXES: [&str; 2] = [".color.png", ".color.jpg"];
/// Intrinsics file some 7-Scenes copies carry beside the frames.
pub const SEVEN_SCENES_INTRINSICS_FILE: &str = "camera-intrinsics.txt";

/// A 7-Scenes sequence folder.
pub struct SevenScenesSequence {
    streams: SequenceStreams,
    stems: Vec<PathBuf>,
    color_suffix: &'static str,
}

/// The colour suffix of the first frame in `dir`, if it is a 7-Scenes folder.
pub fn seven_scenes_color_suffix(dir: &Path) -> Option<&'static str> {
    SEVEN_SCENES_COLOR_SUFFIXES
        .into_iter()
        .find(|suffix| with_suffix(&dir.join("frame-000000"), suffix).is_file())
}

/// Reads a row-major 3x3 camera matrix (`camera-intrinsics.txt`) into intrinsics for an image of
/// `width` x `height` pixels.
pub fn read_intrinsics_3x3(path: &Path, width: u32, height: u32) -> Result<CameraIntrinsics> {
    let text = read_text(path)?;
    let mut k = Vec::with_capacity(9);
    for row in rows(&text) {
        for i in 0..row.fields.len() {
            k.push(row.f64(path, i)?);
        }
    }
    let parse_error = |message: String| DataError::Parse {
        path: path.to_path_buf(),
        line: 0,
        message,
    };
    if k.len() != 9 {
        return Err(parse_error(format!(
            "a camera matrix has 9 values (3 rows of 3), found {}",
            k.len()
        )));
    }
    if k[0] <= 0.0 || k[4] <= 0.0 || k[1] != 0.0 || k[3] != 0.0 || k[6..] != [0.0, 0.0, 1.0] {
        return Err(parse_error(format!(
            "not a pinhole camera matrix [fx 0 cx; 0 fy cy; 0 0 1]: {k:?}"
        )));
    }
    Ok(CameraIntrinsics {
        width,
        height,
        fx: k[0],
        fy: k[4],
        cx: k[2],
        cy: k[5],
        distortion: Vec::new(),
    })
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
    /// Opens a `seq-XX` folder (or a copy with `.color.jpg` frames).
    pub fn open(dir: &Path) -> Result<Self> {
        let Some(color_suffix) = seven_scenes_color_suffix(dir) else {
            return Err(DataError::Missing {
                path: dir.to_path_buf(),
                what: "frame-000000.color.png (or .color.jpg)".into(),
            });
        };
        let mut stems = Vec::new();
        for i in 0.. {
            let stem = dir.join(format!("frame-{i:06}"));
            if !with_suffix(&stem, color_suffix).is_file() {
                break;
            }
            stems.push(stem);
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
        let probe = load_image(&with_suffix(&stems[0], color_suffix))?;
        let intrinsics_path = dir.join(SEVEN_SCENES_INTRINSICS_FILE);
        let camera = if intrinsics_path.is_file() {
            read_intrinsics_3x3(&intrinsics_path, probe.width, probe.height)?
        } else {
            CameraIntrinsics {
                width: 640,
                height: 480,
                fx: 585.0,
                fy: 585.0,
                cx: 320.0,
                cy: 240.0,
                distortion: Vec::new(),
            }
            .scaled_to(probe.width, probe.height)
        };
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
            color_suffix,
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
                image: Some(load_image(&with_suffix(&self.stems[i], self.color_suffix))?),
                depth,
                lidar: None,
            })
        }))
    }
}
