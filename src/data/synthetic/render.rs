//! Ray-cast rendering of a [`Scene`]: pinhole camera (RGB + z-depth) and a spinning LIDAR.

use super::scene::{Scene, V3};
use super::texture::{Rgb, RoadField};
use crate::geometry::Pose;
use crate::sensors::{
    CameraIntrinsics, DepthImage, Image, LidarScan, PixelFormat, RangeProjection,
};
use rand::Rng;
use rand_distr::{Distribution, Normal};
use rayon::prelude::*;

/// Lighting model of a world.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Lighting {
    /// Sun and sky.
    Outdoor,
    /// Ceiling light, no sky.
    Indoor,
}

/// A pinhole camera with precomputed ray directions.
#[derive(Debug, Clone)]
pub struct CameraRig {
    /// Intrinsics (no distortion).
    pub intrinsics: CameraIntrinsics,
    dirs_in_camera: Vec<V3>,
    pixel_angle_rad: f32,
    /// Farthest surface rendered, metres.
    pub max_range_m: f32,
}

impl CameraRig {
    /// A rig for `intrinsics` (x right, y down, z forward).
    pub fn new(intrinsics: CameraIntrinsics, max_range_m: f32) -> Self {
        let (w, h) = (intrinsics.width as usize, intrinsics.height as usize);
        let mut dirs = Vec::with_capacity(w * h);
        for y in 0..h {
            for x in 0..w {
                let dx = (x as f64 - intrinsics.cx) / intrinsics.fx;
                let dy = (y as f64 - intrinsics.cy) / intrinsics.fy;
                let n = (dx * dx + dy * dy + 1.0).sqrt();
                dirs.push([(dx / n) as f32, (dy / n) as f32, (1.0 / n) as f32]);
            }
        }
        Self {
            pixel_angle_rad: (1.0 / intrinsics.fx) as f32,
            intrinsics,
            dirs_in_camera: dirs,
            max_range_m,
        }
    }

    /// A camera with a horizontal field of view of `hfov_deg` and square pixels.
    pub fn with_fov(width: u32, height: u32, hfov_deg: f64, max_range_m: f32) -> Self {
        let f = width as f64 / 2.0 / (hfov_deg.to_radians() / 2.0).tan();
        Self::new(
            CameraIntrinsics {
                width,
                height,
                fx: f,
                fy: f,
                cx: width as f64 / 2.0 - 0.5,
                cy: height as f64 / 2.0 - 0.5,
                distortion: Vec::new(),
            },
            max_range_m,
        )
    }
}

fn rotation_f32(pose: &Pose) -> ([[f32; 3]; 3], V3) {
    let r = pose.rotation.to_rotation_matrix();
    let m = r.matrix();
    let mut out = [[0.0f32; 3]; 3];
    for (i, row) in out.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = m[(i, j)] as f32;
        }
    }
    let t = pose.translation.vector;
    (out, [t.x as f32, t.y as f32, t.z as f32])
}

#[inline]
fn rotate(r: &[[f32; 3]; 3], v: V3) -> V3 {
    [
        r[0][0] * v[0] + r[0][1] * v[1] + r[0][2] * v[2],
        r[1][0] * v[0] + r[1][1] * v[1] + r[1][2] * v[2],
        r[2][0] * v[0] + r[2][1] * v[1] + r[2][2] * v[2],
    ]
}

fn sky(d: V3) -> Rgb {
    let t = d[2].clamp(0.0, 1.0).sqrt();
    [0.78 - 0.4 * t, 0.84 - 0.3 * t, 0.92 - 0.1 * t]
}

#[inline]
fn to_srgb8(c: f32) -> u8 {
    (c.clamp(0.0, 1.0).sqrt() * 255.0 + 0.5) as u8
}

/// Renders an RGB image and its z-depth (metres, 0 = nothing within range) from
/// `world_from_camera`; a town's ground is shaded from `road`, which must serve every sample
/// within the rig's range of the camera ([`super::driving::RoadWindow::around`]).
pub fn render_camera(
    scene: &Scene,
    rig: &CameraRig,
    world_from_camera: &Pose,
    lighting: Lighting,
    road: Option<&RoadField>,
) -> (Image, DepthImage) {
    let (w, h) = (
        rig.intrinsics.width as usize,
        rig.intrinsics.height as usize,
    );
    let (r, o) = rotation_f32(world_from_camera);
    let mut rgb = vec![0u8; w * h * 3];
    let mut depth = vec![0.0f32; w * h];
    rgb.par_chunks_mut(w * 3)
        .zip(depth.par_chunks_mut(w))
        .enumerate()
        .for_each(|(y, (row_rgb, row_depth))| {
            for x in 0..w {
                let dc = rig.dirs_in_camera[y * w + x];
                let d = rotate(&r, dc);
                let color = match scene.cast(o, d, rig.max_range_m) {
                    Some(hit) => {
                        let p = [
                            o[0] + hit.t * d[0],
                            o[1] + hit.t * d[1],
                            o[2] + hit.t * d[2],
                        ];
                        let cos =
                            (hit.normal[0] * d[0] + hit.normal[1] * d[1] + hit.normal[2] * d[2])
                                .abs()
                                .max(0.05);
                        // Geometric mean of the footprint's two axes (t*a across, t*a/cos along):
                        // an isotropic stand-in for anisotropic filtering, so grazing road
                        // surfaces keep their lateral detail.
                        let footprint = hit.t * rig.pixel_angle_rad / cos.sqrt();
                        let albedo = scene
                            .material(&hit)
                            .map(|m| m.albedo(p, hit.uv, footprint, road))
                            .unwrap_or([0.5, 0.5, 0.5]);
                        let light = match lighting {
                            Lighting::Outdoor => super::texture::sun_shading(hit.normal),
                            Lighting::Indoor => super::texture::room_shading(hit.normal),
                        };
                        row_depth[x] = hit.t * dc[2];
                        let c = [albedo[0] * light, albedo[1] * light, albedo[2] * light];
                        if lighting == Lighting::Outdoor {
                            // Aerial perspective: distant surfaces fade towards the horizon.
                            let fog = (hit.t / (rig.max_range_m * 1.6)).min(1.0);
                            let s = sky([d[0], d[1], 0.0]);
                            [
                                c[0] + (s[0] - c[0]) * fog,
                                c[1] + (s[1] - c[1]) * fog,
                                c[2] + (s[2] - c[2]) * fog,
                            ]
                        } else {
                            c
                        }
                    }
                    None => sky(d),
                };
                row_rgb[x * 3] = to_srgb8(color[0]);
                row_rgb[x * 3 + 1] = to_srgb8(color[1]);
                row_rgb[x * 3 + 2] = to_srgb8(color[2]);
            }
        });
    (
        Image {
            width: w as u32,
            height: h as u32,
            format: PixelFormat::Rgb8,
            data: rgb,
        },
        DepthImage {
            width: w as u32,
            height: h as u32,
            depth_m: depth,
        },
    )
}

/// A spinning multi-beam LIDAR: one ray per cell of its range projection.
#[derive(Debug, Clone)]
pub struct LidarRig {
    /// Beam layout (also the range-image layout).
    pub projection: RangeProjection,
    dirs_in_lidar: Vec<V3>,
    /// Maximum range, metres.
    pub max_range_m: f32,
    /// Range noise standard deviation, metres.
    pub range_noise_m: f32,
}

impl LidarRig {
    /// A rig firing one ray per range-image cell.
    pub fn new(projection: RangeProjection, max_range_m: f32, range_noise_m: f32) -> Self {
        let mut dirs = Vec::with_capacity(projection.rows * projection.cols);
        let beta_max = projection.elevation_max_deg.to_radians();
        for row in 0..projection.rows {
            let beta = beta_max - row as f64 * projection.d_beta_rad();
            for col in 0..projection.cols {
                let alpha = std::f64::consts::PI - col as f64 * projection.d_alpha_rad();
                dirs.push([
                    (beta.cos() * alpha.cos()) as f32,
                    (beta.cos() * alpha.sin()) as f32,
                    beta.sin() as f32,
                ]);
            }
        }
        Self {
            projection,
            dirs_in_lidar: dirs,
            max_range_m,
            range_noise_m,
        }
    }
}

/// One sweep from `world_from_lidar` (instantaneous: no motion skew), with Gaussian range noise
/// drawn from `rng`; points in the LIDAR frame.
pub fn scan_lidar(
    scene: &Scene,
    rig: &LidarRig,
    world_from_lidar: &Pose,
    rng: &mut impl Rng,
) -> LidarScan {
    let (r, o) = rotation_f32(world_from_lidar);
    let ranges: Vec<Option<f32>> = rig
        .dirs_in_lidar
        .par_iter()
        .map(|&dl| scene.cast(o, rotate(&r, dl), rig.max_range_m).map(|h| h.t))
        .collect();
    let noise = Normal::new(0.0f32, rig.range_noise_m.max(1e-9)).ok();
    let mut points = Vec::with_capacity(ranges.len());
    let mut intensity = Vec::with_capacity(ranges.len());
    for (dl, range) in rig.dirs_in_lidar.iter().zip(ranges) {
        if let Some(t) = range {
            let n = noise.map(|n| n.sample(rng)).unwrap_or(0.0);
            let t = (t + n).max(0.05);
            points.push([dl[0] * t, dl[1] * t, dl[2] * t]);
            intensity.push((1.0 - t / rig.max_range_m).clamp(0.0, 1.0));
        }
    }
    LidarScan {
        points_in_lidar: points,
        intensity: Some(intensity),
    }
}
