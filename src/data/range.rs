//! A contiguous range of another sequence's frames (`<path>?frames=600-699`), for splits by
//! frame range: neighbouring frames of a real recording are near-identical, so training,
//! validation and test sets are ranges, never random samples.

use super::{DataError, Frame, Result, Sequence, SequenceStreams};

/// Frames `first..=last` of a sequence, re-indexed from 0; times, IMU and ground truth are kept
/// where they fall within the range's time span (plus the IMU before the first frame, which the
/// first pair's window needs, and the ground truth around the ends, for interpolation).
pub struct FrameRange {
    inner: Box<dyn Sequence>,
    first: usize,
    streams: SequenceStreams,
}

/// Splits `<path>?frames=A-B` into the path and the inclusive range; `Ok(None)` for a path
/// without a query, an error naming the input for any other query.
pub fn split_frame_range(input: &str) -> Result<Option<(&str, (usize, usize))>> {
    let Some((path, query)) = input.rsplit_once('?') else {
        return Ok(None);
    };
    let range = query
        .strip_prefix("frames=")
        .and_then(parse_frame_range)
        .ok_or_else(|| DataError::Format {
            input: input.into(),
            message: format!(
                "'?{query}': a path takes only `?frames=A-B` (first and last frame, inclusive)"
            ),
        })?;
    Ok(Some((path, range)))
}

/// Parses `A-B` (inclusive frame indices).
pub fn parse_frame_range(text: &str) -> Option<(usize, usize)> {
    let (a, b) = text.split_once('-')?;
    let (a, b): (usize, usize) = (a.trim().parse().ok()?, b.trim().parse().ok()?);
    (a <= b).then_some((a, b))
}

impl FrameRange {
    /// Frames `first..=last` of `inner`; `spec` names the input in errors.
    pub fn new(inner: Box<dyn Sequence>, first: usize, last: usize, spec: &str) -> Result<Self> {
        let n = inner.frame_count();
        if last >= n {
            return Err(DataError::Format {
                input: spec.into(),
                message: format!(
                    "frames {first}-{last} asked for, but the sequence has {n} frames (0-{})",
                    n.saturating_sub(1)
                ),
            });
        }
        let times = &inner.frame_times_ns()[first..=last];
        let (t0, t1) = (times[0], times[times.len() - 1]);
        // One frame period of margin before and after, so windows and interpolation at the
        // ends see what they would in the whole sequence.
        let before = if first > 0 {
            inner.frame_times_ns()[first - 1]
        } else {
            i64::MIN
        };
        let after = inner
            .frame_times_ns()
            .get(last + 1)
            .copied()
            .unwrap_or(i64::MAX);
        let mut info = inner.info().clone();
        info.name = format!("{}[{first}-{last}]", info.name);
        let streams = SequenceStreams {
            info,
            frame_times_ns: times.to_vec(),
            imu: inner
                .imu_covering(before.min(t0), t1)
                .iter()
                .filter(|s| s.t_ns >= before.min(t0) && s.t_ns <= t1)
                .cloned()
                .collect(),
            ground_truth: inner
                .ground_truth_covering(before.min(t0), after.max(t1))
                .iter()
                .filter(|p| p.t_ns >= before.min(t0) && p.t_ns <= after.max(t1))
                .cloned()
                .collect(),
        };
        Ok(Self {
            inner,
            first,
            streams,
        })
    }
}

impl Sequence for FrameRange {
    fn streams(&self) -> &SequenceStreams {
        &self.streams
    }

    fn frames_from(&self, start: usize) -> Box<dyn Iterator<Item = Result<Frame>> + Send + '_> {
        let n = self.streams.frame_times_ns.len();
        let first = self.first;
        Box::new(
            self.inner
                .frames_from(first + start.min(n))
                .take(n.saturating_sub(start))
                .map(move |f| {
                    f.map(|mut f| {
                        f.index -= first;
                        f
                    })
                }),
        )
    }
}
