//! `selectfusion run`: models in lock-step on one degraded stream, written to a Rerun recording
//! or streamed to a viewer; [`run_and_record`] also serves `demo`.

use super::args::{DegradeArgs, ImageArgs, SequenceArgs, create_parent_dir, open};
use super::progress::frames_bar;
use anyhow::{Context, Result};
use selectfusion::analysis::{ModelMetrics, metrics_table, model_metrics};
use selectfusion::data::OpenOptions;
use selectfusion::data::Sequence;
use selectfusion::data::kitti::write_atomically;
use selectfusion::degrade::DegradeConfig;
use selectfusion::device::DeviceSpec;
use selectfusion::eval::KittiConfig;
use selectfusion::pipeline::{
    FrameResult, FrameSink, LidarLayoutUse, ModelRunner, check_lidar_layout, run_into,
};
use selectfusion::record::{ImageOptions, RecordSink, RunContext, RunRecorder};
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
    #[command(flatten)]
    images: ImageArgs,
    /// Where the models run: cpu, cuda, cuda:N, metal (GPU backends are cargo features:
    /// `cargo build --release --features cuda`).
    #[arg(long, default_value = "cpu")]
    device: DeviceSpec,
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
            images,
            device,
        } = self;
        let sink = match (save, spawn, connect) {
            (_, true, _) => RecordSink::Spawn,
            (_, _, Some(url)) => RecordSink::Connect(url),
            (Some(path), ..) => RecordSink::File(path),
            (None, ..) => RecordSink::File(PathBuf::from("recordings/run.rrd")),
        };
        run_and_record(RunJob {
            sequence: &sequence,
            open_options: &open_args.options(),
            models: &models,
            degrade: degrade.config_seeded(seed)?,
            seed,
            sink: &sink,
            images: images.options(),
            metrics_path: metrics.as_deref(),
            device,
        })
    }
}

/// The `--metrics` file of `run` and `demo`.
#[derive(serde::Serialize)]
struct MetricsFile<'a> {
    models: &'a [ModelMetrics],
}

/// One run to record: what `run` and `demo` ask for.
pub struct RunJob<'a> {
    /// Path or synthetic spec.
    pub sequence: &'a str,
    /// How the sequence is opened.
    pub open_options: &'a OpenOptions,
    /// Model weights files.
    pub models: &'a [PathBuf],
    /// Degradations.
    pub degrade: DegradeConfig,
    /// Seed of hard-mask noise at inference.
    pub seed: u64,
    /// Where the recording goes.
    pub sink: &'a RecordSink,
    /// How images are recorded.
    pub images: ImageOptions,
    /// Metrics JSON to write.
    pub metrics_path: Option<&'a Path>,
    /// Where the models run.
    pub device: DeviceSpec,
}

/// The recorder and the progress bar, fed each frame while the run loop runs.
struct RecordingProgress {
    recorder: RunRecorder,
    bar: indicatif::ProgressBar,
}

impl FrameSink for RecordingProgress {
    fn frame(&mut self, r: &FrameResult) -> Result<(), Box<dyn std::error::Error + Send + Sync>> {
        self.recorder.log_frame(r)?;
        self.bar.set_position(r.pair.curr.index as u64 + 1);
        Ok(())
    }
}

/// Runs the job's models on its sequence, recording each frame as it passes; writes the
/// metrics JSON and prints the side-by-side table.
pub fn run_and_record(job: RunJob) -> Result<()> {
    let RunJob {
        sequence,
        open_options,
        models,
        degrade,
        seed,
        sink,
        images,
        metrics_path,
        device,
    } = job;
    let seq = open(sequence, open_options)?;
    let device = device.open()?;
    let mut runners = models
        .iter()
        .map(|p| {
            ModelRunner::load_on(p, seed, &device).with_context(|| {
                format!(
                    "loading {} (train it with `selectfusion train --recipe assets/recipes/<name>.toml`)",
                    p.display()
                )
            })
        })
        .collect::<Result<Vec<_>>>()?;
    note_lidar_layouts(seq.as_ref(), &runners)?;
    if let RecordSink::File(p) = sink {
        create_parent_dir(p)?;
    }
    if let Some(p) = metrics_path {
        create_parent_dir(p)?;
    }
    let start = std::time::Instant::now();
    let ctx = RunContext {
        sequence_name: &seq.info().name,
        calibration: &seq.info().calibration,
        degrade: &degrade,
        inference_seed: seed,
        images,
        kitti: KittiConfig::default(),
    };
    let mut sink_and_bar = RecordingProgress {
        recorder: RunRecorder::start(sink, &ctx, &runners)?,
        bar: frames_bar(seq.frame_count() as u64, "running"),
    };
    let results = run_into(
        seq.as_ref(),
        &mut runners,
        degrade.clone(),
        &mut sink_and_bar,
    )?;
    let RecordingProgress { recorder, bar } = sink_and_bar;
    bar.finish_and_clear();
    // What follows reads the results only: the sequence (a synthetic world) goes first.
    drop(seq);
    let metrics = model_metrics(&results, &runners, &KittiConfig::default());
    recorder.finish(&results, &runners, &metrics)?;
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
        RecordSink::File(p) => {
            let bytes = std::fs::metadata(p).map(|m| m.len()).unwrap_or(0) as f64;
            format!(
                "recording {} ({:.1} MB, {:.0} KB per frame pair)",
                p.display(),
                bytes / 1e6,
                bytes / 1e3 / results.len().max(1) as f64
            )
        }
        RecordSink::Spawn => "streamed to a spawned viewer".to_string(),
        RecordSink::Connect(url) => format!("streamed to {url}"),
    };
    println!(
        "{target}; metrics {}; {:.1} s in all",
        metrics_path
            .map(|p| p.display().to_string())
            .unwrap_or_else(|| "-".into()),
        start.elapsed().as_secs_f64()
    );
    Ok(())
}

/// Says on stderr how each LIDAR model reads the sequence's scans where it is not as trained
/// (reprojected from another layout, or a layout the sequence does not give); fails where the
/// layouts are too far apart.
pub fn note_lidar_layouts(seq: &dyn Sequence, runners: &[ModelRunner]) -> Result<()> {
    for m in runners {
        match check_lidar_layout(&seq.info().calibration, m)? {
            LidarLayoutUse::Reprojected { from, to } => eprintln!(
                "note: {} reprojects the sequence's LIDAR scans ({from}) into its own layout ({to})",
                m.name
            ),
            LidarLayoutUse::Unknown => eprintln!(
                "note: the sequence does not give its LIDAR layout; {} projects the scans with its \
                 own ({})",
                m.name,
                m.config().lidar_layout
            ),
            LidarLayoutUse::NotUsed | LidarLayoutUse::Same => {}
        }
    }
    Ok(())
}
