//! Timestamp association as evo does it: every pose of the shorter trajectory is matched to
//! the nearest pose of the longer one when they are at most `max_diff` apart. Repeated
//! timestamps are resolved as evo 1.38's `matching_time_indices` resolves them (a binary search
//! for the insertion point after equal stamps, then the nearer neighbour, the earlier one on a
//! tie), so files with repeated stamps give evo's numbers.

/// Matched index pairs and what did not match.
#[derive(Debug, Clone, PartialEq)]
pub struct Association {
    /// `(reference index, estimate index)` pairs in time order of the shorter trajectory.
    pub pairs: Vec<(usize, usize)>,
    /// Poses of the shorter trajectory without a partner within `max_diff`.
    pub unmatched: usize,
    /// Which trajectory was the shorter one (`"reference"` or `"estimate"`).
    pub driven_by: &'static str,
}

/// The index of `long` evo associates with `t`, if any: `np.searchsorted(long, t, "right")`
/// clamped to the last index, then the upper neighbour if it is strictly nearer, else the lower
/// one, each only within `max_diff`. For an exact match that picks the last of equal stamps,
/// except at the end of `long`, where it picks the one before the last (as evo does).
fn evo_match(long: &[i64], t: i64, max_diff: i64) -> Option<usize> {
    let (&first, &last) = (long.first()?, long.last()?);
    if t < first - max_diff || t > last + max_diff {
        return None;
    }
    let i = long.partition_point(|&x| x <= t).min(long.len() - 1);
    let above = long[i] - t;
    let below = if i > 0 { t - long[i - 1] } else { i64::MAX };
    if above <= max_diff && above < below {
        Some(i)
    } else if below <= max_diff && below <= above {
        Some(i - 1)
    } else {
        None
    }
}

/// Associates reference and estimate timestamps (both sorted) within `max_diff_ns`.
pub fn associate(reference_ns: &[i64], estimate_ns: &[i64], max_diff_ns: i64) -> Association {
    let est_longer = estimate_ns.len() > reference_ns.len();
    let (short, long) = if est_longer {
        (reference_ns, estimate_ns)
    } else {
        (estimate_ns, reference_ns)
    };
    let mut pairs = Vec::new();
    let mut unmatched = 0;
    for (i, &t) in short.iter().enumerate() {
        match evo_match(long, t, max_diff_ns) {
            Some(j) => pairs.push(if est_longer { (i, j) } else { (j, i) }),
            None => unmatched += 1,
        }
    }
    Association {
        pairs,
        unmatched,
        driven_by: if est_longer { "reference" } else { "estimate" },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_within_tolerance_from_the_shorter_side() {
        let r = [0, 100, 200, 300, 400];
        let e = [95, 210, 390];
        let a = associate(&r, &e, 12);
        assert_eq!(a.pairs, vec![(1, 0), (2, 1), (4, 2)]);
        assert_eq!(a.unmatched, 0);
        let a = associate(&r, &e, 7);
        assert_eq!(a.pairs, vec![(1, 0)]);
        assert_eq!(a.unmatched, 2);
    }

    /// Expected indices are what evo 1.38.1's `sync.matching_time_indices` returns for the same
    /// stamps: an exact match takes the last of the equal stamps, except at the very end; past
    /// the end the last stamp; a tie between neighbours takes the earlier one.
    #[test]
    fn repeated_stamps_resolve_as_evo_does() {
        let long = [0, 10, 10, 20, 30, 30];
        assert_eq!(evo_match(&long, 10, 3), Some(2));
        assert_eq!(evo_match(&long, 9, 3), Some(1));
        assert_eq!(evo_match(&long, 11, 3), Some(2));
        assert_eq!(evo_match(&long, 15, 5), Some(2));
        assert_eq!(evo_match(&long, 30, 3), Some(4));
        assert_eq!(evo_match(&long, 32, 3), Some(5));
        assert_eq!(evo_match(&long, 25, 5), Some(3));
        assert_eq!(evo_match(&long, 34, 3), None);
        assert_eq!(evo_match(&long, -4, 3), None);
        assert_eq!(evo_match(&[5], 5, 0), Some(0));
        assert_eq!(evo_match(&[], 5, 10), None);
    }
}
