//! EuRoC MAV ASL folders: `mav0/cam0` (images, `data.csv`, `sensor.yaml`), `mav0/imu0`,
//! `mav0/state_groundtruth_estimate0`. The body frame is the IMU frame (`T_BS` of imu0 is the
//! identity in EuRoC); camera `T_BS` is `body_from_camera`.

use super::text::{
    RepeatedStamps, Row, read_text, read_timed_rows, read_timed_rows_keeping_repeats,
};
use super::{
    DataError, Frame, ImuKind, Result, SensorSet, Sequence, SequenceInfo, SequenceStreams,
    SourceFormat, load_image,
};
use crate::geometry::{Pose, pose_from_row_major_4x4, pose_from_translation_quaternion_xyzw};
use crate::sensors::{
    Calibration, CameraIntrinsics, ImuNoise, ImuSample, PixelFormat, PoseStamped,
};
use nalgebra::Vector3;
use std::path::{Path, PathBuf};

/// An EuRoC sequence; images are read from disk as frames are streamed.
pub struct EurocSequence {
    streams: SequenceStreams,
    image_paths: Vec<PathBuf>,
}

impl EurocSequence {
    /// Opens `path` (the folder holding `mav0`, or `mav0` itself).
    pub fn open(path: &Path) -> Result<Self> {
        let mav0 = if path.join("mav0").is_dir() {
            path.join("mav0")
        } else {
            path.to_path_buf()
        };
        let cam_dir = mav0.join("cam0");
        let cam_csv = cam_dir.join("data.csv");
        if !cam_csv.is_file() {
            return Err(DataError::Missing {
                path: cam_csv,
                what: "the camera index (cam0/data.csv)".into(),
            });
        }
        let (frame_times_ns, image_paths) = read_camera_index(&cam_csv, &cam_dir.join("data"))?;
        let cam_yaml = cam_dir.join("sensor.yaml");
        let (camera, body_from_camera) = read_camera_yaml(&cam_yaml)?;
        let imu_dir = mav0.join("imu0");
        let imu = read_imu_csv(&imu_dir.join("data.csv"))?;
        let imu_noise = read_imu_noise(&imu_dir.join("sensor.yaml")).ok();
        let ground_truth = read_ground_truth(&mav0.join("state_groundtruth_estimate0"))?;
        let name = path
            .canonicalize()
            .ok()
            .and_then(|p| {
                let p = if p.ends_with("mav0") {
                    p.parent()?.to_path_buf()
                } else {
                    p
                };
                p.file_name().map(|n| n.to_string_lossy().into_owned())
            })
            .unwrap_or_else(|| "euroc".into());
        Ok(Self {
            streams: SequenceStreams {
                info: SequenceInfo {
                    name,
                    source: path.to_path_buf(),
                    format: SourceFormat::Euroc,
                    calibration: Calibration {
                        camera: Some(camera),
                        body_from_camera,
                        body_from_lidar: None,
                        lidar_layout: None,
                        imu_noise,
                    },
                    sensors: SensorSet {
                        camera: Some(PixelFormat::Gray8),
                        depth: false,
                        lidar: false,
                        imu: if imu.is_empty() {
                            ImuKind::None
                        } else {
                            ImuKind::Full
                        },
                        ground_truth: !ground_truth.is_empty(),
                    },
                },
                frame_times_ns,
                imu,
                ground_truth,
            },
            image_paths,
        })
    }
}

impl Sequence for EurocSequence {
    fn streams(&self) -> &SequenceStreams {
        &self.streams
    }
    fn frames_from(&self, start: usize) -> Box<dyn Iterator<Item = Result<Frame>> + Send + '_> {
        Box::new((start..self.streams.frame_times_ns.len()).map(move |i| {
            Ok(Frame {
                index: i,
                t_ns: self.streams.frame_times_ns[i],
                image: Some(load_image(&self.image_paths[i])?),
                depth: None,
                lidar: None,
            })
        }))
    }
}

fn read_camera_index(csv: &Path, data_dir: &Path) -> Result<(Vec<i64>, Vec<PathBuf>)> {
    let rows = read_timed_rows(
        csv,
        |row| {
            row.expect_fields(csv, 2)?;
            let file = data_dir.join(row.field(csv, 1)?);
            if !file.is_file() {
                return Err(DataError::Missing {
                    path: file,
                    what: format!("the image listed at {}:{}", csv.display(), row.line),
                });
            }
            Ok((row.nanos(csv, 0)?, file))
        },
        |r| r.0,
    )?;
    Ok(rows.into_iter().unzip())
}

/// Reads an EuRoC IMU csv: `t_ns, wx, wy, wz, ax, ay, az`.
pub fn read_imu_csv(csv: &Path) -> Result<Vec<ImuSample>> {
    read_timed_rows(
        csv,
        |row| {
            row.expect_fields(csv, 7)?;
            let v: [f64; 6] = row.f64s(csv, 1)?;
            Ok(ImuSample {
                t_ns: row.nanos(csv, 0)?,
                gyro_rad_per_s: Vector3::new(v[0], v[1], v[2]),
                accel_m_per_s2: Vector3::new(v[3], v[4], v[5]),
            })
        },
        |s| s.t_ns,
    )
}

/// Ground truth from `state_groundtruth_estimate0`: the original `data.csv` when present, else a
/// TUM-format `.txt`, else another csv with EuRoC columns `t_ns, p, q(wxyz), ...`; all as
/// `world_from_body`. An absent folder gives no ground truth.
fn read_ground_truth(dir: &Path) -> Result<Vec<PoseStamped>> {
    if !dir.is_dir() {
        return Ok(Vec::new());
    }
    let original = dir.join("data.csv");
    if original.is_file() {
        return read_euroc_pose_csv(&original);
    }
    let mut entries: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| DataError::io(dir, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .collect();
    entries.sort();
    if let Some(txt) = entries
        .iter()
        .find(|p| p.extension().is_some_and(|e| e == "txt"))
    {
        return super::tum::read_tum_trajectory(txt);
    }
    if let Some(csv) = entries
        .iter()
        .find(|p| p.extension().is_some_and(|e| e == "csv"))
    {
        return read_euroc_pose_csv(csv);
    }
    Ok(Vec::new())
}

/// Reads EuRoC-style pose rows `t_ns, px, py, pz, qw, qx, qy, qz, ...`; timestamps must
/// strictly increase.
pub fn read_euroc_pose_csv(csv: &Path) -> Result<Vec<PoseStamped>> {
    read_timed_rows(csv, |row| euroc_pose(csv, row), |s| s.t_ns)
}

/// Reads EuRoC-style pose rows as evo does: rows may repeat the previous row's timestamp (they
/// are kept, and counted).
pub fn read_euroc_pose_csv_keeping_repeats(
    csv: &Path,
) -> Result<(Vec<PoseStamped>, Option<RepeatedStamps>)> {
    read_timed_rows_keeping_repeats(csv, |row| euroc_pose(csv, row), |s| s.t_ns)
}

fn euroc_pose(csv: &Path, row: &Row) -> Result<PoseStamped> {
    row.expect_fields(csv, 8)?;
    let v: [f64; 7] = row.f64s(csv, 1)?;
    let pose = pose_from_translation_quaternion_xyzw([v[0], v[1], v[2]], [v[4], v[5], v[6], v[3]])
        .ok_or_else(|| DataError::parse(csv, row.line, "quaternion has zero norm"))?;
    Ok(PoseStamped {
        t_ns: row.nanos(csv, 0)?,
        world_from_body: pose,
    })
}

fn read_camera_yaml(yaml: &Path) -> Result<(CameraIntrinsics, Pose)> {
    let text = read_text(yaml)?;
    let intr = yaml_list(&text, "intrinsics").ok_or_else(|| missing_key(yaml, "intrinsics"))?;
    let res = yaml_list(&text, "resolution").ok_or_else(|| missing_key(yaml, "resolution"))?;
    if intr.len() != 4 || res.len() != 2 {
        return Err(DataError::Parse {
            path: yaml.to_path_buf(),
            line: 0,
            message: "intrinsics must have 4 values and resolution 2".into(),
        });
    }
    let distortion = yaml_list(&text, "distortion_coefficients").unwrap_or_default();
    let body_from_camera = read_t_bs(yaml, &text)?;
    Ok((
        CameraIntrinsics {
            width: res[0] as u32,
            height: res[1] as u32,
            fx: intr[0],
            fy: intr[1],
            cx: intr[2],
            cy: intr[3],
            distortion,
        },
        body_from_camera,
    ))
}

fn read_t_bs(yaml: &Path, text: &str) -> Result<Pose> {
    let after = text
        .find("T_BS:")
        .map(|i| &text[i..])
        .ok_or_else(|| missing_key(yaml, "T_BS"))?;
    let data = yaml_list(after, "data").ok_or_else(|| missing_key(yaml, "T_BS.data"))?;
    let m: [f64; 16] = data.try_into().map_err(|d: Vec<f64>| DataError::Parse {
        path: yaml.to_path_buf(),
        line: 0,
        message: format!("T_BS.data must have 16 values, found {}", d.len()),
    })?;
    Ok(pose_from_row_major_4x4(&m))
}

fn read_imu_noise(yaml: &Path) -> Result<ImuNoise> {
    let text = read_text(yaml)?;
    let get = |k: &str| yaml_scalar(&text, k).ok_or_else(|| missing_key(yaml, k));
    Ok(ImuNoise {
        gyro_noise_density: get("gyroscope_noise_density")?,
        gyro_random_walk: get("gyroscope_random_walk")?,
        accel_noise_density: get("accelerometer_noise_density")?,
        accel_random_walk: get("accelerometer_random_walk")?,
    })
}

fn missing_key(yaml: &Path, key: &str) -> DataError {
    DataError::Missing {
        path: yaml.to_path_buf(),
        what: format!("key '{key}'"),
    }
}

/// The flow-style list `key: [a, b, ...]` (may span lines) of a simple YAML text.
fn yaml_list(text: &str, key: &str) -> Option<Vec<f64>> {
    let start = find_key(text, key)?;
    let rest = &text[start..];
    let open = rest.find('[')?;
    // The list must start on the key's line.
    if rest[..open].contains('\n') {
        return None;
    }
    let close = rest.find(']')?;
    rest[open + 1..close]
        .split(',')
        .map(|s| s.trim())
        .filter(|s| !s.is_empty())
        .map(|s| s.parse().ok())
        .collect()
}

/// The scalar `key: value # comment` of a simple YAML text.
fn yaml_scalar(text: &str, key: &str) -> Option<f64> {
    let start = find_key(text, key)?;
    let line = text[start..].lines().next()?;
    line.split('#').next()?.trim().parse().ok()
}

/// Byte offset just after `key:` at the start of a line (after indentation).
fn find_key(text: &str, key: &str) -> Option<usize> {
    let mut offset = 0;
    for line in text.split_inclusive('\n') {
        let trimmed = line.trim_start();
        if trimmed
            .strip_prefix(key)
            .is_some_and(|rest| rest.starts_with(':'))
        {
            return Some(offset + (line.len() - trimmed.len()) + key.len() + 1);
        }
        offset += line.len();
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn yaml_helpers_read_flow_lists_and_scalars() {
        let text = "T_BS:\n  cols: 4\n  data: [1, 2,\n 3]\nrate_hz: 20 # c\nintrinsics: [4.5, 5]\n";
        assert_eq!(yaml_list(text, "data"), Some(vec![1.0, 2.0, 3.0]));
        assert_eq!(yaml_scalar(text, "rate_hz"), Some(20.0));
        assert_eq!(yaml_list(text, "intrinsics"), Some(vec![4.5, 5.0]));
        assert_eq!(yaml_list(text, "missing"), None);
    }
}
