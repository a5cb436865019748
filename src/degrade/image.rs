//! Image degradations: occlusion, blur (ego-motion or box), missing, noise, brightness.

use crate::geometry::{Pose, interpolate_pose};
use crate::sensors::{CameraIntrinsics, Image};
use nalgebra::{Point3, Vector3};
use rand::Rng;
use rand_distr::{Distribution, Normal};

/// Zeroes a rectangle scaled with the image as the paper's 128x128 at 256x512: height
/// `fraction * H`, width `fraction * W / 2` (so `fraction = 0.5` is the paper's patch).
/// Returns `(x, y, width, height)` of the patch; the top-left corner is uniform with the patch
/// inside the image (the authors' h in [0, 128), w in [0, 384) at 256x512).
pub fn occlude(img: &mut Image, fraction: f64, rng: &mut impl Rng) -> (u32, u32, u32, u32) {
    let ph = ((img.height as f64 * fraction).round() as u32).clamp(1, img.height);
    let pw = ((img.width as f64 * fraction / 2.0).round() as u32).clamp(1, img.width);
    let y0 = rng.random_range(0..=img.height - ph);
    let x0 = rng.random_range(0..=img.width - pw);
    let c = img.format.channels();
    for y in y0..y0 + ph {
        let row = (y * img.width) as usize * c;
        img.data[row + x0 as usize * c..row + (x0 + pw) as usize * c].fill(0);
    }
    (x0, y0, pw, ph)
}

/// The authors' box blur (side pixels at this width) plus salt-and-pepper noise (`amount` of
/// pixels set to 0 or 255).
pub fn box_blur_salt_pepper(img: &mut Image, side_px: usize, amount: f64, rng: &mut impl Rng) {
    let (w, h, c) = (
        img.width as usize,
        img.height as usize,
        img.format.channels(),
    );
    let r = (side_px / 2) as isize;
    let src = img.data.clone();
    // Separable box filter with clamped borders.
    let mut tmp = vec![0f32; src.len()];
    for y in 0..h {
        for x in 0..w {
            for ch in 0..c {
                let mut s = 0.0;
                for dx in -r..=r {
                    let xx = (x as isize + dx).clamp(0, w as isize - 1) as usize;
                    s += src[(y * w + xx) * c + ch] as f32;
                }
                tmp[(y * w + x) * c + ch] = s / (2 * r + 1) as f32;
            }
        }
    }
    for y in 0..h {
        for x in 0..w {
            for ch in 0..c {
                let mut s = 0.0;
                for dy in -r..=r {
                    let yy = (y as isize + dy).clamp(0, h as isize - 1) as usize;
                    s += tmp[(yy * w + x) * c + ch];
                }
                img.data[(y * w + x) * c + ch] = (s / (2 * r + 1) as f32).round() as u8;
            }
        }
    }
    for px in 0..w * h {
        if rng.random_bool(amount) {
            let v = if rng.random_bool(0.5) { 255 } else { 0 };
            img.data[px * c..px * c + c].fill(v);
        }
    }
}

/// Depth assumed for pixels without a depth measurement when blurring, metres.
pub const BLUR_ASSUMED_DEPTH_M: f64 = 10.0;
/// Samples along each pixel's motion path.
const BLUR_SAMPLES: usize = 9;

fn bilinear(img: &Image, x: f64, y: f64, ch: usize) -> f32 {
    let (w, h, c) = (
        img.width as usize,
        img.height as usize,
        img.format.channels(),
    );
    let x = x.clamp(0.0, (w - 1) as f64);
    let y = y.clamp(0.0, (h - 1) as f64);
    let (x0, y0) = (x.floor() as usize, y.floor() as usize);
    let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
    let (fx, fy) = ((x - x0 as f64) as f32, (y - y0 as f64) as f32);
    let p = |xx: usize, yy: usize| img.data[(yy * w + xx) * c + ch] as f32;
    (p(x0, y0) * (1.0 - fx) + p(x1, y0) * fx) * (1.0 - fy)
        + (p(x0, y1) * (1.0 - fx) + p(x1, y1) * fx) * fy
}

/// Motion blur from the camera's ego-motion: the camera moves by `end_from_start` (its pose at
/// the exposure start in the frame of the exposure end) while the shutter is open; each pixel
/// averages the image along the path its scene point traces. Depth per pixel from `depth_m`
/// (0 = unknown) or [`BLUR_ASSUMED_DEPTH_M`]. Returns the largest image displacement (pixels).
pub fn ego_motion_blur(
    img: &mut Image,
    intrinsics: &CameraIntrinsics,
    depth_m: Option<&[f32]>,
    end_from_start: &Pose,
) -> f64 {
    let (w, h, c) = (
        img.width as usize,
        img.height as usize,
        img.format.channels(),
    );
    let k = intrinsics.scaled_to(img.width, img.height);
    let src = img.clone();
    let poses: Vec<Pose> = (0..BLUR_SAMPLES)
        .map(|i| {
            interpolate_pose(
                &Pose::identity(),
                end_from_start,
                i as f64 / (BLUR_SAMPLES - 1) as f64,
            )
        })
        .map(|end_from_s| end_from_s.inverse())
        .collect();
    let mut max_shift = 0.0f64;
    for y in 0..h {
        for x in 0..w {
            let d = depth_m
                .and_then(|d| d.get(y * w + x).copied())
                .filter(|d| *d > 0.0 && d.is_finite())
                .map(f64::from)
                .unwrap_or(BLUR_ASSUMED_DEPTH_M);
            let p_end = Point3::from(
                Vector3::new((x as f64 - k.cx) / k.fx, (y as f64 - k.cy) / k.fy, 1.0) * d,
            );
            let mut acc = [0f32; 3];
            let mut n = 0.0f32;
            for s_from_end in &poses {
                let p = s_from_end * p_end;
                if p.z <= 1e-3 {
                    continue;
                }
                let (u, v) = (k.fx * p.x / p.z + k.cx, k.fy * p.y / p.z + k.cy);
                max_shift = max_shift.max(((u - x as f64).powi(2) + (v - y as f64).powi(2)).sqrt());
                for (ch, a) in acc.iter_mut().enumerate().take(c) {
                    *a += bilinear(&src, u, v, ch);
                }
                n += 1.0;
            }
            if n > 0.0 {
                for (ch, a) in acc.iter().enumerate().take(c) {
                    img.data[(y * w + x) * c + ch] = (a / n).round().clamp(0.0, 255.0) as u8;
                }
            }
        }
    }
    max_shift
}

/// Additive Gaussian noise (grey levels).
pub fn add_noise(img: &mut Image, sigma: f64, rng: &mut impl Rng) {
    if let Ok(n) = Normal::new(0.0, sigma) {
        for v in img.data.iter_mut() {
            *v = (*v as f64 + n.sample(rng)).round().clamp(0.0, 255.0) as u8;
        }
    }
}

/// Multiplies intensities by `gain` after a gamma `gamma` (1 = none), clipping at 255.
pub fn apply_gain(img: &mut Image, gain: f64, gamma: f64) {
    for v in img.data.iter_mut() {
        let x = (*v as f64 / 255.0).powf(gamma) * gain;
        *v = (x * 255.0).round().clamp(0.0, 255.0) as u8;
    }
}
