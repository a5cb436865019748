//! Mask interpretation: selection rates against motion (rotation and translation per frame) and
//! per degradation type, as the paper's interpretation figures.

use crate::degrade::Degradation;
use crate::pipeline::FrameRecord;
use serde::Serialize;
use std::collections::BTreeMap;

/// Pearson correlation (`None` when either side is constant or fewer than 2 values).
pub fn pearson(x: &[f64], y: &[f64]) -> Option<f64> {
    let n = x.len().min(y.len());
    if n < 2 {
        return None;
    }
    let (mx, my) = (
        x[..n].iter().sum::<f64>() / n as f64,
        y[..n].iter().sum::<f64>() / n as f64,
    );
    let (mut sxy, mut sxx, mut syy) = (0.0, 0.0, 0.0);
    for i in 0..n {
        let (a, b) = (x[i] - mx, y[i] - my);
        sxy += a * b;
        sxx += a * a;
        syy += b * b;
    }
    (sxx > 0.0 && syy > 0.0).then(|| sxy / (sxx * syy).sqrt())
}

/// Average ranks (ties share the mean rank), as scipy's `rankdata`.
fn ranks(v: &[f64]) -> Vec<f64> {
    let mut idx: Vec<usize> = (0..v.len()).collect();
    idx.sort_by(|&a, &b| v[a].total_cmp(&v[b]));
    let mut r = vec![0.0; v.len()];
    let mut i = 0;
    while i < idx.len() {
        let mut j = i;
        while j + 1 < idx.len() && v[idx[j + 1]] == v[idx[i]] {
            j += 1;
        }
        let rank = (i + j) as f64 / 2.0 + 1.0;
        for k in i..=j {
            r[idx[k]] = rank;
        }
        i = j + 1;
    }
    r
}

/// Spearman rank correlation (Pearson of average ranks).
pub fn spearman(x: &[f64], y: &[f64]) -> Option<f64> {
    let n = x.len().min(y.len());
    pearson(&ranks(&x[..n]), &ranks(&y[..n]))
}

/// Mean selection rate per bin of a motion quantity.
#[derive(Debug, Clone, Serialize, serde::Deserialize)]
pub struct BinnedCurve {
    /// Bin lower edges.
    pub bin_lo: Vec<f64>,
    /// Mean rate per bin and modality (`rates[modality][bin]`, `None` for empty bins).
    pub rates: Vec<Vec<Option<f64>>>,
    /// Samples per bin.
    pub counts: Vec<usize>,
}

/// Correlations and curves of one model's selection rates against motion.
#[derive(Debug, Clone, Serialize, serde::Deserialize)]
pub struct MotionCorrelation {
    /// Modality names in rate order.
    pub modalities: Vec<String>,
    /// Pearson and Spearman of each modality's rate with rotation per frame (deg).
    pub rotation: Vec<(Option<f64>, Option<f64>)>,
    /// Pearson and Spearman with translation per frame (m).
    pub translation: Vec<(Option<f64>, Option<f64>)>,
    /// Rates per bin of rotation per frame (deg).
    pub by_rotation: BinnedCurve,
    /// Rates per bin of translation per frame (m).
    pub by_translation: BinnedCurve,
}

fn binned(motion: &[f64], rates: &[Vec<f64>], width: f64, bins: usize) -> BinnedCurve {
    let m = rates.first().map(|r| r.len()).unwrap_or(0);
    let mut sums = vec![vec![0.0; bins]; m];
    let mut counts = vec![0usize; bins];
    for (v, r) in motion.iter().zip(rates) {
        let b = ((v / width).floor().max(0.0) as usize).min(bins - 1);
        counts[b] += 1;
        for k in 0..m {
            sums[k][b] += r[k];
        }
    }
    BinnedCurve {
        bin_lo: (0..bins).map(|b| b as f64 * width).collect(),
        rates: sums
            .iter()
            .map(|s| {
                s.iter()
                    .zip(&counts)
                    .map(|(x, &c)| (c > 0).then(|| x / c as f64))
                    .collect()
            })
            .collect(),
        counts,
    }
}

/// Selection rates of model `i` against the ground-truth motion of each pair.
pub fn motion_correlation(
    results: &[FrameRecord],
    i: usize,
    modalities: &[&str],
) -> Option<MotionCorrelation> {
    let (mut rot, mut trans, mut rates) = (Vec::new(), Vec::new(), Vec::new());
    for r in results {
        let (Some(motion), Some(rate)) =
            (r.pair.motion(), r.models.get(i)?.selection_rates.as_ref())
        else {
            continue;
        };
        rot.push(motion.rotation_deg);
        trans.push(motion.translation_m);
        rates.push(rate.iter().map(|&x| x as f64).collect::<Vec<f64>>());
    }
    if rates.is_empty() {
        return None;
    }
    let m = rates[0].len();
    let col = |k: usize| rates.iter().map(|r| r[k]).collect::<Vec<f64>>();
    Some(MotionCorrelation {
        modalities: modalities.iter().map(|s| s.to_string()).collect(),
        rotation: (0..m)
            .map(|k| (pearson(&col(k), &rot), spearman(&col(k), &rot)))
            .collect(),
        translation: (0..m)
            .map(|k| (pearson(&col(k), &trans), spearman(&col(k), &trans)))
            .collect(),
        // The paper's figure: rotation in 0.5-degree bins, translation in 0.25 m bins per frame.
        by_rotation: binned(&rot, &rates, 0.5, 8),
        by_translation: binned(&trans, &rates, 0.25, 8),
    })
}

/// Mean selection rates over a set of pairs (JSON: `[rates, pairs]`).
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
#[serde(into = "(Vec<f64>, usize)", from = "(Vec<f64>, usize)")]
pub struct PairRates {
    /// Mean rate per modality, in rate order.
    pub rates: Vec<f64>,
    /// Pairs averaged.
    pub pairs: usize,
}

impl From<(Vec<f64>, usize)> for PairRates {
    fn from((rates, pairs): (Vec<f64>, usize)) -> Self {
        Self { rates, pairs }
    }
}

impl From<PairRates> for (Vec<f64>, usize) {
    fn from(r: PairRates) -> Self {
        (r.rates, r.pairs)
    }
}

/// Mean selection rates of model `i` on pairs where each degradation type was active, and on
/// pairs with no degradation at all (`"clean"`), by type name.
pub fn rates_by_degradation(results: &[FrameRecord], i: usize) -> BTreeMap<String, PairRates> {
    let mut acc: BTreeMap<String, PairRates> = BTreeMap::new();
    for r in results {
        let Some(rate) = r.models.get(i).and_then(|m| m.selection_rates.as_ref()) else {
            continue;
        };
        let mut keys: Vec<String> = r
            .applied
            .iter()
            .map(|a| a.kind.name().to_string())
            .collect();
        keys.dedup();
        if keys.is_empty() {
            keys.push("clean".into());
        }
        for k in keys {
            let e = acc.entry(k).or_insert_with(|| PairRates {
                rates: vec![0.0; rate.len()],
                pairs: 0,
            });
            for (s, x) in e.rates.iter_mut().zip(rate) {
                *s += *x as f64;
            }
            e.pairs += 1;
        }
    }
    for r in acc.values_mut() {
        for s in r.rates.iter_mut() {
            *s /= r.pairs.max(1) as f64;
        }
    }
    acc
}

/// Names of the degradation types in a result set, for reports.
pub fn degradation_names(results: &[FrameRecord]) -> Vec<&'static str> {
    let set: std::collections::BTreeSet<Degradation> = results
        .iter()
        .flat_map(|r| r.applied.iter().map(|a| a.kind))
        .collect();
    set.into_iter().map(|d| d.name()).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn correlations_match_scipy() {
        // scipy.stats 1.x: pearsonr / spearmanr of these vectors.
        let x = [0.1, 0.5, 0.2, 0.9, 0.4, 0.7, 0.3];
        let y = [1.0, 2.1, 1.5, 3.9, 1.9, 3.0, 2.5];
        assert!((pearson(&x, &y).unwrap() - 0.9339298772486185).abs() < 1e-12);
        assert!((spearman(&x, &y).unwrap() - 0.8928571428571429).abs() < 1e-12);
        // With ties (average ranks).
        let a = [1.0, 2.0, 2.0, 3.0, 5.0];
        let b = [2.0, 1.0, 4.0, 4.0, 9.0];
        assert!((spearman(&a, &b).unwrap() - 0.7631578947368421).abs() < 1e-12);
        assert!(pearson(&[1.0, 1.0], &[2.0, 3.0]).is_none());
    }

    fn result(index: usize, degraded: bool, rates: [f32; 2]) -> FrameRecord {
        use crate::data::{FrameStamp, PairStamps};
        use crate::geometry::Pose;
        let frame = |i| FrameStamp {
            index: i,
            t_ns: i as i64,
        };
        FrameRecord {
            pair: PairStamps {
                index,
                prev: frame(index),
                curr: frame(index + 1),
                world_from_prev: None,
                world_from_curr: None,
            },
            applied: if degraded {
                vec![crate::degrade::Applied {
                    kind: Degradation::MissingImage,
                    severity: 3,
                    frame: index + 1,
                    detail: crate::degrade::Detail::None,
                }]
            } else {
                Vec::new()
            },
            models: vec![crate::pipeline::ModelFrame {
                prev_from_curr: Pose::identity(),
                world_from_body: Pose::identity(),
                selection_rates: Some(rates.to_vec()),
                mask: None,
            }],
        }
    }

    #[test]
    fn mask_response_counts_pairs_to_shift_and_back() {
        // Clean pairs 0..40 at (0.6, 0.4); missing images on pairs 40..60; the inertial rate
        // jumps to 0.9 two pairs after onset and returns one pair after the window.
        let mut results = Vec::new();
        for k in 0..80 {
            let degraded = (40..60).contains(&k);
            let inertial = if (42..61).contains(&k) { 0.9 } else { 0.4 };
            results.push(result(k, degraded, [0.6, inertial]));
        }
        let r = mask_response(
            &results,
            0,
            Degradation::MissingImage,
            &["visual", "inertial"],
        );
        assert_eq!(r.len(), 1);
        let r = &r[0];
        assert_eq!(r.window, [40, 59]);
        assert_eq!(r.onset_pairs, vec![None, Some(2)]);
        assert_eq!(r.offset_pairs, vec![None, Some(1)], "visual never shifted");
        assert!((r.before[1] - 0.4).abs() < 1e-6);
        assert!((r.inside[1] - (0.4 * 2.0 + 0.9 * 18.0) / 20.0).abs() < 1e-6);
        // Another type has no window.
        assert!(mask_response(&results, 0, Degradation::Blur, &["v", "i"]).is_empty());
    }

    #[test]
    fn bins_average_rates() {
        let c = binned(
            &[0.1, 0.2, 0.6, 5.0],
            &[
                vec![1.0, 0.0],
                vec![0.0, 1.0],
                vec![0.5, 0.5],
                vec![1.0, 1.0],
            ],
            0.5,
            3,
        );
        assert_eq!(c.counts, vec![2, 1, 1]);
        assert_eq!(c.rates[0], vec![Some(0.5), Some(0.5), Some(1.0)]);
    }
}

/// Per-pair relative-pose errors of model `i` split by whether any degradation was active on the
/// pair: `(degraded, clean)` mean translation error (m) and rotation error (deg), with counts.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct SplitErrors {
    /// Mean translation error on degraded pairs, metres.
    pub degraded_translation_m: f64,
    /// Mean rotation error on degraded pairs, degrees.
    pub degraded_rotation_deg: f64,
    /// Degraded pairs.
    pub degraded_pairs: usize,
    /// Mean translation error on clean pairs, metres.
    pub clean_translation_m: f64,
    /// Mean rotation error on clean pairs, degrees.
    pub clean_rotation_deg: f64,
    /// Clean pairs.
    pub clean_pairs: usize,
}

/// Relative errors inside and outside degradations for model `i`.
pub fn errors_inside_outside(results: &[FrameRecord], i: usize) -> SplitErrors {
    let (mut d, mut c) = ((0.0, 0.0, 0usize), (0.0, 0.0, 0usize));
    for r in results {
        let (Some(gt), Some(m)) = (r.pair.prev_from_curr(), r.models.get(i)) else {
            continue;
        };
        let (t, rot) = crate::geometry::pose_error(&gt, &m.prev_from_curr);
        let acc = if r.applied.is_empty() { &mut c } else { &mut d };
        acc.0 += t;
        acc.1 += rot;
        acc.2 += 1;
    }
    let mean = |s: f64, n: usize| if n == 0 { 0.0 } else { s / n as f64 };
    SplitErrors {
        degraded_translation_m: mean(d.0, d.2),
        degraded_rotation_deg: mean(d.1, d.2),
        degraded_pairs: d.2,
        clean_translation_m: mean(c.0, c.2),
        clean_rotation_deg: mean(c.1, c.2),
        clean_pairs: c.2,
    }
}

/// How quickly a model's selection rates follow one degradation window.
#[derive(Debug, Clone, Serialize, serde::Deserialize, PartialEq)]
pub struct MaskResponse {
    /// Degradation type.
    pub degradation: String,
    /// First and last degraded pair index of the window (pair order in the run).
    pub window: [usize; 2],
    /// Modality names in rate order.
    pub modalities: Vec<String>,
    /// Mean rate per modality over the clean pairs before the window (the reference level).
    pub before: Vec<f64>,
    /// Mean rate per modality inside the window.
    pub inside: Vec<f64>,
    /// Pairs from the window's first pair until the rate has left the reference band for
    /// `RESPONSE_HOLD` pairs in a row (`None`: it never shifted inside the window).
    pub onset_pairs: Vec<Option<usize>>,
    /// Pairs from the first pair after the window until the rate is back in the band for
    /// `RESPONSE_HOLD` pairs in a row (`None`: it never shifted, or it did not return before
    /// the run ended or the next degradation began).
    pub offset_pairs: Vec<Option<usize>>,
}

/// Consecutive pairs a shift (or return) must last to count.
pub const RESPONSE_HOLD: usize = 3;
/// Clean pairs before a window that set the reference level.
pub const RESPONSE_REFERENCE_PAIRS: usize = 30;
/// Smallest half-width of the reference band (selection-rate units).
pub const RESPONSE_MIN_BAND: f64 = 0.02;

/// First index `k` in `0..values.len()` from which `pred` holds for `hold` values in a row.
fn first_run(values: &[f64], hold: usize, pred: impl Fn(f64) -> bool) -> Option<usize> {
    let mut run = 0;
    for (k, &v) in values.iter().enumerate() {
        run = if pred(v) { run + 1 } else { 0 };
        if run >= hold {
            return Some(k + 1 - hold);
        }
    }
    None
}

/// Mask response of model `i` to every window (maximal run of consecutive pairs) of
/// `degradation`: the reference band is the mean of the preceding clean pairs plus or minus
/// `max(3 std, RESPONSE_MIN_BAND)`.
pub fn mask_response(
    results: &[FrameRecord],
    i: usize,
    degradation: Degradation,
    modalities: &[&str],
) -> Vec<MaskResponse> {
    let rates: Vec<Option<&Vec<f32>>> = results
        .iter()
        .map(|r| r.models.get(i).and_then(|m| m.selection_rates.as_ref()))
        .collect();
    let active: Vec<bool> = results
        .iter()
        .map(|r| r.applied.iter().any(|a| a.kind == degradation))
        .collect();
    let clean: Vec<bool> = results.iter().map(|r| r.applied.is_empty()).collect();
    let mut out = Vec::new();
    let mut start = 0;
    while start < results.len() {
        if !active[start] {
            start += 1;
            continue;
        }
        let mut end = start;
        while end + 1 < results.len() && active[end + 1] {
            end += 1;
        }
        let reference: Vec<usize> = (0..start)
            .rev()
            .take_while(|&k| clean[k])
            .take(RESPONSE_REFERENCE_PAIRS)
            .collect();
        if reference.len() >= RESPONSE_HOLD && rates[start].is_some() {
            let n = modalities.len();
            let series = |m: usize, range: std::ops::Range<usize>| -> Vec<f64> {
                range
                    .filter_map(|k| rates[k].map(|r| r[m] as f64))
                    .collect()
            };
            let (mut before, mut inside, mut onset, mut offset) =
                (Vec::new(), Vec::new(), Vec::new(), Vec::new());
            // After the window: until the run ends or another degradation starts.
            let after_end = (end + 1..results.len())
                .find(|&k| !clean[k])
                .unwrap_or(results.len());
            for m in 0..n {
                let refv: Vec<f64> = reference
                    .iter()
                    .filter_map(|&k| rates[k].map(|r| r[m] as f64))
                    .collect();
                let mean = refv.iter().sum::<f64>() / refv.len().max(1) as f64;
                let var =
                    refv.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / refv.len().max(1) as f64;
                let band = (3.0 * var.sqrt()).max(RESPONSE_MIN_BAND);
                let within = |v: f64| (v - mean).abs() <= band;
                let win = series(m, start..end + 1);
                before.push(mean);
                inside.push(win.iter().sum::<f64>() / win.len().max(1) as f64);
                let shifted = first_run(&win, RESPONSE_HOLD, |v| !within(v));
                onset.push(shifted);
                offset.push(shifted.and_then(|_| {
                    first_run(&series(m, end + 1..after_end), RESPONSE_HOLD, within)
                }));
            }
            out.push(MaskResponse {
                degradation: degradation.name().to_string(),
                window: [start, end],
                modalities: modalities.iter().map(|s| s.to_string()).collect(),
                before,
                inside,
                onset_pairs: onset,
                offset_pairs: offset,
            });
        }
        start = end + 1;
    }
    out
}
