//! `selectfusion demo`: the main job on the embedded default.

use super::run::{RunJob, run_and_record};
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
    /// Where the models run: cpu, cuda, cuda:N, metal (GPU backends are cargo features).
    #[arg(long, default_value = "cpu")]
    device: selectfusion::device::DeviceSpec,
}

impl DemoArgs {
    /// Runs the main job.
    pub fn run(self) -> Result<()> {
        let Self { frames, device } = self;
        run_and_record(RunJob {
            sequence: &shipped::demo_sequence(frames),
            open_options: &Default::default(),
            models: &shipped::demo_models(),
            degrade: DegradeConfig::from_preset(shipped::DEMO_PRESET, 0),
            seed: 0,
            sink: &RecordSink::File(PathBuf::from("recordings/demo.rrd")),
            images: Default::default(),
            metrics_path: Some(Path::new("recordings/demo.metrics.json")),
            device,
        })
    }
}
