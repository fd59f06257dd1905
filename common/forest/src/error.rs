//! Errors of the forest: model files, training data, parameters.

use std::path::PathBuf;

/// Why a forest could not be trained, read or used.
#[derive(Debug, thiserror::Error)]
pub enum ForestError {
    #[error("cannot read {path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: not an armpose forest (bad magic bytes)")]
    NotAForest { path: PathBuf },
    #[error("{path}: forest format version {found}, this build reads version {expected}")]
    Version {
        path: PathBuf,
        found: u32,
        expected: u32,
    },
    #[error("{path}: truncated: {what}")]
    Truncated { path: PathBuf, what: String },
    #[error("{path}: corrupt: {what}")]
    Corrupt { path: PathBuf, what: String },
    #[error("{path}: forest of robot {found}, expected {expected}")]
    WrongRobot {
        path: PathBuf,
        /// The forest's robot: its name and the start of its table hash.
        found: String,
        /// The robot asked for, alike.
        expected: String,
    },
    #[error("cannot write {path}: {message}")]
    Write { path: PathBuf, message: String },
    #[error("invalid training parameters: {0}")]
    Params(String),
    #[error("training data: {0}")]
    Data(String),
    #[error(transparent)]
    Dataset(#[from] armpose_dataset::DatasetError),
    #[error("frame of {got} pixels, the forest's classifier is set up for {width} x {height}")]
    FrameSize { width: u32, height: u32, got: usize },
}

/// A robot as a wrong-robot error names it: `'name' (table hash 0123456789ab…)`.
pub fn robot_label(name: &str, hash: &str) -> String {
    format!("'{name}' (table hash {:.12}…)", hash)
}
