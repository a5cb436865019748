//! A full-read summary of a sequence (what `selectfusion info` prints).

use super::{ImuKind, Result, Sequence, SourceFormat};
use serde::Serialize;

/// Counts, rates and extents of a sequence, from reading all of it.
#[derive(Debug, Clone, Serialize)]
pub struct SequenceSummary {
    /// Sequence name.
    pub name: String,
    /// Source format.
    pub format: SourceFormat,
    /// Frames.
    pub frames: usize,
    /// Frames with a camera image / depth image / LIDAR scan.
    pub images: usize,
    /// Frames with depth.
    pub depth_images: usize,
    /// Frames with a LIDAR scan.
    pub lidar_scans: usize,
    /// Image size of the first image, `[width, height]`.
    pub image_size: Option<[u32; 2]>,
    /// Mean LIDAR points per scan.
    pub mean_lidar_points: Option<f64>,
    /// Camera rate from the median frame period, Hz.
    pub camera_rate_hz: Option<f64>,
    /// IMU samples.
    pub imu_samples: usize,
    /// IMU kind.
    pub imu: ImuKind,
    /// IMU rate from the median period, Hz.
    pub imu_rate_hz: Option<f64>,
    /// Ground-truth poses.
    pub ground_truth_poses: usize,
    /// Frames that have ground truth (interpolated within 0.2 s).
    pub frames_with_ground_truth: usize,
    /// Duration from first to last frame, seconds.
    pub duration_secs: f64,
    /// Ground-truth path length, metres.
    pub path_length_m: f64,
}

fn median_rate_hz(times: &[i64]) -> Option<f64> {
    let mut d: Vec<i64> = times.windows(2).map(|w| w[1] - w[0]).collect();
    if d.is_empty() {
        return None;
    }
    d.sort_unstable();
    Some(1e9 / d[d.len() / 2] as f64)
}

impl SequenceSummary {
    /// Reads every frame of `seq` (so a corrupt frame is found), calling `on_frame` after each.
    pub fn compute(seq: &dyn Sequence, mut on_frame: impl FnMut(usize)) -> Result<Self> {
        let info = seq.info();
        let (mut images, mut depth_images, mut lidar_scans, mut lidar_points) =
            (0, 0, 0usize, 0usize);
        let mut image_size = None;
        let mut frames = 0;
        for frame in seq.frames() {
            let frame = frame?;
            frames += 1;
            if let Some(img) = &frame.image {
                images += 1;
                image_size.get_or_insert([img.width, img.height]);
            }
            depth_images += frame.depth.is_some() as usize;
            if let Some(l) = &frame.lidar {
                lidar_scans += 1;
                lidar_points += l.points_in_lidar.len();
            }
            on_frame(frames);
        }
        let times = seq.frame_times_ns();
        let imu_times: Vec<i64> = seq.imu_all().iter().map(|s| s.t_ns).collect();
        let gt = seq.ground_truth_all();
        let path_length_m = gt
            .windows(2)
            .map(|w| {
                (w[1].world_from_body.translation.vector - w[0].world_from_body.translation.vector)
                    .norm()
            })
            .sum();
        let interpolator = crate::geometry::PoseInterpolator::stamped(&gt);
        let frames_with_ground_truth = times
            .iter()
            .filter(|&&t| interpolator.at(t, 200_000_000).is_some())
            .count();
        Ok(Self {
            name: info.name.clone(),
            format: info.format,
            frames,
            images,
            depth_images,
            lidar_scans,
            image_size,
            mean_lidar_points: (lidar_scans > 0).then(|| lidar_points as f64 / lidar_scans as f64),
            camera_rate_hz: median_rate_hz(times),
            imu_samples: imu_times.len(),
            imu: info.sensors.imu,
            imu_rate_hz: median_rate_hz(&imu_times),
            ground_truth_poses: gt.len(),
            frames_with_ground_truth,
            duration_secs: match (times.first(), times.last()) {
                (Some(a), Some(b)) => (b - a) as f64 * 1e-9,
                _ => 0.0,
            },
            path_length_m,
        })
    }
}
