//! Bootstrap confidence intervals for study comparisons: values per unit (a held-out drive,
//! averaged over the study's seeds) and replica (a training seed of the same strategy), resampled
//! hierarchically (units with replacement, then each strategy's replicas with replacement), so
//! the interval carries both the spread over drives and the spread over training seeds.
//! Seeded: the same values give the same interval.

use rand::{Rng, SeedableRng};

/// Resamples per interval.
pub const RESAMPLES: usize = 4000;

/// Units below which an interval is not reported (a percentile bootstrap over one or two drives
/// says nothing).
pub const MIN_UNITS: usize = 3;

/// A point estimate with its 95% percentile-bootstrap interval.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Interval {
    /// The estimate on the data as observed.
    pub estimate: f64,
    /// 2.5th percentile of the resampled estimates.
    pub lo: f64,
    /// 97.5th percentile.
    pub hi: f64,
}

/// `values[unit][replica]`: one strategy's metric.
pub type Samples = Vec<Vec<f64>>;

fn mean(v: impl Iterator<Item = f64>) -> f64 {
    let (mut s, mut n) = (0.0, 0usize);
    for x in v {
        s += x;
        n += 1;
    }
    s / n.max(1) as f64
}

/// The mean over units of `mean(a replicas) - mean(b replicas)` (`b` absent: of `a` alone),
/// with its interval; `None` with fewer than [`MIN_UNITS`] units, units that disagree in
/// number, or a unit without replicas.
pub fn mean_difference(a: &Samples, b: Option<&Samples>, seed: u64) -> Option<Interval> {
    let n = a.len();
    if n < MIN_UNITS
        || b.is_some_and(|b| b.len() != n)
        || a.iter()
            .chain(b.into_iter().flatten())
            .any(|u| u.is_empty())
    {
        return None;
    }
    let unit_value = |u: usize, pick_a: &[usize], pick_b: &[usize]| {
        let va = mean(pick_a.iter().map(|&r| a[u][r]));
        let vb = b.map_or(0.0, |b| mean(pick_b.iter().map(|&r| b[u][r])));
        va - vb
    };
    let all = |k: usize| (0..k).collect::<Vec<_>>();
    let (ra, rb) = (a[0].len(), b.map_or(0, |b| b[0].len()));
    let estimate =
        mean((0..n).map(|u| unit_value(u, &all(a[u].len()), &all(b.map_or(0, |b| b[u].len())))));
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut stats = Vec::with_capacity(RESAMPLES);
    for _ in 0..RESAMPLES {
        // Replicas are the same training runs on every unit: draw them once per resample.
        let pick_a: Vec<usize> = (0..ra).map(|_| rng.random_range(0..ra)).collect();
        let pick_b: Vec<usize> = (0..rb).map(|_| rng.random_range(0..rb)).collect();
        let units: Vec<usize> = (0..n).map(|_| rng.random_range(0..n)).collect();
        stats.push(mean(units.iter().map(|&u| unit_value(u, &pick_a, &pick_b))));
    }
    stats.sort_by(f64::total_cmp);
    let at = |q: f64| stats[((q * RESAMPLES as f64) as usize).min(RESAMPLES - 1)];
    Some(Interval {
        estimate,
        lo: at(0.025),
        hi: at(0.975),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_constant_difference_has_a_zero_width_interval() {
        let a: Samples = (0..5)
            .map(|u| vec![u as f64 + 1.0, u as f64 + 1.0])
            .collect();
        let b: Samples = (0..5).map(|u| vec![u as f64 + 3.0]).collect();
        let i = mean_difference(&a, Some(&b), 0).unwrap();
        assert_eq!((i.estimate, i.lo, i.hi), (-2.0, -2.0, -2.0));
    }

    #[test]
    fn too_few_units_give_no_interval_and_the_seed_fixes_the_interval() {
        let two: Samples = vec![vec![1.0], vec![2.0]];
        assert!(mean_difference(&two, None, 0).is_none());
        let a: Samples = (0..20).map(|u| vec![(u * 37 % 11) as f64]).collect();
        let x = mean_difference(&a, None, 7).unwrap();
        assert_eq!(x, mean_difference(&a, None, 7).unwrap());
        // The interval holds the sample mean (5 here) and lies inside the data's range.
        assert!(x.lo < x.estimate && x.estimate < x.hi, "{x:?}");
        assert!((x.estimate - 5.0).abs() < 1e-12, "{x:?}");
        assert!(x.lo > 0.0 && x.hi < 10.0);
        // The bootstrap's standard error of this mean is the plug-in 3.256 / sqrt(20) = 0.728:
        // the 95% interval spans about 2 x 1.96 x 0.728 = 2.85.
        assert!((x.hi - x.lo - 2.85).abs() < 0.3, "{x:?}");
    }

    #[test]
    fn spread_over_replicas_widens_the_interval() {
        // Same unit means, but the replicas of the second disagree.
        let tight: Samples = (0..10).map(|u| vec![u as f64, u as f64]).collect();
        let loose: Samples = (0..10)
            .map(|u| vec![u as f64 - 3.0, u as f64 + 3.0])
            .collect();
        let t = mean_difference(&tight, None, 1).unwrap();
        let l = mean_difference(&loose, None, 1).unwrap();
        assert_eq!(t.estimate, l.estimate);
        assert!(l.hi - l.lo > t.hi - t.lo + 1.0, "{t:?} {l:?}");
    }
}
