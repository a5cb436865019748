//! `selectfusion evaluate`: trained models over held-out sequences, with baselines and the mask
//! analysis ([`SequenceReport`]).

use super::args::{DegradeArgs, SequenceArgs, open};
use super::progress::frames_bar;
use anyhow::{Context, Result};
use selectfusion::analysis::evaluation::SequenceReport;
use selectfusion::analysis::run_trajectories;
use selectfusion::data::kitti::write_atomically;
use selectfusion::eval::{KittiConfig, TrajectoryFormat, write_trajectory};
use selectfusion::pipeline::{FrameRecord, ModelRunner, run};
use std::path::{Path, PathBuf};

/// Run trained models over held-out sequences (optionally degraded) and report each
/// model's KITTI t_rel / r_rel and ATE (relocalization: median position and orientation
/// errors) and mean selection rates, next to trivial baselines, with the mask analysis.
#[derive(clap::Args)]
pub struct EvaluateArgs {
    /// Model weights (config JSON beside each), repeatable.
    #[arg(long = "model", required = true)]
    models: Vec<PathBuf>,
    /// Sequences (paths or synthetic specs), repeatable.
    #[arg(long = "sequence", required = true)]
    sequences: Vec<String>,
    #[command(flatten)]
    open: SequenceArgs,
    #[command(flatten)]
    degrade: DegradeArgs,
    /// Seed of inference-time Gumbel noise.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Where the models run: cpu, cuda, cuda:N, metal (GPU backends are cargo features).
    #[arg(long, default_value = "cpu")]
    device: selectfusion::device::DeviceSpec,
    /// Write the metrics as JSON.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Write each model's estimated trajectory and the ground truth as TUM files
    /// (`seq<N>-<model>.tum`, `seq<N>-groundtruth.tum`, N = the sequence's position in
    /// the list, from 0; models of equal names get `-<position>` appended) into this
    /// folder, for evo or plots.
    #[arg(long)]
    trajectories: Option<PathBuf>,
}

/// The JSON file of `evaluate --json`.
#[derive(serde::Serialize)]
struct EvaluateFile<'a> {
    degradation: &'a selectfusion::degrade::DegradeConfig,
    runs: &'a [SequenceReport],
}

impl EvaluateArgs {
    /// Runs every sequence and prints each report.
    pub fn run(self) -> Result<()> {
        let Self {
            models,
            sequences,
            open: open_args,
            degrade,
            seed,
            device,
            json,
            trajectories,
        } = self;
        let device = device.open()?;
        let open_options = open_args.options();
        let cfg = degrade.config_seeded(0)?;
        let kitti = KittiConfig::default();
        if let Some(dir) = &trajectories {
            std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        }
        let mut reports = Vec::new();
        for (seq_index, spec) in sequences.iter().enumerate() {
            let seq = open(spec, &open_options)?;
            let mut runners = models
                .iter()
                .map(|p| {
                    ModelRunner::load_on(p, seed, &device)
                        .with_context(|| format!("loading {}", p.display()))
                })
                .collect::<Result<Vec<_>>>()?;
            super::run::note_lidar_layouts(seq.as_ref(), &runners)?;
            let pb = frames_bar(seq.frame_count() as u64, "evaluating");
            let results = run(seq.as_ref(), &mut runners, cfg.clone(), |r| {
                pb.set_position(r.pair.curr.index as u64)
            })?;
            pb.finish_and_clear();
            if let Some(dir) = &trajectories {
                write_run_trajectories(dir, seq_index, &results, &runners)?;
            }
            let report = SequenceReport::compute(spec, &results, &runners, &kitti);
            print!("{}", report.to_text());
            reports.push(report);
        }
        if let Some(path) = json {
            let text = serde_json::to_string_pretty(&EvaluateFile {
                degradation: &cfg,
                runs: &reports,
            })?;
            write_atomically(&path, text.as_bytes())?;
        }
        Ok(())
    }
}

/// Writes the trajectories of one evaluated run (ground truth and every model's estimate) as
/// `<dir>/seq<N>-<name>.tum`.
fn write_run_trajectories(
    dir: &Path,
    seq_index: usize,
    results: &[FrameRecord],
    runners: &[ModelRunner],
) -> Result<()> {
    for (name, traj) in run_trajectories(results, runners) {
        let path = dir.join(format!("seq{seq_index}-{name}.tum"));
        write_trajectory(&path, &traj, TrajectoryFormat::Tum)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}
