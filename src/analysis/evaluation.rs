//! The report of `selectfusion evaluate` on one sequence: every model's metrics, the trivial
//! baselines, errors inside and outside degradations and the mask analysis, as one serde struct
//! and its text rendering.

use super::masks::{
    MotionCorrelation, SplitErrors, errors_inside_outside, motion_correlation, rates_by_degradation,
};
use super::report::Table;
use super::{
    ModelMetrics, OdometryBaseline, RelocBaseline, baseline_metrics, metrics_table, model_metrics,
    reloc_baselines,
};
use crate::eval::KittiConfig;
use crate::model::Task;
use crate::pipeline::{FrameRecord, ModelRunner};
use serde::Serialize;
use std::collections::BTreeMap;
use std::fmt::Write as _;

/// One model's errors on degraded pairs against clean ones.
#[derive(Debug, Clone, Serialize)]
pub struct ModelSplitErrors {
    /// Model name.
    pub name: String,
    /// The split.
    pub errors: SplitErrors,
}

/// One masked model's selection rates against motion and per degradation type.
#[derive(Debug, Clone, Serialize)]
pub struct MaskReport {
    /// Model name.
    pub name: String,
    /// Rates against rotation and translation per frame.
    pub motion: MotionCorrelation,
    /// Mean rates on pairs where each type was active (and `clean`), with pair counts.
    pub by_degradation: BTreeMap<String, super::masks::PairRates>,
}

/// Everything `evaluate` reports on one sequence.
#[derive(Debug, Clone, Serialize)]
pub struct SequenceReport {
    /// The sequence (path or spec).
    pub sequence: String,
    /// Per model, in the given order.
    pub models: Vec<ModelMetrics>,
    /// Masked models' rate analysis.
    pub masks: Vec<MaskReport>,
    /// Per model, errors inside and outside degradations.
    pub errors_inside_outside_degradations: Vec<ModelSplitErrors>,
    /// Zero-motion and constant-velocity baselines.
    pub baselines: Vec<OdometryBaseline>,
    /// First-pose and mean-pose baselines (relocalization runs only).
    pub reloc_baselines: Vec<RelocBaseline>,
}

impl SequenceReport {
    /// The report of one run of `runners` over `sequence`.
    pub fn compute(
        sequence: &str,
        results: &[FrameRecord],
        runners: &[ModelRunner],
        kitti: &KittiConfig,
    ) -> Self {
        let reloc = runners.iter().any(|r| r.config().task == Task::Reloc);
        let errors_inside_outside_degradations = runners
            .iter()
            .enumerate()
            .map(|(i, m)| ModelSplitErrors {
                name: m.name.clone(),
                errors: errors_inside_outside(results, i),
            })
            .collect();
        let masks = runners
            .iter()
            .enumerate()
            .filter_map(|(i, m)| {
                let names: Vec<&str> = m.config().modalities().iter().map(|x| x.name()).collect();
                Some(MaskReport {
                    name: m.name.clone(),
                    motion: motion_correlation(results, i, &names)?,
                    by_degradation: rates_by_degradation(results, i),
                })
            })
            .collect();
        Self {
            sequence: sequence.to_string(),
            models: model_metrics(results, runners, kitti),
            masks,
            errors_inside_outside_degradations,
            baselines: baseline_metrics(results, kitti),
            reloc_baselines: if reloc {
                reloc_baselines(results)
            } else {
                Vec::new()
            },
        }
    }

    /// The report as text: the sequence, the model table, the baseline table, then one line per
    /// model for the degraded/clean split and for its masks.
    pub fn to_text(&self) -> String {
        let mut out = format!("{}\n", self.sequence);
        out.push_str(&metrics_table(&self.models).to_text(2));
        out.push_str(&self.baseline_table().to_text(2));
        for s in &self.errors_inside_outside_degradations {
            let e = &s.errors;
            if e.degraded_pairs > 0 {
                let _ = writeln!(
                    out,
                    "  {} per-pair error degraded {:.3} m / {:.3} deg ({} pairs) vs clean {:.3} m / {:.3} deg ({} pairs)",
                    s.name,
                    e.degraded_translation_m,
                    e.degraded_rotation_deg,
                    e.degraded_pairs,
                    e.clean_translation_m,
                    e.clean_rotation_deg,
                    e.clean_pairs
                );
            }
        }
        for m in &self.masks {
            let names = &m.motion.modalities;
            let spearman = |v: &[(Option<f64>, Option<f64>)]| {
                names
                    .iter()
                    .zip(v)
                    .map(|(n, (_, s))| format!("{n} {}", fmt_opt(*s)))
                    .collect::<Vec<_>>()
                    .join(", ")
            };
            let _ = writeln!(
                out,
                "  {} masks: Spearman with rotation/frame: {}; with translation/frame: {}",
                m.name,
                spearman(&m.motion.rotation),
                spearman(&m.motion.translation)
            );
            let by_type: Vec<String> = m
                .by_degradation
                .iter()
                .map(|(k, r)| {
                    let rates: Vec<String> = r.rates.iter().map(|x| format!("{x:.2}")).collect();
                    format!("{k} [{}] ({})", rates.join(" "), r.pairs)
                })
                .collect();
            let _ = writeln!(
                out,
                "  {} rates by degradation ({}): {}",
                m.name,
                names.join(" "),
                by_type.join("; ")
            );
        }
        out
    }

    /// The baselines as a table (odometry errors, or relocalization medians).
    pub fn baseline_table(&self) -> Table {
        let mut table = Table::new(&[
            "baseline",
            "t_rel %",
            "r_rel deg/100m",
            "ATE m",
            "median pos m",
            "median rot deg",
        ]);
        let dash = || "-".to_string();
        if self.reloc_baselines.is_empty() {
            for b in &self.baselines {
                table.push(vec![
                    b.name.clone(),
                    fmt_opt(b.t_rel_percent),
                    fmt_opt(b.r_rel_deg_per_100m),
                    format!("{:.2}", b.ate_m),
                    dash(),
                    dash(),
                ]);
            }
        } else {
            for b in &self.reloc_baselines {
                table.push(vec![
                    b.name.clone(),
                    dash(),
                    dash(),
                    dash(),
                    format!("{:.2}", b.median_position_m),
                    format!("{:.2}", b.median_orientation_deg),
                ]);
            }
        }
        table
    }
}

fn fmt_opt(v: Option<f64>) -> String {
    v.map(|x| format!("{x:.2}")).unwrap_or_else(|| "-".into())
}
