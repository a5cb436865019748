//! `selectfusion eval`: compare an estimated trajectory file with the reference, as evo and
//! the KITTI devkit do.

use anyhow::Result;
use selectfusion::data::kitti::write_atomically;
use selectfusion::eval::{
    Alignment, EvalConfig, KittiConfig, RpeDelta, Trajectory, TrajectoryFormat, evaluate,
    read_trajectory_file,
};
use std::path::{Path, PathBuf};

/// The unit of the RPE pair spacing.
#[derive(Clone, Copy, clap::ValueEnum)]
enum RpeUnit {
    Frames,
    Metres,
}

/// Compare an estimated trajectory with the reference: ATE, RPE, the KITTI devkit's
/// t_rel / r_rel (segments 100..800 m) and relocalization errors, as evo and the devkit
/// compute them.
#[derive(clap::Args)]
pub struct EvalArgs {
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
}

impl EvalArgs {
    /// Reads both files, evaluates, and prints or writes the report.
    pub fn run(self) -> Result<()> {
        let Self {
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
        } = self;
        let reference = read_noting_repeats(&gt, gt_format.unwrap_or(format), gt_times.as_deref())?;
        let mut estimate = read_noting_repeats(&est, est_format.unwrap_or(format), None)?;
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
                Some(path) => write_atomically(Path::new(path), text.as_bytes())?,
                None => {}
            }
        }
        if !printed {
            print!("{}", report.table());
        }
        Ok(())
    }
}

/// Reads a trajectory file and warns (on stderr) where rows repeat a timestamp: they are kept
/// and associated as evo does.
fn read_noting_repeats(
    path: &Path,
    format: TrajectoryFormat,
    times: Option<&Path>,
) -> Result<Trajectory> {
    let file = read_trajectory_file(path, format, times)?;
    if let Some(r) = file.repeated_stamps {
        let rows = if r.count == 1 {
            "row repeats"
        } else {
            "rows repeat"
        };
        eprintln!(
            "warning: {}: {} {rows} the timestamp of the row before (first at line {}); kept and \
             associated as evo does",
            path.display(),
            r.count,
            r.first_line
        );
    }
    Ok(file.trajectory)
}
