//! Writes a sequence as an MCAP file with ROS 2 messages (zstd chunks), atomically.

use super::messages::*;
use super::{McapTopics, frame_ids};
use crate::data::{DataError, Result, Sequence};
use crate::geometry::{Pose, quaternion_xyzw};
use crate::sensors::Calibration;
use crate::sensors::{
    CameraIntrinsics, DepthImage, Image, ImuSample, LidarScan, PixelFormat, PoseStamped,
};
use std::collections::BTreeMap;
use std::io::BufWriter;
use std::path::Path;

/// What was written.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct McapWriteStats {
    /// Camera frames written.
    pub frames: usize,
    /// IMU messages written.
    pub imu: usize,
    /// Ground-truth pose messages written.
    pub poses: usize,
    /// Bytes on disk.
    pub bytes: u64,
}

struct Channels {
    image: u16,
    depth: u16,
    lidar: u16,
    imu: u16,
    pose: u16,
    camera_info: u16,
    tf_static: u16,
}

fn mcap_err(path: &Path, e: impl std::fmt::Display) -> DataError {
    DataError::Mcap {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

fn ros_transform(pose: &Pose) -> RosTransform {
    let t = pose.translation.vector;
    let q = quaternion_xyzw(&pose.rotation);
    RosTransform {
        translation: RosVector3 {
            x: t.x,
            y: t.y,
            z: t.z,
        },
        rotation: RosQuaternion {
            x: q[0],
            y: q[1],
            z: q[2],
            w: q[3],
        },
    }
}

fn header(t_ns: i64, frame_id: &str) -> Header {
    Header {
        stamp: Time::from_nanos(t_ns),
        frame_id: frame_id.into(),
    }
}

/// Writes every frame, IMU sample and ground-truth pose of `seq` to `path` (via a temporary
/// file renamed at the end), calling `on_frame` after each frame for progress.
pub fn write_sequence_mcap(
    seq: &dyn Sequence,
    path: &Path,
    topics: &McapTopics,
    mut on_frame: impl FnMut(usize),
) -> Result<McapWriteStats> {
    let mut stats = crate::atomic_file::write_via_tmp(
        path,
        |tmp| write_to(seq, tmp, path, topics, &mut on_frame),
        |e| DataError::io(path, e),
    )?;
    stats.bytes = std::fs::metadata(path).map(|m| m.len()).unwrap_or(0);
    Ok(stats)
}

type FileWriter = mcap::Writer<BufWriter<std::fs::File>>;

/// The open writer with its message counter; every message goes through [`Out::put`].
struct Out<'a> {
    w: FileWriter,
    sequence_no: u32,
    path: &'a Path,
}

impl Out<'_> {
    fn channel(&mut self, topic: &str, ty: RosType, meta: BTreeMap<String, String>) -> Result<u16> {
        let path = self.path;
        let schema = self
            .w
            .add_schema(ty.schema_name(), "ros2msg", ty.schema_text().as_bytes())
            .map_err(|e| mcap_err(path, e))?;
        self.w
            .add_channel(schema, topic, "cdr", &meta)
            .map_err(|e| mcap_err(path, e))
    }

    /// Writes one message stamped `t_ns` (log and publish time; negative times clamp to 0).
    fn put<T: serde::Serialize>(&mut self, channel_id: u16, t_ns: i64, msg: &T) -> Result<()> {
        let path = self.path;
        let bytes = to_cdr(msg).map_err(|e| mcap_err(path, format!("CDR encoding failed: {e}")))?;
        self.sequence_no += 1;
        let t = t_ns.max(0) as u64;
        self.w
            .write_to_known_channel(
                &mcap::records::MessageHeader {
                    channel_id,
                    sequence: self.sequence_no,
                    log_time: t,
                    publish_time: t,
                },
                &bytes,
            )
            .map_err(|e| mcap_err(path, e))
    }
}

fn write_to(
    seq: &dyn Sequence,
    tmp: &Path,
    path: &Path,
    topics: &McapTopics,
    on_frame: &mut dyn FnMut(usize),
) -> Result<McapWriteStats> {
    let file = std::fs::File::create(tmp).map_err(|e| DataError::io(tmp, e))?;
    let w = mcap::WriteOptions::new()
        .profile("ros2")
        .library(concat!("selectfusion ", env!("CARGO_PKG_VERSION")))
        .compression(Some(mcap::Compression::Zstd))
        .create(BufWriter::new(file))
        .map_err(|e| mcap_err(path, e))?;
    let mut out = Out {
        w,
        sequence_no: 0,
        path,
    };
    let info = seq.info();
    let ch = Channels {
        image: out.channel(&topics.image, RosType::Image, BTreeMap::new())?,
        depth: out.channel(&topics.depth, RosType::Image, BTreeMap::new())?,
        lidar: out.channel(
            &topics.lidar,
            RosType::PointCloud2,
            info.calibration
                .lidar_layout
                .map(|l| l.to_metadata())
                .unwrap_or_default(),
        )?,
        imu: out.channel(&topics.imu, RosType::Imu, imu_metadata(&info.calibration))?,
        pose: out.channel(&topics.pose, RosType::PoseStamped, BTreeMap::new())?,
        camera_info: out.channel(&topics.camera_info, RosType::CameraInfo, BTreeMap::new())?,
        tf_static: out.channel(&topics.tf_static, RosType::TfMessage, BTreeMap::new())?,
    };

    // Static calibration first.
    let t0 = seq.frame_times_ns().first().copied().unwrap_or(0);
    put_calibration(&mut out, &ch, t0, &info.calibration)?;

    // Frames interleaved in time order with the IMU and ground-truth streams.
    let (imu, gt) = (seq.imu_all(), seq.ground_truth_all());
    let (mut next_imu, mut next_gt) = (0usize, 0usize);
    let mut stats = McapWriteStats::default();
    let mut flush_until = |out: &mut Out, t_ns: i64, stats: &mut McapWriteStats| -> Result<()> {
        while next_imu < imu.len() && imu[next_imu].t_ns <= t_ns {
            out.put(ch.imu, imu[next_imu].t_ns, &imu_msg(&imu[next_imu]))?;
            next_imu += 1;
            stats.imu += 1;
        }
        while next_gt < gt.len() && gt[next_gt].t_ns <= t_ns {
            out.put(ch.pose, gt[next_gt].t_ns, &pose_msg(&gt[next_gt]))?;
            next_gt += 1;
            stats.poses += 1;
        }
        Ok(())
    };
    for frame in seq.frames() {
        let frame = frame?;
        flush_until(&mut out, frame.t_ns, &mut stats)?;
        if let Some(img) = &frame.image {
            out.put(ch.image, frame.t_ns, &image_msg(frame.t_ns, img))?;
        }
        if let Some(d) = &frame.depth {
            out.put(ch.depth, frame.t_ns, &depth_msg(frame.t_ns, d))?;
        }
        if let Some(l) = &frame.lidar {
            out.put(ch.lidar, frame.t_ns, &cloud_msg(frame.t_ns, l))?;
        }
        stats.frames += 1;
        on_frame(stats.frames);
    }
    flush_until(&mut out, i64::MAX, &mut stats)?;
    out.w.finish().map_err(|e| mcap_err(path, e))?;
    Ok(stats)
}

/// The IMU noise densities and random walks as channel metadata (the names Kalibr uses).
fn imu_metadata(calibration: &Calibration) -> BTreeMap<String, String> {
    let mut imu_meta = BTreeMap::new();
    if let Some(n) = calibration.imu_noise {
        imu_meta.insert(
            "gyroscope_noise_density".into(),
            n.gyro_noise_density.to_string(),
        );
        imu_meta.insert(
            "gyroscope_random_walk".into(),
            n.gyro_random_walk.to_string(),
        );
        imu_meta.insert(
            "accelerometer_noise_density".into(),
            n.accel_noise_density.to_string(),
        );
        imu_meta.insert(
            "accelerometer_random_walk".into(),
            n.accel_random_walk.to_string(),
        );
    }
    imu_meta
}

/// The camera info and the static `body -> camera`, `body -> lidar` transforms, at `t0`.
fn put_calibration(out: &mut Out, ch: &Channels, t0: i64, calibration: &Calibration) -> Result<()> {
    if let Some(cam) = &calibration.camera {
        out.put(ch.camera_info, t0, &camera_info(t0, cam))?;
    }
    let mut transforms = vec![RosTransformStamped {
        header: header(t0, frame_ids::BODY),
        child_frame_id: frame_ids::CAMERA.into(),
        transform: ros_transform(&calibration.body_from_camera),
    }];
    if let Some(l) = &calibration.body_from_lidar {
        transforms.push(RosTransformStamped {
            header: header(t0, frame_ids::BODY),
            child_frame_id: frame_ids::LIDAR.into(),
            transform: ros_transform(l),
        });
    }
    out.put(ch.tf_static, t0, &RosTfMessage { transforms })?;
    Ok(())
}

fn camera_info(t_ns: i64, cam: &CameraIntrinsics) -> RosCameraInfo {
    let mut d = cam.distortion.clone();
    d.resize(5.max(d.len()), 0.0);
    RosCameraInfo {
        header: header(t_ns, frame_ids::CAMERA),
        height: cam.height,
        width: cam.width,
        distortion_model: "plumb_bob".into(),
        d,
        k: [cam.fx, 0.0, cam.cx, 0.0, cam.fy, cam.cy, 0.0, 0.0, 1.0],
        r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: [
            cam.fx, 0.0, cam.cx, 0.0, 0.0, cam.fy, cam.cy, 0.0, 0.0, 0.0, 1.0, 0.0,
        ],
        binning_x: 0,
        binning_y: 0,
        roi: RosRegionOfInterest::default(),
    }
}

fn imu_msg(s: &ImuSample) -> RosImu {
    let mut orientation_covariance = [0.0; 9];
    orientation_covariance[0] = -1.0; // no orientation estimate (REP 145)
    RosImu {
        header: header(s.t_ns, frame_ids::BODY),
        orientation: RosQuaternion::default(),
        orientation_covariance,
        angular_velocity: RosVector3 {
            x: s.gyro_rad_per_s.x,
            y: s.gyro_rad_per_s.y,
            z: s.gyro_rad_per_s.z,
        },
        angular_velocity_covariance: [0.0; 9],
        linear_acceleration: RosVector3 {
            x: s.accel_m_per_s2.x,
            y: s.accel_m_per_s2.y,
            z: s.accel_m_per_s2.z,
        },
        linear_acceleration_covariance: [0.0; 9],
    }
}

fn pose_msg(p: &PoseStamped) -> RosPoseStamped {
    let t = p.world_from_body.translation.vector;
    let q = quaternion_xyzw(&p.world_from_body.rotation);
    RosPoseStamped {
        header: header(p.t_ns, frame_ids::WORLD),
        pose: RosPose {
            position: RosPoint {
                x: t.x,
                y: t.y,
                z: t.z,
            },
            orientation: RosQuaternion {
                x: q[0],
                y: q[1],
                z: q[2],
                w: q[3],
            },
        },
    }
}

fn image_msg(t_ns: i64, img: &Image) -> RosImage {
    let (encoding, c) = match img.format {
        PixelFormat::Gray8 => ("mono8", 1),
        PixelFormat::Rgb8 => ("rgb8", 3),
    };
    RosImage {
        header: header(t_ns, frame_ids::CAMERA),
        height: img.height,
        width: img.width,
        encoding: encoding.into(),
        is_bigendian: 0,
        step: img.width * c,
        data: img.data.clone(),
    }
}

fn depth_msg(t_ns: i64, d: &DepthImage) -> RosImage {
    RosImage {
        header: header(t_ns, frame_ids::CAMERA),
        height: d.height,
        width: d.width,
        encoding: "32FC1".into(),
        is_bigendian: 0,
        step: d.width * 4,
        data: d.depth_m.iter().flat_map(|v| v.to_le_bytes()).collect(),
    }
}

fn cloud_msg(t_ns: i64, scan: &LidarScan) -> RosPointCloud2 {
    let has_i = scan.intensity.is_some();
    let point_step = if has_i { 16 } else { 12 };
    let mut fields: Vec<RosPointField> = ["x", "y", "z"]
        .iter()
        .enumerate()
        .map(|(k, n)| RosPointField {
            name: (*n).into(),
            offset: 4 * k as u32,
            datatype: POINT_FIELD_FLOAT32,
            count: 1,
        })
        .collect();
    if has_i {
        fields.push(RosPointField {
            name: "intensity".into(),
            offset: 12,
            datatype: POINT_FIELD_FLOAT32,
            count: 1,
        });
    }
    let mut data = Vec::with_capacity(scan.points_in_lidar.len() * point_step as usize);
    for (i, p) in scan.points_in_lidar.iter().enumerate() {
        for v in p {
            data.extend_from_slice(&v.to_le_bytes());
        }
        if let Some(int) = &scan.intensity {
            data.extend_from_slice(&int.get(i).copied().unwrap_or(0.0).to_le_bytes());
        }
    }
    let n = scan.points_in_lidar.len() as u32;
    RosPointCloud2 {
        header: header(t_ns, frame_ids::LIDAR),
        height: 1,
        width: n,
        fields,
        is_bigendian: false,
        point_step,
        row_step: point_step * n,
        data,
        is_dense: true,
    }
}
