//! `selectfusion degrade`: apply degradations to a sequence and report what was applied.

use super::args::{DegradeArgs, SequenceArgs, create_parent_dir, open};
use super::progress::frames_bar;
use anyhow::Result;
use selectfusion::data::Sequence;
use selectfusion::data::kitti::write_atomically;
use selectfusion::data::preview::{frames_sheet, save_png};
use selectfusion::degrade::{Applied, DegradeConfig, DegradedPairs};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Apply degradations to a sequence and report, per frame pair, what was applied (JSON
/// lines), with counts per type; optionally a contact sheet of degraded frames.
#[derive(clap::Args)]
pub struct DegradeCommandArgs {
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
    open: SequenceArgs,
}

impl DegradeCommandArgs {
    /// Degrades the sequence, writes the report (and sheet) and prints the counts.
    pub fn run(self) -> Result<()> {
        let Self {
            path,
            degrade,
            report,
            preview_frames,
            preview,
            open: open_args,
        } = self;
        let cfg = degrade.config_seeded(0)?;
        let seq = open(&path, &open_args.options())?;
        run_degrade(seq.as_ref(), cfg, &report, &preview_frames, &preview)
    }
}

/// One line of the per-pair report.
#[derive(serde::Serialize)]
struct ReportLine<'a> {
    pair: usize,
    prev_frame: usize,
    frame: usize,
    t_ns: i64,
    applied: &'a [Applied],
}

fn run_degrade(
    seq: &dyn Sequence,
    cfg: DegradeConfig,
    report: &Path,
    preview_frames: &[usize],
    preview: &Path,
) -> Result<()> {
    let pb = frames_bar(seq.frame_count() as u64, "degrading");
    let mut lines = String::new();
    let mut counts: BTreeMap<&'static str, usize> = BTreeMap::new();
    let mut sheet_frames = Vec::new();
    let mut pairs = 0usize;
    for pair in DegradedPairs::new(seq, cfg, Default::default()) {
        let p = pair?;
        pairs += 1;
        for a in &p.applied {
            *counts.entry(a.kind.name()).or_default() += 1;
        }
        lines.push_str(&serde_json::to_string(&ReportLine {
            pair: p.pair.index,
            prev_frame: p.pair.prev.index,
            frame: p.pair.curr.index,
            t_ns: p.pair.curr.t_ns,
            applied: &p.applied,
        })?);
        lines.push('\n');
        if preview_frames.contains(&p.pair.curr.index) {
            sheet_frames.push((*p.pair.curr).clone());
        }
        pb.set_position(p.pair.curr.index as u64 + 1);
    }
    pb.finish_and_clear();
    create_parent_dir(report)?;
    write_atomically(report, lines.as_bytes())?;
    println!("{pairs} frame pairs; report in {}", report.display());
    for (name, n) in &counts {
        println!(
            "  {name:<24} {n:>6} pairs ({:.1}%)",
            100.0 * *n as f64 / pairs.max(1) as f64
        );
    }
    if !sheet_frames.is_empty() {
        let layout = seq.info().calibration.lidar_layout_or_default();
        let sheet = frames_sheet(&sheet_frames, &layout);
        save_png(&sheet, preview)?;
        println!("degraded frames in {}", preview.display());
    }
    Ok(())
}
