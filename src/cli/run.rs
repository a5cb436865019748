//! `selectfusion run`: models in lock-step on one degraded stream, written to a Rerun recording
//! or streamed to a viewer; [`run_and_record`] also serves `demo`.

use super::args::{DegradeArgs, SequenceArgs, create_parent_dir, open};
use super::progress::frames_bar;
use anyhow::{Context, Result};
use selectfusion::analysis::{ModelMetrics, metrics_table, model_metrics};
use selectfusion::data::OpenOptions;
use selectfusion::data::kitti::write_atomically;
use selectfusion::degrade::DegradeConfig;
use selectfusion::eval::KittiConfig;
use selectfusion::pipeline::{ModelRunner, run};
use selectfusion::record::{RecordSink, RunContext, write_run};
use std::path::{Path, PathBuf};

/// Run models over one (degraded) stream in lock-step and save everything to a Rerun
/// recording (or stream it to a new or running viewer): trajectories, poses, the camera
/// frustum with the degraded image, LIDAR points, selection rates, errors, mask heatmaps,
/// correlation plots, degradation lanes and events, metrics, and the run's properties
/// (models, hashes, configs, seeds), with a default blueprint.
#[derive(clap::Args)]
pub struct RunArgs {
    /// The sequence (path or synthetic spec).
    #[arg(long)]
    sequence: String,
    /// Model weights (config JSON beside each), repeatable.
    #[arg(long = "model", required = true)]
    models: Vec<PathBuf>,
    #[command(flatten)]
    open: SequenceArgs,
    #[command(flatten)]
    degrade: DegradeArgs,
    /// Seed of hard-mask noise at inference and (unless --degrade-seed) of the
    /// degradations.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Recording to write (the default when neither --spawn nor --connect is given:
    /// recordings/run.rrd).
    #[arg(long, conflicts_with_all = ["spawn", "connect"])]
    save: Option<PathBuf>,
    /// Start a Rerun viewer (`rerun` on PATH, version 0.36) and stream the run to it.
    #[arg(long, conflicts_with = "connect")]
    spawn: bool,
    /// Stream to a running viewer (default address rerun+http://127.0.0.1:9876/proxy).
    #[arg(long, num_args = 0..=1, default_missing_value = RecordSink::DEFAULT_URL)]
    connect: Option<String>,
    /// Metrics JSON to write.
    #[arg(long)]
    metrics: Option<PathBuf>,
}

impl RunArgs {
    /// Runs and records.
    pub fn run(self) -> Result<()> {
        let Self {
            sequence,
            models,
            open: open_args,
            degrade,
            seed,
            save,
            spawn,
            connect,
            metrics,
        } = self;
        let sink = match (save, spawn, connect) {
            (_, true, _) => RecordSink::Spawn,
            (_, _, Some(url)) => RecordSink::Connect(url),
            (Some(path), ..) => RecordSink::File(path),
            (None, ..) => RecordSink::File(PathBuf::from("recordings/run.rrd")),
        };
        run_and_record(
            &sequence,
            &open_args.options(),
            &models,
            degrade.config_seeded(seed)?,
            seed,
            &sink,
            metrics.as_deref(),
        )
    }
}

/// The `--metrics` file of `run` and `demo`.
#[derive(serde::Serialize)]
struct MetricsFile<'a> {
    models: &'a [ModelMetrics],
}

/// Runs `models` on `sequence` under `degrade`, logs the run to `sink`, writes the metrics JSON
/// and prints the side-by-side table.
pub fn run_and_record(
    sequence: &str,
    open_options: &OpenOptions,
    models: &[PathBuf],
    degrade: DegradeConfig,
    seed: u64,
    sink: &RecordSink,
    metrics_path: Option<&Path>,
) -> Result<()> {
    let seq = open(sequence, open_options)?;
    let mut runners = models
        .iter()
        .map(|p| {
            ModelRunner::load(p, seed).with_context(|| {
                format!(
                    "loading {} (train it with `selectfusion train --recipe assets/recipes/<name>.toml`)",
                    p.display()
                )
            })
        })
        .collect::<Result<Vec<_>>>()?;
    let pb = frames_bar(seq.frame_count() as u64, "running");
    let start = std::time::Instant::now();
    let results = run(seq.as_ref(), &mut runners, degrade.clone(), |r| {
        pb.set_position(r.pair.curr.index as u64 + 1)
    })?;
    pb.finish_and_clear();
    let metrics = model_metrics(&results, &runners, &KittiConfig::default());
    if let RecordSink::File(p) = sink {
        create_parent_dir(p)?;
    }
    if let Some(p) = metrics_path {
        create_parent_dir(p)?;
    }
    let log_start = std::time::Instant::now();
    let ctx = RunContext {
        sequence_name: &seq.info().name,
        calibration: &seq.info().calibration,
        degrade: &degrade,
        metrics: &metrics,
        inference_seed: seed,
    };
    write_run(sink, &ctx, &results, &runners)?;
    let log_secs = log_start.elapsed().as_secs_f64();
    if let Some(path) = metrics_path {
        let text = serde_json::to_string_pretty(&MetricsFile { models: &metrics })?;
        write_atomically(path, text.as_bytes())?;
    }
    let applied: Vec<String> = degrade
        .specs
        .iter()
        .map(|s| format!("{}={}", s.kind.name(), s.probability))
        .collect();
    println!(
        "{sequence}: {} frame pairs, degradation {}",
        results.len(),
        applied.join(",")
    );
    print!("{}", metrics_table(&metrics).to_text(2));
    let target = match sink {
        RecordSink::File(p) => format!(
            "recording {} ({:.1} MB, ",
            p.display(),
            std::fs::metadata(p).map(|m| m.len()).unwrap_or(0) as f64 / 1e6
        ),
        RecordSink::Spawn => "streamed to a spawned viewer (".to_string(),
        RecordSink::Connect(url) => format!("streamed to {url} ("),
    };
    println!(
        "{target}logged in {log_secs:.1} s, {:.0} frames/s); metrics {}; {:.1} s in all",
        results.len() as f64 / log_secs.max(1e-9),
        metrics_path
            .map(|p| p.display().to_string())
            .unwrap_or_else(|| "-".into()),
        start.elapsed().as_secs_f64()
    );
    Ok(())
}
