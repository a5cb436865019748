//! Frame pairs: two consecutive frames, the IMU window between them and their ground truth.

use super::{DataError, Frame, ImuWindowConfig, Result, Sequence, resample_imu_window};
use crate::geometry::{Pose, relative_pose};
use crate::sensors::ImuSample;
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// How frames are paired.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PairingConfig {
    /// IMU window layout.
    pub imu_window: ImuWindowConfig,
    /// Use every `frame_stride`-th frame (2 turns 20 Hz EuRoC into 10 Hz pairs).
    pub frame_stride: usize,
    /// Longest ground-truth gap to interpolate across, nanoseconds.
    pub ground_truth_max_gap_ns: i64,
}

impl Default for PairingConfig {
    fn default() -> Self {
        Self {
            imu_window: ImuWindowConfig::default(),
            frame_stride: 1,
            ground_truth_max_gap_ns: 200_000_000,
        }
    }
}

/// Two frames and everything measured between them.
#[derive(Debug, Clone)]
pub struct FramePair {
    /// Index of the pair (0 for the first two frames used).
    pub index: usize,
    /// The earlier frame.
    pub prev: Arc<Frame>,
    /// The later frame.
    pub curr: Arc<Frame>,
    /// IMU resampled between `prev.t_ns` and `curr.t_ns` (empty without IMU).
    pub imu_window: Vec<ImuSample>,
    /// Ground-truth body pose at `prev`.
    pub world_from_prev: Option<Pose>,
    /// Ground-truth body pose at `curr`.
    pub world_from_curr: Option<Pose>,
}

impl FramePair {
    /// Ground-truth relative body motion `prev_from_curr`, when both poses are known.
    pub fn prev_from_curr(&self) -> Option<Pose> {
        self.stamps().prev_from_curr()
    }

    /// How far the body turned and moved over the pair (ground truth), when both poses are
    /// known: what the mask analysis correlates selection rates with.
    pub fn motion(&self) -> Option<PairMotion> {
        self.stamps().motion()
    }

    /// The pair without its sensor data: indices, times and ground truth.
    pub fn stamps(&self) -> PairStamps {
        PairStamps {
            index: self.index,
            prev: FrameStamp::of(&self.prev),
            curr: FrameStamp::of(&self.curr),
            world_from_prev: self.world_from_prev,
            world_from_curr: self.world_from_curr,
        }
    }
}

/// A frame's index and capture time.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FrameStamp {
    /// 0-based index in the sequence.
    pub index: usize,
    /// Capture time in nanoseconds.
    pub t_ns: i64,
}

impl FrameStamp {
    /// The stamp of `frame`.
    pub fn of(frame: &Frame) -> Self {
        Self {
            index: frame.index,
            t_ns: frame.t_ns,
        }
    }
}

/// A frame pair without its sensor data: what a run keeps of each pair once its sinks have
/// taken the whole pair (fields as in [`FramePair`]).
#[derive(Debug, Clone, Copy)]
pub struct PairStamps {
    /// Index of the pair (0 for the first two frames used).
    pub index: usize,
    /// The earlier frame.
    pub prev: FrameStamp,
    /// The later frame.
    pub curr: FrameStamp,
    /// Ground-truth body pose at `prev`.
    pub world_from_prev: Option<Pose>,
    /// Ground-truth body pose at `curr`.
    pub world_from_curr: Option<Pose>,
}

impl PairStamps {
    /// Ground-truth relative body motion `prev_from_curr`, when both poses are known.
    pub fn prev_from_curr(&self) -> Option<Pose> {
        Some(relative_pose(
            &self.world_from_prev?,
            &self.world_from_curr?,
        ))
    }

    /// How far the body turned and moved over the pair (ground truth), when both poses are
    /// known: what the mask analysis correlates selection rates with.
    pub fn motion(&self) -> Option<PairMotion> {
        let rel = self.prev_from_curr()?;
        Some(PairMotion {
            rotation_deg: crate::geometry::rotation_angle_rad(&rel.rotation).to_degrees(),
            translation_m: rel.translation.vector.norm(),
        })
    }
}

/// The ground-truth motion over one frame pair.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PairMotion {
    /// Rotation angle, degrees.
    pub rotation_deg: f64,
    /// Translation length, metres.
    pub translation_m: f64,
}

/// Iterator over the frame pairs of a sequence; holds only the previous frame.
pub struct FramePairs<'a> {
    sequence: &'a dyn Sequence,
    frames: Box<dyn Iterator<Item = Result<Frame>> + Send + 'a>,
    cfg: PairingConfig,
    prev: Option<(Arc<Frame>, Option<Pose>)>,
    next_index: usize,
}

impl<'a> FramePairs<'a> {
    /// Pairs the frames of `sequence`.
    pub fn new(sequence: &'a dyn Sequence, cfg: PairingConfig) -> Self {
        let stride = cfg.frame_stride.max(1);
        let frames = Box::new(sequence.frames().step_by(stride));
        Self {
            sequence,
            frames,
            cfg: PairingConfig {
                frame_stride: stride,
                ..cfg
            },
            prev: None,
            next_index: 0,
        }
    }

    /// Number of pairs this iterator yields in total.
    pub fn len_hint(&self) -> usize {
        let frames = self.sequence.frame_count().div_ceil(self.cfg.frame_stride);
        frames.saturating_sub(1)
    }

    fn ground_truth_at(&self, t_ns: i64) -> Option<Pose> {
        self.sequence
            .ground_truth_at(t_ns, self.cfg.ground_truth_max_gap_ns)
    }
}

impl Iterator for FramePairs<'_> {
    type Item = Result<FramePair>;

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            let frame = match self.frames.next()? {
                Ok(f) => Arc::new(f),
                Err(e) => return Some(Err(e)),
            };
            let gt = self.ground_truth_at(frame.t_ns);
            let Some((prev, prev_gt)) = self.prev.replace((frame.clone(), gt)) else {
                continue;
            };
            let imu_window = if self.sequence.imu_count() == 0 {
                Vec::new()
            } else {
                let times = self.cfg.imu_window.sample_times_ns(prev.t_ns, frame.t_ns);
                let imu = self.sequence.imu_covering(times[0], times[times.len() - 1]);
                match resample_imu_window(&imu, &times) {
                    Some(w) => w,
                    None => {
                        let (first, last) = self.sequence.imu_span_ns().unwrap_or_default();
                        return Some(Err(DataError::Frame {
                            sequence: self.sequence.info().name.clone(),
                            frame: prev.index,
                            message: format!(
                                "the IMU ({} .. {} ns) does not cover the window {} .. {} ns",
                                first, last, prev.t_ns, frame.t_ns
                            ),
                        }));
                    }
                }
            };
            let index = self.next_index;
            self.next_index += 1;
            return Some(Ok(FramePair {
                index,
                prev,
                curr: frame,
                imu_window,
                world_from_prev: prev_gt,
                world_from_curr: gt,
            }));
        }
    }
}
