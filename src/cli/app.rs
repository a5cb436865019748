//! `selectfusion app`: the live panel.

use super::args::SequenceArgs;
use anyhow::Result;
use selectfusion::app::{PanelSettings, run_app};
use std::path::PathBuf;

/// The live panel: models side by side on one degraded stream, degradations toggled
/// live, trajectories, selection rates, errors, correlation and masks plotted. With no
/// arguments it opens the embedded default (a held-out drive, the shipped VIO models) or
/// the settings saved at the last launch.
#[derive(clap::Args)]
pub struct AppArgs {
    /// Sequence (path or synthetic spec) instead of the saved one; the sequence options below
    /// go with it (without --sequence the saved sequence keeps its saved options).
    #[arg(long)]
    sequence: Option<String>,
    #[command(flatten)]
    open: SequenceArgs,
    /// Models instead of the saved ones, repeatable.
    #[arg(long = "model")]
    models: Vec<PathBuf>,
    /// Settings file (default: $XDG_CONFIG_HOME/selectfusion/panel.json).
    #[arg(long)]
    settings: Option<PathBuf>,
    /// Where the models run instead of the saved device: cpu, cuda, cuda:N, metal (GPU
    /// backends are cargo features).
    #[arg(long)]
    device: Option<selectfusion::device::DeviceSpec>,
}

impl AppArgs {
    /// Opens the panel.
    pub fn run(self) -> Result<()> {
        let Self {
            sequence,
            open,
            models,
            settings,
            device,
        } = self;
        let path = settings.unwrap_or_else(PanelSettings::default_path);
        let mut s = PanelSettings::load(&path)?;
        if let Some(seq) = sequence {
            s.sequence = seq;
            s.open = open.options();
        }
        if !models.is_empty() {
            s.models = models;
        }
        if let Some(d) = device {
            s.device = d;
        }
        run_app(s, Some(path))?;
        Ok(())
    }
}
