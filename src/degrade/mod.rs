//! The degradation engine: the paper's seven sensor degradations and a graded superset, one
//! config used by the headless run, the study and the panel. Schedules are drawn from
//! `(seed, type, frame)`, so the same config degrades the same frames everywhere and toggling
//! one type never shifts another's draws.

mod config;
mod image;
mod kind;
mod sensors_extra;
mod stream;

pub use config::{
    BlurModel, DegradationSpec, DegradeConfig, PRESET_NAMES, Preset, SeverityMode, TemporalModel,
};
pub use kind::{Degradation, PAPER_SEVERITY, SEVERITY_LEVELS, Target, valid_names};
pub use stream::{Applied, DegradedPair, DegradedPairs, Degrader, Detail};

use std::path::PathBuf;

/// A configuration error.
#[derive(Debug, thiserror::Error)]
pub enum DegradeError {
    /// A degradation name that does not exist.
    #[error("unknown degradation '{name}'; valid names: {valid}")]
    UnknownName {
        /// The name given.
        name: String,
        /// The valid names.
        valid: String,
    },
    /// A preset name that does not exist.
    #[error("unknown degradation preset '{name}'; valid: {valid}")]
    UnknownPreset {
        /// The name given.
        name: String,
        /// The valid presets.
        valid: String,
    },
    /// A malformed item of the CLI syntax.
    #[error("'{item}': {message}")]
    Syntax {
        /// The item.
        item: String,
        /// What is wrong.
        message: String,
    },
    /// A value out of range.
    #[error("{kind}: {message}")]
    OutOfRange {
        /// The degradation.
        kind: &'static str,
        /// What is wrong.
        message: String,
    },
    /// A config file that cannot be read or parsed.
    #[error("{path}: {message}")]
    File {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
}
