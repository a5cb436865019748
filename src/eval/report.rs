//! The whole evaluation of one estimate against one reference, with table / JSON / CSV output.

use super::{
    Alignment, AlignmentResult, EvalError, KittiConfig, KittiErrors, RelocErrors, Result, RpeDelta,
    Stats, Trajectory, TrajectoryErrors, align, associate, ate, kitti_errors,
    relocalization_errors, rpe,
};
use serde::Serialize;

/// What to compute.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EvalConfig {
    /// Alignment before absolute errors.
    pub alignment: Alignment,
    /// Use only the first N matched poses to estimate the alignment.
    pub first_n: Option<usize>,
    /// Largest timestamp difference for association, nanoseconds (evo: 0.01 s).
    pub max_diff_ns: i64,
    /// RPE pairs.
    pub rpe_delta: RpeDelta,
    /// KITTI devkit parameters.
    pub kitti: KittiConfig,
}

impl Default for EvalConfig {
    fn default() -> Self {
        Self {
            alignment: Alignment::None,
            first_n: None,
            max_diff_ns: 10_000_000,
            rpe_delta: RpeDelta::Frames(1),
            kitti: KittiConfig::default(),
        }
    }
}

/// All metrics.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EvalReport {
    /// Matched pose pairs.
    pub matched: usize,
    /// Poses of the driving (shorter) trajectory without a partner.
    pub unmatched: usize,
    /// How poses were matched.
    pub association: String,
    /// Alignment used.
    pub alignment: Alignment,
    /// The alignment transform.
    pub alignment_result: AlignmentResult,
    /// Reference path length over the matched poses, metres.
    pub path_length_m: f64,
    /// Absolute trajectory error (after alignment).
    pub ate: TrajectoryErrors,
    /// Relative pose error.
    pub rpe: TrajectoryErrors,
    /// RPE pair definition.
    pub rpe_delta: RpeDelta,
    /// KITTI devkit errors, where a segment fits.
    pub kitti: Option<KittiErrors>,
    /// Relocalization errors (per-frame absolute errors after alignment).
    pub relocalization: RelocErrors,
}

/// Evaluates `estimate` against `reference`.
pub fn evaluate(
    reference: &Trajectory,
    estimate: &Trajectory,
    cfg: &EvalConfig,
) -> Result<EvalReport> {
    let (pairs, unmatched, association) = match (&reference.times_ns, &estimate.times_ns) {
        (Some(r), Some(e)) => {
            let a = associate(r, e, cfg.max_diff_ns);
            let how = format!(
                "nearest timestamp within {} ms, every pose of the {} trajectory",
                cfg.max_diff_ns as f64 * 1e-6,
                if a.driven_by == "reference" {
                    "reference (shorter)"
                } else {
                    "estimated (shorter or equal)"
                }
            );
            (a.pairs, a.unmatched, how)
        }
        _ => {
            let n = reference.len().min(estimate.len());
            let extra = reference.len().max(estimate.len()) - n;
            (
                (0..n).map(|i| (i, i)).collect(),
                extra,
                "by index (no timestamps)".to_string(),
            )
        }
    };
    if pairs.len() < 2 {
        return Err(EvalError::Empty {
            message: format!(
                "only {} pose pairs matched ({unmatched} unmatched; {association}); check the formats, timestamps and --max-diff",
                pairs.len()
            ),
        });
    }
    let r: Vec<_> = pairs.iter().map(|&(i, _)| reference.poses[i]).collect();
    let e: Vec<_> = pairs.iter().map(|&(_, j)| estimate.poses[j]).collect();
    let (aligned, alignment_result) = align(&r, &e, cfg.alignment, cfg.first_n);
    let matched_ref = Trajectory {
        times_ns: None,
        poses: r.clone(),
    };
    Ok(EvalReport {
        matched: pairs.len(),
        unmatched,
        association,
        alignment: cfg.alignment,
        alignment_result,
        path_length_m: matched_ref.path_length_m(),
        ate: ate(&r, &aligned),
        rpe: rpe(&r, &e, cfg.rpe_delta),
        rpe_delta: cfg.rpe_delta,
        kitti: kitti_errors(&r, &e, &cfg.kitti),
        relocalization: relocalization_errors(&r, &aligned),
    })
}

impl EvalReport {
    /// A readable table.
    pub fn table(&self) -> String {
        let mut s = format!(
            "matched {} pose pairs ({} unmatched; {}), alignment {:?} (scale {:.6}), path {:.1} m\n\n",
            self.matched,
            self.unmatched,
            self.association,
            self.alignment,
            self.alignment_result.scale,
            self.path_length_m
        );
        s.push_str(&format!(
            "{:<24}{:>12}{:>12}{:>12}{:>12}{:>12}{:>12}\n",
            "metric", "rmse", "mean", "median", "std", "min", "max"
        ));
        for (name, st) in self.rows() {
            s.push_str(&format!(
                "{name:<24}{:>12.6}{:>12.6}{:>12.6}{:>12.6}{:>12.6}{:>12.6}\n",
                st.rmse, st.mean, st.median, st.std, st.min, st.max
            ));
        }
        match &self.kitti {
            Some(k) => {
                s.push_str(&format!("\nKITTI devkit ({} segments): t_rel {:.4} %   r_rel {:.4} deg/100 m ({:.6} rad/m)\n", k.segments, k.t_rel_percent, k.r_rel_deg_per_100m, k.r_rel_rad_per_m));
                for (len, t, r, n) in &k.per_length {
                    s.push_str(&format!(
                        "  {len:>5.0} m: t_rel {t:.4} %  r_rel {r:.4} deg/100 m  ({n} segments)\n"
                    ));
                }
            }
            None => {
                s.push_str("\nKITTI devkit: trajectory shorter than the shortest segment length\n")
            }
        }
        s
    }

    fn rows(&self) -> [(&'static str, Stats); 6] {
        [
            ("ate.translation_m", self.ate.translation_m),
            ("ate.rotation_deg", self.ate.rotation_deg),
            ("rpe.translation_m", self.rpe.translation_m),
            ("rpe.rotation_deg", self.rpe.rotation_deg),
            ("reloc.position_m", self.relocalization.position_m),
            ("reloc.orientation_deg", self.relocalization.orientation_deg),
        ]
    }

    /// CSV: one row per metric (`metric,rmse,mean,median,std,min,max`), then the KITTI values.
    pub fn csv(&self) -> String {
        let mut s = String::from("metric,rmse,mean,median,std,min,max\n");
        for (name, st) in self.rows() {
            s.push_str(&format!(
                "{name},{},{},{},{},{},{}\n",
                st.rmse, st.mean, st.median, st.std, st.min, st.max
            ));
        }
        if let Some(k) = &self.kitti {
            s.push_str(&format!(
                "kitti.t_rel_percent,{},,,,,\nkitti.r_rel_deg_per_100m,{},,,,,\n",
                k.t_rel_percent, k.r_rel_deg_per_100m
            ));
        }
        s
    }
}
