//! Resampling the IMU stream between two frames to a fixed number of samples.

use crate::sensors::ImuSample;
use serde::{Deserialize, Serialize};

/// How the window's sample times are laid out between the two frame times `t0` and `t1`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum WindowEndpoints {
    /// `t_i = t0 + i (t1 - t0) / (n - 1)`, both frame times included, so consecutive windows
    /// share their endpoint sample (Visual-Selective-VIO: 11 samples at 100 Hz, 10 Hz camera).
    Shared,
    /// `t_i = t0 + i (t1 - t0) / n`, `t1` excluded (the authors' SelectFusion code: 10 samples).
    HalfOpen,
}

/// IMU window configuration of a frame pair.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ImuWindowConfig {
    /// Samples per window.
    pub samples: usize,
    /// Sample time layout.
    pub endpoints: WindowEndpoints,
}

impl Default for ImuWindowConfig {
    /// 11 samples with shared endpoints (100 Hz IMU between 10 Hz frames).
    fn default() -> Self {
        Self {
            samples: 11,
            endpoints: WindowEndpoints::Shared,
        }
    }
}

impl ImuWindowConfig {
    /// The authors' SelectFusion layout: 10 samples, end excluded.
    pub const AUTHORS: Self = Self {
        samples: 10,
        endpoints: WindowEndpoints::HalfOpen,
    };

    /// Sample times of the window `[t0_ns, t1_ns]`.
    pub fn sample_times_ns(&self, t0_ns: i64, t1_ns: i64) -> Vec<i64> {
        let n = self.samples.max(1);
        let span = (t1_ns - t0_ns) as f64;
        let denom = match self.endpoints {
            WindowEndpoints::Shared => (n.max(2) - 1) as f64,
            WindowEndpoints::HalfOpen => n as f64,
        };
        (0..n)
            .map(|i| t0_ns + (span * i as f64 / denom).round() as i64)
            .collect()
    }
}

/// Resamples `imu` (strictly increasing in time) at `times_ns` by linear interpolation of each
/// channel. Returns `None` if a requested time lies outside the IMU stream.
pub fn resample_imu_window(imu: &[ImuSample], times_ns: &[i64]) -> Option<Vec<ImuSample>> {
    let first = imu.first()?;
    let last = imu.last()?;
    let mut out = Vec::with_capacity(times_ns.len());
    for &t in times_ns {
        if t < first.t_ns || t > last.t_ns {
            return None;
        }
        let i = imu.partition_point(|s| s.t_ns <= t);
        let lo = &imu[i - 1];
        if lo.t_ns == t || i >= imu.len() {
            out.push(ImuSample { t_ns: t, ..*lo });
            continue;
        }
        let hi = &imu[i];
        let s = (t - lo.t_ns) as f64 / (hi.t_ns - lo.t_ns) as f64;
        out.push(ImuSample {
            t_ns: t,
            gyro_rad_per_s: lo.gyro_rad_per_s.lerp(&hi.gyro_rad_per_s, s),
            accel_m_per_s2: lo.accel_m_per_s2.lerp(&hi.accel_m_per_s2, s),
        });
    }
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    fn ramp(rate_hz: i64, seconds: i64) -> Vec<ImuSample> {
        let dt = 1_000_000_000 / rate_hz;
        (0..=rate_hz * seconds)
            .map(|k| {
                let t = k as f64 * dt as f64 * 1e-9;
                ImuSample {
                    t_ns: k * dt,
                    gyro_rad_per_s: Vector3::new(t, 2.0 * t, -t),
                    accel_m_per_s2: Vector3::new(1.0, t * 3.0, 9.81),
                }
            })
            .collect()
    }

    #[test]
    fn shared_endpoints_give_eleven_samples_at_100hz_between_10hz_frames() {
        let cfg = ImuWindowConfig::default();
        let times = cfg.sample_times_ns(0, 100_000_000);
        assert_eq!(times.len(), 11);
        assert_eq!(times[0], 0);
        assert_eq!(times[10], 100_000_000);
        assert_eq!(times[1], 10_000_000);
        let next = cfg.sample_times_ns(100_000_000, 200_000_000);
        assert_eq!(
            next[0], times[10],
            "consecutive windows share their endpoint"
        );
    }

    #[test]
    fn authors_layout_excludes_the_end() {
        let times = ImuWindowConfig::AUTHORS.sample_times_ns(0, 100_000_000);
        assert_eq!(times.len(), 10);
        assert_eq!(times[9], 90_000_000);
    }

    #[test]
    fn resampling_a_200hz_ramp_is_exact_for_linear_signals() {
        let imu = ramp(200, 2);
        let times = ImuWindowConfig::default().sample_times_ns(123_456_789, 223_456_789);
        let out = resample_imu_window(&imu, &times).unwrap();
        for s in &out {
            let t = s.t_ns as f64 * 1e-9;
            assert!((s.gyro_rad_per_s.y - 2.0 * t).abs() < 1e-9);
            assert!((s.accel_m_per_s2.y - 3.0 * t).abs() < 1e-9);
        }
    }

    #[test]
    fn outside_the_stream_is_none() {
        let imu = ramp(100, 1);
        assert!(resample_imu_window(&imu, &[-1]).is_none());
        assert!(resample_imu_window(&imu, &[2_000_000_000]).is_none());
        assert!(resample_imu_window(&[], &[0]).is_none());
    }
}
