//! Errors of the metrics crate. Every variant that concerns a file names it.

use std::path::PathBuf;

/// Why a metric could not be combined or a figure could not be written.
#[derive(Debug, thiserror::Error)]
pub enum MetricsError {
    /// Writing the output file failed.
    #[error("{path}: {source}")]
    Io {
        /// The file being written.
        path: PathBuf,
        /// The operating-system error.
        source: std::io::Error,
    },

    /// The PNG encoder rejected the image.
    #[error("{path}: PNG encoding failed: {message}")]
    Encode {
        /// The file being written.
        path: PathBuf,
        /// The encoder's message.
        message: String,
    },

    /// Plotting failed (font, layout or backend error).
    #[error("{path}: drawing the chart failed: {message}")]
    Draw {
        /// The chart file being written.
        path: PathBuf,
        /// The plotting library's message.
        message: String,
    },

    /// The inputs of a figure do not fit together (sizes, lengths).
    #[error("{path}: {message}")]
    BadInput {
        /// The figure file that was to be written.
        path: PathBuf,
        /// What does not fit.
        message: String,
    },

    /// Two label images (or label slices) to compare have different lengths.
    #[error("label images differ in size: truth has {truth} pixels, prediction has {pred}")]
    LengthMismatch {
        /// Pixels of the true label image.
        truth: usize,
        /// Pixels of the predicted label image.
        pred: usize,
    },

    /// Two confusion matrices over different class counts cannot be merged.
    #[error("cannot merge confusion matrices over {ours} and {theirs} classes")]
    ClassCountMismatch {
        /// Classes of the matrix merged into.
        ours: usize,
        /// Classes of the matrix merged from.
        theirs: usize,
    },
}
