//! The paper's study: a set of models over held-out sequences under the paper's test sets
//! (clean, `vision`, `all`, each single type), written as the paper's tables in our numbers.
//!
//! Every (seed, sequence, test set) is one run of the shared run loop with all models in
//! lock-step on the same degraded stream. Values are averaged over the sequences of a seed (the
//! paper averages its test sequences); with several seeds, tables show the mean and the sample
//! standard deviation over seeds. Single-type test sets come twice: at the per-type preset
//! (30% of frames, for errors and selection rates) and as one contiguous window
//! (`<type>@window`, frames 40%..60%, for the mask response timing).

use crate::analysis::masks::{
    MaskResponse, MotionCorrelation, mask_response, motion_correlation, rates_by_degradation,
};
use crate::analysis::report::Table;
use crate::analysis::{ModelMetrics, model_metrics};
use crate::data::{OpenOptions, open_sequence};
use crate::degrade::{Degradation, DegradationSpec, DegradeConfig, Preset, SeverityMode};
use crate::model::Task;
use crate::pipeline::{ModelRunner, PipelineError, run};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

pub mod drives;
pub mod figures;
pub mod shard;
pub mod verdicts;
pub use shard::{Shard, StudyShard, merge_shards};

/// A study error.
#[derive(Debug, thiserror::Error)]
pub enum StudyError {
    /// A run failed.
    #[error("{context}: {source}")]
    Run {
        /// Which run.
        context: String,
        /// Why.
        #[source]
        source: PipelineError,
    },
    /// Bad study settings.
    #[error("{0}")]
    Config(String),
    /// A degradation preset failed.
    #[error(transparent)]
    Degrade(#[from] crate::degrade::DegradeError),
    /// A figure could not be drawn.
    #[error("drawing {path}: {message}", path = path.display())]
    Figure {
        /// File.
        path: PathBuf,
        /// Why.
        message: String,
    },
    /// A shard file could not be read.
    #[error("reading {path}: {message}", path = path.display())]
    Read {
        /// File.
        path: PathBuf,
        /// Why.
        message: String,
    },
    /// Writing an output failed.
    #[error("writing {path}: {source}", path = path.display())]
    Write {
        /// File or folder.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
}

/// One test condition.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub enum TestSet {
    /// A degradation preset (`clean`, `vision`, `all` or a type at 30%).
    Preset(Preset),
    /// One type on every pair of one contiguous window (frames 40%..60%), for mask response.
    Window(Degradation),
}

impl TestSet {
    /// Parses a test-set name: a preset name, or `<type>@window`.
    pub fn from_name(name: &str) -> Result<Self, crate::degrade::DegradeError> {
        match name.strip_suffix("@window") {
            Some(kind) => Ok(Self::Window(Degradation::from_name(kind)?)),
            None => Ok(Self::Preset(Preset::from_name(name)?)),
        }
    }

    /// Name in tables (`clean`, `blur`, `blur@window`).
    pub fn name(&self) -> String {
        match self {
            Self::Preset(p) => p.name().to_string(),
            Self::Window(d) => format!("{}@window", d.name()),
        }
    }

    /// The degradation config of this set for a sequence of `frames` frames.
    pub fn config(&self, seed: u64, frames: usize) -> Result<DegradeConfig, StudyError> {
        match self {
            Self::Preset(p) => Ok(DegradeConfig::from_preset(*p, seed)),
            Self::Window(kind) => {
                let mut cfg = DegradeConfig::clean(seed);
                cfg.specs.push(DegradationSpec {
                    kind: *kind,
                    probability: 1.0,
                    severity: crate::degrade::PAPER_SEVERITY,
                    frames: Some([frames * 2 / 5, frames * 3 / 5]),
                    severity_mode: SeverityMode::Static,
                });
                Ok(cfg)
            }
        }
    }
}

/// The single degradation types a task's study tests (the others leave its sensors alone).
pub fn task_degradations(task: Task) -> Vec<Degradation> {
    use Degradation::*;
    match task {
        Task::Vio => Degradation::PAPER.to_vec(),
        Task::Lvo => vec![
            Occlusion,
            Blur,
            MissingImage,
            LidarPointDropout,
            LidarBeamDropout,
            LidarNoise,
        ],
        Task::Reloc => vec![Occlusion, Blur, MissingImage, DepthHoles, DepthNoise],
    }
}

/// The paper's test sets for a task: clean, `vision`, `all` (odometry), each type at 30%, and
/// each type as a window.
pub fn task_test_sets(task: Task) -> Vec<TestSet> {
    let mut sets = vec![
        TestSet::Preset(Preset::Clean),
        TestSet::Preset(Preset::Vision),
    ];
    if task != Task::Reloc {
        sets.push(TestSet::Preset(Preset::All));
    }
    let types = task_degradations(task);
    sets.extend(types.iter().map(|&d| TestSet::Preset(Preset::Single(d))));
    sets.extend(types.into_iter().map(TestSet::Window));
    sets
}

/// What to run.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct StudyConfig {
    /// Model weights files (config JSON beside each).
    pub models: Vec<PathBuf>,
    /// Held-out sequences (paths or synthetic specs).
    pub sequences: Vec<String>,
    /// Seeds of degradations and hard-mask noise; one run set per seed.
    pub seeds: Vec<u64>,
    /// Test conditions.
    pub test_sets: Vec<TestSet>,
    /// KITTI segment lengths (m) for t_rel / r_rel; `None`: the devkit's 100..800 m.
    pub kitti_lengths_m: Option<Vec<f64>>,
    /// How the sequences are opened (MCAP topics, KITTI poses file).
    pub open: OpenOptions,
    /// Where the models run.
    pub device: crate::device::DeviceSpec,
}

/// One model on one run.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ModelRun {
    /// Metrics (errors and mean selection rates).
    pub metrics: ModelMetrics,
    /// Mean selection rates on pairs where each type was active, and on clean pairs.
    pub rates_by_degradation: BTreeMap<String, crate::analysis::masks::PairRates>,
    /// Rates against motion (masked models, clean set only).
    pub motion: Option<MotionCorrelation>,
    /// Mask response per window (window sets only).
    pub response: Vec<MaskResponse>,
    /// KITTI errors per segment length, `(length_m, t_rel_percent, r_rel_deg_per_100m)`
    /// (odometry, where segments fit).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub segment_errors: Vec<(f64, f64, f64)>,
    /// The estimated trajectory seen from above, x and y in metres, at most
    /// [`TRAJECTORY_POINTS`] points (clean set only, for the figures).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub trajectory_xy: Vec<[f32; 2]>,
}

/// Points kept of each trajectory for the study's figures.
pub const TRAJECTORY_POINTS: usize = 150;

/// Every `stride`-th pose's x and y, the last one included, so that at most
/// [`TRAJECTORY_POINTS`] remain.
fn top_down(poses: &[crate::geometry::Pose]) -> Vec<[f32; 2]> {
    let stride = poses.len().div_ceil(TRAJECTORY_POINTS).max(1);
    let mut xy: Vec<[f32; 2]> = poses
        .iter()
        .step_by(stride)
        .map(|p| [p.translation.vector.x as f32, p.translation.vector.y as f32])
        .collect();
    if let Some(last) = poses.last()
        && !(poses.len() - 1).is_multiple_of(stride)
    {
        xy.push([
            last.translation.vector.x as f32,
            last.translation.vector.y as f32,
        ]);
    }
    xy
}

/// A trivial baseline on one run (odometry: zero motion, constant velocity; relocalization:
/// first pose, mean pose).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct BaselineRun {
    /// Name.
    pub name: String,
    /// t_rel, percent (odometry).
    pub t_rel_percent: Option<f64>,
    /// r_rel, degrees per 100 m (odometry).
    pub r_rel_deg_per_100m: Option<f64>,
    /// ATE RMSE, metres (odometry).
    pub ate_m: Option<f64>,
    /// Median position and orientation errors (relocalization).
    pub reloc_medians: Option<crate::analysis::RelocMedians>,
}

/// One (seed, sequence, test set) run.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct StudyRun {
    /// Seed.
    pub seed: u64,
    /// Sequence.
    pub sequence: String,
    /// Test set name.
    pub test_set: String,
    /// Degradation config used.
    pub degradation: DegradeConfig,
    /// Frame pairs.
    pub pairs: usize,
    /// Per model, in the study's order.
    pub models: Vec<ModelRun>,
    /// Trivial baselines on the same run.
    pub baselines: Vec<BaselineRun>,
    /// The true trajectory seen from above (clean set only), as [`ModelRun::trajectory_xy`].
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub ground_truth_xy: Vec<[f32; 2]>,
}

/// A model of the study, as recorded.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct StudyModel {
    /// Name, hash, task, kind, modalities.
    #[serde(flatten)]
    pub model: crate::pipeline::ModelDescriptor,
    /// File.
    pub path: PathBuf,
}

/// Everything a study produced.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct StudyResult {
    /// Settings.
    pub config: StudyConfig,
    /// The task (all models share it).
    pub task: Task,
    /// The models.
    pub models: Vec<StudyModel>,
    /// Every run.
    pub runs: Vec<StudyRun>,
    /// Tool version.
    pub tool_version: String,
}

/// Runs the study; `progress(done, total, label)` after each run.
pub fn run_study(
    cfg: &StudyConfig,
    progress: impl FnMut(usize, usize, &str),
) -> Result<StudyResult, StudyError> {
    let cells = run_cells(cfg, |_| true, progress)?;
    Ok(StudyResult {
        config: cfg.clone(),
        task: cells.task,
        models: cells.models,
        runs: cells.runs.into_iter().map(|(_, r)| r).collect(),
        tool_version: env!("CARGO_PKG_VERSION").into(),
    })
}

/// The cells of a study that were run: (cell index, run) in cell order.
pub(crate) struct Cells {
    pub task: Task,
    pub models: Vec<StudyModel>,
    pub runs: Vec<(usize, StudyRun)>,
}

/// The number of cells (seed x sequence x test set) of `cfg`.
pub fn cell_count(cfg: &StudyConfig) -> usize {
    cfg.seeds.len() * cfg.sequences.len() * cfg.test_sets.len()
}

/// Runs the cells whose index `keep` accepts, in cell order (seeds, then sequences, then test
/// sets); `progress(done, total, label)` after each. Every cell starts the models afresh
/// (`reset` to the seed), so a cell's result does not depend on which cells ran before it.
pub(crate) fn run_cells(
    cfg: &StudyConfig,
    keep: impl Fn(usize) -> bool,
    mut progress: impl FnMut(usize, usize, &str),
) -> Result<Cells, StudyError> {
    if cfg.models.is_empty() || cfg.sequences.is_empty() || cfg.seeds.is_empty() {
        return Err(StudyError::Config(
            "a study needs at least one model, one sequence and one seed".into(),
        ));
    }
    let (mut runners, task) = load_models(cfg)?;
    let models: Vec<StudyModel> = runners
        .iter()
        .zip(&cfg.models)
        .map(|(m, p)| StudyModel {
            model: m.descriptor(),
            path: p.clone(),
        })
        .collect();
    let total = (0..cell_count(cfg)).filter(|&k| keep(k)).count();
    let mut kitti = crate::eval::KittiConfig::default();
    if let Some(l) = &cfg.kitti_lengths_m {
        kitti.lengths_m = l.clone();
    }
    let mut runs = Vec::with_capacity(total);
    let sequences = open_sequences(cfg)?;
    let mut cell = 0;
    for &seed in &cfg.seeds {
        for (spec, seq) in cfg.sequences.iter().zip(&sequences) {
            for set in &cfg.test_sets {
                let k = cell;
                cell += 1;
                if !keep(k) {
                    continue;
                }
                let label = format!("seed {seed}, {spec}, {}", set.name());
                let degradation = set.config(seed, seq.frame_count())?;
                for r in runners.iter_mut() {
                    r.reset(seed).map_err(|e| StudyError::Run {
                        context: label.clone(),
                        source: e,
                    })?;
                }
                let results = run(seq.as_ref(), &mut runners, degradation.clone(), |_| {})
                    .map_err(|e| StudyError::Run {
                        context: label.clone(),
                        source: e,
                    })?;
                let mut per_model = model_runs(&results, &runners, set, &kitti);
                let baselines = baseline_runs(task, &results, &kitti);
                let clean = *set == TestSet::Preset(Preset::Clean);
                let reference = crate::analysis::reference_poses(&results).unwrap_or_default();
                if !reference.is_empty() {
                    for (i, m) in per_model.iter_mut().enumerate() {
                        let est = crate::analysis::estimate_poses(&results, i, reference[0]);
                        if task != Task::Reloc
                            && let Some(e) = crate::eval::kitti_errors(&reference, &est, &kitti)
                        {
                            m.segment_errors =
                                e.per_length.iter().map(|p| (p.0, p.1, p.2)).collect();
                        }
                        if clean {
                            m.trajectory_xy = top_down(&est);
                        }
                    }
                }
                runs.push((
                    k,
                    StudyRun {
                        baselines,
                        seed,
                        sequence: spec.clone(),
                        test_set: set.name(),
                        degradation,
                        pairs: results.len(),
                        models: per_model,
                        ground_truth_xy: if clean {
                            top_down(&reference)
                        } else {
                            Vec::new()
                        },
                    },
                ));
                progress(runs.len(), total, &label);
            }
        }
    }
    Ok(Cells { task, models, runs })
}

/// The study's models, loaded once (every run starts them afresh with `reset`: zero state, the
/// seed's noise), and the task they share.
fn load_models(cfg: &StudyConfig) -> Result<(Vec<ModelRunner>, Task), StudyError> {
    let device = cfg.device.open().map_err(|e| StudyError::Run {
        context: format!("opening device {}", cfg.device),
        source: e.into(),
    })?;
    let runners = cfg
        .models
        .iter()
        .map(|p| {
            ModelRunner::load_on(p, cfg.seeds[0], &device).map_err(|e| StudyError::Run {
                context: format!("loading {}", p.display()),
                source: e,
            })
        })
        .collect::<Result<Vec<_>, _>>()?;
    let task = runners[0].config().task;
    if let Some(m) = runners.iter().find(|m| m.config().task != task) {
        return Err(StudyError::Config(format!(
            "{} is a {} model, {} is {}: a study compares models of one task",
            m.name,
            m.config().task.name(),
            runners[0].name,
            task.name()
        )));
    }
    Ok((runners, task))
}

/// The study's sequences, opened once.
fn open_sequences(cfg: &StudyConfig) -> Result<Vec<Box<dyn crate::data::Sequence>>, StudyError> {
    cfg.sequences
        .iter()
        .map(|spec| {
            open_sequence(spec, &cfg.open).map_err(|e| StudyError::Run {
                context: format!("opening {spec}"),
                source: e.into(),
            })
        })
        .collect()
}

/// Every model's metrics and mask analysis on one run of test set `set`.
fn model_runs(
    results: &[crate::pipeline::FrameRecord],
    runners: &[ModelRunner],
    set: &TestSet,
    kitti: &crate::eval::KittiConfig,
) -> Vec<ModelRun> {
    let metrics = model_metrics(results, runners, kitti);
    runners
        .iter()
        .zip(metrics)
        .enumerate()
        .map(|(i, (r, metrics))| {
            let names: Vec<&str> = r.config().modalities().iter().map(|m| m.name()).collect();
            let masked = r.config().kind.has_mask();
            ModelRun {
                metrics,
                rates_by_degradation: if masked {
                    rates_by_degradation(results, i)
                } else {
                    BTreeMap::new()
                },
                motion: (masked && *set == TestSet::Preset(Preset::Clean))
                    .then(|| motion_correlation(results, i, &names))
                    .flatten(),
                response: match set {
                    TestSet::Window(kind) if masked => mask_response(results, i, *kind, &names),
                    _ => Vec::new(),
                },
                segment_errors: Vec::new(),
                trajectory_xy: Vec::new(),
            }
        })
        .collect()
}

/// The task's trivial baselines on one run.
fn baseline_runs(
    task: Task,
    results: &[crate::pipeline::FrameRecord],
    kitti: &crate::eval::KittiConfig,
) -> Vec<BaselineRun> {
    if task == Task::Reloc {
        crate::analysis::reloc_baselines(results)
            .into_iter()
            .map(|b| BaselineRun {
                name: b.name,
                t_rel_percent: None,
                r_rel_deg_per_100m: None,
                ate_m: None,
                reloc_medians: Some(crate::analysis::RelocMedians {
                    position_m: b.median_position_m,
                    orientation_deg: b.median_orientation_deg,
                }),
            })
            .collect()
    } else {
        crate::analysis::baseline_metrics(results, kitti)
            .into_iter()
            .map(|b| BaselineRun {
                name: b.name,
                t_rel_percent: b.t_rel_percent,
                r_rel_deg_per_100m: b.r_rel_deg_per_100m,
                ate_m: Some(b.ate_m),
                reloc_medians: None,
            })
            .collect()
    }
}

/// The indices of `keys` grouped by key, groups in first-appearance order (strategies of the
/// models, drives of the sequences).
pub(crate) fn groups_in_order(keys: impl IntoIterator<Item = String>) -> Vec<(String, Vec<usize>)> {
    let mut groups: Vec<(String, Vec<usize>)> = Vec::new();
    for (i, key) in keys.into_iter().enumerate() {
        match groups.iter_mut().find(|(k, _)| *k == key) {
            Some((_, v)) => v.push(i),
            None => groups.push((key, vec![i])),
        }
    }
    groups
}

/// Mean and sample standard deviation (`None` for fewer than two values).
pub fn mean_std(values: &[f64]) -> Option<(f64, Option<f64>)> {
    if values.is_empty() {
        return None;
    }
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    let std = (values.len() > 1)
        .then(|| (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt());
    Some((mean, std))
}

impl StudyResult {
    /// Per seed, the mean over sequences of `value(run)` on `test_set`; then mean and spread
    /// over seeds.
    fn aggregate_runs(
        &self,
        test_set: &str,
        value: impl Fn(&StudyRun) -> Option<f64>,
    ) -> Option<(f64, Option<f64>)> {
        let per_seed: Vec<f64> = self
            .config
            .seeds
            .iter()
            .filter_map(|&seed| {
                let v: Vec<f64> = self
                    .runs
                    .iter()
                    .filter(|r| r.seed == seed && r.test_set == test_set)
                    .filter_map(&value)
                    .collect();
                mean_std(&v).map(|m| m.0)
            })
            .collect();
        mean_std(&per_seed)
    }

    /// [`Self::aggregate_runs`] of model `model`'s `value(run, model run)`.
    fn aggregate(
        &self,
        test_set: &str,
        model: usize,
        value: impl Fn(&StudyRun, &ModelRun) -> Option<f64>,
    ) -> Option<(f64, Option<f64>)> {
        self.aggregate_runs(test_set, |r| value(r, r.models.get(model)?))
    }

    /// [`Self::aggregate_runs`] of the baseline named `name`.
    fn aggregate_baseline(
        &self,
        test_set: &str,
        name: &str,
        value: impl Fn(&BaselineRun) -> Option<f64>,
    ) -> Option<(f64, Option<f64>)> {
        self.aggregate_runs(test_set, |r| {
            value(r.baselines.iter().find(|b| b.name == name)?)
        })
    }

    /// Names of the trivial baselines.
    fn baseline_names(&self) -> Vec<String> {
        self.runs
            .first()
            .map(|r| r.baselines.iter().map(|b| b.name.clone()).collect())
            .unwrap_or_default()
    }

    fn test_set_names(&self) -> Vec<String> {
        self.config.test_sets.iter().map(|t| t.name()).collect()
    }

    /// One row per non-window test set, one column per model (cells from `cell(set, model)`)
    /// and per trivial baseline (cells from `baseline(set, name)`).
    fn per_set_table(
        &self,
        cell: impl Fn(&str, usize) -> String,
        baseline: impl Fn(&str, &str) -> String,
    ) -> Table {
        let names = self.baseline_names();
        let mut header = vec!["test set".to_string()];
        header.extend(self.models.iter().map(|m| m.model.name.clone()));
        header.extend(names.iter().cloned());
        let mut t = Table::new(&header.iter().map(|s| s.as_str()).collect::<Vec<_>>());
        for set in self
            .test_set_names()
            .iter()
            .filter(|s| !s.ends_with("@window"))
        {
            let mut row = vec![set.clone()];
            row.extend((0..self.models.len()).map(|i| cell(set, i)));
            row.extend(names.iter().map(|n| baseline(set, n)));
            t.push(row);
        }
        t
    }

    /// Errors per test set (rows) and model (columns): `t_rel / r_rel` for odometry, median
    /// `position m / orientation deg` for relocalization.
    pub fn error_table(&self) -> Table {
        let reloc = self.task == Task::Reloc;
        self.per_set_table(
            |set, i| {
                let (a, b) = if reloc {
                    (
                        self.aggregate(set, i, |_, m| {
                            m.metrics.reloc_medians().map(|r| r.position_m)
                        }),
                        self.aggregate(set, i, |_, m| {
                            m.metrics.reloc_medians().map(|r| r.orientation_deg)
                        }),
                    )
                } else {
                    (
                        self.aggregate(set, i, |_, m| m.metrics.t_rel_percent()),
                        self.aggregate(set, i, |_, m| m.metrics.r_rel_deg_per_100m()),
                    )
                };
                format!("{} / {}", fmt(a, 2), fmt(b, 2))
            },
            |set, name| {
                let (a, b) = if reloc {
                    (
                        self.aggregate_baseline(set, name, |b| {
                            b.reloc_medians.map(|r| r.position_m)
                        }),
                        self.aggregate_baseline(set, name, |b| {
                            b.reloc_medians.map(|r| r.orientation_deg)
                        }),
                    )
                } else {
                    (
                        self.aggregate_baseline(set, name, |b| b.t_rel_percent),
                        self.aggregate_baseline(set, name, |b| b.r_rel_deg_per_100m),
                    )
                };
                format!("{} / {}", fmt(a, 2), fmt(b, 2))
            },
        )
    }

    /// ATE RMSE (m) per test set and model (odometry).
    pub fn ate_table(&self) -> Table {
        self.per_set_table(
            |set, i| fmt(self.aggregate(set, i, |_, m| m.metrics.ate_m()), 2),
            |set, name| fmt(self.aggregate_baseline(set, name, |b| b.ate_m), 2),
        )
    }

    /// Models with masks (soft and hard).
    fn masked(&self) -> Vec<usize> {
        (0..self.models.len())
            .filter(|&i| self.models[i].model.masked)
            .collect()
    }

    /// Mean selection rate per modality on the degraded pairs of each single-type test set (and
    /// on the clean set), for the soft and hard models: the paper's selection-rate figure.
    pub fn selection_table(&self) -> Table {
        let mut t = Table::new(&[
            "degradation",
            "model",
            "rates on degraded pairs",
            "clean set",
        ]);
        for i in self.masked() {
            let mods = &self.models[i].model.modalities;
            let clean: Vec<String> = (0..mods.len())
                .map(|k| {
                    let v = self.aggregate("clean", i, |_, m| {
                        m.rates_by_degradation.get("clean").map(|r| r.rates[k])
                    });
                    format!("{} {}", mods[k], fmt(v, 2))
                })
                .collect();
            for set in self.test_set_names() {
                if set.ends_with("@window") || set == "clean" {
                    continue;
                }
                if Degradation::from_name(&set).is_err() {
                    continue;
                }
                let rates: Vec<String> = (0..mods.len())
                    .map(|k| {
                        let v = self.aggregate(&set, i, |_, m| {
                            m.rates_by_degradation.get(&set).map(|r| r.rates[k])
                        });
                        format!("{} {}", mods[k], fmt(v, 2))
                    })
                    .collect();
                t.push(vec![
                    set.clone(),
                    self.models[i].model.name.clone(),
                    rates.join(", "),
                    clean.join(", "),
                ]);
            }
        }
        t
    }

    /// Pearson / Spearman of each modality's selection rate with rotation and translation per
    /// frame (clean set), and the mean rate in the lowest and highest populated bins.
    pub fn motion_table(&self) -> Table {
        let mut t = Table::new(&[
            "model",
            "modality",
            "rotation Pearson / Spearman",
            "translation Pearson / Spearman",
        ]);
        for i in self.masked() {
            for (k, md) in self.models[i].model.modalities.iter().enumerate() {
                let get = |rot: bool, spear: bool| {
                    self.aggregate("clean", i, |_, m| {
                        let c = m.motion.as_ref()?;
                        let v = if rot { &c.rotation } else { &c.translation };
                        let (p, s) = v.get(k)?;
                        if spear { *s } else { *p }
                    })
                };
                t.push(vec![
                    self.models[i].model.name.clone(),
                    md.clone(),
                    format!("{} / {}", fmt(get(true, false), 2), fmt(get(true, true), 2)),
                    format!(
                        "{} / {}",
                        fmt(get(false, false), 2),
                        fmt(get(false, true), 2)
                    ),
                ]);
            }
        }
        t
    }

    /// Mask response to each windowed type: rate before and inside the window, pairs until the
    /// mask shifts and until it returns (means over windows; `-` where it never shifted).
    pub fn response_table(&self) -> Table {
        let mut t = Table::new(&[
            "degradation",
            "model",
            "modality",
            "rate before",
            "rate inside",
            "onset pairs",
            "offset pairs",
            "shifted runs",
        ]);
        for set in self.config.test_sets.iter() {
            let TestSet::Window(kind) = set else {
                continue;
            };
            let name = set.name();
            for i in self.masked() {
                for (k, md) in self.models[i].model.modalities.iter().enumerate() {
                    let all: Vec<&MaskResponse> = self
                        .runs
                        .iter()
                        .filter(|r| r.test_set == name)
                        .filter_map(|r| r.models.get(i))
                        .flat_map(|m| m.response.iter())
                        .collect();
                    let pick = |f: &dyn Fn(&MaskResponse) -> Option<f64>| {
                        mean_std(&all.iter().filter_map(|r| f(r)).collect::<Vec<_>>())
                    };
                    let shifted = all.iter().filter(|r| r.onset_pairs[k].is_some()).count();
                    t.push(vec![
                        kind.name().into(),
                        self.models[i].model.name.clone(),
                        md.clone(),
                        fmt(pick(&|r| Some(r.before[k])), 2),
                        fmt(pick(&|r| Some(r.inside[k])), 2),
                        fmt(pick(&|r| r.onset_pairs[k].map(|x| x as f64)), 1),
                        fmt(pick(&|r| r.offset_pairs[k].map(|x| x as f64)), 1),
                        format!("{shifted}/{}", all.len()),
                    ]);
                }
            }
        }
        t
    }

    /// Every value of every run, one row per (seed, sequence, test set, model, metric): CSV.
    pub fn long_table(&self) -> Table {
        let mut t = Table::new(&["seed", "sequence", "test_set", "model", "metric", "value"]);
        for r in &self.runs {
            for (i, m) in r.models.iter().enumerate() {
                // `keep_empty`: write the row with an empty value when there is none (a mask
                // that never shifted), instead of leaving it out (a metric that does not apply).
                let mut push_row = |metric: String, v: Option<f64>, keep_empty: bool| {
                    if v.is_some() || keep_empty {
                        t.push(vec![
                            r.seed.to_string(),
                            r.sequence.clone(),
                            r.test_set.clone(),
                            self.models[i].model.name.clone(),
                            metric,
                            v.map(|v| format!("{v}")).unwrap_or_default(),
                        ]);
                    }
                };
                let mut push = |metric: String, v: Option<f64>| push_row(metric, v, false);
                push("t_rel_percent".into(), m.metrics.t_rel_percent());
                push("r_rel_deg_per_100m".into(), m.metrics.r_rel_deg_per_100m());
                push("ate_m".into(), m.metrics.ate_m());
                if let Some(r) = m.metrics.reloc_medians() {
                    push("median_position_m".into(), Some(r.position_m));
                    push("median_orientation_deg".into(), Some(r.orientation_deg));
                }
                for (k, v) in &m.metrics.selection_rate {
                    push(format!("selection_rate.{k}"), Some(*v));
                }
                for resp in &m.response {
                    for (k, md) in resp.modalities.iter().enumerate() {
                        push_row(
                            format!("onset_pairs.{md}"),
                            resp.onset_pairs[k].map(|x| x as f64),
                            true,
                        );
                        push_row(
                            format!("offset_pairs.{md}"),
                            resp.offset_pairs[k].map(|x| x as f64),
                            true,
                        );
                    }
                }
            }
        }
        t
    }

    /// The Markdown report: every table, then the models (with hashes), sequences and seeds.
    pub fn markdown(&self) -> String {
        let spread = if self.config.seeds.len() > 1 {
            format!(
                "mean ± standard deviation over {} seeds",
                self.config.seeds.len()
            )
        } else {
            "one seed".into()
        };
        let mut s = format!(
            "# SelectFusion study: {} ({spread}; values averaged over {} held-out sequence(s))\n\n",
            self.task.name(),
            self.config.sequences.len()
        );
        if self.task == Task::Reloc {
            s.push_str("## Median position (m) / orientation (deg) error\n\n");
            s.push_str(&self.error_table().to_markdown());
        } else {
            s.push_str("## t_rel (%) / r_rel (deg/100 m), KITTI devkit metric\n\n");
            s.push_str(&self.error_table().to_markdown());
            s.push_str("\n## ATE RMSE (m), no alignment, estimate started at the true pose\n\n");
            s.push_str(&self.ate_table().to_markdown());
            let groups = self.drive_groups();
            if groups.len() > 1 || groups.iter().any(|(g, _)| drives::is_kitti(g)) {
                s.push_str("\n## t_rel (%) / r_rel (deg/100 m) per test drive (mean ± spread over training seeds where a strategy has several models; each drive the mean over its world seeds and the study's seeds)\n\n");
                s.push_str(&self.drive_table().to_markdown());
            }
        }
        s.push_str("\n## Selection rate per degradation (soft: mean mask weight; hard: share of kept features)\n\n");
        s.push_str(&self.selection_table().to_markdown());
        s.push_str("\n## Selection rate against motion per frame (clean set)\n\n");
        s.push_str(&self.motion_table().to_markdown());
        s.push_str(&format!(
            "\n## Mask response (degradation on every pair of frames 40%..60%; shift: {} pairs in a row outside the pre-window band of mean ± max(3 std, {}); values: mean ± std over all windows of all runs; offset only where the rate shifted)\n\n",
            crate::analysis::masks::RESPONSE_HOLD,
            crate::analysis::masks::RESPONSE_MIN_BAND
        ));
        s.push_str(&self.response_table().to_markdown());
        s.push_str(&format!(
            "\n## Verdicts on the paper's claims (PAPER.md section 5; 95% percentile bootstrap over the held-out sequences (each the mean over the seeds), and over training seeds where a strategy has several models; {} resamples; holds / does not hold where the interval lies on one side)\n\n",
            crate::analysis::bootstrap::RESAMPLES
        ));
        s.push_str(&self.verdict_table().to_markdown());
        let groups = self.drive_groups();
        let targets = self.target_table();
        if !targets.rows.is_empty() && groups.iter().all(|(g, _)| drives::is_kitti(g)) {
            s.push_str("\n## The protocol's targets on the KITTI-shaped drives (docs/protocol.md; tested as the verdicts: hard's values against their bound, the paired differences against zero)\n\n");
            s.push_str(&targets.to_markdown());
        }
        s.push_str("\n## Runs\n\n");
        let mut models = Table::new(&["model", "fusion", "hash", "file"]);
        for m in &self.models {
            models.push(vec![
                m.model.name.clone(),
                m.model.kind.name().to_string(),
                m.model.hash.clone(),
                m.path.display().to_string(),
            ]);
        }
        s.push_str(&models.to_markdown());
        s.push_str(&format!(
            "\nSequences: {}. Seeds: {}. selectfusion {}.\n",
            self.config
                .sequences
                .iter()
                .map(|q| format!("`{q}`"))
                .collect::<Vec<_>>()
                .join(", "),
            self.config
                .seeds
                .iter()
                .map(|x| x.to_string())
                .collect::<Vec<_>>()
                .join(", "),
            self.tool_version
        ));
        s
    }

    /// Writes `study.md`, `study.csv` (long format) and `study.json` into `dir` (each via a
    /// temporary file).
    pub fn write(&self, dir: &Path) -> Result<[PathBuf; 3], StudyError> {
        let err = |path: &Path| {
            let path = path.to_path_buf();
            move |source| StudyError::Write { path, source }
        };
        std::fs::create_dir_all(dir).map_err(err(dir))?;
        let paths = [
            dir.join("study.md"),
            dir.join("study.csv"),
            dir.join("study.json"),
        ];
        // The study is plain data: serialising it cannot fail.
        let json = serde_json::to_string_pretty(self).unwrap_or_default();
        for (p, text) in paths
            .iter()
            .zip([self.markdown(), self.long_table().to_csv(), json])
        {
            crate::atomic_file::write_bytes(p, text.as_bytes()).map_err(err(p))?;
        }
        Ok(paths)
    }
}

fn fmt(v: Option<(f64, Option<f64>)>, digits: usize) -> String {
    match v {
        None => "-".into(),
        Some((m, None)) => format!("{m:.digits$}"),
        Some((m, Some(s))) => format!("{m:.digits$} ± {s:.digits$}"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spreads_are_sample_standard_deviations() {
        assert_eq!(mean_std(&[]), None);
        assert_eq!(mean_std(&[2.0]), Some((2.0, None)));
        let (m, s) = mean_std(&[1.0, 2.0, 3.0, 4.0]).unwrap();
        assert_eq!(m, 2.5);
        // numpy.std([1, 2, 3, 4], ddof=1)
        assert!((s.unwrap() - 1.2909944487358056).abs() < 1e-12);
        assert_eq!(fmt(Some((0.5, Some(0.25))), 2), "0.50 ± 0.25");
    }

    #[test]
    fn test_sets_follow_the_paper_and_windows_sit_mid_sequence() {
        let sets = task_test_sets(Task::Vio);
        let names: Vec<String> = sets.iter().map(|s| s.name()).collect();
        assert_eq!(&names[..4], &["clean", "vision", "all", "occlusion"]);
        assert_eq!(names.len(), 3 + 7 + 7);
        assert!(names.contains(&"temporal-misalignment@window".to_string()));
        let cfg = TestSet::Window(Degradation::Blur).config(3, 100).unwrap();
        assert_eq!(cfg.specs[0].frames, Some([40, 60]));
        assert_eq!(cfg.seed, 3);
        assert!(!task_test_sets(Task::Reloc).contains(&TestSet::Preset(Preset::All)));
    }
}
