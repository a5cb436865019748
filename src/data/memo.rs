//! A sequence that keeps what another one produced, for a sequence run whole again and again
//! (the validation drives of `checkpoint = "validation-drift"`, once per epoch): its frames
//! after the first full pass from frame 0, and each IMU and ground-truth window the first
//! time it is asked for. A synthetic drive renders its frames and makes its IMU and ground
//! truth by window on demand; kept, a repeated run reads them back instead of making them
//! again. Every value is the inner sequence's own, so a run over it gives the same results.

use super::{Frame, ImuSample, PoseStamped, Result, Sequence, SequenceInfo, SequenceStreams};
use std::borrow::Cow;
use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Mutex, OnceLock, PoisonError};

/// Windows keyed by their `(t0_ns, t1_ns)`.
type Windows<T> = Mutex<HashMap<(i64, i64), Vec<T>>>;

/// `inner`, with its frames and windows kept once produced (see the module docs).
pub struct MemoSequence {
    inner: Box<dyn Sequence>,
    /// Most bytes of frames kept; a longer sequence streams its frames every time.
    max_frame_bytes: usize,
    frames: OnceLock<Vec<Frame>>,
    /// Set when a pass found the frames longer than `max_frame_bytes`: later passes stream
    /// them without copying.
    too_long: AtomicBool,
    imu: Windows<ImuSample>,
    ground_truth: Windows<PoseStamped>,
}

impl MemoSequence {
    /// Wraps `inner`, keeping at most `max_frame_bytes` of its frames; nothing is kept until
    /// it is read.
    pub fn new(inner: Box<dyn Sequence>, max_frame_bytes: usize) -> Self {
        Self {
            inner,
            max_frame_bytes,
            frames: OnceLock::new(),
            too_long: AtomicBool::new(false),
            imu: Mutex::default(),
            ground_truth: Mutex::default(),
        }
    }

    /// Whether the frames of a full pass are kept.
    pub fn frames_kept(&self) -> bool {
        self.frames.get().is_some()
    }
}

/// The window `(t0, t1)` of `windows`, made by `make` the first time.
fn window<T: Clone>(
    windows: &Windows<T>,
    key: (i64, i64),
    make: impl FnOnce() -> Vec<T>,
) -> Vec<T> {
    if let Some(kept) = windows
        .lock()
        .unwrap_or_else(PoisonError::into_inner)
        .get(&key)
    {
        return kept.clone();
    }
    let made = make();
    windows
        .lock()
        .unwrap_or_else(PoisonError::into_inner)
        .insert(key, made.clone());
    made
}

/// The bytes a frame's image, depth and LIDAR sweep hold.
fn frame_bytes(frame: &Frame) -> usize {
    frame.image.as_ref().map_or(0, |i| i.data.len())
        + frame.depth.as_ref().map_or(0, |d| 4 * d.depth_m.len())
        + frame.lidar.as_ref().map_or(0, |l| {
            12 * l.points_in_lidar.len() + 4 * l.intensity.as_ref().map_or(0, Vec::len)
        })
}

/// The inner sequence's frames from 0, each also copied into `kept` while they fit in
/// `room` bytes; at the end of a pass without error, `kept` becomes the sequence's kept frames.
struct Recording<'a> {
    frames: Box<dyn Iterator<Item = Result<Frame>> + Send + 'a>,
    kept: Vec<Frame>,
    room: usize,
    failed: bool,
    into: &'a OnceLock<Vec<Frame>>,
    too_long: &'a AtomicBool,
}

impl Iterator for Recording<'_> {
    type Item = Result<Frame>;

    fn next(&mut self) -> Option<Result<Frame>> {
        match self.frames.next() {
            Some(Ok(frame)) => {
                if !self.failed {
                    match self.room.checked_sub(frame_bytes(&frame)) {
                        Some(room) => {
                            self.room = room;
                            self.kept.push(frame.clone());
                        }
                        None => {
                            // Too long to keep: this pass streams on, and so will the next.
                            self.failed = true;
                            self.kept = Vec::new();
                            self.too_long.store(true, Ordering::Relaxed);
                        }
                    }
                }
                Some(Ok(frame))
            }
            Some(Err(e)) => {
                self.failed = true;
                Some(Err(e))
            }
            None => {
                if !self.failed {
                    let _ = self.into.set(std::mem::take(&mut self.kept));
                }
                None
            }
        }
    }
}

impl Sequence for MemoSequence {
    fn streams(&self) -> &SequenceStreams {
        self.inner.streams()
    }

    fn frames_from(&self, start: usize) -> Box<dyn Iterator<Item = Result<Frame>> + Send + '_> {
        if let Some(frames) = self.frames.get() {
            return Box::new(frames.iter().skip(start).cloned().map(Ok));
        }
        if start > 0 || self.too_long.load(Ordering::Relaxed) {
            return self.inner.frames_from(start);
        }
        Box::new(Recording {
            frames: self.inner.frames_from(0),
            kept: Vec::new(),
            room: self.max_frame_bytes,
            failed: false,
            into: &self.frames,
            too_long: &self.too_long,
        })
    }

    fn info(&self) -> &SequenceInfo {
        self.inner.info()
    }

    fn frame_times_ns(&self) -> &[i64] {
        self.inner.frame_times_ns()
    }

    fn imu_count(&self) -> usize {
        self.inner.imu_count()
    }

    fn imu_span_ns(&self) -> Option<(i64, i64)> {
        self.inner.imu_span_ns()
    }

    fn imu_covering(&self, t0_ns: i64, t1_ns: i64) -> Cow<'_, [ImuSample]> {
        Cow::Owned(window(&self.imu, (t0_ns, t1_ns), || {
            self.inner.imu_covering(t0_ns, t1_ns).into_owned()
        }))
    }

    fn imu_all(&self) -> Cow<'_, [ImuSample]> {
        self.inner.imu_all()
    }

    fn ground_truth_count(&self) -> usize {
        self.inner.ground_truth_count()
    }

    fn ground_truth_covering(&self, t0_ns: i64, t1_ns: i64) -> Cow<'_, [PoseStamped]> {
        Cow::Owned(window(&self.ground_truth, (t0_ns, t1_ns), || {
            self.inner.ground_truth_covering(t0_ns, t1_ns).into_owned()
        }))
    }

    fn ground_truth_all(&self) -> Cow<'_, [PoseStamped]> {
        self.inner.ground_truth_all()
    }

    fn frame_count(&self) -> usize {
        self.inner.frame_count()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_kept_sequence_reads_back_what_the_inner_one_made() {
        let spec = "synthetic:driving?seed=3&frames=12&width=32&height=16&lidar=0";
        let open = || super::super::open_sequence(spec, &Default::default()).unwrap();
        let (plain, memo) = (open(), MemoSequence::new(open(), usize::MAX));
        let images = |s: &dyn Sequence| -> Vec<Vec<u8>> {
            s.frames()
                .map(|f| f.unwrap().image.unwrap().data.clone())
                .collect()
        };
        let want = images(plain.as_ref());
        assert!(!memo.frames_kept());
        assert_eq!(images(&memo), want, "first pass");
        assert!(memo.frames_kept());
        assert_eq!(images(&memo), want, "kept frames");
        let t = plain.frame_times_ns();
        for (a, b) in [(t[1], t[2]), (t[3], t[7]), (t[1], t[2])] {
            let (p, m) = (plain.imu_covering(a, b), memo.imu_covering(a, b));
            assert_eq!(p.len(), m.len());
            assert!(p.iter().zip(m.iter()).all(|(p, m)| p.t_ns == m.t_ns
                && p.gyro_rad_per_s == m.gyro_rad_per_s
                && p.accel_m_per_s2 == m.accel_m_per_s2));
            let (p, m) = (
                plain.ground_truth_covering(a, b),
                memo.ground_truth_covering(a, b),
            );
            assert_eq!(p.len(), m.len());
        }
        // A sequence longer than the room streams its frames every time.
        let small = MemoSequence::new(open(), 3 * 32 * 16 * 3);
        assert_eq!(images(&small), want);
        assert!(!small.frames_kept());
        assert_eq!(images(&small), want);
    }
}
