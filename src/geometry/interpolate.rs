//! Pose interpolation in time: linear in translation, slerp in rotation.

use super::Pose;
use nalgebra::Translation3;

/// Interpolates between `a` (at `s = 0`) and `b` (at `s = 1`): lerp translation, slerp rotation.
pub fn interpolate_pose(a: &Pose, b: &Pose, s: f64) -> Pose {
    let t = a.translation.vector.lerp(&b.translation.vector, s);
    // `slerp` picks the shortest arc; `try_slerp` fails only for antipodal inputs, where any
    // arc is as good as another, so fall back to the normalised lerp.
    let r = a
        .rotation
        .try_slerp(&b.rotation, s, 1e-12)
        .unwrap_or_else(|| a.rotation.nlerp(&b.rotation, s));
    Pose::from_parts(Translation3::from(t), r)
}

/// Samples a time-stamped pose list at arbitrary times (nanoseconds).
#[derive(Debug, Clone)]
pub struct PoseInterpolator<'a> {
    times_ns: &'a [i64],
    poses: &'a [Pose],
}

impl<'a> PoseInterpolator<'a> {
    /// `times_ns` must be strictly increasing and as long as `poses`.
    pub fn new(times_ns: &'a [i64], poses: &'a [Pose]) -> Self {
        debug_assert_eq!(times_ns.len(), poses.len());
        Self { times_ns, poses }
    }

    /// The pose at `t_ns`, or `None` outside `[first, last]` or when the two bracketing samples
    /// are more than `max_gap_ns` apart (a hole in the ground truth).
    pub fn at(&self, t_ns: i64, max_gap_ns: i64) -> Option<Pose> {
        let n = self.times_ns.len();
        if n == 0 || t_ns < self.times_ns[0] || t_ns > self.times_ns[n - 1] {
            return None;
        }
        let i = self.times_ns.partition_point(|&t| t <= t_ns);
        if i == 0 {
            return None;
        }
        let lo = i - 1;
        if self.times_ns[lo] == t_ns || lo + 1 >= n {
            return Some(self.poses[lo]);
        }
        let (t0, t1) = (self.times_ns[lo], self.times_ns[lo + 1]);
        if t1 - t0 > max_gap_ns {
            return None;
        }
        let s = (t_ns - t0) as f64 / (t1 - t0) as f64;
        Some(interpolate_pose(&self.poses[lo], &self.poses[lo + 1], s))
    }
}
