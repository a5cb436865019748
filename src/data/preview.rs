//! Contact sheets of frames (camera, depth, LIDAR range image) for a quick look at a sequence.

use super::{DataError, Result, Sequence};
use crate::sensors::{DepthImage, Image, PixelFormat, RangeProjection};
use std::path::Path;

/// Grey-to-colour ramp for depth and range (near = bright).
fn ramp(v: f32, max: f32) -> [u8; 3] {
    if v <= 0.0 || !v.is_finite() {
        return [0, 0, 0];
    }
    let s = (1.0 - (v / max).clamp(0.0, 1.0)).powf(1.5);
    [
        (255.0 * s) as u8,
        (255.0 * s * s) as u8,
        (80.0 + 175.0 * (1.0 - s)) as u8,
    ]
}

fn depth_to_rgb(d: &DepthImage, max_m: f32) -> Image {
    Image {
        width: d.width,
        height: d.height,
        format: PixelFormat::Rgb8,
        data: d.depth_m.iter().flat_map(|&v| ramp(v, max_m)).collect(),
    }
}

fn blit(dst: &mut Image, src: &Image, x0: u32, y0: u32) {
    let src = src.to_rgb();
    for y in 0..src.height.min(dst.height.saturating_sub(y0)) {
        for x in 0..src.width.min(dst.width.saturating_sub(x0)) {
            let s = ((y * src.width + x) * 3) as usize;
            let d = (((y + y0) * dst.width + x + x0) * 3) as usize;
            dst.data[d..d + 3].copy_from_slice(&src.data[s..s + 3]);
        }
    }
}

/// One row per requested frame: image | depth | LIDAR range image (32 x 512, HDL-32 layout),
/// each scaled to the image height.
pub fn contact_sheet(seq: &dyn Sequence, indices: &[usize]) -> Result<Image> {
    let mut frames = Vec::new();
    for &i in indices {
        if i >= seq.frame_count() {
            return Err(DataError::Frame {
                sequence: seq.info().name.clone(),
                frame: i,
                message: format!("the sequence has {} frames", seq.frame_count()),
            });
        }
        let frame = seq
            .frames_from(i)
            .next()
            .transpose()?
            .ok_or_else(|| DataError::Frame {
                sequence: seq.info().name.clone(),
                frame: i,
                message: "no frame".into(),
            })?;
        frames.push(frame);
    }
    Ok(frames_sheet(
        &frames,
        &seq.info().calibration.lidar_layout_or_default(),
    ))
}

/// The contact sheet of frames already in memory (see [`contact_sheet`]); LIDAR scans are drawn
/// as range images of `lidar_layout` (the sequence's).
pub fn frames_sheet(frames: &[super::Frame], lidar_layout: &RangeProjection) -> Image {
    let mut tiles: Vec<Vec<Image>> = Vec::new();
    for frame in frames {
        let mut row = Vec::new();
        let h = frame.image.as_ref().map(|im| im.height).unwrap_or(128);
        if let Some(img) = &frame.image {
            row.push(img.to_rgb());
        }
        if let Some(d) = &frame.depth {
            let max = d.depth_m.iter().cloned().fold(0.0f32, f32::max).min(60.0);
            row.push(depth_to_rgb(d, max.max(1.0)));
        }
        if let Some(scan) = &frame.lidar {
            let r = lidar_layout.project(scan);
            let d = DepthImage {
                width: r.cols as u32,
                height: r.rows as u32,
                depth_m: r.range_m,
            };
            let img = depth_to_rgb(&d, 50.0);
            let w = (img.width as f32 * h as f32 / img.height as f32 / 4.0) as u32;
            row.push(img.resized(w.max(1), h));
        }
        tiles.push(row);
    }
    let width = tiles
        .iter()
        .map(|r| r.iter().map(|t| t.width + 4).sum::<u32>())
        .max()
        .unwrap_or(1);
    let height: u32 = tiles
        .iter()
        .map(|r| r.iter().map(|t| t.height).max().unwrap_or(0) + 4)
        .sum();
    let mut sheet = Image::zeros(width.max(1), height.max(1), PixelFormat::Rgb8);
    let mut y = 0;
    for row in &tiles {
        let mut x = 0;
        for t in row {
            blit(&mut sheet, t, x, y);
            x += t.width + 4;
        }
        y += row.iter().map(|t| t.height).max().unwrap_or(0) + 4;
    }
    sheet
}

/// Saves an image as PNG (via a temporary file and a rename).
pub fn save_png(img: &Image, path: &Path) -> Result<()> {
    let color = match img.format {
        PixelFormat::Gray8 => image::ExtendedColorType::L8,
        PixelFormat::Rgb8 => image::ExtendedColorType::Rgb8,
    };
    let mut bytes = Vec::new();
    image::ImageEncoder::write_image(
        image::codecs::png::PngEncoder::new(&mut bytes),
        &img.data,
        img.width,
        img.height,
        color,
    )
    .map_err(|e| DataError::Image {
        path: path.display().to_string(),
        message: e.to_string(),
    })?;
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| DataError::io(dir, e))?;
    }
    super::kitti::write_atomically(path, &bytes)
}
