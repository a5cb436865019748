//! Sensor data to network inputs: resizing, the authors' normalisation, later-first stacking.

use super::{ModelConfig, ModelError, Result};
use crate::sensors::{DepthImage, Image, ImuSample, LidarScan, RangeProjection};
use candle_core::{Device, Tensor};

/// Per-channel mean subtracted after `x / 255` (the authors' code).
pub const IMAGE_MEAN: [f32; 3] = [0.411, 0.432, 0.45];
/// Range normalisation for LIDAR range images, metres.
pub const RANGE_SCALE_M: f32 = 80.0;
/// Depth normalisation for relocalization, metres.
pub const DEPTH_SCALE_M: f32 = 10.0;

fn image_chw(img: &Image, h: usize, w: usize) -> Vec<f32> {
    let rgb = img.to_rgb().resized(w as u32, h as u32);
    let mut out = vec![0f32; 3 * h * w];
    for (i, px) in rgb.data.chunks_exact(3).enumerate() {
        for c in 0..3 {
            out[c * h * w + i] = px[c] as f32 / 255.0 - IMAGE_MEAN[c];
        }
    }
    out
}

/// `(1, 6, H, W)`: `[curr, prev]` (later first), each resized and normalised.
pub fn visual_input(
    prev: &Image,
    curr: &Image,
    cfg: &ModelConfig,
    device: &Device,
) -> Result<Tensor> {
    let (h, w) = (cfg.flownet.height, cfg.flownet.width);
    let mut v = image_chw(curr, h, w);
    v.extend(image_chw(prev, h, w));
    Ok(Tensor::from_vec(v, (1, 6, h, w), device)?)
}

/// `(1, T, 6)`: channels `[ax, ay, az, wx, wy, wz]`; the window must have the model's length.
pub fn imu_input(window: &[ImuSample], cfg: &ModelConfig, device: &Device) -> Result<Tensor> {
    if window.len() != cfg.imu.window {
        return Err(ModelError::Input {
            input: "inertial",
            message: format!(
                "IMU window has {} samples, the model expects {} (set the pairing's IMU window to match)",
                window.len(),
                cfg.imu.window
            ),
        });
    }
    let [sa, sg] = cfg.imu.input_scale;
    let v: Vec<f32> = window
        .iter()
        .flat_map(|s| {
            let c = s.channels();
            [
                c[0] * sa,
                c[1] * sa,
                c[2] * sa,
                c[3] * sg,
                c[4] * sg,
                c[5] * sg,
            ]
            .map(|x| x as f32)
        })
        .collect();
    Ok(Tensor::from_vec(v, (1, window.len(), 6), device)?)
}

fn range_hw(scan: &LidarScan, proj: &RangeProjection, h: usize, w: usize) -> Vec<f32> {
    let r = proj.project(scan);
    // Nearest-neighbour resize keeps empty cells empty.
    let mut out = vec![0f32; h * w];
    for y in 0..h {
        let sy = y * r.rows / h;
        for x in 0..w {
            let sx = x * r.cols / w;
            out[y * w + x] = r.range_m[sy * r.cols + sx] / RANGE_SCALE_M;
        }
    }
    out
}

/// `(1, 2, H, W)`: range images of `[curr, prev]` (later first) in units of 80 m.
pub fn lidar_input(
    prev: &LidarScan,
    curr: &LidarScan,
    proj: &RangeProjection,
    cfg: &ModelConfig,
    device: &Device,
) -> Result<Tensor> {
    let (h, w) = (cfg.lidar_flownet.height, cfg.lidar_flownet.width);
    let mut v = range_hw(curr, proj, h, w);
    v.extend(range_hw(prev, proj, h, w));
    Ok(Tensor::from_vec(v, (1, 2, h, w), device)?)
}

/// `(1, 3, H, W)` normalised RGB.
pub fn rgb_input(img: &Image, cfg: &ModelConfig, device: &Device) -> Result<Tensor> {
    let (h, w) = (cfg.rgb_resnet.height, cfg.rgb_resnet.width);
    Ok(Tensor::from_vec(
        image_chw(img, h, w),
        (1, 3, h, w),
        device,
    )?)
}

/// `(1, 1, H, W)` depth in units of 10 m (nearest-neighbour resize).
pub fn depth_input(d: &DepthImage, cfg: &ModelConfig, device: &Device) -> Result<Tensor> {
    let (h, w) = (cfg.depth_resnet.height, cfg.depth_resnet.width);
    let (sw, sh) = (d.width as usize, d.height as usize);
    let mut v = vec![0f32; h * w];
    for y in 0..h {
        for x in 0..w {
            v[y * w + x] = d.depth_m[(y * sh / h) * sw + x * sw / w] / DEPTH_SCALE_M;
        }
    }
    Ok(Tensor::from_vec(v, (1, 1, h, w), device)?)
}

/// The network input of modality `m` for one frame pair, with a leading batch dimension of 1.
/// LIDAR scans are projected with the model's layout ([`ModelConfig::lidar_layout`]): scans of
/// another sensor are reprojected into it (see `pipeline::check_lidar_layout`).
pub fn modality_input(
    pair: &crate::data::FramePair,
    cfg: &ModelConfig,
    m: super::Modality,
    device: &Device,
) -> Result<Tensor> {
    use super::Modality;
    let missing = |what: &str| ModelError::Input {
        input: m.name(),
        message: format!("frame {} has no {what}", pair.curr.index),
    };
    match m {
        Modality::Visual => match (pair.prev.image.as_ref(), pair.curr.image.as_ref()) {
            (Some(a), Some(b)) => visual_input(a, b, cfg, device),
            _ => Err(missing("image")),
        },
        Modality::Inertial => imu_input(&pair.imu_window, cfg, device),
        Modality::Lidar => match (pair.prev.lidar.as_ref(), pair.curr.lidar.as_ref()) {
            (Some(a), Some(b)) => lidar_input(a, b, &cfg.lidar_layout, cfg, device),
            _ => Err(missing("LIDAR scan")),
        },
        Modality::Rgb => match pair.curr.image.as_ref() {
            Some(img) => rgb_input(img, cfg, device),
            None => Err(missing("image")),
        },
        Modality::Depth => match pair.curr.depth.as_ref() {
            Some(d) => depth_input(d, cfg, device),
            None => Err(missing("depth")),
        },
    }
}

/// The network inputs of one frame pair for all of `cfg`'s modalities.
pub fn pair_inputs(
    pair: &crate::data::FramePair,
    cfg: &ModelConfig,
    device: &Device,
) -> Result<super::ModelInputs> {
    let mut out = super::ModelInputs::default();
    for m in cfg.modalities() {
        out.set(m, modality_input(pair, cfg, m, device)?);
    }
    Ok(out)
}

/// The odometry target of a pair: body `prev_from_curr` as `[tx, ty, tz, rx, ry, rz]`.
pub fn relative_target(pair: &crate::data::FramePair) -> Option<[f32; 6]> {
    let v = crate::geometry::pose_to_translation_euler(&pair.prev_from_curr()?);
    Some(v.map(|x| x as f32))
}

/// The relocalization target of a pair: the later frame's `world_from_body` as
/// `[px, py, pz, qw, qx, qy, qz]`, the quaternion on the `qw >= 0` hemisphere (q and -q are the
/// same rotation; one sign keeps the L1 loss well defined).
pub fn absolute_target(pair: &crate::data::FramePair) -> Option<[f32; 7]> {
    let pose = pair.world_from_curr?;
    let t = pose.translation.vector;
    let q = pose.rotation.quaternion();
    let s = if q.w < 0.0 { -1.0 } else { 1.0 };
    Some([t.x, t.y, t.z, s * q.w, s * q.i, s * q.j, s * q.k].map(|x| x as f32))
}

/// The training target of a pair for `cfg`'s task: relative `[t, r]` (odometry, 6 values) or
/// absolute `[p, q]` (relocalization, 7 values).
pub fn task_target(pair: &crate::data::FramePair, cfg: &ModelConfig) -> Option<Vec<f32>> {
    match cfg.task {
        super::Task::Reloc => absolute_target(pair).map(|v| v.to_vec()),
        _ => relative_target(pair).map(|v| v.to_vec()),
    }
}

/// The pose a network output stands for: an absolute `[p, q]` (relocalization, quaternion
/// normalised) or a relative `[t, Euler r]`.
pub fn output_pose(v: &[f32], task: super::Task) -> Option<crate::geometry::Pose> {
    use nalgebra::{Quaternion, Translation3, UnitQuaternion};
    match task {
        super::Task::Reloc if v.len() >= 7 => {
            let q = Quaternion::new(v[3] as f64, v[4] as f64, v[5] as f64, v[6] as f64);
            if q.norm() < 1e-12 || !q.norm().is_finite() {
                return None;
            }
            Some(crate::geometry::Pose::from_parts(
                Translation3::new(v[0] as f64, v[1] as f64, v[2] as f64),
                UnitQuaternion::from_quaternion(q),
            ))
        }
        super::Task::Reloc => None,
        _ if v.len() >= 6 => Some(crate::geometry::pose_from_translation_euler(
            &[v[0], v[1], v[2], v[3], v[4], v[5]].map(|x| x as f64),
        )),
        _ => None,
    }
}
