//! LIDAR scans and the paper's cylindrical range-image projection (PAPER.md section 1).

use serde::{Deserialize, Serialize};

/// One LIDAR sweep: points in the LIDAR frame (metres) with optional intensities.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct LidarScan {
    /// Points `[x, y, z]` in the LIDAR frame, metres.
    pub points_in_lidar: Vec<[f32; 3]>,
    /// Reflectance per point, when the sensor reports it.
    pub intensity: Option<Vec<f32>>,
}

/// Channel-metadata key of the number of beams.
pub const LAYOUT_BEAMS: &str = "lidar_beams";
/// Channel-metadata key of the number of azimuth columns.
pub const LAYOUT_COLUMNS: &str = "lidar_columns";
/// Channel-metadata key of the highest elevation, degrees.
pub const LAYOUT_ELEVATION_MAX: &str = "lidar_elevation_max_deg";
/// Channel-metadata key of the lowest elevation, degrees.
pub const LAYOUT_ELEVATION_MIN: &str = "lidar_elevation_min_deg";

/// Parameters of the cylindrical projection
/// `col = atan2(y, x) / d_alpha`, `row = asin(z / r) / d_beta`, value `r = |p|`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RangeProjection {
    /// Rows (beams / elevation bins).
    pub rows: usize,
    /// Columns (azimuth bins over 360 degrees).
    pub cols: usize,
    /// Highest elevation angle covered, degrees (row 0).
    pub elevation_max_deg: f64,
    /// Lowest elevation angle covered, degrees (last row).
    pub elevation_min_deg: f64,
}

impl RangeProjection {
    /// A 32-beam sensor like the Velodyne HDL-32E (+10.67 to -30.67 degrees).
    pub const HDL32: Self = Self {
        rows: 32,
        cols: 512,
        elevation_max_deg: 10.67,
        elevation_min_deg: -30.67,
    };

    /// A 64-beam sensor like KITTI's Velodyne HDL-64E (+2.0 to -24.8 degrees).
    pub const HDL64: Self = Self {
        rows: 64,
        cols: 2048,
        elevation_max_deg: 2.0,
        elevation_min_deg: -24.8,
    };

    /// The fraction of this layout's vertical field of view that `other`'s covers (0 to 1).
    pub fn vertical_coverage_by(&self, other: &Self) -> f64 {
        let lo = self.elevation_min_deg.max(other.elevation_min_deg);
        let hi = self.elevation_max_deg.min(other.elevation_max_deg);
        let span = self.elevation_max_deg - self.elevation_min_deg;
        if span <= 0.0 {
            return 0.0;
        }
        ((hi - lo) / span).clamp(0.0, 1.0)
    }

    /// The layout as channel metadata (MCAP PointCloud2 topics).
    pub fn to_metadata(&self) -> std::collections::BTreeMap<String, String> {
        [
            (LAYOUT_BEAMS, self.rows.to_string()),
            (LAYOUT_COLUMNS, self.cols.to_string()),
            (LAYOUT_ELEVATION_MAX, self.elevation_max_deg.to_string()),
            (LAYOUT_ELEVATION_MIN, self.elevation_min_deg.to_string()),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_string(), v))
        .collect()
    }

    /// The layout from channel metadata, when all four keys are there and sensible.
    pub fn from_metadata(meta: &std::collections::BTreeMap<String, String>) -> Option<Self> {
        let layout = Self {
            rows: meta.get(LAYOUT_BEAMS)?.parse().ok()?,
            cols: meta.get(LAYOUT_COLUMNS)?.parse().ok()?,
            elevation_max_deg: meta.get(LAYOUT_ELEVATION_MAX)?.parse().ok()?,
            elevation_min_deg: meta.get(LAYOUT_ELEVATION_MIN)?.parse().ok()?,
        };
        (layout.rows >= 2
            && layout.cols >= 1
            && layout.elevation_max_deg > layout.elevation_min_deg)
            .then_some(layout)
    }

    /// Elevation step `d_beta` between rows, radians.
    pub fn d_beta_rad(&self) -> f64 {
        (self.elevation_max_deg - self.elevation_min_deg).to_radians() / (self.rows - 1) as f64
    }

    /// Azimuth step `d_alpha` between columns, radians.
    pub fn d_alpha_rad(&self) -> f64 {
        std::f64::consts::TAU / self.cols as f64
    }

    /// The continuous `(row, col)` of a point (before rounding; the column in `[0, cols)`,
    /// the row unbounded) and its range `r` (metres); `None` for a point at the origin or not
    /// finite.
    pub fn cell_of(&self, p: [f64; 3]) -> Option<(f64, f64, f64)> {
        let (x, y, z) = (p[0], p[1], p[2]);
        let r = (x * x + y * y + z * z).sqrt();
        if !(r.is_finite() && r > 1e-3) {
            return None;
        }
        let alpha = y.atan2(x); // (-pi, pi], 0 = forward, + = left
        let beta = (z / r).clamp(-1.0, 1.0).asin();
        let col =
            ((std::f64::consts::PI - alpha) / self.d_alpha_rad()).rem_euclid(self.cols as f64);
        let row = (self.elevation_max_deg.to_radians() - beta) / self.d_beta_rad();
        Some((row, col, r))
    }

    /// Projects a scan. Column 0 looks backwards and azimuth decreases to the right, so the
    /// forward direction (`+x`) sits in the middle column, left of it is `+y`. Cells that receive
    /// several points keep the nearest; empty cells are `0.0`.
    pub fn project(&self, scan: &LidarScan) -> RangeImage {
        let mut range_m = vec![0.0f32; self.rows * self.cols];
        for p in &scan.points_in_lidar {
            let Some((row, col, r)) = self.cell_of(p.map(|v| v as f64)) else {
                continue;
            };
            let col = (col.round() as isize).rem_euclid(self.cols as isize) as usize;
            let row = row.round();
            if row < 0.0 || row >= self.rows as f64 {
                continue;
            }
            let cell = &mut range_m[row as usize * self.cols + col];
            if *cell == 0.0 || (r as f32) < *cell {
                *cell = r as f32;
            }
        }
        RangeImage {
            rows: self.rows,
            cols: self.cols,
            range_m,
        }
    }
}

impl std::fmt::Display for RangeProjection {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} beams from {:+.2} to {:+.2} deg, {} columns",
            self.rows, self.elevation_max_deg, self.elevation_min_deg, self.cols
        )
    }
}

/// A cylindrical range image, row-major `rows x cols`, metres; `0.0` = no return.
#[derive(Debug, Clone, PartialEq)]
pub struct RangeImage {
    /// Rows (elevation).
    pub rows: usize,
    /// Columns (azimuth).
    pub cols: usize,
    /// Range per cell, metres.
    pub range_m: Vec<f32>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn forward_point_lands_in_middle_column_at_its_elevation() {
        let proj = RangeProjection::HDL32;
        let scan = LidarScan {
            points_in_lidar: vec![[10.0, 0.0, 0.0], [0.0, 5.0, 0.0]],
            intensity: None,
        };
        let img = proj.project(&scan);
        // Elevation 0 -> row (10.67 / d_beta).
        let row = (10.67f64.to_radians() / proj.d_beta_rad()).round() as usize;
        assert_eq!(img.range_m[row * proj.cols + proj.cols / 2], 10.0);
        // +y (left) is a quarter turn before the middle.
        assert_eq!(img.range_m[row * proj.cols + proj.cols / 4], 5.0);
        let filled = img.range_m.iter().filter(|r| **r > 0.0).count();
        assert_eq!(filled, 2);
    }

    #[test]
    fn layouts_round_trip_through_metadata_and_compare_by_field_of_view() {
        let hdl64 = RangeProjection::HDL64;
        assert_eq!(
            RangeProjection::from_metadata(&hdl64.to_metadata()),
            Some(hdl64)
        );
        let mut partial = hdl64.to_metadata();
        partial.remove(LAYOUT_COLUMNS);
        assert_eq!(RangeProjection::from_metadata(&partial), None);
        // HDL-64E's +2.0..-24.8 covers 26.8 of HDL-32E's 41.34 degrees.
        let c = RangeProjection::HDL32.vertical_coverage_by(&hdl64);
        assert!((c - 26.8 / 41.34).abs() < 1e-9, "{c}");
        assert_eq!(hdl64.vertical_coverage_by(&RangeProjection::HDL32), 1.0);
        assert_eq!(
            hdl64.to_string(),
            "64 beams from +2.00 to -24.80 deg, 2048 columns"
        );
    }

    #[test]
    fn nearest_point_wins_and_out_of_fov_is_dropped() {
        let proj = RangeProjection::HDL32;
        let scan = LidarScan {
            points_in_lidar: vec![[10.0, 0.0, 0.0], [4.0, 0.0, 0.0], [1.0, 0.0, 5.0]],
            intensity: None,
        };
        let img = proj.project(&scan);
        let vals: Vec<f32> = img.range_m.iter().copied().filter(|r| *r > 0.0).collect();
        assert_eq!(vals, vec![4.0]);
    }
}
