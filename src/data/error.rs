//! Errors of the data layer. Every variant names the file, line, topic or frame at fault.

use std::path::PathBuf;

/// An error while reading, writing or streaming a sensor sequence.
#[derive(Debug, thiserror::Error)]
pub enum DataError {
    /// A file or folder could not be opened, read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file at fault.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A required file or folder is absent.
    #[error("{path}: missing {what}")]
    Missing {
        /// Where it was expected.
        path: PathBuf,
        /// What was expected there.
        what: String,
    },
    /// A text file has a malformed row or value.
    #[error("{path}:{line}: {message}")]
    Parse {
        /// The file at fault.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong with the row.
        message: String,
    },
    /// Timestamps that go backwards or repeat.
    #[error("{source_name}: {message}")]
    Timestamps {
        /// The file (with line) or topic at fault.
        source_name: String,
        /// Which timestamps are wrong.
        message: String,
    },
    /// An image could not be decoded or has an unsupported layout.
    #[error("{path}: {message}")]
    Image {
        /// The image file (or `file@topic#index` for messages).
        path: String,
        /// What is wrong.
        message: String,
    },
    /// An MCAP container problem (truncated, corrupt, missing summary...).
    #[error("{path}: MCAP: {message}")]
    Mcap {
        /// The MCAP file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// A message on a topic could not be decoded or has unsupported content.
    #[error("{path}: topic {topic}, message {index}: {message}")]
    Message {
        /// The MCAP file.
        path: PathBuf,
        /// The topic at fault.
        topic: String,
        /// 0-based index of the message on its topic.
        index: usize,
        /// What is wrong.
        message: String,
    },
    /// A frame pair cannot be formed (e.g. the IMU does not cover it).
    #[error("{sequence}: frame {frame}: {message}")]
    Frame {
        /// The sequence name.
        sequence: String,
        /// The frame index at fault.
        frame: usize,
        /// What is wrong.
        message: String,
    },
    /// The path is not a sequence in any supported format, or a spec is malformed.
    #[error("{input}: {message}")]
    Format {
        /// The path or spec given.
        input: String,
        /// Why it is not understood.
        message: String,
    },
}

impl DataError {
    /// Wraps an I/O error with the path it happened on.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Self::Io {
            path: path.into(),
            source,
        }
    }

    /// A parse error at `path:line`.
    pub fn parse(path: impl Into<PathBuf>, line: usize, message: impl Into<String>) -> Self {
        Self::Parse {
            path: path.into(),
            line,
            message: message.into(),
        }
    }
}

/// Result alias of the data layer.
pub type Result<T, E = DataError> = std::result::Result<T, E>;
