//! TUM RGB-D folders (`rgb.txt`, `depth.txt`, `groundtruth.txt`, `accelerometer.txt`) and the
//! TUM trajectory format `t tx ty tz qx qy qz qw` (seconds).

use super::text::{RepeatedStamps, Row, read_timed_rows, read_timed_rows_keeping_repeats};
use super::{
    DataError, Frame, ImuKind, Result, SensorSet, Sequence, SequenceInfo, SequenceStreams,
    SourceFormat, load_depth_png, load_image,
};
use crate::geometry::pose_from_translation_quaternion_xyzw;
use crate::sensors::{Calibration, CameraIntrinsics, ImuSample, PoseStamped};
use nalgebra::Vector3;
use std::path::{Path, PathBuf};

/// TUM depth PNGs store 5000 units per metre.
pub const TUM_DEPTH_UNITS_PER_METRE: f32 = 5000.0;
/// Largest rgb/depth timestamp difference for association (the TUM tools' default 0.02 s).
pub const TUM_ASSOCIATION_MAX_DIFF_NS: i64 = 20_000_000;

/// Reads a TUM trajectory file (`t tx ty tz qx qy qz qw`, seconds) as `world_from_body`;
/// timestamps must strictly increase.
pub fn read_tum_trajectory(path: &Path) -> Result<Vec<PoseStamped>> {
    read_timed_rows(path, |row| tum_pose(path, row), |s| s.t_ns)
}

/// Reads a TUM trajectory file as evo does: rows may repeat the previous row's timestamp (they
/// are kept, and counted).
pub fn read_tum_trajectory_keeping_repeats(
    path: &Path,
) -> Result<(Vec<PoseStamped>, Option<RepeatedStamps>)> {
    read_timed_rows_keeping_repeats(path, |row| tum_pose(path, row), |s| s.t_ns)
}

fn tum_pose(path: &Path, row: &Row) -> Result<PoseStamped> {
    check_tum_columns(path, row)?;
    let v: [f64; 7] = row.f64s(path, 1)?;
    let pose = pose_from_translation_quaternion_xyzw([v[0], v[1], v[2]], [v[3], v[4], v[5], v[6]])
        .ok_or_else(|| DataError::parse(path, row.line, "quaternion has zero norm"))?;
    Ok(PoseStamped {
        t_ns: row.seconds_as_nanos(path, 0)?,
        world_from_body: pose,
    })
}

/// A TUM trajectory line has exactly the 8 columns `t tx ty tz qx qy qz qw` (as evo reads
/// them); a line of another format gets a message naming the format it looks like.
fn check_tum_columns(path: &Path, row: &Row) -> Result<()> {
    let n = row.fields.len();
    if n == 8 && !row.commas {
        return Ok(());
    }
    let hint = if row.commas {
        " (comma-separated, as EuRoC CSV files are: try --format euroc)"
    } else if n == 12 {
        " (12 values are a KITTI 3x4 pose: try --format kitti)"
    } else {
        ""
    };
    let columns = if n == 1 { "column" } else { "columns" };
    Err(DataError::parse(
        path,
        row.line,
        format!("has {n} {columns}; a TUM line has 8 (t tx ty tz qx qy qz qw){hint}"),
    ))
}

/// A TUM RGB-D sequence with RGB associated to the nearest depth image.
pub struct TumSequence {
    streams: SequenceStreams,
    rgb_paths: Vec<PathBuf>,
    depth_paths: Vec<Option<PathBuf>>,
}

/// Reads a TUM file list `t filename` (seconds).
fn read_file_list(path: &Path, dir: &Path) -> Result<Vec<(i64, PathBuf)>> {
    read_timed_rows(
        path,
        |row| {
            row.expect_fields(path, 2)?;
            let file = dir.join(row.field(path, 1)?);
            if !file.is_file() {
                return Err(DataError::Missing {
                    path: file,
                    what: format!("the image listed at {}:{}", path.display(), row.line),
                });
            }
            Ok((row.seconds_as_nanos(path, 0)?, file))
        },
        |r| r.0,
    )
}

impl TumSequence {
    /// Opens a TUM RGB-D folder. Intrinsics are the TUM ROS defaults (525, 525, 319.5, 239.5).
    pub fn open(dir: &Path) -> Result<Self> {
        let rgb = read_file_list(&dir.join("rgb.txt"), dir)?;
        let depth_list = dir.join("depth.txt");
        let depth = if depth_list.is_file() {
            read_file_list(&depth_list, dir)?
        } else {
            Vec::new()
        };
        let depth_times: Vec<i64> = depth.iter().map(|d| d.0).collect();
        let rgb_times: Vec<i64> = rgb.iter().map(|r| r.0).collect();
        let depth_paths =
            associate_one_to_one(&rgb_times, &depth_times, TUM_ASSOCIATION_MAX_DIFF_NS)
                .into_iter()
                .map(|m| m.map(|i| depth[i].1.clone()))
                .collect::<Vec<_>>();
        let gt_path = dir.join("groundtruth.txt");
        let ground_truth = if gt_path.is_file() {
            read_tum_trajectory(&gt_path)?
        } else {
            Vec::new()
        };
        let acc_path = dir.join("accelerometer.txt");
        let imu = if acc_path.is_file() {
            read_accelerometer(&acc_path)?
        } else {
            Vec::new()
        };
        let first_rgb = rgb.first().ok_or_else(|| DataError::Missing {
            path: dir.join("rgb.txt"),
            what: "at least one image row".into(),
        })?;
        let probe = load_image(&first_rgb.1)?;
        let camera = CameraIntrinsics {
            width: 640,
            height: 480,
            fx: 525.0,
            fy: 525.0,
            cx: 319.5,
            cy: 239.5,
            distortion: Vec::new(),
        }
        .scaled_to(probe.width, probe.height);
        Ok(Self {
            streams: SequenceStreams {
                info: SequenceInfo {
                    name: SequenceInfo::name_from_path(dir, "tum"),
                    source: dir.to_path_buf(),
                    format: SourceFormat::TumRgbd,
                    calibration: Calibration {
                        camera: Some(camera),
                        ..Calibration::default()
                    },
                    sensors: SensorSet {
                        camera: Some(probe.format),
                        depth: depth_paths.iter().any(Option::is_some),
                        lidar: false,
                        imu: if imu.is_empty() {
                            ImuKind::None
                        } else {
                            ImuKind::AccelOnly
                        },
                        ground_truth: !ground_truth.is_empty(),
                    },
                },
                frame_times_ns: rgb.iter().map(|r| r.0).collect(),
                imu,
                ground_truth,
            },
            rgb_paths: rgb.into_iter().map(|r| r.1).collect(),
            depth_paths,
        })
    }
}

/// TUM accelerometer rows `t ax ay az` (m/s^2) as IMU samples with zero gyro.
fn read_accelerometer(path: &Path) -> Result<Vec<ImuSample>> {
    read_timed_rows(
        path,
        |row| {
            row.expect_fields(path, 4)?;
            let a: [f64; 3] = row.f64s(path, 1)?;
            Ok(ImuSample {
                t_ns: row.seconds_as_nanos(path, 0)?,
                gyro_rad_per_s: Vector3::zeros(),
                accel_m_per_s2: Vector3::new(a[0], a[1], a[2]),
            })
        },
        |s| s.t_ns,
    )
}

/// One-to-one association of two sorted timestamp lists as the TUM `associate.py` does: all
/// pairs within `max_diff_ns`, taken greedily from the smallest difference, each entry used at
/// most once. Returns, for each entry of `a`, its partner in `b`.
pub fn associate_one_to_one(a: &[i64], b: &[i64], max_diff_ns: i64) -> Vec<Option<usize>> {
    let mut candidates = Vec::new();
    for (i, &t) in a.iter().enumerate() {
        let lo = b.partition_point(|&x| x < t - max_diff_ns);
        for (j, &u) in b.iter().enumerate().skip(lo) {
            if u > t + max_diff_ns {
                break;
            }
            candidates.push(((t - u).abs(), i, j));
        }
    }
    candidates.sort_unstable();
    let mut out = vec![None; a.len()];
    let mut used = vec![false; b.len()];
    for (_, i, j) in candidates {
        if out[i].is_none() && !used[j] {
            out[i] = Some(j);
            used[j] = true;
        }
    }
    out
}

/// Index of the entry of sorted `times` nearest to `t`, if within `max_diff_ns`.
pub fn nearest_within(times: &[i64], t: i64, max_diff_ns: i64) -> Option<usize> {
    let i = times.partition_point(|&x| x < t);
    let mut best: Option<usize> = None;
    for j in [i.wrapping_sub(1), i] {
        if j < times.len()
            && (times[j] - t).abs() <= max_diff_ns
            && best.is_none_or(|b| (times[j] - t).abs() < (times[b] - t).abs())
        {
            best = Some(j);
        }
    }
    best
}

impl Sequence for TumSequence {
    fn streams(&self) -> &SequenceStreams {
        &self.streams
    }
    fn frames_from(&self, start: usize) -> Box<dyn Iterator<Item = Result<Frame>> + Send + '_> {
        Box::new((start..self.streams.frame_times_ns.len()).map(move |i| {
            let depth = match &self.depth_paths[i] {
                Some(p) => Some(load_depth_png(p, TUM_DEPTH_UNITS_PER_METRE, None)?),
                None => None,
            };
            Ok(Frame {
                index: i,
                t_ns: self.streams.frame_times_ns[i],
                image: Some(load_image(&self.rgb_paths[i])?),
                depth,
                lidar: None,
            })
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_within_picks_closest_inside_tolerance() {
        let t = [0, 10, 20, 35];
        assert_eq!(nearest_within(&t, 14, 5), Some(1));
        assert_eq!(nearest_within(&t, 16, 5), Some(2));
        assert_eq!(nearest_within(&t, 28, 5), None);
        assert_eq!(nearest_within(&t, 100, 5), None);
        assert_eq!(nearest_within(&[], 1, 5), None);
    }

    #[test]
    fn one_to_one_association_is_greedy_by_difference() {
        // b[1] is nearest to both a[1] and a[2]; a[1] is closer, so a[2] takes b[2].
        let a = [0, 100, 110];
        let b = [5, 104, 128];
        assert_eq!(
            associate_one_to_one(&a, &b, 20),
            vec![Some(0), Some(1), Some(2)]
        );
        assert_eq!(associate_one_to_one(&a, &b, 3), vec![None, None, None]);
    }
}
