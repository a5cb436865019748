//! `selectfusion demo`: the main job on the embedded default.

use super::run::run_and_record;
use anyhow::Result;
use selectfusion::degrade::DegradeConfig;
use selectfusion::record::RecordSink;
use selectfusion::shipped;
use std::path::{Path, PathBuf};

/// The main job on the embedded default: a held-out synthetic drive, the shipped VIO models
/// (vision-only, direct, soft, hard) under the paper's `all` degradation set; writes
/// recordings/demo.rrd and recordings/demo.metrics.json and prints the comparison.
#[derive(clap::Args)]
pub struct DemoArgs {
    /// Frames of the held-out drive.
    #[arg(long, default_value_t = shipped::DEMO_FRAMES)]
    frames: usize,
}

impl DemoArgs {
    /// Runs the main job.
    pub fn run(self) -> Result<()> {
        let Self { frames } = self;
        run_and_record(
            &shipped::demo_sequence(frames),
            &Default::default(),
            &shipped::demo_models(),
            DegradeConfig::from_preset(shipped::DEMO_PRESET, 0),
            0,
            &RecordSink::File(PathBuf::from("recordings/demo.rrd")),
            Some(Path::new("recordings/demo.metrics.json")),
        )
    }
}
