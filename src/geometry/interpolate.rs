//! Pose interpolation in time: linear in translation, slerp in rotation.

use super::Pose;
use crate::sensors::PoseStamped;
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

/// Samples a time-stamped pose list at arbitrary times (nanoseconds), reading the list in
/// place: a sequence's ground truth is sampled without a copy of it.
#[derive(Debug, Clone, Copy)]
pub struct PoseInterpolator<'a> {
    samples: Samples<'a>,
}

#[derive(Debug, Clone, Copy)]
enum Samples<'a> {
    /// Times and poses in two lists of the same length.
    Split {
        times_ns: &'a [i64],
        poses: &'a [Pose],
    },
    /// Time-stamped poses.
    Stamped(&'a [PoseStamped]),
}

impl Samples<'_> {
    fn len(&self) -> usize {
        match self {
            Samples::Split { times_ns, .. } => times_ns.len(),
            Samples::Stamped(s) => s.len(),
        }
    }

    fn time_ns(&self, i: usize) -> i64 {
        match self {
            Samples::Split { times_ns, .. } => times_ns[i],
            Samples::Stamped(s) => s[i].t_ns,
        }
    }

    fn pose(&self, i: usize) -> &Pose {
        match self {
            Samples::Split { poses, .. } => &poses[i],
            Samples::Stamped(s) => &s[i].world_from_body,
        }
    }

    /// Number of samples at or before `t_ns`.
    fn count_at_or_before(&self, t_ns: i64) -> usize {
        match self {
            Samples::Split { times_ns, .. } => times_ns.partition_point(|&t| t <= t_ns),
            Samples::Stamped(s) => s.partition_point(|p| p.t_ns <= t_ns),
        }
    }
}

impl<'a> PoseInterpolator<'a> {
    /// `times_ns` must be strictly increasing and as long as `poses`.
    pub fn new(times_ns: &'a [i64], poses: &'a [Pose]) -> Self {
        debug_assert_eq!(times_ns.len(), poses.len());
        Self {
            samples: Samples::Split { times_ns, poses },
        }
    }

    /// Over time-stamped poses (strictly increasing in time), such as a sequence's ground truth.
    pub fn stamped(poses: &'a [PoseStamped]) -> Self {
        Self {
            samples: Samples::Stamped(poses),
        }
    }

    /// The pose at `t_ns`, or `None` outside `[first, last]` or when the two bracketing samples
    /// are more than `max_gap_ns` apart (a hole in the ground truth).
    pub fn at(&self, t_ns: i64, max_gap_ns: i64) -> Option<Pose> {
        let s = &self.samples;
        let n = s.len();
        if n == 0 || t_ns < s.time_ns(0) || t_ns > s.time_ns(n - 1) {
            return None;
        }
        let i = s.count_at_or_before(t_ns);
        if i == 0 {
            return None;
        }
        let lo = i - 1;
        if s.time_ns(lo) == t_ns || lo + 1 >= n {
            return Some(*s.pose(lo));
        }
        let (t0, t1) = (s.time_ns(lo), s.time_ns(lo + 1));
        if t1 - t0 > max_gap_ns {
            return None;
        }
        let f = (t_ns - t0) as f64 / (t1 - t0) as f64;
        Some(interpolate_pose(s.pose(lo), s.pose(lo + 1), f))
    }
}
