//! The `selectfusion` command line: parses arguments, builds configs, calls the library.

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use selectfusion::data::mcap::{McapTopics, write_sequence_mcap};
use selectfusion::data::synthetic::{SyntheticSpec, World};
use selectfusion::data::{OpenOptions, SequenceSummary, open_sequence};
use selectfusion::degrade::{BlurModel, DegradeConfig, TemporalModel};
use selectfusion::eval::{
    Alignment, EvalConfig, KittiConfig, RpeDelta, TrajectoryFormat, evaluate, read_trajectory,
};
use std::path::{Path, PathBuf};

/// Learned selective sensor fusion (SelectFusion, TNNLS 2022): generate and inspect sensor
/// sequences for visual-inertial, LIDAR-visual and RGB-depth state estimation.
#[derive(Parser)]
#[command(name = "selectfusion", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

/// MCAP topic names (defaults are what `generate` writes).
#[derive(clap::Args, Clone)]
struct TopicArgs {
    /// Camera topic (sensor_msgs/Image or CompressedImage).
    #[arg(long, default_value = "/camera/image_raw")]
    topic_image: String,
    /// Depth topic (sensor_msgs/Image, 32FC1 metres or 16UC1 millimetres).
    #[arg(long, default_value = "/camera/depth/image_raw")]
    topic_depth: String,
    /// LIDAR topic (sensor_msgs/PointCloud2).
    #[arg(long, default_value = "/lidar/points")]
    topic_lidar: String,
    /// IMU topic (sensor_msgs/Imu).
    #[arg(long, default_value = "/imu/data")]
    topic_imu: String,
    /// Ground-truth topic (geometry_msgs/PoseStamped, body pose in the world).
    #[arg(long, default_value = "/ground_truth/pose")]
    topic_pose: String,
}

impl TopicArgs {
    fn topics(&self) -> McapTopics {
        McapTopics {
            image: self.topic_image.clone(),
            depth: self.topic_depth.clone(),
            lidar: self.topic_lidar.clone(),
            imu: self.topic_imu.clone(),
            pose: self.topic_pose.clone(),
            ..McapTopics::default()
        }
    }
}

/// Sensor degradations (the same flags wherever a stream is degraded).
#[derive(clap::Args, Clone)]
struct DegradeArgs {
    /// Degradations as `name=probability[:severity][@first-last]`, comma-separated, e.g.
    /// `occlusion=0.1,imu-noise=0.05:3,blur=1@100-200`. Severity 1-5, 3 = the paper's setting.
    /// Names: occlusion, blur, missing-image, imu-noise, imu-missing, spatial-misalignment,
    /// temporal-misalignment, image-noise, brightness, darkness, frozen-frame, frame-drop,
    /// imu-scale, imu-bias-drift, imu-saturation, imu-dropout, lidar-point-dropout,
    /// lidar-beam-dropout, lidar-noise, depth-holes, depth-noise.
    #[arg(long)]
    degrade: Option<String>,
    /// A named test set: `clean`, `vision` (occlusion, blur, missing images at 10%), `all`
    /// (the paper's seven at 5%), or a degradation name (that type alone at 30%).
    #[arg(long, conflicts_with = "degrade")]
    degrade_preset: Option<String>,
    /// A TOML or JSON degradation config file (seed, blur, temporal, [[degradation]] entries).
    #[arg(long, conflicts_with_all = ["degrade", "degrade_preset"])]
    degrade_file: Option<PathBuf>,
    /// Seed of the degradation schedules and draws (default 0; `run` uses its `--seed`).
    #[arg(long)]
    degrade_seed: Option<u64>,
    /// Motion blur model: ego-motion (from the camera's motion) or the authors' box blur.
    #[arg(long, value_enum)]
    blur_model: Option<BlurArg>,
    /// Temporal misalignment model: a real time shift, or the authors' per-sample zeroing.
    #[arg(long, value_enum)]
    temporal_model: Option<TemporalArg>,
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum RpeUnit {
    Frames,
    Metres,
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum BlurArg {
    EgoMotion,
    Box,
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum TemporalArg {
    Shift,
    ZeroSamples,
}

impl DegradeArgs {
    fn config(&self) -> Result<DegradeConfig> {
        self.config_seeded(0)
    }

    /// The config, seeded by `--degrade-seed` or else by `default_seed` (a config file keeps
    /// its own seed).
    fn config_seeded(&self, default_seed: u64) -> Result<DegradeConfig> {
        let seed = self.degrade_seed.unwrap_or(default_seed);
        let mut cfg = if let Some(path) = &self.degrade_file {
            DegradeConfig::from_file(path)?
        } else if let Some(p) = &self.degrade_preset {
            DegradeConfig::preset(p, seed)?
        } else if let Some(d) = &self.degrade {
            DegradeConfig::parse_cli(d, seed)?
        } else {
            DegradeConfig::clean(seed)
        };
        if let Some(b) = self.blur_model {
            cfg.blur = match b {
                BlurArg::EgoMotion => BlurModel::EgoMotion,
                BlurArg::Box => BlurModel::Box,
            };
        }
        if let Some(t) = self.temporal_model {
            cfg.temporal = match t {
                TemporalArg::Shift => TemporalModel::Shift,
                TemporalArg::ZeroSamples => TemporalModel::ZeroSamples,
            };
        }
        Ok(cfg)
    }
}

#[derive(Subcommand)]
enum Command {
    /// Render a synthetic sequence (deterministic by seed) and write it as an MCAP file with
    /// ROS 2 messages: camera (sensor_msgs/Image), depth, LIDAR (PointCloud2), IMU
    /// (sensor_msgs/Imu), ground truth (geometry_msgs/PoseStamped), calibration.
    Generate {
        /// Which world: `driving` (KITTI-like town, 10 Hz) or `room` (7-Scenes-like, 30 Hz).
        #[arg(long, value_enum, default_value_t = World::Driving)]
        world: World,
        /// Seed of the world layout, route and sensor noise.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Number of camera frames.
        #[arg(long, default_value_t = 800)]
        frames: usize,
        /// Camera width in pixels (default: 416 driving, 320 room).
        #[arg(long)]
        width: Option<u32>,
        /// Camera height in pixels (default: 128 driving, 240 room).
        #[arg(long)]
        height: Option<u32>,
        /// Driving: follow a KITTI pose file (e.g. ../shared/data/kitti_poses/05.txt).
        #[arg(long)]
        trajectory: Option<PathBuf>,
        /// Room: which hand-held trajectory through the scene (0, 1, 2, ...).
        #[arg(long, default_value_t = 0)]
        take: u64,
        /// Driving: skip the LIDAR.
        #[arg(long)]
        no_lidar: bool,
        /// Output MCAP file.
        #[arg(long, default_value = "recordings/sequence.mcap")]
        out: PathBuf,
        #[command(flatten)]
        topics: TopicArgs,
    },
    /// Summarise a sequence in any supported format by reading all of it: frames, rates,
    /// duration, path length, sensors, calibration. PATH is an .mcap file, a folder (EuRoC,
    /// KITTI odometry, KITTI raw, TUM RGB-D, 7-Scenes) or a spec like `synthetic:driving?seed=1`.
    Info {
        /// The sequence.
        path: String,
        /// KITTI odometry: the ground-truth pose file (default ../../poses/XX.txt).
        #[arg(long)]
        kitti_poses: Option<PathBuf>,
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
        #[command(flatten)]
        topics: TopicArgs,
    },
    /// Write a contact sheet PNG of some frames of a sequence: camera image, depth (when
    /// present) and the LIDAR range image (when present), one row per frame.
    Preview {
        /// The sequence (as for `info`).
        path: String,
        /// Frame indices to show.
        #[arg(long, value_delimiter = ',', default_value = "0")]
        frames: Vec<usize>,
        /// Output PNG.
        #[arg(long, default_value = "recordings/preview.png")]
        out: PathBuf,
        #[command(flatten)]
        topics: TopicArgs,
    },
    /// Compare an estimated trajectory with the reference: ATE, RPE, the KITTI devkit's
    /// t_rel / r_rel (segments 100..800 m) and relocalization errors, as evo and the devkit
    /// compute them.
    Eval {
        /// Reference (ground-truth) trajectory file.
        gt: PathBuf,
        /// Estimated trajectory file.
        est: PathBuf,
        /// Format of both files.
        #[arg(long, value_enum, default_value_t = TrajectoryFormat::Kitti)]
        format: TrajectoryFormat,
        /// Format of the reference (overrides --format).
        #[arg(long, value_enum)]
        gt_format: Option<TrajectoryFormat>,
        /// Format of the estimate (overrides --format).
        #[arg(long, value_enum)]
        est_format: Option<TrajectoryFormat>,
        /// KITTI only: timestamps (seconds, one per line) for the reference, to associate by time.
        #[arg(long)]
        gt_times: Option<PathBuf>,
        /// Alignment before absolute errors.
        #[arg(long, value_enum, default_value_t = Alignment::None)]
        align: Alignment,
        /// Estimate the alignment from the first N matched poses only.
        #[arg(long)]
        first_n: Option<usize>,
        /// Largest timestamp difference when associating, seconds.
        #[arg(long, default_value_t = 0.01)]
        max_diff: f64,
        /// RPE pair spacing.
        #[arg(long, default_value_t = 1.0)]
        rpe_delta: f64,
        /// RPE spacing unit: frames or metres.
        #[arg(long, value_enum, default_value_t = RpeUnit::Frames)]
        rpe_unit: RpeUnit,
        /// KITTI segment lengths in metres (devkit: 100,...,800; shorten for short sequences).
        #[arg(long, value_delimiter = ',')]
        kitti_lengths: Option<Vec<f64>>,
        /// KITTI: a segment starts every N frames.
        #[arg(long, default_value_t = 10)]
        kitti_step: usize,
        /// Write JSON here (`-` for stdout).
        #[arg(long)]
        json: Option<String>,
        /// Write CSV here (`-` for stdout).
        #[arg(long)]
        csv: Option<String>,
    },
    /// Train a model from a recipe (TOML): task, fusion, preset, data, epochs, batch, sequence
    /// length, optimiser, temperature schedule, augmentation, seed. Writes the best weights
    /// (by validation loss) to <out_dir>/<name>.safetensors with the config JSON and a training
    /// log beside them, and a last checkpoint every epoch; Ctrl-C stops after the current step
    /// with that checkpoint saved.
    Train {
        /// The recipe, e.g. assets/recipes/vio-hard.toml.
        #[arg(long)]
        recipe: PathBuf,
        /// Continue from <out_dir>/<name>.last.safetensors and its log.
        #[arg(long)]
        resume: bool,
        /// Override the recipe's epochs.
        #[arg(long)]
        epochs: Option<usize>,
        /// Override the recipe's output folder.
        #[arg(long)]
        out_dir: Option<PathBuf>,
    },
    /// Run trained models over held-out sequences (optionally degraded) and report each
    /// model's KITTI t_rel / r_rel and ATE (relocalization: median position and orientation
    /// errors) and mean selection rates, next to trivial baselines, with the mask analysis.
    Evaluate {
        /// Model weights (config JSON beside each), repeatable.
        #[arg(long = "model", required = true)]
        models: Vec<PathBuf>,
        /// Sequences (paths or synthetic specs), repeatable.
        #[arg(long = "sequence", required = true)]
        sequences: Vec<String>,
        #[command(flatten)]
        degrade: DegradeArgs,
        /// Seed of inference-time Gumbel noise.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Write the metrics as JSON.
        #[arg(long)]
        json: Option<PathBuf>,
        /// Write each model's estimated trajectory and the ground truth as TUM files
        /// (`seq<N>-<model>.tum`, `seq<N>-groundtruth.tum`, N = the sequence's position in
        /// the list, from 0; models of equal names get `-<position>` appended) into this
        /// folder, for evo or plots.
        #[arg(long)]
        trajectories: Option<PathBuf>,
    },
    /// Run models over one (degraded) stream in lock-step and save everything to a Rerun
    /// recording (or stream it to a new or running viewer): trajectories, poses, the camera
    /// frustum with the degraded image, LIDAR points, selection rates, errors, mask heatmaps,
    /// correlation plots, degradation lanes and events, metrics, and the run's properties
    /// (models, hashes, configs, seeds), with a default blueprint.
    Run {
        /// The sequence (path or synthetic spec).
        #[arg(long)]
        sequence: String,
        /// Model weights (config JSON beside each), repeatable.
        #[arg(long = "model", required = true)]
        models: Vec<PathBuf>,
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
        #[arg(long, num_args = 0..=1, default_missing_value = selectfusion::record::RecordSink::DEFAULT_URL)]
        connect: Option<String>,
        /// Metrics JSON to write.
        #[arg(long)]
        metrics: Option<PathBuf>,
    },
    /// The main job on the embedded default: a held-out synthetic drive, the shipped VIO models
    /// (vision-only, direct, soft, hard) under the paper's `all` degradation set; writes
    /// recordings/demo.rrd and recordings/demo.metrics.json and prints the comparison.
    Demo {
        /// Frames of the held-out drive.
        #[arg(long, default_value_t = 800)]
        frames: usize,
    },
    /// The live panel: models side by side on one degraded stream, degradations toggled
    /// live, trajectories, selection rates, errors, correlation and masks plotted. With no
    /// arguments it opens the embedded default (a held-out drive, the shipped VIO models) or
    /// the settings saved at the last launch.
    App {
        /// Sequence (path or synthetic spec) instead of the saved one.
        #[arg(long)]
        sequence: Option<String>,
        /// Models instead of the saved ones, repeatable.
        #[arg(long = "model")]
        models: Vec<PathBuf>,
        /// Settings file (default: $XDG_CONFIG_HOME/selectfusion/panel.json).
        #[arg(long)]
        settings: Option<PathBuf>,
    },
    /// The paper's study: models x held-out sequences x test sets (clean, vision, all, each
    /// type at 30%, each type as one window for the mask response), written as Markdown, CSV
    /// and JSON tables with every seed and model hash.
    Study {
        /// Shipped model set and default held-out sequences: vio (vision, imu, direct, soft,
        /// hard on driving towns 101-102), lvo (vision, lidar, direct, soft, hard), reloc (rgb,
        /// depth, direct, soft, hard on room 1, takes 100-101).
        #[arg(long, value_enum, default_value_t = StudyTask::Vio)]
        task: StudyTask,
        /// Model weights instead of the shipped set, repeatable (all of one task).
        #[arg(long = "model")]
        models: Vec<PathBuf>,
        /// Sequences instead of the defaults, repeatable.
        #[arg(long = "sequence")]
        sequences: Vec<String>,
        /// Frames per default sequence.
        #[arg(long, default_value_t = 800)]
        frames: usize,
        /// Seeds (degradation schedules and hard-mask noise), comma-separated; several give
        /// means and spreads.
        #[arg(long, value_delimiter = ',', default_value = "0")]
        seeds: Vec<u64>,
        /// Test sets instead of the task's full list, comma-separated (`clean`, `vision`,
        /// `all`, a type name, or `<type>@window`).
        #[arg(long, value_delimiter = ',')]
        test_sets: Vec<String>,
        /// KITTI segment lengths in metres (default the devkit's 100..800; shorter ones for
        /// short sequences).
        #[arg(long, value_delimiter = ',')]
        kitti_lengths: Vec<f64>,
        /// Output folder for study.md, study.csv, study.json.
        #[arg(long, default_value = "recordings/study")]
        out_dir: PathBuf,
    },
    /// Apply degradations to a sequence and report, per frame pair, what was applied (JSON
    /// lines), with counts per type; optionally a contact sheet of degraded frames.
    Degrade {
        /// The sequence (as for `info`).
        path: String,
        #[command(flatten)]
        degrade: DegradeArgs,
        /// Per-pair report (JSON lines: pair, frames, applied degradations with parameters).
        #[arg(long, default_value = "recordings/degradations.jsonl")]
        report: PathBuf,
        /// Also write a contact sheet of these (degraded) frames.
        #[arg(long, value_delimiter = ',')]
        preview_frames: Vec<usize>,
        /// Contact sheet path.
        #[arg(long, default_value = "recordings/degraded.png")]
        preview: PathBuf,
        #[command(flatten)]
        topics: TopicArgs,
    },
}

/// A task whose shipped models the study runs.
#[derive(Debug, Clone, Copy, clap::ValueEnum)]
enum StudyTask {
    Vio,
    Lvo,
    Reloc,
}

impl StudyTask {
    fn task(self) -> selectfusion::model::Task {
        use selectfusion::model::Task;
        match self {
            Self::Vio => Task::Vio,
            Self::Lvo => Task::Lvo,
            Self::Reloc => Task::Reloc,
        }
    }
}

/// The shipped models of a task: single-modality baselines, then direct, soft, hard.
fn shipped_models(task: selectfusion::model::Task) -> Vec<PathBuf> {
    use selectfusion::model::Task;
    let kinds: &[&str] = match task {
        Task::Vio => &["vision", "imu", "direct", "soft", "hard"],
        Task::Lvo => &["vision", "lidar", "direct", "soft", "hard"],
        Task::Reloc => &["rgb", "depth", "direct", "soft", "hard"],
    };
    kinds
        .iter()
        .map(|k| PathBuf::from(format!("assets/models/{}-{k}.safetensors", task.name())))
        .collect()
}

/// Held-out test sequences of a task (never used in training or validation).
fn held_out_sequences(task: selectfusion::model::Task, frames: usize) -> Vec<String> {
    use selectfusion::model::Task;
    match task {
        Task::Vio => [101, 102]
            .map(|s| {
                format!("synthetic:driving?seed={s}&frames={frames}&width=192&height=64&lidar=0")
            })
            .to_vec(),
        Task::Lvo => [101, 102]
            .map(|s| format!("synthetic:driving?seed={s}&frames={frames}&width=192&height=64"))
            .to_vec(),
        Task::Reloc => [100, 101]
            .map(|t| format!("synthetic:room?seed=1&take={t}&frames={frames}&width=64&height=64"))
            .to_vec(),
    }
}

fn bar(len: u64, what: &str) -> ProgressBar {
    let pb = ProgressBar::new(len);
    pb.set_style(
        ProgressStyle::with_template(&format!(
            "{what} {{bar:40}} {{pos}}/{{len}} frames, {{per_sec}}, ETA {{eta}}"
        ))
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    pb
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Command::Generate {
            world,
            seed,
            frames,
            width,
            height,
            trajectory,
            take,
            no_lidar,
            out,
            topics,
        } => {
            let mut spec = SyntheticSpec::new(world, seed, frames);
            spec.width = width.unwrap_or(spec.width);
            spec.height = height.unwrap_or(spec.height);
            spec.trajectory = trajectory;
            spec.take = take;
            spec.lidar = spec.lidar && !no_lidar;
            let start = std::time::Instant::now();
            let seq = spec.build().context("building the synthetic world")?;
            if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
                std::fs::create_dir_all(dir)
                    .with_context(|| format!("creating {}", dir.display()))?;
            }
            let pb = bar(
                selectfusion::data::Sequence::frame_count(&seq) as u64,
                "rendering",
            );
            let stats =
                write_sequence_mcap(&seq, &out, &topics.topics(), |n| pb.set_position(n as u64))
                    .with_context(|| format!("writing {}", out.display()))?;
            pb.finish_and_clear();
            println!(
                "wrote {}: {} frames, {} IMU samples, {} poses, {:.1} MB in {:.1} s ({})",
                out.display(),
                stats.frames,
                stats.imu,
                stats.poses,
                stats.bytes as f64 / 1e6,
                start.elapsed().as_secs_f64(),
                spec.to_spec_string()
            );
        }
        Command::Info {
            path,
            kitti_poses,
            json,
            topics,
        } => {
            let opts = OpenOptions {
                topics: topics.topics(),
                kitti_poses,
            };
            let seq = open_sequence(&path, &opts).with_context(|| format!("opening {path}"))?;
            let pb = bar(seq.frame_count() as u64, "reading");
            let summary = SequenceSummary::compute(seq.as_ref(), |n| pb.set_position(n as u64))?;
            pb.finish_and_clear();
            if json {
                println!("{}", serde_json::to_string_pretty(&summary)?);
            } else {
                print_summary(&summary, seq.as_ref());
            }
        }
        Command::Preview {
            path,
            frames,
            out,
            topics,
        } => {
            let opts = OpenOptions {
                topics: topics.topics(),
                kitti_poses: None,
            };
            let seq = open_sequence(&path, &opts).with_context(|| format!("opening {path}"))?;
            let sheet = selectfusion::data::preview::contact_sheet(seq.as_ref(), &frames)?;
            selectfusion::data::preview::save_png(&sheet, &out)?;
            println!(
                "wrote {} ({} x {})",
                out.display(),
                sheet.width,
                sheet.height
            );
        }
        Command::Eval {
            gt,
            est,
            format,
            gt_format,
            est_format,
            gt_times,
            align,
            first_n,
            max_diff,
            rpe_delta,
            rpe_unit,
            kitti_lengths,
            kitti_step,
            json,
            csv,
        } => {
            let reference = read_trajectory(&gt, gt_format.unwrap_or(format), gt_times.as_deref())?;
            let mut estimate = read_trajectory(&est, est_format.unwrap_or(format), None)?;
            if estimate.times_ns.is_none()
                && reference.times_ns.is_some()
                && estimate.len() == reference.len()
            {
                // A KITTI estimate with as many poses as the timed reference shares its stamps.
                estimate.times_ns = reference.times_ns.clone();
            }
            let mut kitti = KittiConfig {
                step: kitti_step,
                ..KittiConfig::default()
            };
            if let Some(l) = kitti_lengths {
                kitti.lengths_m = l;
            }
            let cfg = EvalConfig {
                alignment: align,
                first_n,
                max_diff_ns: (max_diff * 1e9).round() as i64,
                rpe_delta: match rpe_unit {
                    RpeUnit::Frames => RpeDelta::Frames(rpe_delta.max(1.0) as usize),
                    RpeUnit::Metres => RpeDelta::Metres(rpe_delta),
                },
                kitti,
            };
            let report = evaluate(&reference, &estimate, &cfg)?;
            let mut printed = false;
            for (target, text) in [
                (json, serde_json::to_string_pretty(&report)?),
                (csv, report.csv()),
            ] {
                match target.as_deref() {
                    Some("-") => {
                        println!("{text}");
                        printed = true;
                    }
                    Some(path) => selectfusion::data::kitti::write_atomically(
                        std::path::Path::new(path),
                        text.as_bytes(),
                    )?,
                    None => {}
                }
            }
            if !printed {
                print!("{}", report.table());
            }
        }
        Command::Train {
            recipe,
            resume,
            epochs,
            out_dir,
        } => {
            let mut r = selectfusion::train::Recipe::from_file(&recipe)?;
            if let Some(e) = epochs {
                r.epochs = e;
            }
            if let Some(d) = out_dir {
                r.out_dir = d;
            }
            static STOP: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);
            ctrlc::set_handler(|| STOP.store(true, std::sync::atomic::Ordering::SeqCst))
                .context("installing the Ctrl-C handler")?;
            let start = std::time::Instant::now();
            let out = selectfusion::train::train(&r, resume, &STOP)?;
            let best = out
                .log
                .best
                .map(|(e, l)| format!("epoch {} (validation loss {l:.5})", e + 1))
                .unwrap_or_else(|| "none".into());
            println!(
                "{}: best {best}; weights {}; {:.0} s",
                r.name,
                out.weights.display(),
                start.elapsed().as_secs_f64()
            );
        }
        Command::Evaluate {
            models,
            sequences,
            degrade,
            seed,
            json,
            trajectories,
        } => {
            let cfg = degrade.config()?;
            let kitti = KittiConfig::default();
            let mut all = Vec::new();
            if let Some(dir) = &trajectories {
                std::fs::create_dir_all(dir)
                    .with_context(|| format!("creating {}", dir.display()))?;
            }
            for (seq_index, spec) in sequences.iter().enumerate() {
                let seq = open_sequence(spec, &OpenOptions::default())
                    .with_context(|| format!("opening {spec}"))?;
                let mut runners = models
                    .iter()
                    .map(|p| {
                        selectfusion::pipeline::ModelRunner::load(p, seed)
                            .with_context(|| format!("loading {}", p.display()))
                    })
                    .collect::<Result<Vec<_>>>()?;
                let pb = bar(seq.frame_count() as u64, "evaluating");
                let results =
                    selectfusion::pipeline::run(seq.as_ref(), &mut runners, cfg.clone(), |r| {
                        pb.set_position(r.pair.curr.index as u64)
                    })?;
                pb.finish_and_clear();
                if let Some(dir) = &trajectories {
                    write_run_trajectories(dir, seq_index, &results, &runners)?;
                }
                let metrics = selectfusion::analysis::model_metrics(&results, &runners, &kitti);
                let baselines = selectfusion::analysis::baseline_metrics(&results, &kitti);
                println!("{spec}");
                print!(
                    "{}",
                    selectfusion::analysis::metrics_table(&metrics).to_text(2)
                );
                let f = |v: Option<f64>| v.map(|x| format!("{x:.2}")).unwrap_or_else(|| "-".into());
                let reloc = runners
                    .iter()
                    .any(|r| r.config().task == selectfusion::model::Task::Reloc);
                let reloc_baselines = if reloc {
                    selectfusion::analysis::reloc_baselines(&results)
                } else {
                    Vec::new()
                };
                let mut table = selectfusion::analysis::report::Table::new(&[
                    "baseline",
                    "t_rel %",
                    "r_rel deg/100m",
                    "ATE m",
                    "median pos m",
                    "median rot deg",
                ]);
                if reloc {
                    for (name, p, o) in &reloc_baselines {
                        table.push(vec![
                            name.clone(),
                            "-".into(),
                            "-".into(),
                            "-".into(),
                            format!("{p:.2}"),
                            format!("{o:.2}"),
                        ]);
                    }
                } else {
                    for (name, t, r, a) in &baselines {
                        table.push(vec![
                            name.clone(),
                            f(*t),
                            f(*r),
                            format!("{a:.2}"),
                            "-".into(),
                            "-".into(),
                        ]);
                    }
                }
                print!("{}", table.to_text(2));
                let mut masks = Vec::new();
                let mut split = Vec::new();
                for (i, m) in runners.iter().enumerate() {
                    let e = selectfusion::analysis::masks::errors_inside_outside(&results, i);
                    if e.degraded_pairs > 0 {
                        println!(
                            "  {} per-pair error degraded {:.3} m / {:.3} deg ({} pairs) vs clean {:.3} m / {:.3} deg ({} pairs)",
                            m.name,
                            e.degraded_translation_m,
                            e.degraded_rotation_deg,
                            e.degraded_pairs,
                            e.clean_translation_m,
                            e.clean_rotation_deg,
                            e.clean_pairs
                        );
                    }
                    split.push(serde_json::json!({"name": m.name, "errors": e}));
                }
                for (i, m) in runners.iter().enumerate() {
                    let names: Vec<&str> =
                        m.config().modalities().iter().map(|x| x.name()).collect();
                    let Some(corr) =
                        selectfusion::analysis::masks::motion_correlation(&results, i, &names)
                    else {
                        continue;
                    };
                    let by_deg = selectfusion::analysis::masks::rates_by_degradation(&results, i);
                    let sp = |v: &[(Option<f64>, Option<f64>)]| {
                        names
                            .iter()
                            .zip(v)
                            .map(|(n, (_, s))| format!("{n} {}", f(*s)))
                            .collect::<Vec<_>>()
                            .join(", ")
                    };
                    println!(
                        "  {} masks: Spearman with rotation/frame: {}; with translation/frame: {}",
                        m.name,
                        sp(&corr.rotation),
                        sp(&corr.translation)
                    );
                    let deg: Vec<String> = by_deg
                        .iter()
                        .map(|(k, (r, n))| {
                            format!(
                                "{k} [{}] ({n})",
                                r.iter()
                                    .map(|x| format!("{x:.2}"))
                                    .collect::<Vec<_>>()
                                    .join(" ")
                            )
                        })
                        .collect();
                    println!(
                        "  {} rates by degradation ({}): {}",
                        m.name,
                        names.join(" "),
                        deg.join("; ")
                    );
                    masks.push(serde_json::json!({"name": m.name, "motion": corr, "by_degradation": by_deg}));
                }
                all.push(serde_json::json!({"sequence": spec, "models": metrics, "masks": masks, "errors_inside_outside_degradations": split, "baselines": baselines.iter().map(|(n, t, r, a)| serde_json::json!({"name": n, "t_rel_percent": t, "r_rel_deg_per_100m": r, "ate_m": a})).collect::<Vec<_>>(), "reloc_baselines": reloc_baselines.iter().map(|(n, p, o)| serde_json::json!({"name": n, "median_position_m": p, "median_orientation_deg": o})).collect::<Vec<_>>()}));
            }
            if let Some(path) = json {
                let text = serde_json::to_string_pretty(
                    &serde_json::json!({"degradation": cfg, "runs": all}),
                )?;
                selectfusion::data::kitti::write_atomically(&path, text.as_bytes())?;
            }
        }
        Command::Run {
            sequence,
            models,
            degrade,
            seed,
            save,
            spawn,
            connect,
            metrics,
        } => {
            use selectfusion::record::RecordSink;
            let sink = match (save, spawn, connect) {
                (_, true, _) => RecordSink::Spawn,
                (_, _, Some(url)) => RecordSink::Connect(url),
                (Some(path), ..) => RecordSink::File(path),
                (None, ..) => RecordSink::File(PathBuf::from("recordings/run.rrd")),
            };
            run_and_record(
                &sequence,
                &models,
                degrade.config_seeded(seed)?,
                seed,
                &sink,
                metrics.as_deref(),
            )?;
        }
        Command::Demo { frames } => {
            let models: Vec<PathBuf> = ["vio-vision", "vio-direct", "vio-soft", "vio-hard"]
                .iter()
                .map(|m| PathBuf::from(format!("assets/models/{m}.safetensors")))
                .collect();
            let sequence =
                format!("synthetic:driving?seed=101&frames={frames}&width=192&height=64&lidar=0");
            let cfg = DegradeConfig::preset("all", 0)?;
            run_and_record(
                &sequence,
                &models,
                cfg,
                0,
                &selectfusion::record::RecordSink::File(PathBuf::from("recordings/demo.rrd")),
                Some(std::path::Path::new("recordings/demo.metrics.json")),
            )?;
        }
        Command::App {
            sequence,
            models,
            settings,
        } => {
            use selectfusion::app::PanelSettings;
            let path = settings.unwrap_or_else(PanelSettings::default_path);
            let mut s = PanelSettings::load(&path).map_err(anyhow::Error::msg)?;
            if let Some(seq) = sequence {
                s.sequence = seq;
            }
            if !models.is_empty() {
                s.models = models;
            }
            selectfusion::app::run_app(s, Some(path)).map_err(anyhow::Error::msg)?;
        }
        Command::Study {
            task,
            models,
            sequences,
            frames,
            seeds,
            test_sets,
            kitti_lengths,
            out_dir,
        } => {
            use selectfusion::study::{StudyConfig, TestSet, run_study, task_test_sets};
            let task = task.task();
            let models = if models.is_empty() {
                shipped_models(task)
            } else {
                models
            };
            let sequences = if sequences.is_empty() {
                held_out_sequences(task, frames)
            } else {
                sequences
            };
            let test_sets = if test_sets.is_empty() {
                task_test_sets(task)
            } else {
                test_sets
                    .iter()
                    .map(|t| match t.strip_suffix("@window") {
                        Some(kind) => Ok(TestSet::Window(
                            selectfusion::degrade::Degradation::from_name(kind)?,
                        )),
                        None => {
                            DegradeConfig::preset(t, 0)?;
                            Ok(TestSet::Preset(t.clone()))
                        }
                    })
                    .collect::<Result<Vec<_>>>()?
            };
            let cfg = StudyConfig {
                models,
                sequences,
                seeds,
                test_sets,
                kitti_lengths_m: (!kitti_lengths.is_empty()).then_some(kitti_lengths),
            };
            let total = cfg.seeds.len() * cfg.sequences.len() * cfg.test_sets.len();
            let pb = ProgressBar::new(total as u64);
            pb.set_style(
                ProgressStyle::with_template("study {bar:40} {pos}/{len} runs, ETA {eta} {msg}")
                    .unwrap_or_else(|_| ProgressStyle::default_bar()),
            );
            let start = std::time::Instant::now();
            let result = run_study(&cfg, |done, _, label| {
                pb.set_position(done as u64);
                pb.set_message(label.to_string());
            })?;
            pb.finish_and_clear();
            let paths = result.write(&out_dir)?;
            print!("{}", result.markdown());
            println!(
                "\nwrote {} in {:.0} s",
                paths
                    .iter()
                    .map(|p| p.display().to_string())
                    .collect::<Vec<_>>()
                    .join(", "),
                start.elapsed().as_secs_f64()
            );
        }
        Command::Degrade {
            path,
            degrade,
            report,
            preview_frames,
            preview,
            topics,
        } => {
            let cfg = degrade.config()?;
            let opts = OpenOptions {
                topics: topics.topics(),
                kitti_poses: None,
            };
            let seq = open_sequence(&path, &opts).with_context(|| format!("opening {path}"))?;
            run_degrade(seq.as_ref(), cfg, &report, &preview_frames, &preview)?;
        }
    }
    Ok(())
}

fn run_and_record(
    sequence: &str,
    models: &[PathBuf],
    degrade: DegradeConfig,
    seed: u64,
    sink: &selectfusion::record::RecordSink,
    metrics_path: Option<&std::path::Path>,
) -> Result<()> {
    use selectfusion::record::RecordSink;
    let save = match sink {
        RecordSink::File(p) => Some(p.as_path()),
        _ => None,
    };
    let seq = open_sequence(sequence, &OpenOptions::default())
        .with_context(|| format!("opening {sequence}"))?;
    let mut runners = models
        .iter()
        .map(|p| selectfusion::pipeline::ModelRunner::load(p, seed).with_context(|| format!("loading {} (train it with `selectfusion train --recipe assets/recipes/<name>.toml`)", p.display())))
        .collect::<Result<Vec<_>>>()?;
    let pb = bar(seq.frame_count() as u64, "running");
    let start = std::time::Instant::now();
    let results = selectfusion::pipeline::run(seq.as_ref(), &mut runners, degrade.clone(), |r| {
        pb.set_position(r.pair.curr.index as u64 + 1)
    })?;
    pb.finish_and_clear();
    let kitti = KittiConfig::default();
    let metrics = selectfusion::analysis::model_metrics(&results, &runners, &kitti);
    for dir in [
        save.and_then(|p| p.parent()),
        metrics_path.and_then(|p| p.parent()),
    ]
    .into_iter()
    .flatten()
    .filter(|d| !d.as_os_str().is_empty())
    {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let log_start = std::time::Instant::now();
    selectfusion::record::write_run(
        sink,
        &selectfusion::record::RunContext {
            sequence_name: &seq.info().name,
            calibration: &seq.info().calibration,
            degrade: &degrade,
            metrics: &metrics,
            inference_seed: seed,
        },
        &results,
        &runners,
    )?;
    let log_secs = log_start.elapsed().as_secs_f64();
    if let Some(path) = metrics_path {
        let text = serde_json::to_string_pretty(&serde_json::json!({ "models": metrics }))?;
        selectfusion::data::kitti::write_atomically(path, text.as_bytes())?;
    }
    println!(
        "{sequence}: {} frame pairs, degradation {}",
        results.len(),
        degrade
            .specs
            .iter()
            .map(|s| format!("{}={}", s.kind.name(), s.probability))
            .collect::<Vec<_>>()
            .join(",")
    );
    print!(
        "{}",
        selectfusion::analysis::metrics_table(&metrics).to_text(2)
    );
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

fn run_degrade(
    seq: &dyn selectfusion::data::Sequence,
    cfg: DegradeConfig,
    report: &std::path::Path,
    preview_frames: &[usize],
    preview: &std::path::Path,
) -> Result<()> {
    use selectfusion::degrade::DegradedPairs;
    let pb = bar(seq.frame_count() as u64, "degrading");
    let mut lines = String::new();
    let mut counts: std::collections::BTreeMap<&'static str, usize> = Default::default();
    let mut sheet_frames = Vec::new();
    let mut pairs = 0usize;
    for pair in DegradedPairs::new(seq, cfg, Default::default()) {
        let p = pair?;
        pairs += 1;
        for a in &p.applied {
            *counts.entry(a.kind.name()).or_default() += 1;
        }
        lines.push_str(&serde_json::to_string(&serde_json::json!({
            "pair": p.pair.index,
            "prev_frame": p.pair.prev.index,
            "frame": p.pair.curr.index,
            "t_ns": p.pair.curr.t_ns,
            "applied": p.applied,
        }))?);
        lines.push('\n');
        if preview_frames.contains(&p.pair.curr.index) {
            sheet_frames.push((*p.pair.curr).clone());
        }
        pb.set_position(p.pair.curr.index as u64 + 1);
    }
    pb.finish_and_clear();
    if let Some(dir) = report.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    selectfusion::data::kitti::write_atomically(report, lines.as_bytes())?;
    println!("{pairs} frame pairs; report in {}", report.display());
    for (name, n) in &counts {
        println!(
            "  {name:<24} {n:>6} pairs ({:.1}%)",
            100.0 * *n as f64 / pairs.max(1) as f64
        );
    }
    if !sheet_frames.is_empty() {
        let sheet = selectfusion::data::preview::frames_sheet(&sheet_frames);
        selectfusion::data::preview::save_png(&sheet, preview)?;
        println!("degraded frames in {}", preview.display());
    }
    Ok(())
}

fn print_summary(s: &SequenceSummary, seq: &dyn selectfusion::data::Sequence) {
    let info = seq.info();
    let opt = |v: Option<f64>, unit: &str| {
        v.map(|v| format!("{v:.2} {unit}"))
            .unwrap_or_else(|| "-".into())
    };
    println!("sequence        {} ({:?})", s.name, s.format);
    println!("source          {}", info.source.display());
    println!(
        "frames          {} ({} images, {} depth, {} LIDAR)",
        s.frames, s.images, s.depth_images, s.lidar_scans
    );
    if let Some([w, h]) = s.image_size {
        println!("image size      {w} x {h} ({:?})", info.sensors.camera);
    }
    println!("camera rate     {}", opt(s.camera_rate_hz, "Hz"));
    println!("duration        {:.2} s", s.duration_secs);
    println!(
        "IMU             {} samples, {} ({:?})",
        s.imu_samples,
        opt(s.imu_rate_hz, "Hz"),
        s.imu
    );
    if let Some(p) = s.mean_lidar_points {
        println!("LIDAR           {p:.0} points per scan");
    }
    println!(
        "ground truth    {} poses, {} of {} frames covered, path {:.1} m",
        s.ground_truth_poses, s.frames_with_ground_truth, s.frames, s.path_length_m
    );
    let cal = &info.calibration;
    if let Some(c) = &cal.camera {
        println!(
            "intrinsics      fx {:.3} fy {:.3} cx {:.3} cy {:.3} ({}x{})",
            c.fx, c.fy, c.cx, c.cy, c.width, c.height
        );
    }
    let t = cal.body_from_camera.translation.vector;
    println!(
        "body_from_camera t = [{:.4}, {:.4}, {:.4}] m",
        t.x, t.y, t.z
    );
    if let Some(l) = &cal.body_from_lidar {
        let t = l.translation.vector;
        println!(
            "body_from_lidar  t = [{:.4}, {:.4}, {:.4}] m",
            t.x, t.y, t.z
        );
    }
}

/// Writes the trajectories of one evaluated run (ground truth and every model's estimate) as
/// `<dir>/seq<N>-<name>.tum`.
fn write_run_trajectories(
    dir: &Path,
    seq_index: usize,
    results: &[selectfusion::pipeline::FrameResult],
    runners: &[selectfusion::pipeline::ModelRunner],
) -> Result<()> {
    use selectfusion::eval::{TrajectoryFormat, write_trajectory};
    for (name, traj) in selectfusion::analysis::run_trajectories(results, runners) {
        let path = dir.join(format!("seq{seq_index}-{name}.tum"));
        write_trajectory(&path, &traj, TrajectoryFormat::Tum)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}
