//! How camera and depth images go into a recording: JPEG-encoded camera images (Rerun's
//! `EncodedImage`) at a chosen quality and scale by default, depth at reduced resolution on
//! request.

use crate::sensors::{DepthImage, Image, PixelFormat};

/// Default JPEG quality of recorded camera images.
pub const DEFAULT_JPEG_QUALITY: u8 = 80;

/// How images are recorded.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct ImageOptions {
    /// Camera images: JPEG quality 1-100, or `None` for raw (uncompressed) pixels.
    pub jpeg_quality: Option<u8>,
    /// Scale of recorded camera images (1: full resolution; 0.5: half width and height).
    pub camera_scale: f32,
    /// Depth images at this scale (16-bit millimetres); `None`: depth is not recorded.
    pub depth_scale: Option<f32>,
}

impl Default for ImageOptions {
    fn default() -> Self {
        Self {
            jpeg_quality: Some(DEFAULT_JPEG_QUALITY),
            camera_scale: 1.0,
            depth_scale: None,
        }
    }
}

/// Bad image options.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ImageOptionsError {
    /// JPEG quality outside 1-100.
    #[error("JPEG quality {0} is outside 1-100")]
    Quality(u8),
    /// A scale outside (0, 1].
    #[error("{what} scale {value} is outside (0, 1]")]
    Scale {
        /// Which scale.
        what: &'static str,
        /// The value given.
        value: f32,
    },
}

impl ImageOptions {
    /// Checks the quality and both scales.
    pub fn validate(&self) -> Result<(), ImageOptionsError> {
        if let Some(q) = self.jpeg_quality
            && !(1..=100).contains(&q)
        {
            return Err(ImageOptionsError::Quality(q));
        }
        let check = |what, value: f32| {
            if value > 0.0 && value <= 1.0 {
                Ok(())
            } else {
                Err(ImageOptionsError::Scale { what, value })
            }
        };
        check("camera", self.camera_scale)?;
        if let Some(s) = self.depth_scale {
            check("depth", s)?;
        }
        Ok(())
    }
}

/// A camera image as it goes into the recording.
#[derive(Debug, Clone, PartialEq)]
pub enum RecordedImage {
    /// JPEG bytes.
    Jpeg {
        /// The encoded image.
        bytes: Vec<u8>,
        /// Width in pixels.
        width: u32,
        /// Height in pixels.
        height: u32,
    },
    /// Raw RGB pixels.
    Rgb(Image),
}

impl RecordedImage {
    /// Encodes `img` as `opts` asks.
    pub fn encode(img: &Image, opts: &ImageOptions) -> Result<Self, image::ImageError> {
        let img = scaled(img, opts.camera_scale);
        let Some(quality) = opts.jpeg_quality else {
            return Ok(Self::Rgb(img.to_rgb()));
        };
        let mut bytes = Vec::new();
        let colour = match img.format {
            PixelFormat::Gray8 => image::ExtendedColorType::L8,
            PixelFormat::Rgb8 => image::ExtendedColorType::Rgb8,
        };
        image::codecs::jpeg::JpegEncoder::new_with_quality(&mut bytes, quality)
            .encode(&img.data, img.width, img.height, colour)?;
        Ok(Self::Jpeg {
            bytes,
            width: img.width,
            height: img.height,
        })
    }

    /// Width and height in pixels.
    pub fn size(&self) -> (u32, u32) {
        match self {
            Self::Jpeg { width, height, .. } => (*width, *height),
            Self::Rgb(img) => (img.width, img.height),
        }
    }

    /// Bytes held (what a panel keeping it per frame pays).
    pub fn len_bytes(&self) -> usize {
        match self {
            Self::Jpeg { bytes, .. } => bytes.len(),
            Self::Rgb(img) => img.data.len(),
        }
    }

    /// The Rerun archetype.
    pub fn to_rerun(&self) -> Box<dyn rerun::AsComponents> {
        match self {
            Self::Jpeg { bytes, .. } => Box::new(
                rerun::EncodedImage::from_file_contents(bytes.clone())
                    .with_media_type(rerun::MediaType::jpeg()),
            ),
            Self::Rgb(img) => Box::new(rerun::Image::from_rgb24(
                img.data.clone(),
                [img.width, img.height],
            )),
        }
    }
}

/// `img` resized by `scale` (area-averaged), or unchanged at scale 1.
fn scaled(img: &Image, scale: f32) -> Image {
    let (w, h) = scaled_size(img.width, img.height, scale);
    if (w, h) == (img.width, img.height) {
        return img.clone();
    }
    let channels = img.format.channels();
    let mut data = vec![0u8; w as usize * h as usize * channels];
    let (sx, sy) = (img.width as f32 / w as f32, img.height as f32 / h as f32);
    for y in 0..h as usize {
        let (y0, y1) = span(y, sy, img.height);
        for x in 0..w as usize {
            let (x0, x1) = span(x, sx, img.width);
            for c in 0..channels {
                let mut sum = 0u32;
                for yy in y0..y1 {
                    for xx in x0..x1 {
                        sum += img.data[(yy * img.width as usize + xx) * channels + c] as u32;
                    }
                }
                let n = ((y1 - y0) * (x1 - x0)) as u32;
                data[(y * w as usize + x) * channels + c] = ((sum + n / 2) / n) as u8;
            }
        }
    }
    Image {
        width: w,
        height: h,
        format: img.format,
        data,
    }
}

/// Source pixel range `[lo, hi)` covered by target pixel `i` at a step of `step` source pixels.
fn span(i: usize, step: f32, len: u32) -> (usize, usize) {
    let lo = ((i as f32 * step) as usize).min(len as usize - 1);
    let hi = (((i + 1) as f32 * step).ceil() as usize).clamp(lo + 1, len as usize);
    (lo, hi)
}

fn scaled_size(width: u32, height: u32, scale: f32) -> (u32, u32) {
    (
        ((width as f32 * scale).round() as u32).max(1),
        ((height as f32 * scale).round() as u32).max(1),
    )
}

/// Depth as 16-bit millimetres at `scale` (nearest sample; 0 = no reading), for Rerun's
/// `DepthImage` with a meter of 1000.
pub fn depth_millimetres(depth: &DepthImage, scale: f32) -> (Vec<u16>, [u32; 2]) {
    let (w, h) = scaled_size(depth.width, depth.height, scale);
    let mut out = Vec::with_capacity(w as usize * h as usize);
    for y in 0..h {
        let sy = ((y as f32 + 0.5) / scale) as u32;
        let sy = sy.min(depth.height - 1);
        for x in 0..w {
            let sx = ((x as f32 + 0.5) / scale).min((depth.width - 1) as f32) as u32;
            let d = depth.depth_m[(sy * depth.width + sx) as usize];
            out.push(if d.is_finite() && d > 0.0 {
                (d * 1000.0).round().min(u16::MAX as f32) as u16
            } else {
                0
            });
        }
    }
    (out, [w, h])
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gradient(w: u32, h: u32) -> Image {
        Image {
            width: w,
            height: h,
            format: PixelFormat::Rgb8,
            data: (0..w * h)
                .flat_map(|i| {
                    let (x, y) = (i % w, i / w);
                    [(x * 255 / w) as u8, (y * 255 / h) as u8, 128]
                })
                .collect(),
        }
    }

    #[test]
    fn jpeg_decodes_to_the_image_at_the_chosen_scale() {
        let img = gradient(124, 38);
        let opts = ImageOptions {
            camera_scale: 0.5,
            ..Default::default()
        };
        let RecordedImage::Jpeg {
            bytes,
            width,
            height,
        } = RecordedImage::encode(&img, &opts).unwrap()
        else {
            panic!("JPEG by default");
        };
        assert_eq!((width, height), (62, 19));
        let back = image::load_from_memory(&bytes).unwrap().to_rgb8();
        assert_eq!(back.dimensions(), (62, 19));
        // Area-averaged and JPEG-coded: the gradient survives within a few grey levels.
        let px = back.get_pixel(31, 9);
        assert!(
            (px[0] as i32 - 127).abs() < 8 && (px[1] as i32 - 127).abs() < 12,
            "{px:?}"
        );
    }

    #[test]
    fn raw_keeps_pixels_and_bad_options_are_named() {
        let img = gradient(8, 4);
        let raw = ImageOptions {
            jpeg_quality: None,
            ..Default::default()
        };
        assert_eq!(
            RecordedImage::encode(&img, &raw).unwrap(),
            RecordedImage::Rgb(img)
        );
        let bad = ImageOptions {
            jpeg_quality: Some(0),
            ..Default::default()
        };
        assert_eq!(bad.validate(), Err(ImageOptionsError::Quality(0)));
        let bad = ImageOptions {
            depth_scale: Some(2.0),
            ..Default::default()
        };
        assert!(
            bad.validate()
                .unwrap_err()
                .to_string()
                .contains("depth scale 2")
        );
    }

    #[test]
    fn depth_keeps_millimetres_and_holes_at_half_resolution() {
        let depth = DepthImage {
            width: 4,
            height: 2,
            depth_m: vec![1.0, 1.0, 0.0, 0.0, 2.5, 2.5, f32::NAN, 0.0],
        };
        let (mm, size) = depth_millimetres(&depth, 0.5);
        assert_eq!(size, [2, 1]);
        assert_eq!(mm, vec![2500, 0]);
    }
}
