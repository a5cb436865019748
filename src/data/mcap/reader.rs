//! Reads an MCAP file of ROS 2 CDR messages as a [`Sequence`]. The file is streamed: opening
//! reads it once (IMU, poses, calibration, frame stamps); frames are decoded one at a time as
//! they are streamed, so memory stays bounded by a chunk.

use super::messages::*;
use super::{McapTopics, frame_ids};
use crate::data::text::check_strictly_increasing;
use crate::data::{
    DataError, Frame, ImuKind, Result, SensorSet, Sequence, SequenceInfo, SequenceStreams,
    SourceFormat,
};
use crate::geometry::{Pose, pose_from_translation_quaternion_xyzw};
use crate::sensors::{
    Calibration, CameraIntrinsics, DepthImage, Image, ImuNoise, ImuSample, LidarScan, PixelFormat,
    PoseStamped, RangeProjection,
};
use nalgebra::Vector3;
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

/// An MCAP sequence.
pub struct McapSequence {
    streams: SequenceStreams,
    path: PathBuf,
    topics: ResolvedTopics,
    /// Largest stamp difference for attaching depth/LIDAR to a camera frame.
    attach_tolerance_ns: i64,
}

#[derive(Debug, Clone, Default)]
struct ResolvedTopics {
    image: Option<String>,
    depth: Option<String>,
    lidar: Option<String>,
    imu: Option<String>,
    pose: Option<String>,
    camera_info: Option<String>,
    tf_static: Option<String>,
}

/// Only the header of a message (CDR decoding stops after it).
#[derive(serde::Deserialize)]
struct HeaderOnly {
    header: Header,
}

fn mcap_err(path: &Path, e: impl std::fmt::Display) -> DataError {
    DataError::Mcap {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

fn msg_err(path: &Path, topic: &str, index: usize, message: impl Into<String>) -> DataError {
    DataError::Message {
        path: path.to_path_buf(),
        topic: topic.to_string(),
        index,
        message: message.into(),
    }
}

/// Largest record (or decompressed chunk) accepted, bytes: far above any real sensor message,
/// low enough that a corrupt length fails cleanly instead of exhausting memory.
const RECORD_LENGTH_LIMIT: usize = 1 << 30;

/// A streaming message reader over the file that checks chunk CRCs before yielding messages and
/// rejects implausible record lengths.
fn message_reader(
    path: &Path,
) -> Result<mcap::io::MessageReader<std::io::BufReader<std::fs::File>>> {
    let file = std::fs::File::open(path).map_err(|e| DataError::io(path, e))?;
    let options = mcap::sans_io::LinearReaderOptions::default()
        .with_prevalidate_chunk_crcs(true)
        .with_record_length_limit(RECORD_LENGTH_LIMIT);
    Ok(mcap::io::MessageReader::new_with_options(
        std::io::BufReader::new(file),
        options,
    ))
}

impl McapSequence {
    /// Opens `path`, resolving `topics` (a configured topic that is absent falls back to the
    /// only topic of the right message type).
    pub fn open(path: &Path, topics: &McapTopics) -> Result<Self> {
        let scan = scan(path)?;
        let resolved = resolve_topics(topics, &scan.schema_of);
        let small = decode_small(path, scan.messages, &resolved)?;
        let frame_times_ns = resolved
            .image
            .as_ref()
            .and_then(|t| scan.image_stamps.get(t))
            .cloned()
            .unwrap_or_default();
        check_stamps(path, &resolved, &small, &frame_times_ns)?;
        let attach_tolerance_ns = median_period_ns(&frame_times_ns)
            .map(|p| p / 2)
            .unwrap_or(50_000_000);
        let has = |t: &Option<String>| {
            t.as_ref()
                .is_some_and(|t| scan.image_stamps.contains_key(t))
        };
        let sensors = SensorSet {
            camera: None,
            depth: has(&resolved.depth),
            lidar: has(&resolved.lidar),
            imu: if small.imu.is_empty() {
                ImuKind::None
            } else {
                ImuKind::Full
            },
            ground_truth: !small.ground_truth.is_empty(),
        };
        let mut seq = Self {
            streams: SequenceStreams {
                info: SequenceInfo {
                    name: path
                        .file_stem()
                        .map(|s| s.to_string_lossy().into_owned())
                        .unwrap_or_else(|| "mcap".into()),
                    source: path.to_path_buf(),
                    format: SourceFormat::Mcap,
                    calibration: calibration(
                        small.camera_info,
                        &small.tf,
                        &scan.imu_meta,
                        resolved
                            .lidar
                            .as_ref()
                            .and_then(|t| scan.lidar_meta.get(t))
                            .unwrap_or(&BTreeMap::new()),
                    ),
                    sensors,
                },
                frame_times_ns,
                imu: small.imu,
                ground_truth: small.ground_truth,
            },
            path: path.to_path_buf(),
            topics: resolved,
            attach_tolerance_ns,
        };
        if !seq.streams.frame_times_ns.is_empty() {
            let first = seq.frames().next().transpose()?;
            seq.streams.info.sensors.camera = first.and_then(|f| f.image).map(|i| i.format);
        }
        Ok(seq)
    }

    /// The topics in use for each stream (`None` where the file has none).
    pub fn topic_summary(&self) -> Vec<(&'static str, Option<String>)> {
        let t = &self.topics;
        vec![
            ("image", t.image.clone()),
            ("depth", t.depth.clone()),
            ("lidar", t.lidar.clone()),
            ("imu", t.imu.clone()),
            ("pose", t.pose.clone()),
            ("camera_info", t.camera_info.clone()),
            ("tf_static", t.tf_static.clone()),
        ]
    }
}

fn median_period_ns(times: &[i64]) -> Option<i64> {
    let mut d: Vec<i64> = times.windows(2).map(|w| w[1] - w[0]).collect();
    if d.is_empty() {
        return None;
    }
    d.sort_unstable();
    Some(d[d.len() / 2])
}

/// What one streaming pass over a file finds: each topic's schema, the small messages (decoded
/// once the topics are resolved), the frame stamps of every image-like topic, IMU metadata.
struct Scan {
    schema_of: BTreeMap<String, String>,
    messages: Vec<(String, RosType, Vec<u8>)>,
    image_stamps: HashMap<String, Vec<i64>>,
    imu_meta: BTreeMap<String, String>,
    /// Channel metadata of each PointCloud2 topic (its layout, where the writer gave it).
    lidar_meta: BTreeMap<String, BTreeMap<String, String>>,
}

fn scan(path: &Path) -> Result<Scan> {
    let mut out = Scan {
        schema_of: BTreeMap::new(),
        messages: Vec::new(),
        image_stamps: HashMap::new(),
        imu_meta: BTreeMap::new(),
        lidar_meta: BTreeMap::new(),
    };
    let mut counts: HashMap<String, usize> = HashMap::new();
    for msg in message_reader(path)? {
        let msg = msg.map_err(|e| mcap_err(path, e))?;
        let topic = msg.channel.topic.clone();
        let schema = msg
            .channel
            .schema
            .as_ref()
            .map(|s| s.name.clone())
            .unwrap_or_default();
        out.schema_of
            .entry(topic.clone())
            .or_insert_with(|| schema.clone());
        let index = {
            let c = counts.entry(topic.clone()).or_default();
            *c += 1;
            *c - 1
        };
        let Some(ty) = RosType::from_schema_name(&schema) else {
            continue;
        };
        if msg.channel.message_encoding != "cdr" {
            return Err(msg_err(
                path,
                &topic,
                index,
                format!(
                    "message encoding '{}' is not cdr",
                    msg.channel.message_encoding
                ),
            ));
        }
        match ty {
            RosType::Imu | RosType::PoseStamped | RosType::CameraInfo | RosType::TfMessage => {
                if ty == RosType::Imu && out.imu_meta.is_empty() {
                    out.imu_meta = msg.channel.metadata.clone();
                }
                // Decoded after topic resolution; these are small.
                out.messages.push((topic, ty, msg.data.into_owned()));
            }
            RosType::Image | RosType::CompressedImage | RosType::PointCloud2 => {
                if ty == RosType::PointCloud2 && !out.lidar_meta.contains_key(&topic) {
                    out.lidar_meta
                        .insert(topic.clone(), msg.channel.metadata.clone());
                }
                let h: HeaderOnly = from_cdr(&msg.data)
                    .map_err(|e| msg_err(path, &topic, index, format!("bad CDR header: {e}")))?;
                out.image_stamps
                    .entry(topic)
                    .or_default()
                    .push(h.header.stamp.nanos());
            }
        }
    }
    Ok(out)
}

/// The small streams of the resolved topics, decoded.
struct SmallStreams {
    imu: Vec<ImuSample>,
    ground_truth: Vec<PoseStamped>,
    camera_info: Option<RosCameraInfo>,
    tf: Vec<RosTransformStamped>,
}

fn decode_small(
    path: &Path,
    messages: Vec<(String, RosType, Vec<u8>)>,
    resolved: &ResolvedTopics,
) -> Result<SmallStreams> {
    let mut out = SmallStreams {
        imu: Vec::new(),
        ground_truth: Vec::new(),
        camera_info: None,
        tf: Vec::new(),
    };
    let mut per_topic_index: HashMap<String, usize> = HashMap::new();
    for (topic, ty, data) in messages {
        let index = {
            let c = per_topic_index.entry(topic.clone()).or_default();
            *c += 1;
            *c - 1
        };
        let bad = |e: String| {
            msg_err(
                path,
                &topic,
                index,
                format!("cannot decode {}: {e}", ty.schema_name()),
            )
        };
        match ty {
            RosType::Imu if Some(&topic) == resolved.imu.as_ref() => {
                let m: RosImu = from_cdr(&data).map_err(bad)?;
                let v = [
                    m.angular_velocity.x,
                    m.angular_velocity.y,
                    m.angular_velocity.z,
                    m.linear_acceleration.x,
                    m.linear_acceleration.y,
                    m.linear_acceleration.z,
                ];
                if v.iter().any(|x| !x.is_finite()) {
                    return Err(msg_err(path, &topic, index, "IMU value is not finite"));
                }
                out.imu.push(ImuSample {
                    t_ns: m.header.stamp.nanos(),
                    gyro_rad_per_s: Vector3::new(v[0], v[1], v[2]),
                    accel_m_per_s2: Vector3::new(v[3], v[4], v[5]),
                });
            }
            RosType::PoseStamped if Some(&topic) == resolved.pose.as_ref() => {
                let m: RosPoseStamped = from_cdr(&data).map_err(bad)?;
                let p = m.pose.position;
                let q = m.pose.orientation;
                let pose =
                    pose_from_translation_quaternion_xyzw([p.x, p.y, p.z], [q.x, q.y, q.z, q.w])
                        .ok_or_else(|| {
                            msg_err(
                                path,
                                &topic,
                                index,
                                "pose is not finite or has a zero quaternion",
                            )
                        })?;
                out.ground_truth.push(PoseStamped {
                    t_ns: m.header.stamp.nanos(),
                    world_from_body: pose,
                });
            }
            RosType::CameraInfo
                if Some(&topic) == resolved.camera_info.as_ref() && out.camera_info.is_none() =>
            {
                out.camera_info = Some(from_cdr(&data).map_err(bad)?);
            }
            RosType::TfMessage if Some(&topic) == resolved.tf_static.as_ref() => {
                let m: RosTfMessage = from_cdr(&data).map_err(bad)?;
                out.tf.extend(m.transforms);
            }
            _ => {}
        }
    }
    Ok(out)
}

/// IMU, ground-truth and frame stamps must increase strictly, per topic.
fn check_stamps(
    path: &Path,
    resolved: &ResolvedTopics,
    small: &SmallStreams,
    frame_times_ns: &[i64],
) -> Result<()> {
    let path_s = path.display().to_string();
    let check = |topic: &Option<String>, times: &[i64]| -> Result<()> {
        let labels: Vec<String> = (0..times.len()).map(|i| format!("message {i}")).collect();
        check_strictly_increasing(
            &format!("{path_s}: topic {}", topic.as_deref().unwrap_or("?")),
            times,
            &labels,
        )
    };
    check(
        &resolved.imu,
        &small.imu.iter().map(|s| s.t_ns).collect::<Vec<_>>(),
    )?;
    check(
        &resolved.pose,
        &small
            .ground_truth
            .iter()
            .map(|s| s.t_ns)
            .collect::<Vec<_>>(),
    )?;
    check(&resolved.image, frame_times_ns)
}

/// The calibration from the camera info, the static transforms and the IMU topic's metadata.
fn calibration(
    camera_info: Option<RosCameraInfo>,
    tf: &[RosTransformStamped],
    imu_meta: &BTreeMap<String, String>,
    lidar_meta: &BTreeMap<String, String>,
) -> Calibration {
    let transform = |child: &str| -> Option<Pose> {
        tf.iter()
            .find(|t| t.header.frame_id == frame_ids::BODY && t.child_frame_id == child)
            .and_then(|t| {
                let (tr, q) = (t.transform.translation, t.transform.rotation);
                pose_from_translation_quaternion_xyzw([tr.x, tr.y, tr.z], [q.x, q.y, q.z, q.w])
            })
    };
    let camera = camera_info.map(|ci| CameraIntrinsics {
        width: ci.width,
        height: ci.height,
        fx: ci.k[0],
        fy: ci.k[4],
        cx: ci.k[2],
        cy: ci.k[5],
        distortion: if ci.d.iter().all(|d| *d == 0.0) {
            Vec::new()
        } else {
            ci.d
        },
    });
    let meta = |k: &str| imu_meta.get(k).and_then(|v| v.parse::<f64>().ok());
    let imu_noise = match (
        meta("gyroscope_noise_density"),
        meta("gyroscope_random_walk"),
        meta("accelerometer_noise_density"),
        meta("accelerometer_random_walk"),
    ) {
        (Some(a), Some(b), Some(c), Some(d)) => Some(ImuNoise {
            gyro_noise_density: a,
            gyro_random_walk: b,
            accel_noise_density: c,
            accel_random_walk: d,
        }),
        _ => None,
    };
    Calibration {
        camera,
        body_from_camera: transform(frame_ids::CAMERA).unwrap_or_else(Pose::identity),
        body_from_lidar: transform(frame_ids::LIDAR),
        lidar_layout: RangeProjection::from_metadata(lidar_meta),
        imu_noise,
    }
}

fn resolve_topics(cfg: &McapTopics, schema_of: &BTreeMap<String, String>) -> ResolvedTopics {
    let of_type = |types: &[RosType], exclude: &[&str]| -> Vec<String> {
        schema_of
            .iter()
            .filter(|(t, s)| {
                !exclude.contains(&t.as_str())
                    && RosType::from_schema_name(s).is_some_and(|ty| types.contains(&ty))
            })
            .map(|(t, _)| t.clone())
            .collect()
    };
    let pick = |wanted: &str, types: &[RosType], exclude: &[&str]| -> Option<String> {
        if let Some(s) = schema_of.get(wanted) {
            return RosType::from_schema_name(s)
                .is_some_and(|ty| types.contains(&ty))
                .then(|| wanted.to_string());
        }
        let candidates = of_type(types, exclude);
        (candidates.len() == 1).then(|| candidates[0].clone())
    };
    let depth = schema_of
        .contains_key(&cfg.depth)
        .then(|| cfg.depth.clone());
    let image = pick(
        &cfg.image,
        &[RosType::Image, RosType::CompressedImage],
        &[cfg.depth.as_str()],
    );
    ResolvedTopics {
        image,
        depth,
        lidar: pick(&cfg.lidar, &[RosType::PointCloud2], &[]),
        imu: pick(&cfg.imu, &[RosType::Imu], &[]),
        pose: pick(&cfg.pose, &[RosType::PoseStamped], &[]),
        camera_info: pick(&cfg.camera_info, &[RosType::CameraInfo], &[]),
        tf_static: pick(&cfg.tf_static, &[RosType::TfMessage], &[]),
    }
}

/// Decodes a sensor_msgs/Image (camera encodings) into an [`Image`].
fn decode_image(m: &RosImage) -> std::result::Result<Image, String> {
    let (w, h) = (m.width as usize, m.height as usize);
    let step = m.step as usize;
    type Reorder = fn(&[u8]) -> [u8; 3];
    let (format, bpp, reorder): (PixelFormat, usize, Reorder) = match m.encoding.as_str() {
        "mono8" | "8UC1" => (PixelFormat::Gray8, 1, |p| [p[0], 0, 0]),
        "rgb8" => (PixelFormat::Rgb8, 3, |p| [p[0], p[1], p[2]]),
        "bgr8" => (PixelFormat::Rgb8, 3, |p| [p[2], p[1], p[0]]),
        "rgba8" => (PixelFormat::Rgb8, 4, |p| [p[0], p[1], p[2]]),
        "bgra8" => (PixelFormat::Rgb8, 4, |p| [p[2], p[1], p[0]]),
        "mono16" | "16UC1" => (PixelFormat::Gray8, 2, |p| [p[1], 0, 0]),
        other => {
            return Err(format!(
                "unknown image encoding '{other}' (supported: mono8, rgb8, bgr8, rgba8, bgra8, mono16)"
            ));
        }
    };
    if step < w * bpp || m.data.len() < step * h {
        return Err(format!(
            "{}x{} {} needs {} bytes (step {}), message has {}",
            w,
            h,
            m.encoding,
            step * h,
            step,
            m.data.len()
        ));
    }
    let c = format.channels();
    let mut data = Vec::with_capacity(w * h * c);
    for y in 0..h {
        let row = &m.data[y * step..y * step + w * bpp];
        for px in row.chunks_exact(bpp) {
            let mut p = [0u8; 4];
            p[..bpp].copy_from_slice(px);
            if bpp == 2 && m.is_bigendian != 0 {
                p.swap(0, 1);
            }
            let v = reorder(&p);
            data.extend_from_slice(&v[..c]);
        }
    }
    Ok(Image {
        width: m.width,
        height: m.height,
        format,
        data,
    })
}

fn decode_compressed(m: &RosCompressedImage) -> std::result::Result<Image, String> {
    let img = image::load_from_memory(&m.data)
        .map_err(|e| format!("compressed image ({}) does not decode: {e}", m.format))?;
    let (width, height) = (img.width(), img.height());
    Ok(match img {
        image::DynamicImage::ImageLuma8(b) => Image {
            width,
            height,
            format: PixelFormat::Gray8,
            data: b.into_raw(),
        },
        other => Image {
            width,
            height,
            format: PixelFormat::Rgb8,
            data: other.to_rgb8().into_raw(),
        },
    })
}

fn decode_depth(m: &RosImage) -> std::result::Result<DepthImage, String> {
    let (w, h) = (m.width as usize, m.height as usize);
    let step = m.step as usize;
    let (bpp, scale): (usize, f32) = match m.encoding.as_str() {
        "32FC1" => (4, 1.0),
        "16UC1" | "mono16" => (2, 1e-3),
        other => {
            return Err(format!(
                "unknown depth encoding '{other}' (supported: 32FC1 metres, 16UC1 millimetres)"
            ));
        }
    };
    if step < w * bpp || m.data.len() < step * h {
        return Err(format!(
            "depth {w}x{h} {} needs {} bytes, message has {}",
            m.encoding,
            step * h,
            m.data.len()
        ));
    }
    let mut depth_m = Vec::with_capacity(w * h);
    for y in 0..h {
        for px in m.data[y * step..y * step + w * bpp].chunks_exact(bpp) {
            let v = if bpp == 4 {
                let b = [px[0], px[1], px[2], px[3]];
                if m.is_bigendian != 0 {
                    f32::from_be_bytes(b)
                } else {
                    f32::from_le_bytes(b)
                }
            } else {
                let b = [px[0], px[1]];
                (if m.is_bigendian != 0 {
                    u16::from_be_bytes(b)
                } else {
                    u16::from_le_bytes(b)
                }) as f32
                    * scale
            };
            depth_m.push(if v.is_finite() && v > 0.0 { v } else { 0.0 });
        }
    }
    Ok(DepthImage {
        width: m.width,
        height: m.height,
        depth_m,
    })
}

fn decode_cloud(m: &RosPointCloud2) -> std::result::Result<LidarScan, String> {
    let field = |name: &str| m.fields.iter().find(|f| f.name == name);
    let read = |f: &RosPointField, p: &[u8]| -> std::result::Result<f32, String> {
        let o = f.offset as usize;
        match f.datatype {
            POINT_FIELD_FLOAT32 => {
                let b: [u8; 4] = p
                    .get(o..o + 4)
                    .ok_or("point field out of range")?
                    .try_into()
                    .map_err(|_| "field")?;
                Ok(if m.is_bigendian {
                    f32::from_be_bytes(b)
                } else {
                    f32::from_le_bytes(b)
                })
            }
            POINT_FIELD_FLOAT64 => {
                let b: [u8; 8] = p
                    .get(o..o + 8)
                    .ok_or("point field out of range")?
                    .try_into()
                    .map_err(|_| "field")?;
                Ok((if m.is_bigendian {
                    f64::from_be_bytes(b)
                } else {
                    f64::from_le_bytes(b)
                }) as f32)
            }
            d => Err(format!(
                "field '{}' has datatype {d}; only FLOAT32 and FLOAT64 are supported",
                f.name
            )),
        }
    };
    let (fx, fy, fz) = match (field("x"), field("y"), field("z")) {
        (Some(x), Some(y), Some(z)) => (x, y, z),
        _ => return Err("PointCloud2 lacks x, y or z fields".into()),
    };
    let fi = field("intensity");
    let n = m.width as usize * m.height as usize;
    let step = m.point_step as usize;
    if step == 0 || m.data.len() < n * step {
        return Err(format!(
            "{n} points of {step} bytes need {} bytes, message has {}",
            n * step,
            m.data.len()
        ));
    }
    let mut points = Vec::with_capacity(n);
    let mut intensity = fi.map(|_| Vec::with_capacity(n));
    for p in m.data.chunks_exact(step).take(n) {
        let xyz = [read(fx, p)?, read(fy, p)?, read(fz, p)?];
        if xyz.iter().all(|v| v.is_finite()) {
            points.push(xyz);
            if let (Some(f), Some(out)) = (fi, intensity.as_mut()) {
                out.push(read(f, p)?);
            }
        }
    }
    Ok(LidarScan {
        points_in_lidar: points,
        intensity,
    })
}

/// A frame being assembled from its messages.
#[derive(Default)]
struct PartialFrame {
    image: Option<Image>,
    depth: Option<DepthImage>,
    lidar: Option<LidarScan>,
}

/// Streams frames from the mapped file.
struct FrameStream<'a> {
    seq: &'a McapSequence,
    stream: Option<mcap::io::MessageReader<std::io::BufReader<std::fs::File>>>,
    start: usize,
    next_emit: usize,
    pending: BTreeMap<usize, PartialFrame>,
    counts: HashMap<String, usize>,
    peeked: Option<mcap::Message<'static>>,
    done: bool,
}

impl FrameStream<'_> {
    fn frame_of(&self, t_ns: i64) -> Option<usize> {
        crate::data::tum::nearest_within(
            &self.seq.streams.frame_times_ns,
            t_ns,
            self.seq.attach_tolerance_ns,
        )
    }

    fn emit(&mut self, index: usize) -> Frame {
        let p = self.pending.remove(&index).unwrap_or_default();
        Frame {
            index,
            t_ns: self.seq.streams.frame_times_ns[index],
            image: p.image,
            depth: p.depth,
            lidar: p.lidar,
        }
    }
}

impl Iterator for FrameStream<'_> {
    type Item = Result<Frame>;

    fn next(&mut self) -> Option<Self::Item> {
        let n = self.seq.streams.frame_times_ns.len();
        loop {
            if self.next_emit >= n {
                return None;
            }
            // A frame is complete once the stream has passed its time by the tolerance.
            if self.done {
                let i = self.next_emit;
                self.next_emit += 1;
                return Some(Ok(self.emit(i)));
            }
            let Some(stream) = self.stream.as_mut() else {
                self.done = true;
                continue;
            };
            // A message past the next frame's time completes that frame: emit it before
            // decoding the message, which belongs to a later frame.
            let next_t = self.seq.streams.frame_times_ns[self.next_emit];
            if self
                .peeked
                .as_ref()
                .is_some_and(|m| (m.log_time as i64) > next_t + self.seq.attach_tolerance_ns)
            {
                let i = self.next_emit;
                self.next_emit += 1;
                return Some(Ok(self.emit(i)));
            }
            let next = match self.peeked.take() {
                Some(m) => Some(Ok(m)),
                None => stream.next(),
            };
            let msg = match next {
                None => {
                    self.done = true;
                    continue;
                }
                Some(Err(e)) => {
                    self.done = true;
                    self.next_emit = n;
                    return Some(Err(mcap_err(&self.seq.path, e)));
                }
                Some(Ok(m)) => m,
            };
            if (msg.log_time as i64) > next_t + self.seq.attach_tolerance_ns {
                self.peeked = Some(msg);
                continue;
            }
            if let Some(role) = self.role_of(&msg.channel.topic)
                && let Err(e) = self.attach(role, &msg)
            {
                return Some(Err(e));
            }
        }
    }
}

/// Which frame stream a message feeds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum FrameRole {
    Image,
    Depth,
    Lidar,
}

impl FrameStream<'_> {
    fn role_of(&self, topic: &str) -> Option<FrameRole> {
        let t = &self.seq.topics;
        if Some(topic) == t.image.as_deref() {
            Some(FrameRole::Image)
        } else if Some(topic) == t.depth.as_deref() {
            Some(FrameRole::Depth)
        } else if Some(topic) == t.lidar.as_deref() {
            Some(FrameRole::Lidar)
        } else {
            None
        }
    }

    /// Decodes a camera, depth or LIDAR message into the pending frame its stamp belongs to
    /// (nothing for frames already emitted or before the start). A message that does not
    /// decode ends the stream.
    fn attach(&mut self, role: FrameRole, msg: &mcap::Message) -> Result<()> {
        let topic = msg.channel.topic.as_str();
        let index = {
            let c = self.counts.entry(topic.to_string()).or_default();
            *c += 1;
            *c - 1
        };
        let path = &self.seq.path;
        let h: HeaderOnly = from_cdr(&msg.data)
            .map_err(|e| msg_err(path, topic, index, format!("bad CDR header: {e}")))?;
        let Some(fi) = self
            .frame_of(h.header.stamp.nanos())
            .filter(|&fi| fi >= self.start.max(self.next_emit))
        else {
            return Ok(());
        };
        let schema = msg
            .channel
            .schema
            .as_ref()
            .map(|s| s.name.as_str())
            .unwrap_or("");
        let decoded: std::result::Result<(), String> = (|| {
            let entry = self.pending.entry(fi).or_default();
            match (role, RosType::from_schema_name(schema)) {
                (FrameRole::Image, Some(RosType::CompressedImage)) => {
                    entry.image = Some(decode_compressed(&from_cdr(&msg.data)?)?)
                }
                (FrameRole::Image, _) => entry.image = Some(decode_image(&from_cdr(&msg.data)?)?),
                (FrameRole::Depth, _) => entry.depth = Some(decode_depth(&from_cdr(&msg.data)?)?),
                (FrameRole::Lidar, _) => entry.lidar = Some(decode_cloud(&from_cdr(&msg.data)?)?),
            }
            Ok(())
        })();
        decoded.map_err(|e| {
            self.next_emit = self.seq.streams.frame_times_ns.len();
            msg_err(&self.seq.path, topic, index, e)
        })
    }
}

impl Sequence for McapSequence {
    fn streams(&self) -> &SequenceStreams {
        &self.streams
    }
    fn frames_from(&self, start: usize) -> Box<dyn Iterator<Item = Result<Frame>> + Send + '_> {
        match message_reader(&self.path) {
            Ok(stream) => Box::new(FrameStream {
                seq: self,
                stream: Some(stream),
                start,
                next_emit: start,
                pending: BTreeMap::new(),
                counts: HashMap::new(),
                peeked: None,
                done: false,
            }),
            Err(e) => Box::new(std::iter::once(Err(mcap_err(&self.path, e)))),
        }
    }
}
