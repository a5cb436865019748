//! Training: recipes, datasets of frame-pair windows, the optimiser loop with checkpoints,
//! resume, best-by-validation and a JSON log, optical-flow pre-training of the visual encoder
//! ([`flow`]), scene-coordinate pre-training of the relocalization encoders ([`scene_coords`]),
//! and frozen cached encoders (the authors' frozen visual encoder: pre-train it in
//! the vision-only model, then cache its features).

mod adam;
pub mod check;
mod dataset;
pub mod flow;
mod pretext;
mod progress;
mod recipe;
pub mod scene_coords;
mod trainer;

pub use adam::Adam;
pub use dataset::{CacheStage, Dataset, build_dataset, reversed_input};
pub use progress::{Reporter, TrainEvent};
pub use recipe::{Augment, Checkpoint, ConvInit, DataSpec, Recipe, TemperatureSchedule};
pub use trainer::{DataCache, TrainOutcome, train, train_reporting, train_sharing_data};

use std::path::PathBuf;

/// A training error.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// Data could not be read or paired.
    #[error(transparent)]
    Data(#[from] crate::data::DataError),
    /// A model problem.
    #[error(transparent)]
    Model(#[from] crate::model::ModelError),
    /// A tensor operation failed.
    #[error(transparent)]
    Candle(#[from] candle_core::Error),
    /// A degradation config problem.
    #[error(transparent)]
    Degrade(#[from] crate::degrade::DegradeError),
    /// A recipe, checkpoint or log file problem.
    #[error("{path}: {message}")]
    File {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// The recipe's options do not fit the model or the data.
    #[error("recipe {name}: {message}")]
    Recipe {
        /// The recipe's name.
        name: String,
        /// What is wrong.
        message: String,
    },
    /// A recipe option has a value the model or the code does not have.
    #[error("recipe option {option}: {message}")]
    RecipeOption {
        /// The option (`flow_pretrain.layers`, `reverse_sequences`).
        option: String,
        /// What is wrong.
        message: String,
    },
    /// The data yields nothing to train on.
    #[error("{sequences}: {message}")]
    NoData {
        /// The sequences, comma-separated.
        sequences: String,
        /// What was needed.
        message: String,
    },
    /// A training or validation sequence's LIDAR layout differs from the model's (one model
    /// learns one layout: the first training sequence's).
    #[error(
        "{sequence}: LIDAR layout {layout}; the model's (from the first training sequence) is \
         {expected}"
    )]
    LidarLayout {
        /// The sequence.
        sequence: String,
        /// Its layout.
        layout: crate::sensors::RangeProjection,
        /// The model's.
        expected: crate::sensors::RangeProjection,
    },
    /// A validation sequence could not be run through the pipeline (checkpoint choice by
    /// validation drift).
    #[error("validation sequence {sequence}: {source}")]
    Validation {
        /// The sequence.
        sequence: String,
        /// What failed.
        source: Box<crate::pipeline::PipelineError>,
    },
    /// The training device cannot be used.
    #[error(transparent)]
    Device(Box<crate::device::DeviceError>),
    /// The model's variables are unusable: a thread panicked while holding their lock.
    #[error("the model's variables lock is poisoned (a thread panicked while training)")]
    VariablesLocked,
}

/// Result alias of the training layer.
pub type Result<T, E = TrainError> = std::result::Result<T, E>;

impl From<crate::device::DeviceError> for TrainError {
    fn from(e: crate::device::DeviceError) -> Self {
        Self::Device(Box::new(e))
    }
}
