//! Timestamp association as evo does it: every pose of the shorter trajectory is matched to
//! the nearest pose of the longer one when they are at most `max_diff` apart.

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

fn nearest(sorted: &[i64], t: i64) -> usize {
    let i = sorted.partition_point(|&x| x < t);
    if i == 0 {
        return 0;
    }
    if i >= sorted.len() {
        return sorted.len() - 1;
    }
    // Ties go to the earlier stamp, as numpy's argmin does.
    if (sorted[i] - t).abs() < (t - sorted[i - 1]).abs() {
        i
    } else {
        i - 1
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
        if long.is_empty() {
            unmatched += 1;
            continue;
        }
        let j = nearest(long, t);
        if (long[j] - t).abs() <= max_diff_ns {
            pairs.push(if est_longer { (i, j) } else { (j, i) });
        } else {
            unmatched += 1;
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
}
