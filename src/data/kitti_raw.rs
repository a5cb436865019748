//! KITTI raw drives: `<date>/<drive>/{image_02, oxts, velodyne_points}` with the calibration
//! files in `<date>/`. The body frame is the OXTS IMU frame (x forward, y left, z up); ground
//! truth is the OXTS pose (Mercator projection as in the KITTI devkit's `convertOxtsToPose`)
//! relative to the first pose; IMU samples are the OXTS `ax ay az` and `wx wy wz` channels.

use super::kitti::{calib_key, read_calib_values, read_velodyne_bin};
use super::text::{check_strictly_increasing, read_text, rows};
use super::{
    DataError, Frame, ImuKind, Result, SensorSet, Sequence, SequenceInfo, SequenceStreams,
    SourceFormat, load_image,
};
use crate::geometry::{Pose, rotation_from_euler_zyx};
use crate::sensors::{
    Calibration, CameraIntrinsics, ImuSample, LidarScan, PoseStamped, RangeProjection,
};
use nalgebra::{Matrix3, Translation3, UnitQuaternion, Vector3};
use std::path::{Path, PathBuf};

/// Earth radius used by the KITTI devkit, metres.
const EARTH_RADIUS_M: f64 = 6_378_137.0;

/// Parses a KITTI timestamp `YYYY-MM-DD HH:MM:SS.fffffffff` (UTC) into Unix nanoseconds.
pub fn parse_kitti_timestamp(s: &str) -> Option<i64> {
    let (date, time) = s.trim().split_once(' ')?;
    let mut d = date.split('-').map(|x| x.parse::<i64>().ok());
    let (y, m, day) = (d.next()??, d.next()??, d.next()??);
    let mut t = time.split(':');
    let (hh, mm) = (
        t.next()?.parse::<i64>().ok()?,
        t.next()?.parse::<i64>().ok()?,
    );
    let secs_ns = super::text::parse_seconds_to_nanos(t.next()?)?;
    if !(1..=12).contains(&m) || !(1..=31).contains(&day) || hh > 23 || mm > 59 {
        return None;
    }
    // Days from civil (Howard Hinnant's algorithm).
    let y = if m <= 2 { y - 1 } else { y };
    let era = y.div_euclid(400);
    let yoe = y - era * 400;
    let mp = (m + 9) % 12;
    let doy = (153 * mp + 2) / 5 + day - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    let days = era * 146_097 + doe - 719_468;
    Some((days * 86_400 + hh * 3600 + mm * 60) * 1_000_000_000 + secs_ns)
}

fn read_timestamps(path: &Path) -> Result<Vec<i64>> {
    let text = read_text(path)?;
    let mut out = Vec::new();
    let mut labels = Vec::new();
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        out.push(parse_kitti_timestamp(line).ok_or_else(|| {
            DataError::parse(path, i + 1, format!("'{line}' is not a KITTI timestamp"))
        })?);
        labels.push(format!("line {}", i + 1));
    }
    check_strictly_increasing(&path.display().to_string(), &out, &labels)?;
    Ok(out)
}

/// A KITTI raw drive.
pub struct KittiRawSequence {
    streams: SequenceStreams,
    image_paths: Vec<PathBuf>,
    velodyne_paths: Option<Vec<PathBuf>>,
}

fn rigid(r: &[f64], t: &[f64]) -> Pose {
    let m = Matrix3::new(r[0], r[1], r[2], r[3], r[4], r[5], r[6], r[7], r[8]);
    Pose::from_parts(
        Translation3::new(t[0], t[1], t[2]),
        UnitQuaternion::from_matrix_eps(&m, 1e-12, 100, UnitQuaternion::identity()),
    )
}

impl KittiRawSequence {
    /// Opens a drive folder (e.g. `2011_09_26/2011_09_26_drive_0001_sync`).
    pub fn open(dir: &Path) -> Result<Self> {
        let image_dir = dir.join("image_02");
        let frame_times_ns = read_timestamps(&image_dir.join("timestamps.txt"))?;
        let image_paths: Vec<PathBuf> = (0..frame_times_ns.len())
            .map(|i| image_dir.join("data").join(format!("{i:010}.png")))
            .collect();
        if let Some(missing) = image_paths.iter().find(|p| !p.is_file()) {
            return Err(DataError::Missing {
                path: missing.clone(),
                what: "an image for every line of image_02/timestamps.txt".into(),
            });
        }
        let (imu, ground_truth) = read_oxts(&dir.join("oxts"))?;
        let velo_dir = dir.join("velodyne_points").join("data");
        let velodyne_paths = velo_dir.is_dir().then(|| {
            (0..frame_times_ns.len())
                .map(|i| velo_dir.join(format!("{i:010}.bin")))
                .collect::<Vec<_>>()
        });
        let date_dir = dir.parent().unwrap_or(dir);
        let (camera, body_from_camera, body_from_lidar) =
            read_raw_calibration(date_dir, &image_paths[0])?;
        let probe = load_image(&image_paths[0])?;
        Ok(Self {
            streams: SequenceStreams {
                info: SequenceInfo {
                    name: SequenceInfo::name_from_path(dir, "kitti-raw"),
                    source: dir.to_path_buf(),
                    format: SourceFormat::KittiRaw,
                    calibration: Calibration {
                        camera: Some(camera),
                        body_from_camera,
                        body_from_lidar: Some(body_from_lidar),
                        lidar_layout: Some(RangeProjection::HDL64),
                        imu_noise: None,
                    },
                    sensors: SensorSet {
                        camera: Some(probe.format),
                        depth: false,
                        lidar: velodyne_paths.is_some(),
                        imu: ImuKind::Full,
                        ground_truth: true,
                    },
                },
                frame_times_ns,
                imu,
                ground_truth,
            },
            image_paths,
            velodyne_paths,
        })
    }
}

/// The OXTS packets of a drive as IMU samples and ground-truth poses (Mercator projection of
/// the GPS fixes, the first pose at the origin), as the KITTI raw devkit converts them.
fn read_oxts(oxts_dir: &Path) -> Result<(Vec<ImuSample>, Vec<PoseStamped>)> {
    let oxts_times = read_timestamps(&oxts_dir.join("timestamps.txt"))?;
    let mut imu = Vec::with_capacity(oxts_times.len());
    let mut ground_truth = Vec::with_capacity(oxts_times.len());
    let mut world_from_first: Option<Pose> = None;
    let mut mercator_scale = 1.0;
    for (i, &t_ns) in oxts_times.iter().enumerate() {
        let path = oxts_dir.join("data").join(format!("{i:010}.txt"));
        let text = read_text(&path)?;
        let row = rows(&text)
            .next()
            .ok_or_else(|| DataError::parse(&path, 1, "empty OXTS file"))?;
        row.expect_fields(&path, 23)?;
        let v: [f64; 23] = row.f64s(&path, 0)?;
        let (lat, lon, alt, roll, pitch, yaw) = (v[0], v[1], v[2], v[3], v[4], v[5]);
        if i == 0 {
            mercator_scale = (lat.to_radians()).cos();
        }
        let tx = mercator_scale * lon.to_radians() * EARTH_RADIUS_M;
        let ty = mercator_scale
            * EARTH_RADIUS_M
            * ((90.0 + lat) * std::f64::consts::PI / 360.0).tan().ln();
        let world_from_imu = Pose::from_parts(
            Translation3::new(tx, ty, alt),
            rotation_from_euler_zyx([roll, pitch, yaw]),
        );
        let first = *world_from_first.get_or_insert(world_from_imu);
        ground_truth.push(PoseStamped {
            t_ns,
            world_from_body: first.inverse() * world_from_imu,
        });
        imu.push(ImuSample {
            t_ns,
            gyro_rad_per_s: Vector3::new(v[17], v[18], v[19]),
            accel_m_per_s2: Vector3::new(v[11], v[12], v[13]),
        });
    }
    Ok((imu, ground_truth))
}

/// Camera intrinsics, `imu_from_cam2` and `imu_from_velo` from the date folder's files.
fn read_raw_calibration(
    date_dir: &Path,
    first_image: &Path,
) -> Result<(CameraIntrinsics, Pose, Pose)> {
    let c2c_path = date_dir.join("calib_cam_to_cam.txt");
    let i2v_path = date_dir.join("calib_imu_to_velo.txt");
    let v2c_path = date_dir.join("calib_velo_to_cam.txt");
    let c2c = read_calib_values(&c2c_path)?;
    let i2v = read_calib_values(&i2v_path)?;
    let v2c = read_calib_values(&v2c_path)?;
    let p2 = calib_key(&c2c_path, &c2c, "P_rect_02", 12)?;
    let r_rect = calib_key(&c2c_path, &c2c, "R_rect_00", 9)?;
    let velo_from_imu = rigid(
        &calib_key(&i2v_path, &i2v, "R", 9)?,
        &calib_key(&i2v_path, &i2v, "T", 3)?,
    );
    let cam0_from_velo = rigid(
        &calib_key(&v2c_path, &v2c, "R", 9)?,
        &calib_key(&v2c_path, &v2c, "T", 3)?,
    );
    let rect0_from_cam0 = rigid(&r_rect, &[0.0, 0.0, 0.0]);
    let probe = image::image_dimensions(first_image).map_err(|e| DataError::Image {
        path: first_image.display().to_string(),
        message: e.to_string(),
    })?;
    let (camera, rect0_from_cam2) = super::kitti::camera_from_projection(&p2, probe.0, probe.1);
    let cam2_from_imu =
        rect0_from_cam2.inverse() * rect0_from_cam0 * cam0_from_velo * velo_from_imu;
    Ok((camera, cam2_from_imu.inverse(), velo_from_imu.inverse()))
}

impl Sequence for KittiRawSequence {
    fn streams(&self) -> &SequenceStreams {
        &self.streams
    }
    fn frames_from(&self, start: usize) -> Box<dyn Iterator<Item = Result<Frame>> + Send + '_> {
        Box::new((start..self.streams.frame_times_ns.len()).map(move |i| {
            let lidar: Option<LidarScan> = match &self.velodyne_paths {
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kitti_timestamps_are_unix_nanoseconds() {
        // 2011-09-26 13:02:25.594360375 UTC = 1317042145.594360375 s.
        assert_eq!(
            parse_kitti_timestamp("2011-09-26 13:02:25.594360375"),
            Some(1_317_042_145_594_360_375)
        );
        assert_eq!(parse_kitti_timestamp("1970-01-01 00:00:00.0"), Some(0));
        assert_eq!(parse_kitti_timestamp("2011-13-26 13:02:25.5"), None);
        assert_eq!(parse_kitti_timestamp("garbage"), None);
    }
}
