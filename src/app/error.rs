//! Errors of the live panel: settings files, the worker's sequence and models, the window.

use std::path::PathBuf;

/// A panel error; each names the file, sequence or model at fault.
#[derive(Debug, thiserror::Error)]
pub enum AppError {
    /// The settings file exists but cannot be read.
    #[error("{path}: {source}", path = path.display())]
    ReadSettings {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// The settings file is not valid settings JSON.
    #[error("{path}: line {line}: {source}", path = path.display(), line = source.line())]
    ParseSettings {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: serde_json::Error,
    },
    /// Settings could not be written.
    #[error("saving the settings: {0}")]
    SaveSettings(#[source] crate::data::DataError),
    /// A folder could not be created.
    #[error("{path}: {source}", path = path.display())]
    CreateDir {
        /// The folder.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// The sequence could not be opened.
    #[error("{sequence}: {source}")]
    OpenSequence {
        /// Path or spec.
        sequence: String,
        /// Why.
        #[source]
        source: crate::data::DataError,
    },
    /// A model could not be loaded.
    #[error("{path}: {source}", path = path.display())]
    LoadModel {
        /// The weights file.
        path: PathBuf,
        /// Why.
        #[source]
        source: crate::pipeline::PipelineError,
    },
    /// A frame's camera image could not be encoded for a later recording.
    #[error("encoding the camera image of frame {frame}: {source}")]
    EncodeImage {
        /// Index of the frame.
        frame: usize,
        /// Why.
        #[source]
        source: image::ImageError,
    },
    /// The temporary file the panel keeps its camera images in failed.
    #[error("the panel's image spool (a temporary file): {0}")]
    Spool(#[source] std::io::Error),
    /// The run loop failed.
    #[error(transparent)]
    Run(#[from] crate::pipeline::PipelineError),
    /// The window could not be opened.
    #[error("opening the panel window: {0}")]
    Window(String),
}
