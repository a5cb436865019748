//! Verdicts on the paper's claims (`../shared/docs/PAPER.md` section 5): every ordering of two
//! strategies in its tables ("hard fusion has a lower t_rel than direct fusion under `vision`")
//! and its interpretation claims about the hard masks, each tested on a study's runs with a 95%
//! bootstrap interval ([`crate::analysis::bootstrap`]): holds, does not hold, or undecided.
//! Models of the same strategy (fusion or single modality) are training-seed replicas.

use super::StudyResult;
use crate::analysis::bootstrap::{Interval, Samples, mean_difference};
use crate::analysis::report::Table;
use crate::model::Task;

/// A metric the paper reports per strategy and test set.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PaperMetric {
    /// KITTI t_rel, percent.
    TRel,
    /// KITTI r_rel, degrees per 100 m.
    RRel,
    /// ATE RMSE, metres (the paper's EuRoC table).
    Ate,
    /// Median position error, metres.
    Position,
    /// Median orientation error, degrees.
    Orientation,
}

impl PaperMetric {
    fn name(self) -> &'static str {
        match self {
            Self::TRel => "t_rel",
            Self::RRel => "r_rel",
            Self::Ate => "ATE",
            Self::Position => "position error",
            Self::Orientation => "orientation error",
        }
    }
}

/// One row of the paper's tables: a task, a test set, a metric and each strategy's value.
pub struct PaperRow {
    /// Task.
    pub task: Task,
    /// Test set name (`clean`, `vision`, `all`, a degradation type).
    pub test_set: &'static str,
    /// Metric.
    pub metric: PaperMetric,
    /// (strategy, value): strategies as model kinds name them (`vision`, `direct`, ...).
    pub values: &'static [(&'static str, f64)],
    /// Where in the paper.
    pub source: &'static str,
}

const KITTI_RAW: &str = "KITTI raw 05/07/10";

/// PAPER.md section 5, as data.
pub const PAPER_ROWS: &[PaperRow] = &[
    PaperRow {
        task: Task::Vio,
        test_set: "clean",
        metric: PaperMetric::TRel,
        values: &[
            ("vision", 6.49),
            ("direct", 3.45),
            ("soft", 3.41),
            ("hard", 3.02),
        ],
        source: KITTI_RAW,
    },
    PaperRow {
        task: Task::Vio,
        test_set: "clean",
        metric: PaperMetric::RRel,
        values: &[
            ("vision", 2.85),
            ("direct", 1.69),
            ("soft", 1.41),
            ("hard", 1.42),
        ],
        source: KITTI_RAW,
    },
    PaperRow {
        task: Task::Vio,
        test_set: "vision",
        metric: PaperMetric::TRel,
        values: &[
            ("vision", 11.8),
            ("direct", 5.06),
            ("soft", 4.39),
            ("hard", 4.76),
        ],
        source: KITTI_RAW,
    },
    PaperRow {
        task: Task::Vio,
        test_set: "vision",
        metric: PaperMetric::RRel,
        values: &[
            ("vision", 3.53),
            ("direct", 1.29),
            ("soft", 1.84),
            ("hard", 1.12),
        ],
        source: KITTI_RAW,
    },
    PaperRow {
        task: Task::Vio,
        test_set: "all",
        metric: PaperMetric::TRel,
        values: &[
            ("vision", 8.06),
            ("direct", 3.62),
            ("soft", 3.49),
            ("hard", 3.27),
        ],
        source: KITTI_RAW,
    },
    PaperRow {
        task: Task::Vio,
        test_set: "all",
        metric: PaperMetric::RRel,
        values: &[
            ("vision", 3.18),
            ("direct", 1.28),
            ("soft", 1.40),
            ("hard", 1.29),
        ],
        source: KITTI_RAW,
    },
    PaperRow {
        task: Task::Vio,
        test_set: "occlusion",
        metric: PaperMetric::TRel,
        values: &[("direct", 4.24), ("soft", 3.85), ("hard", 3.77)],
        source: KITTI_RAW,
    },
    PaperRow {
        task: Task::Vio,
        test_set: "blur",
        metric: PaperMetric::TRel,
        values: &[("direct", 4.28), ("soft", 3.82), ("hard", 3.75)],
        source: KITTI_RAW,
    },
    PaperRow {
        task: Task::Vio,
        test_set: "missing-image",
        metric: PaperMetric::TRel,
        values: &[
            ("vision", 27.6),
            ("direct", 5.61),
            ("soft", 6.42),
            ("hard", 5.45),
        ],
        source: KITTI_RAW,
    },
    PaperRow {
        task: Task::Vio,
        test_set: "imu-noise",
        metric: PaperMetric::TRel,
        values: &[("direct", 3.74), ("soft", 3.72), ("hard", 3.16)],
        source: KITTI_RAW,
    },
    PaperRow {
        task: Task::Vio,
        test_set: "imu-missing",
        metric: PaperMetric::TRel,
        values: &[("direct", 3.59), ("soft", 3.50), ("hard", 3.18)],
        source: KITTI_RAW,
    },
    PaperRow {
        task: Task::Vio,
        test_set: "spatial-misalignment",
        metric: PaperMetric::TRel,
        values: &[("direct", 4.12), ("soft", 3.45), ("hard", 3.22)],
        source: KITTI_RAW,
    },
    PaperRow {
        task: Task::Vio,
        test_set: "temporal-misalignment",
        metric: PaperMetric::TRel,
        values: &[("direct", 3.27), ("soft", 3.43), ("hard", 3.20)],
        source: KITTI_RAW,
    },
    PaperRow {
        task: Task::Vio,
        test_set: "clean",
        metric: PaperMetric::Ate,
        values: &[
            ("vision", 2.42),
            ("direct", 0.99),
            ("soft", 1.06),
            ("hard", 0.84),
        ],
        source: "EuRoC MH_05",
    },
    PaperRow {
        task: Task::Vio,
        test_set: "vision",
        metric: PaperMetric::Ate,
        values: &[
            ("vision", 2.44),
            ("direct", 1.14),
            ("soft", 1.18),
            ("hard", 1.04),
        ],
        source: "EuRoC MH_05",
    },
    PaperRow {
        task: Task::Vio,
        test_set: "all",
        metric: PaperMetric::Ate,
        values: &[
            ("vision", 1.99),
            ("direct", 1.15),
            ("soft", 1.21),
            ("hard", 1.12),
        ],
        source: "EuRoC MH_05",
    },
    PaperRow {
        task: Task::Lvo,
        test_set: "clean",
        metric: PaperMetric::TRel,
        values: &[
            ("vision", 6.49),
            ("lidar", 11.3),
            ("direct", 4.99),
            ("soft", 5.78),
            ("hard", 4.84),
        ],
        source: "KITTI odometry",
    },
    PaperRow {
        task: Task::Lvo,
        test_set: "clean",
        metric: PaperMetric::RRel,
        values: &[
            ("vision", 2.85),
            ("lidar", 4.04),
            ("direct", 1.96),
            ("soft", 2.01),
            ("hard", 1.80),
        ],
        source: "KITTI odometry",
    },
    PaperRow {
        task: Task::Reloc,
        test_set: "clean",
        metric: PaperMetric::Position,
        values: &[("direct", 0.24), ("soft", 0.23), ("hard", 0.22)],
        source: "7-Scenes",
    },
    PaperRow {
        task: Task::Reloc,
        test_set: "clean",
        metric: PaperMetric::Orientation,
        values: &[("direct", 8.30), ("soft", 8.27), ("hard", 8.08)],
        source: "7-Scenes",
    },
];

/// The outcome of testing a claim.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum Outcome {
    /// The interval lies on the claim's side.
    Holds,
    /// The interval lies on the other side.
    DoesNotHold,
    /// The interval straddles the boundary.
    Undecided,
    /// Too few units (held-out sequences) for an interval.
    TooFewRuns,
}

impl Outcome {
    fn text(self) -> String {
        match self {
            Self::Holds => "holds".into(),
            Self::DoesNotHold => "does not hold".into(),
            Self::Undecided => "undecided".into(),
            Self::TooFewRuns => format!(
                "undecided (fewer than {} sequences)",
                crate::analysis::bootstrap::MIN_UNITS
            ),
        }
    }

    /// `lo..hi` against the claim "value < bound" (`below`) or "value > bound".
    fn of(i: Option<Interval>, bound: f64, below: bool) -> Self {
        match i {
            None => Self::TooFewRuns,
            Some(i) if (below && i.hi < bound) || (!below && i.lo > bound) => Self::Holds,
            Some(i) if (below && i.lo > bound) || (!below && i.hi < bound) => Self::DoesNotHold,
            Some(_) => Self::Undecided,
        }
    }

    /// `lo..hi` against the claim "|value| < bound".
    fn within(i: Option<Interval>, bound: f64) -> Self {
        match i {
            None => Self::TooFewRuns,
            Some(i) if i.lo > -bound && i.hi < bound => Self::Holds,
            Some(i) if i.lo >= bound || i.hi <= -bound => Self::DoesNotHold,
            Some(_) => Self::Undecided,
        }
    }
}

/// One tested claim.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Verdict {
    /// The claim in words.
    pub claim: String,
    /// The paper's numbers for it.
    pub paper: String,
    /// Test set.
    pub test_set: String,
    /// Our estimate and interval (a difference, a rate or a correlation).
    pub interval: Option<Interval>,
    /// Units (runs) and replicas (training seeds) per strategy behind it.
    pub support: String,
    /// The outcome.
    pub outcome: Outcome,
}

/// Whether a target of the protocol is reached ([`StudyResult::targets`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum TargetStatus {
    /// The interval lies on the target's side.
    Reached,
    /// The interval lies on the other side.
    NotReached,
    /// The interval straddles the target, or too few sequences for one.
    Undecided,
}

impl TargetStatus {
    /// A claim's outcome read as a target: reached where it holds.
    fn of(o: Outcome) -> Self {
        match o {
            Outcome::Holds => Self::Reached,
            Outcome::DoesNotHold => Self::NotReached,
            Outcome::Undecided | Outcome::TooFewRuns => Self::Undecided,
        }
    }

    fn text(self) -> &'static str {
        match self {
            Self::Reached => "reached",
            Self::NotReached => "not reached",
            Self::Undecided => "undecided",
        }
    }
}

/// One target of the protocol, tested.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Target {
    /// The target in words.
    pub target: String,
    /// Test set.
    pub test_set: String,
    /// Our estimate and interval (a value or a paired difference).
    pub interval: Option<Interval>,
    /// Units (held-out sequences) and models per strategy behind it.
    pub support: String,
    /// Whether it is reached.
    pub status: TargetStatus,
}

/// Which correlations of a model's motion analysis (with rotation or with translation).
type Correlations =
    fn(&crate::analysis::masks::MotionCorrelation) -> &Vec<(Option<f64>, Option<f64>)>;

/// Seed of the bootstrap (fixed: the same study gives the same verdicts).
const SEED: u64 = 0x5e1ec7;

impl StudyResult {
    /// The study's models grouped by strategy (model kind name), in first-appearance order.
    pub fn strategies(&self) -> Vec<(String, Vec<usize>)> {
        super::groups_in_order(self.models.iter().map(|m| m.model.kind.name().to_string()))
    }

    /// `value(run, model)` per held-out sequence (a unit) and model of `models`, averaged over
    /// the study's seeds on that sequence (degradation schedules and hard-mask noise vary with
    /// the seed, the drive does not: counting each seed as a unit would overstate the
    /// evidence), in the study's sequence order; `None` where a value is missing.
    pub(super) fn per_sequence(
        &self,
        test_set: &str,
        models: &[usize],
        value: &dyn Fn(&super::StudyRun, usize) -> Option<f64>,
    ) -> Vec<Option<Vec<f64>>> {
        self.config
            .sequences
            .iter()
            .map(|seq| {
                let runs: Vec<&super::StudyRun> = self
                    .runs
                    .iter()
                    .filter(|r| r.test_set == test_set && &r.sequence == seq)
                    .collect();
                if runs.is_empty() {
                    return None;
                }
                models
                    .iter()
                    .map(|&i| {
                        let v = runs
                            .iter()
                            .map(|r| value(r, i))
                            .collect::<Option<Vec<_>>>()?;
                        Some(v.iter().sum::<f64>() / v.len() as f64)
                    })
                    .collect::<Option<Vec<_>>>()
            })
            .collect()
    }

    /// [`Self::per_sequence`] without the sequences that lack a value.
    fn samples(
        &self,
        test_set: &str,
        models: &[usize],
        value: &dyn Fn(&super::StudyRun, usize) -> Option<f64>,
    ) -> Samples {
        self.per_sequence(test_set, models, value)
            .into_iter()
            .flatten()
            .collect()
    }

    /// Two strategies' values on the sequences where both have them, paired by sequence.
    fn paired(
        &self,
        test_set: &str,
        (a, b): (&[usize], &[usize]),
        value: &dyn Fn(&super::StudyRun, usize) -> Option<f64>,
    ) -> (Samples, Samples) {
        self.per_sequence(test_set, a, value)
            .into_iter()
            .zip(self.per_sequence(test_set, b, value))
            .filter_map(|(x, y)| Some((x?, y?)))
            .unzip()
    }

    pub(super) fn paper_value(run: &super::StudyRun, i: usize, metric: PaperMetric) -> Option<f64> {
        let m = &run.models[i].metrics;
        match metric {
            PaperMetric::TRel => m.t_rel_percent(),
            PaperMetric::RRel => m.r_rel_deg_per_100m(),
            PaperMetric::Ate => m.ate_m(),
            PaperMetric::Position => m.reloc_medians().map(|r| r.position_m),
            PaperMetric::Orientation => m.reloc_medians().map(|r| r.orientation_deg),
        }
    }

    /// Every claim of PAPER.md section 5 this study can test: each ordering of two of its
    /// strategies in the paper's rows for its task and test sets, then the interpretation
    /// claims about the hard masks (VIO).
    pub fn verdicts(&self) -> Vec<Verdict> {
        let strategies = self.strategies();
        let group = |name: &str| strategies.iter().find(|(k, _)| k == name).map(|(_, v)| v);
        let sets = self.test_set_names();
        let mut out = Vec::new();
        for row in PAPER_ROWS
            .iter()
            .filter(|r| r.task == self.task && sets.iter().any(|s| s == r.test_set))
        {
            for (a, va) in row.values {
                for (b, vb) in row.values {
                    if va >= vb {
                        continue;
                    }
                    let (Some(ga), Some(gb)) = (group(a), group(b)) else {
                        continue;
                    };
                    let value = |r: &super::StudyRun, i: usize| Self::paper_value(r, i, row.metric);
                    let (sa, sb) = self.paired(row.test_set, (ga, gb), &value);
                    let interval = mean_difference(&sa, Some(&sb), SEED);
                    out.push(Verdict {
                        claim: format!("{a} < {b} in {}", row.metric.name()),
                        paper: format!("{va} < {vb} ({})", row.source),
                        test_set: row.test_set.into(),
                        interval,
                        support: format!(
                            "{} sequences x {}/{} models",
                            sa.len(),
                            ga.len(),
                            gb.len()
                        ),
                        outcome: Outcome::of(interval, 0.0, true),
                    });
                }
            }
        }
        if self.task == Task::Vio
            && let Some(hard) = group("hard")
        {
            out.extend(self.mask_verdicts(hard, &sets));
        }
        out
    }

    /// The paper's interpretation claims about the hard masks of VIO.
    fn mask_verdicts(&self, hard: &[usize], sets: &[String]) -> Vec<Verdict> {
        let mut out = Vec::new();
        let rate = |key: &'static str, modality: usize| {
            move |r: &super::StudyRun, i: usize| {
                r.models[i]
                    .rates_by_degradation
                    .get(key)
                    .and_then(|p| p.rates.get(modality).copied())
            }
        };
        let support = |s: &Samples| format!("{} sequences x {} models", s.len(), hard.len());
        // `bound`: the claim is "value > bound" (`Some(false)`), "value < bound" (`Some(true)`)
        // or "|value| < bound" (`None`).
        let mut push = |claim: &str, paper: &str, set: &str, s: Samples, bound: f64, below| {
            let interval = mean_difference(&s, None, SEED);
            out.push(Verdict {
                claim: claim.into(),
                paper: paper.into(),
                test_set: set.into(),
                support: support(&s),
                interval,
                outcome: match below {
                    Some(below) => Outcome::of(interval, bound, below),
                    None => Outcome::within(interval, bound),
                },
            });
        };
        // Rates are in modality order: visual, inertial.
        for set in sets.iter().filter(|s| !s.ends_with("@window")) {
            push(
                "hard masks keep > 60% of the visual features",
                "> 60% in most conditions",
                set,
                self.samples(set, hard, &|r, i| {
                    r.models[i].metrics.selection_rate.get("visual").copied()
                }),
                0.6,
                Some(false),
            );
        }
        if sets.iter().any(|s| s == "missing-image") {
            push(
                "inertial share > 90% on pairs with a missing image",
                "> 90%",
                "missing-image",
                self.samples("missing-image", hard, &rate("missing-image", 1)),
                0.9,
                Some(false),
            );
        }
        if sets.iter().any(|s| s == "occlusion") {
            let d = |r: &super::StudyRun, i: usize| {
                Some(rate("occlusion", 0)(r, i)? - rate("occlusion", 1)(r, i)?)
            };
            push(
                "occluded pairs: |visual - inertial rate| < 0.1 (about equal)",
                "both modalities about equal",
                "occlusion",
                self.samples("occlusion", hard, &d),
                0.1,
                None,
            );
        }
        if sets.iter().any(|s| s == "blur") && sets.iter().any(|s| s == "clean") {
            // Blurred pairs in the blur set against clean pairs of the clean set, per sequence.
            let visual = |r: &super::StudyRun, i: usize| {
                r.models[i].metrics.selection_rate.get("visual").copied()
            };
            let d: Samples = self
                .per_sequence("blur", hard, &rate("blur", 0))
                .into_iter()
                .zip(self.per_sequence("clean", hard, &visual))
                .filter_map(|(b, c)| Some(b?.iter().zip(c?).map(|(x, y)| x - y).collect()))
                .collect();
            push(
                "blurred pairs: |visual rate - clean visual rate| < 0.05",
                "barely changes the rates",
                "blur",
                d,
                0.05,
                None,
            );
        }
        if sets.iter().any(|s| s == "clean") {
            let corr = |which: Correlations, modality: usize| {
                move |r: &super::StudyRun, i: usize| {
                    r.models[i]
                        .motion
                        .as_ref()
                        .and_then(|m| which(m).get(modality).and_then(|c| c.0))
                }
            };
            push(
                "inertial rate rises with rotation (Pearson > 0)",
                "inertial selection rises when turning",
                "clean",
                self.samples("clean", hard, &corr(|m| &m.rotation, 1)),
                0.0,
                Some(false),
            );
            push(
                "visual rate rises with speed (Pearson > 0)",
                "50-60% at 0.5 m, 60-75% at 1.5 m per 0.1 s",
                "clean",
                self.samples("clean", hard, &corr(|m| &m.translation, 0)),
                0.0,
                Some(false),
            );
        }
        out
    }

    /// The targets of the protocol for the VIO fusions on the KITTI-shaped test drives
    /// (docs/protocol.md), each tested as the verdicts are: hard fusion's clean t_rel under 5%
    /// and r_rel under 2 deg / 100 m; every fusion ahead of vision-only (clean); hard fusion not
    /// behind direct fusion under `vision` and `all` (the interval of hard - direct not above
    /// zero); the inertial share of the kept features above 90% on pairs with a missing image.
    /// Empty for other tasks or where the strategies are missing.
    pub fn targets(&self) -> Vec<Target> {
        let strategies = self.strategies();
        let group = |name: &str| strategies.iter().find(|(k, _)| k == name).map(|(_, v)| v);
        let sets = self.test_set_names();
        let has = |set: &str| sets.iter().any(|s| s == set);
        let mut out = Vec::new();
        if self.task != Task::Vio {
            return out;
        }
        let Some(hard) = group("hard") else {
            return out;
        };
        let metric =
            |m: PaperMetric| move |r: &super::StudyRun, i: usize| Self::paper_value(r, i, m);
        let support = |n: usize, models: String| format!("{n} sequences x {models} models");
        if has("clean") {
            for (m, bound, unit) in [
                (PaperMetric::TRel, 5.0, "%"),
                (PaperMetric::RRel, 2.0, " deg / 100 m"),
            ] {
                let s = self.samples("clean", hard, &metric(m));
                let interval = mean_difference(&s, None, SEED);
                out.push(Target {
                    target: format!("hard {} < {bound}{unit}", m.name()),
                    test_set: "clean".into(),
                    interval,
                    support: support(s.len(), hard.len().to_string()),
                    status: TargetStatus::of(Outcome::of(interval, bound, true)),
                });
            }
            if let Some(vision) = group("vision") {
                for fusion in ["direct", "soft", "hard"] {
                    let Some(g) = group(fusion) else { continue };
                    for m in [PaperMetric::TRel, PaperMetric::RRel] {
                        let (a, b) = self.paired("clean", (g, vision), &metric(m));
                        let interval = mean_difference(&a, Some(&b), SEED);
                        out.push(Target {
                            target: format!("{fusion} - vision < 0 in {}", m.name()),
                            test_set: "clean".into(),
                            interval,
                            support: support(a.len(), format!("{}/{}", g.len(), vision.len())),
                            status: TargetStatus::of(Outcome::of(interval, 0.0, true)),
                        });
                    }
                }
            }
        }
        if let Some(direct) = group("direct") {
            for set in ["vision", "all"].into_iter().filter(|s| has(s)) {
                let (a, b) = self.paired(set, (hard, direct), &metric(PaperMetric::TRel));
                let interval = mean_difference(&a, Some(&b), SEED);
                // Reached unless the whole interval lies above zero.
                let status = match Outcome::of(interval, 0.0, false) {
                    Outcome::Holds => TargetStatus::NotReached,
                    Outcome::TooFewRuns => TargetStatus::Undecided,
                    _ => TargetStatus::Reached,
                };
                out.push(Target {
                    target: "hard - direct not above 0 in t_rel (the interval)".into(),
                    test_set: set.into(),
                    interval,
                    support: support(a.len(), format!("{}/{}", hard.len(), direct.len())),
                    status,
                });
            }
        }
        if has("missing-image") {
            let inertial = |r: &super::StudyRun, i: usize| {
                r.models[i]
                    .rates_by_degradation
                    .get("missing-image")
                    .and_then(|p| p.rates.get(1).copied())
            };
            let s = self.samples("missing-image", hard, &inertial);
            let interval = mean_difference(&s, None, SEED);
            out.push(Target {
                target: "hard: inertial share > 0.9 on pairs with a missing image".into(),
                test_set: "missing-image".into(),
                interval,
                support: support(s.len(), hard.len().to_string()),
                status: TargetStatus::of(Outcome::of(interval, 0.9, false)),
            });
        }
        out
    }

    /// [`Self::targets`] as a table.
    pub fn target_table(&self) -> Table {
        let mut t = Table::new(&[
            "test set",
            "target",
            "ours: estimate [95% interval]",
            "support",
            "status",
        ]);
        for v in self.targets() {
            t.push(vec![
                v.test_set,
                v.target,
                match v.interval {
                    Some(i) => format!("{:+.3} [{:+.3}, {:+.3}]", i.estimate, i.lo, i.hi),
                    None => "-".into(),
                },
                v.support,
                v.status.text().into(),
            ]);
        }
        t
    }

    /// The verdicts as a table.
    pub fn verdict_table(&self) -> Table {
        let mut t = Table::new(&[
            "test set",
            "claim",
            "paper",
            "ours: estimate [95% interval]",
            "support",
            "verdict",
        ]);
        for v in self.verdicts() {
            t.push(vec![
                v.test_set,
                v.claim,
                v.paper,
                match v.interval {
                    Some(i) => format!("{:+.3} [{:+.3}, {:+.3}]", i.estimate, i.lo, i.hi),
                    None => "-".into(),
                },
                v.support,
                v.outcome.text(),
            ]);
        }
        t
    }
}
