//! KITTI odometry: `sequences/XX/{image_2, times.txt, calib.txt, velodyne}` and `poses/XX.txt`.
//! The body frame is the left grey camera `cam0` (the frame of the ground-truth poses); there is
//! no IMU. `Tr` in `calib.txt` (velodyne to cam0) is `body_from_lidar`.

use super::text::{check_strictly_increasing, read_text, rows};
use super::{
    DataError, Frame, ImuKind, Result, SensorSet, Sequence, SequenceInfo, SequenceStreams,
    SourceFormat, load_image,
};
use crate::geometry::{Pose, pose_from_row_major_3x4, row_major_3x4};
use crate::sensors::{Calibration, CameraIntrinsics, LidarScan, PoseStamped, RangeProjection};
use nalgebra::Translation3;
use std::path::{Path, PathBuf};

/// Reads a KITTI pose file: one row-major 3x4 `world_from_camera` per line.
pub fn read_kitti_poses(path: &Path) -> Result<Vec<Pose>> {
    let text = read_text(path)?;
    let mut out = Vec::new();
    for row in rows(&text) {
        if row.fields.len() != 12 {
            return Err(DataError::parse(
                path,
                row.line,
                format!(
                    "has {} values; a KITTI pose line has 12 values (a 3x4 matrix){}",
                    row.fields.len(),
                    if row.fields.len() == 8 && !row.commas {
                        " (8 values are a TUM line: try --format tum)"
                    } else if row.commas {
                        " (comma-separated, as EuRoC CSV files are: try --format euroc)"
                    } else {
                        ""
                    }
                ),
            ));
        }
        let m: [f64; 12] = row.f64s(path, 0)?;
        out.push(pose_from_row_major_3x4(&m));
    }
    Ok(out)
}

/// Writes poses in KITTI format through a temporary file renamed into place.
pub fn write_kitti_poses(path: &Path, poses: &[Pose]) -> Result<()> {
    let mut text = String::new();
    for p in poses {
        let m = row_major_3x4(p);
        let line: Vec<String> = m.iter().map(|v| format!("{v:.9e}")).collect();
        text.push_str(&line.join(" "));
        text.push('\n');
    }
    write_atomically(path, text.as_bytes())
}

/// Writes `bytes` to `path` via a temporary file and a rename ([`crate::atomic_file`]).
pub fn write_atomically(path: &Path, bytes: &[u8]) -> Result<()> {
    crate::atomic_file::write_bytes(path, bytes).map_err(|e| DataError::io(path, e))
}

/// Reads a velodyne `.bin` (float32 little-endian `x y z reflectance` per point).
pub fn read_velodyne_bin(path: &Path) -> Result<LidarScan> {
    let bytes = std::fs::read(path).map_err(|e| DataError::io(path, e))?;
    if bytes.len() % 16 != 0 {
        return Err(DataError::Parse {
            path: path.to_path_buf(),
            line: 0,
            message: format!(
                "size {} is not a multiple of 16 bytes (4 x f32 per point)",
                bytes.len()
            ),
        });
    }
    let mut points = Vec::with_capacity(bytes.len() / 16);
    let mut intensity = Vec::with_capacity(bytes.len() / 16);
    for chunk in bytes.chunks_exact(16) {
        let f = |k: usize| f32::from_le_bytes([chunk[k], chunk[k + 1], chunk[k + 2], chunk[k + 3]]);
        points.push([f(0), f(4), f(8)]);
        intensity.push(f(12));
    }
    Ok(LidarScan {
        points_in_lidar: points,
        intensity: Some(intensity),
    })
}

/// `key: v1 v2 ...` rows of a KITTI calibration file.
pub fn read_calib_values(path: &Path) -> Result<Vec<(String, Vec<f64>)>> {
    let text = read_text(path)?;
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let Some((key, values)) = line.split_once(':') else {
            continue;
        };
        let parsed: std::result::Result<Vec<f64>, _> =
            values.split_whitespace().map(str::parse::<f64>).collect();
        // Non-numeric rows (calib_time: 09-Jan-2012 ...) are skipped.
        if let Ok(v) = parsed {
            if v.iter().any(|x| !x.is_finite()) {
                return Err(DataError::parse(
                    path,
                    i + 1,
                    format!("{key}: non-finite value"),
                ));
            }
            out.push((key.trim().to_string(), v));
        }
    }
    Ok(out)
}

/// The value list of `key` with exactly `n` values.
pub fn calib_key(
    path: &Path,
    values: &[(String, Vec<f64>)],
    key: &str,
    n: usize,
) -> Result<Vec<f64>> {
    let v = values
        .iter()
        .find(|(k, _)| k == key)
        .map(|(_, v)| v.clone())
        .ok_or_else(|| DataError::Missing {
            path: path.to_path_buf(),
            what: format!("calibration key '{key}'"),
        })?;
    if v.len() != n {
        return Err(DataError::Parse {
            path: path.to_path_buf(),
            line: 0,
            message: format!("{key} has {} values, expected {n}", v.len()),
        });
    }
    Ok(v)
}

/// Intrinsics and the `cam0_from_camK` offset of a rectified projection matrix `P_K`.
pub fn camera_from_projection(p: &[f64], width: u32, height: u32) -> (CameraIntrinsics, Pose) {
    let intr = CameraIntrinsics {
        width,
        height,
        fx: p[0],
        fy: p[5],
        cx: p[2],
        cy: p[6],
        distortion: Vec::new(),
    };
    // P_K = K [I | t_K] with t_K = camK_from_cam0 translation; so cam0_from_camK = -t_K.
    let tx = p[3] / p[0];
    let ty = p[7] / p[5];
    let tz = p[11];
    (
        intr,
        Pose::from_parts(Translation3::new(-tx, -ty, -tz), Default::default()),
    )
}

/// A KITTI odometry sequence.
pub struct KittiOdometrySequence {
    streams: SequenceStreams,
    image_paths: Vec<PathBuf>,
    velodyne_paths: Option<Vec<PathBuf>>,
}

impl KittiOdometrySequence {
    /// Opens `sequences/XX`; `poses` is the ground-truth file (default `../../poses/XX.txt`).
    pub fn open(dir: &Path, poses: Option<&Path>) -> Result<Self> {
        let times_path = dir.join("times.txt");
        let times = read_times(&times_path)?;
        let image_dir = ["image_2", "image_0"]
            .iter()
            .map(|d| dir.join(d))
            .find(|d| d.is_dir())
            .ok_or_else(|| DataError::Missing {
                path: dir.to_path_buf(),
                what: "image_2 or image_0".into(),
            })?;
        let image_paths: Vec<PathBuf> = (0..times.len())
            .map(|i| image_dir.join(format!("{i:06}.png")))
            .collect();
        if let Some(missing) = image_paths.iter().find(|p| !p.is_file()) {
            return Err(DataError::Missing {
                path: missing.clone(),
                what: format!("an image for every row of {}", times_path.display()),
            });
        }
        let velo_dir = dir.join("velodyne");
        let velodyne_paths = velo_dir.is_dir().then(|| {
            (0..times.len())
                .map(|i| velo_dir.join(format!("{i:06}.bin")))
                .collect::<Vec<_>>()
        });
        let calib_path = dir.join("calib.txt");
        let calib = read_calib_values(&calib_path)?;
        let cam_key = if image_dir.ends_with("image_2") {
            "P2"
        } else {
            "P0"
        };
        let p = calib_key(&calib_path, &calib, cam_key, 12)?;
        let probe = load_image(&image_paths[0])?;
        let (camera, body_from_camera) = camera_from_projection(&p, probe.width, probe.height);
        let body_from_lidar = match calib_key(&calib_path, &calib, "Tr", 12) {
            Ok(tr) => {
                let m: [f64; 12] = tr.try_into().unwrap_or([0.0; 12]);
                Some(pose_from_row_major_3x4(&m))
            }
            Err(_) => None,
        };
        let seq_name = SequenceInfo::name_from_path(dir, "kitti");
        let default_poses = dir.join("../../poses").join(format!("{seq_name}.txt"));
        let poses_path = poses
            .map(Path::to_path_buf)
            .or_else(|| default_poses.is_file().then_some(default_poses));
        let ground_truth = match poses_path {
            Some(p) => stamped_poses(&p, &times)?,
            None => Vec::new(),
        };
        Ok(Self {
            streams: SequenceStreams {
                info: SequenceInfo {
                    name: format!("kitti-{seq_name}"),
                    source: dir.to_path_buf(),
                    format: SourceFormat::KittiOdometry,
                    calibration: Calibration {
                        camera: Some(camera),
                        body_from_camera,
                        lidar_layout: body_from_lidar.map(|_| RangeProjection::HDL64),
                        body_from_lidar,
                        imu_noise: None,
                    },
                    sensors: SensorSet {
                        camera: Some(probe.format),
                        depth: false,
                        lidar: velodyne_paths.is_some(),
                        imu: ImuKind::None,
                        ground_truth: !ground_truth.is_empty(),
                    },
                },
                frame_times_ns: times,
                imu: Vec::new(),
                ground_truth,
            },
            image_paths,
            velodyne_paths,
        })
    }
}

/// The frame times of a `times.txt` (seconds, one per line), strictly increasing.
fn read_times(times_path: &Path) -> Result<Vec<i64>> {
    let text = read_text(times_path)?;
    let mut times = Vec::new();
    let mut labels = Vec::new();
    for row in rows(&text) {
        times.push(row.seconds_as_nanos(times_path, 0)?);
        labels.push(format!("line {}", row.line));
    }
    check_strictly_increasing(&times_path.display().to_string(), &times, &labels)?;
    Ok(times)
}

/// The poses of a KITTI pose file stamped with the frame times (one pose per frame).
fn stamped_poses(path: &Path, times: &[i64]) -> Result<Vec<PoseStamped>> {
    let poses = read_kitti_poses(path)?;
    if poses.len() != times.len() {
        return Err(DataError::Parse {
            path: path.to_path_buf(),
            line: poses.len(),
            message: format!("{} poses for {} frames", poses.len(), times.len()),
        });
    }
    Ok(poses
        .into_iter()
        .zip(times)
        .map(|(world_from_body, &t_ns)| PoseStamped {
            t_ns,
            world_from_body,
        })
        .collect())
}

impl Sequence for KittiOdometrySequence {
    fn streams(&self) -> &SequenceStreams {
        &self.streams
    }
    fn frames_from(&self, start: usize) -> Box<dyn Iterator<Item = Result<Frame>> + Send + '_> {
        Box::new((start..self.streams.frame_times_ns.len()).map(move |i| {
            let lidar = match &self.velodyne_paths {
                Some(p) => Some(read_velodyne_bin(&p[i])?),
                None => None,
            };
            Ok(Frame {
                index: i,
                t_ns: self.streams.frame_times_ns[i],
                image: Some(load_image(&self.image_paths[i])?),
                depth: None,
                lidar,
            })
        }))
    }
}
