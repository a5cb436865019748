//! Loading camera and depth images from PNG/JPEG files.

use super::{DataError, Result};
use crate::sensors::{DepthImage, Image, PixelFormat};
use std::path::Path;

/// Loads an 8-bit camera image (grey, RGB; RGBA and 16-bit are converted).
pub fn load_image(path: &Path) -> Result<Image> {
    let img = image::open(path).map_err(|e| DataError::Image {
        path: path.display().to_string(),
        message: e.to_string(),
    })?;
    let (w, h) = (img.width(), img.height());
    Ok(match img {
        image::DynamicImage::ImageLuma8(buf) => Image {
            width: w,
            height: h,
            format: PixelFormat::Gray8,
            data: buf.into_raw(),
        },
        image::DynamicImage::ImageLuma16(_) | image::DynamicImage::ImageLumaA8(_) => Image {
            width: w,
            height: h,
            format: PixelFormat::Gray8,
            data: img.to_luma8().into_raw(),
        },
        other => Image {
            width: w,
            height: h,
            format: PixelFormat::Rgb8,
            data: other.to_rgb8().into_raw(),
        },
    })
}

/// Loads a 16-bit depth PNG as metres: `depth_m = value / units_per_metre`; `invalid` values
/// (and zero) become `0.0`.
pub fn load_depth_png(
    path: &Path,
    units_per_metre: f32,
    invalid: Option<u16>,
) -> Result<DepthImage> {
    let img = image::open(path).map_err(|e| DataError::Image {
        path: path.display().to_string(),
        message: e.to_string(),
    })?;
    let image::DynamicImage::ImageLuma16(buf) = img else {
        return Err(DataError::Image {
            path: path.display().to_string(),
            message: format!(
                "depth must be a 16-bit single-channel PNG, found {:?}",
                img.color()
            ),
        });
    };
    let (width, height) = buf.dimensions();
    let depth_m = buf
        .into_raw()
        .into_iter()
        .map(|v| {
            if v == 0 || Some(v) == invalid {
                0.0
            } else {
                v as f32 / units_per_metre
            }
        })
        .collect();
    Ok(DepthImage {
        width,
        height,
        depth_m,
    })
}
