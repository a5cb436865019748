//! `selectfusion preview`: a contact sheet of some frames of a sequence.

use super::args::{SequenceArgs, open};
use anyhow::Result;
use selectfusion::data::preview::{contact_sheet, save_png};
use std::path::PathBuf;

/// Write a contact sheet PNG of some frames of a sequence: camera image, depth (when
/// present) and the LIDAR range image (when present), one row per frame.
#[derive(clap::Args)]
pub struct PreviewArgs {
    /// The sequence (as for `info`).
    path: String,
    /// Frame indices to show.
    #[arg(long, value_delimiter = ',', default_value = "0")]
    frames: Vec<usize>,
    /// Output PNG.
    #[arg(long, default_value = "recordings/preview.png")]
    out: PathBuf,
    #[command(flatten)]
    open: SequenceArgs,
}

impl PreviewArgs {
    /// Renders the sheet and writes it.
    pub fn run(self) -> Result<()> {
        let Self {
            path,
            frames,
            out,
            open: open_args,
        } = self;
        let seq = open(&path, &open_args.options())?;
        let sheet = contact_sheet(seq.as_ref(), &frames)?;
        save_png(&sheet, &out)?;
        println!(
            "wrote {} ({} x {})",
            out.display(),
            sheet.width,
            sheet.height
        );
        Ok(())
    }
}
