//! The on-disk dataset format that every stage of the pipeline reads and writes.
//!
//! A dataset is a directory:
//! - `manifest.json`: the header ([`Manifest`], pretty JSON), written last by [`DatasetWriter::finish`].
//! - `frames.jsonl`: one JSON object per frame in seq order: the [`FrameRecord`] fields plus
//!   `"depth": "depth/000000.png"` and, when the dataset has labels, `"labels": "labels/000000.png"`.
//! - `depth/NNNNNN.png`: depth, 16-bit grayscale PNG, millimetres, 0 = no return.
//! - `labels/NNNNNN.png`: part labels, 8-bit grayscale PNG (only when `has_labels`):
//!   0 = no return, 1 = background, 2 = static robot body, 3 + k = part `label_names[k]`.
//!
//! File names are the seq zero-padded to 6 digits (more when seq >= 1_000_000). Output is
//! byte-identical for identical input: maps are `BTreeMap`s, PNG settings are fixed, nothing
//! records a wall-clock time.

pub mod error;
pub mod frame;
pub mod manifest;
mod png_io;
pub mod reader;
pub mod writer;

/// The camera a manifest records (defined once, in the robot crate, which the renderer shares).
pub use armpose_robot::Intrinsics;
pub use error::DatasetError;
pub use frame::{
    Frame, FrameRecord, PoseRecord, Truth, depth_rel_path, frame_file_stem, labels_rel_path,
};
pub use manifest::{FORMAT, FORMAT_VERSION, MAX_PARTS, Manifest, RobotRef};
pub use reader::Dataset;
pub use writer::{DatasetWriter, EncodedFrame, encode_frame};

/// File name of the dataset header.
pub const MANIFEST_FILE: &str = "manifest.json";
/// File name of the frame index.
pub const FRAMES_FILE: &str = "frames.jsonl";
/// Directory of the depth images.
pub const DEPTH_DIR: &str = "depth";
/// Directory of the label images.
pub const LABELS_DIR: &str = "labels";
