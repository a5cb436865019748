//! Camera and depth images (row-major, any size).

/// Pixel layout of an [`Image`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum PixelFormat {
    /// 8-bit grey, one byte per pixel.
    Gray8,
    /// 8-bit RGB, three bytes per pixel.
    Rgb8,
}

impl PixelFormat {
    /// Bytes per pixel.
    pub fn channels(self) -> usize {
        match self {
            Self::Gray8 => 1,
            Self::Rgb8 => 3,
        }
    }
}

/// An 8-bit camera image, row-major, `height * width * channels` bytes.
#[derive(Debug, Clone, PartialEq)]
pub struct Image {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Pixel layout.
    pub format: PixelFormat,
    /// Pixel bytes.
    pub data: Vec<u8>,
}

impl Image {
    /// A black image.
    pub fn zeros(width: u32, height: u32, format: PixelFormat) -> Self {
        Self {
            width,
            height,
            format,
            data: vec![0; width as usize * height as usize * format.channels()],
        }
    }

    /// Wraps pixel bytes; `None` when the length does not match the size.
    pub fn from_raw(width: u32, height: u32, format: PixelFormat, data: Vec<u8>) -> Option<Self> {
        (data.len() == width as usize * height as usize * format.channels()).then_some(Self {
            width,
            height,
            format,
            data,
        })
    }

    /// The image as RGB (grey replicated into three channels).
    pub fn to_rgb(&self) -> Image {
        match self.format {
            PixelFormat::Rgb8 => self.clone(),
            PixelFormat::Gray8 => Image {
                width: self.width,
                height: self.height,
                format: PixelFormat::Rgb8,
                data: self.data.iter().flat_map(|&g| [g, g, g]).collect(),
            },
        }
    }

    /// The image as grey (ITU-R BT.601 luma).
    pub fn to_gray(&self) -> Image {
        match self.format {
            PixelFormat::Gray8 => self.clone(),
            PixelFormat::Rgb8 => Image {
                width: self.width,
                height: self.height,
                format: PixelFormat::Gray8,
                data: self
                    .data
                    .chunks_exact(3)
                    .map(|p| {
                        (0.299 * p[0] as f32 + 0.587 * p[1] as f32 + 0.114 * p[2] as f32).round()
                            as u8
                    })
                    .collect(),
            },
        }
    }

    /// Bilinear resize to `width x height` (pixel centres aligned, as OpenCV's INTER_LINEAR).
    pub fn resized(&self, width: u32, height: u32) -> Image {
        if width == self.width && height == self.height {
            return self.clone();
        }
        let c = self.format.channels();
        let (sw, sh) = (self.width as usize, self.height as usize);
        let mut data = vec![0u8; width as usize * height as usize * c];
        let sx = sw as f32 / width as f32;
        let sy = sh as f32 / height as f32;
        for y in 0..height as usize {
            let fy = ((y as f32 + 0.5) * sy - 0.5).clamp(0.0, (sh - 1) as f32);
            let y0 = fy.floor() as usize;
            let y1 = (y0 + 1).min(sh - 1);
            let wy = fy - y0 as f32;
            for x in 0..width as usize {
                let fx = ((x as f32 + 0.5) * sx - 0.5).clamp(0.0, (sw - 1) as f32);
                let x0 = fx.floor() as usize;
                let x1 = (x0 + 1).min(sw - 1);
                let wx = fx - x0 as f32;
                for ch in 0..c {
                    let p = |xx: usize, yy: usize| self.data[(yy * sw + xx) * c + ch] as f32;
                    let v = (p(x0, y0) * (1.0 - wx) + p(x1, y0) * wx) * (1.0 - wy)
                        + (p(x0, y1) * (1.0 - wx) + p(x1, y1) * wx) * wy;
                    data[(y * width as usize + x) * c + ch] = v.round().clamp(0.0, 255.0) as u8;
                }
            }
        }
        Image {
            width,
            height,
            format: self.format,
            data,
        }
    }
}

/// A depth image in metres, row-major; `0.0` marks a pixel without a measurement.
#[derive(Debug, Clone, PartialEq)]
pub struct DepthImage {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Depth along the optical axis (z), metres.
    pub depth_m: Vec<f32>,
}

impl DepthImage {
    /// Fraction of pixels with a valid (positive, finite) depth.
    pub fn valid_fraction(&self) -> f64 {
        if self.depth_m.is_empty() {
            return 0.0;
        }
        self.depth_m
            .iter()
            .filter(|d| d.is_finite() && **d > 0.0)
            .count() as f64
            / self.depth_m.len() as f64
    }
}
