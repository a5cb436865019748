//! Trajectory evaluation users can trust: formats, association, alignment, ATE/RPE, the KITTI
//! devkit's t_rel/r_rel and relocalization errors, reproducing evo and the devkit.

mod align;
mod associate;
mod kitti_devkit;
mod metrics;
mod report;
mod trajectory;

pub use align::{Alignment, AlignmentResult, align};
pub use associate::{Association, associate};
pub use kitti_devkit::{KittiConfig, KittiErrors, SegmentError, kitti_errors};
pub use metrics::{
    RelocErrors, RpeDelta, Stats, TrajectoryErrors, ate, relocalization_errors, rpe,
};
pub use report::{EvalConfig, EvalReport, evaluate};
pub use trajectory::{
    Trajectory, TrajectoryFile, TrajectoryFormat, read_trajectory, read_trajectory_file,
    write_trajectory,
};

use std::path::PathBuf;

/// An evaluation error.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// Reading or parsing a trajectory file failed.
    #[error(transparent)]
    Data(#[from] crate::data::DataError),
    /// Nothing could be compared.
    #[error("{message}")]
    Empty {
        /// Why.
        message: String,
    },
    /// Writing an output failed.
    #[error("{path}: {message}")]
    Write {
        /// The file.
        path: PathBuf,
        /// Why.
        message: String,
    },
}

/// Result alias of the evaluation layer.
pub type Result<T, E = EvalError> = std::result::Result<T, E>;
