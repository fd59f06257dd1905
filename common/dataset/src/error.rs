//! Errors of dataset writing and reading. Every variant names the file at fault.

use std::path::PathBuf;

/// Why a dataset could not be written or read; the message always names the file (and line, frame or joint).
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    /// An operating-system read or write failed.
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },

    /// `DatasetWriter::create` found an existing dataset in the target directory.
    #[error(
        "{path}: already holds a dataset ({found} exists); remove it or allow overwriting (armpose synth --overwrite)"
    )]
    AlreadyExists { path: PathBuf, found: &'static str },

    /// The directory has no manifest.json: not a dataset, or its writing never finished.
    #[error(
        "{path}: not found: not a dataset directory, or its writing never finished (manifest.json is written last)"
    )]
    MissingManifest { path: PathBuf },

    /// manifest.json is not valid JSON or lacks a field.
    #[error("{path}: not a valid dataset manifest: {source}")]
    ManifestParse {
        path: PathBuf,
        source: serde_json::Error,
    },

    /// manifest.json's `format` is not "armpose-dataset".
    #[error("{path}: format is {found:?}, expected \"{expected}\"", expected = crate::FORMAT)]
    WrongFormat { path: PathBuf, found: String },

    /// manifest.json was written by a newer armpose than this one.
    #[error(
        "{path}: dataset format version {found} is newer than this build supports (version {supported}); use a newer armpose"
    )]
    NewerVersion {
        path: PathBuf,
        found: u64,
        supported: u32,
    },

    /// manifest.json has a format version this build cannot read (older or missing).
    #[error(
        "{path}: dataset format version {found} is not supported (this build reads version {supported})"
    )]
    UnsupportedVersion {
        path: PathBuf,
        found: u64,
        supported: u32,
    },

    /// The manifest parses but its values are unusable (zero image size, duplicate names, ...).
    #[error("{path}: invalid manifest: {message}")]
    InvalidManifest { path: PathBuf, message: String },

    /// A frames.jsonl line is not valid JSON for a frame record.
    #[error("{path}:{line}:{column}: {message}")]
    BadLine {
        path: PathBuf,
        line: u64,
        column: u64,
        message: String,
    },

    /// A frames.jsonl line parses but contradicts the manifest or names an unsafe file path.
    #[error("{path}:{line}: {message}")]
    InvalidLine {
        path: PathBuf,
        line: u64,
        message: String,
    },

    /// A frames.jsonl line repeats a seq or goes backwards.
    #[error(
        "{path}:{line}: seq {found} is out of order, expected {expected} (a repeated or backwards frame)"
    )]
    SeqOutOfOrder {
        path: PathBuf,
        line: u64,
        expected: u64,
        found: u64,
    },

    /// frames.jsonl lacks a frame that the manifest declares (a gap in seq, or too few lines).
    #[error("{path}: frame {seq} is missing (manifest.json declares {frame_count} frames)")]
    MissingFrame {
        path: PathBuf,
        seq: u64,
        frame_count: u64,
    },

    /// frames.jsonl holds more frames than the manifest declares.
    #[error(
        "{path}: holds {lines} frames but manifest.json declares {frame_count}; frames from seq {frame_count} on are extra"
    )]
    ExtraFrames {
        path: PathBuf,
        lines: u64,
        frame_count: u64,
    },

    /// An image file named by frames.jsonl does not exist.
    #[error("{path}: file missing (listed in {listed_in} line {line})")]
    MissingFile {
        path: PathBuf,
        listed_in: PathBuf,
        line: u64,
    },

    /// An image file is truncated or not a PNG.
    #[error("{path}: truncated or corrupt PNG: {message}")]
    CorruptPng { path: PathBuf, message: String },

    /// A PNG has the wrong bit depth or colour type.
    #[error("{path}: PNG is {found}, expected {expected}")]
    PngFormat {
        path: PathBuf,
        expected: &'static str,
        found: String,
    },

    /// An image's size differs from the manifest camera.
    #[error(
        "{path}: image is {found_width}x{found_height}, the manifest camera is {width}x{height}"
    )]
    ImageSize {
        path: PathBuf,
        width: u32,
        height: u32,
        found_width: u32,
        found_height: u32,
    },

    /// A label image holds a value that is no label (values are 0, 1, 2 and 3 + part index).
    #[error(
        "{path}: label value {value} at pixel ({x}, {y}) is not a label (the manifest has {parts} part names, so values go up to {max})"
    )]
    LabelValue {
        path: PathBuf,
        value: u8,
        x: u32,
        y: u32,
        parts: usize,
        max: usize,
    },

    /// `Dataset::frame` was asked for a frame past the end.
    #[error("{dir}: frame index {index} out of range (the dataset has {len} frames)")]
    FrameIndex {
        dir: PathBuf,
        index: usize,
        len: usize,
    },

    /// `DatasetWriter::write_frame` got a frame whose seq is not the next one.
    #[error("{path}: frame with seq {found} written out of order, expected seq {expected}")]
    WriteSeq {
        path: PathBuf,
        expected: u64,
        found: u64,
    },

    /// `DatasetWriter::write_frame` got a frame that contradicts the manifest (labels or truth presence).
    #[error("{path}: frame {seq}: {message}")]
    InvalidFrame {
        path: PathBuf,
        seq: u64,
        message: String,
    },

    /// A frame record holds NaN or infinity, which JSON cannot store.
    #[error("{path}: frame {seq}: {what} is {value}, not a finite number")]
    NonFinite {
        path: PathBuf,
        seq: u64,
        what: String,
        value: f64,
    },

    /// `encode_frame` got a pixel slice whose length is not width * height.
    #[error("{what} image: expected {expected} pixels ({width}x{height}), got {got}")]
    PixelCount {
        what: &'static str,
        width: u32,
        height: u32,
        expected: u64,
        got: usize,
    },

    /// PNG encoding failed (e.g. a zero-sized image).
    #[error("cannot PNG-encode the {what} image: {message}")]
    Encode { what: &'static str, message: String },

    /// The dataset was made for a different robot (or a different joint/part table).
    #[error(
        "{path}: dataset was made for robot '{found_name}' (table hash {}…), not '{expected_name}' ({}…){}",
        short_hash(found_hash),
        short_hash(expected_hash),
        if found_name == expected_name { ": same name, different joint/part table" } else { "" }
    )]
    WrongRobot {
        path: PathBuf,
        found_name: String,
        found_hash: String,
        expected_name: String,
        expected_hash: String,
    },
}

/// The first 8 characters of a hash, for messages.
fn short_hash(hash: &str) -> String {
    hash.chars().take(8).collect()
}

impl DatasetError {
    /// Wraps an I/O error with the path it concerns.
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        DatasetError::Io {
            path: path.into(),
            source,
        }
    }
}
