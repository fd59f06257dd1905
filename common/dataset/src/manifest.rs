//! The dataset header, `manifest.json`.

use std::collections::BTreeSet;

use serde::{Deserialize, Serialize};

use armpose_robot::Intrinsics;

/// The `format` string every manifest carries.
pub const FORMAT: &str = "armpose-dataset";
/// The format version this build writes and the newest it reads.
pub const FORMAT_VERSION: u32 = 1;
use armpose_robot::label::FIRST_PART;
pub use armpose_robot::label::MAX_PARTS;

/// The dataset's header: what it shows, how it was made, how many frames it holds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    /// Always [`FORMAT`].
    pub format: String,
    /// The format version the dataset was written with ([`FORMAT_VERSION`]).
    pub format_version: u32,
    /// Which robot the data shows.
    pub robot: RobotRef,
    /// The depth camera's intrinsics and image size.
    pub camera: Intrinsics,
    /// Nominal frame rate of the sequence.
    pub frame_rate_hz: f64,
    /// Number of frames in frames.jsonl (set by `DatasetWriter::finish`).
    pub frame_count: u64,
    /// Whether every frame has a part-label image.
    pub has_labels: bool,
    /// Whether every frame has ground truth.
    pub has_truth: bool,
    /// The random seed the data was generated with, if any.
    pub seed: Option<u64>,
    /// Part names; part k has label value 3 + k (0 = no return, 1 = background, 2 = static robot body).
    pub label_names: Vec<String>,
    /// The estimated joints, in order.
    pub joint_names: Vec<String>,
    /// The robot's actuated joints in URDF order: the order of a pose's angles on the pipeline's
    /// topics (empty in datasets written before it was recorded).
    #[serde(default)]
    pub actuated_joints: Vec<String>,
    /// Every generation parameter (free-form; `Null` for recordings).
    #[serde(default)]
    pub generator: serde_json::Value,
}

/// Which robot a dataset shows.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct RobotRef {
    /// The robot's name (e.g. "panda").
    pub name: String,
    /// Hex SHA-256 of the robot's joint/part table.
    pub hash: String,
    /// Where the robot description came from (e.g. a URDF path), if known.
    pub source: Option<String>,
}

impl Manifest {
    /// A manifest of the current format with no frames, no labels, no truth, no names and a `Null` generator.
    pub fn new(robot: RobotRef, camera: Intrinsics, frame_rate_hz: f64) -> Manifest {
        Manifest {
            format: FORMAT.to_string(),
            format_version: FORMAT_VERSION,
            robot,
            camera,
            frame_rate_hz,
            frame_count: 0,
            has_labels: false,
            has_truth: false,
            seed: None,
            label_names: Vec::new(),
            joint_names: Vec::new(),
            actuated_joints: Vec::new(),
            generator: serde_json::Value::Null,
        }
    }

    /// The label value of part `k` (3 + k), if it fits in 8 bits.
    pub fn part_label(k: usize) -> Option<u8> {
        u8::try_from(k).ok().and_then(|k| k.checked_add(FIRST_PART))
    }

    /// Checks the values a reader relies on; the message says what is wrong.
    pub(crate) fn validate(&self) -> Result<(), String> {
        let c = &self.camera;
        if c.width == 0 || c.height == 0 {
            return Err(format!(
                "camera image size {}x{} is empty",
                c.width, c.height
            ));
        }
        if usize::try_from(c.pixel_count()).is_err() {
            return Err(format!(
                "camera image size {}x{} is too large",
                c.width, c.height
            ));
        }
        for (name, v) in [("fx", c.fx), ("fy", c.fy), ("cx", c.cx), ("cy", c.cy)] {
            if !v.is_finite() {
                return Err(format!("camera {name} is {v}, not a finite number"));
            }
        }
        if c.fx <= 0.0 || c.fy <= 0.0 {
            return Err(format!(
                "camera focal lengths fx {} fy {} must be positive",
                c.fx, c.fy
            ));
        }
        if !(self.frame_rate_hz.is_finite() && self.frame_rate_hz > 0.0) {
            return Err(format!(
                "frame_rate_hz is {}, expected a positive number",
                self.frame_rate_hz
            ));
        }
        if self.label_names.len() > MAX_PARTS {
            return Err(format!(
                "{} label names, at most {MAX_PARTS} fit in 8-bit labels",
                self.label_names.len()
            ));
        }
        check_unique("label_names", &self.label_names)?;
        check_unique("joint_names", &self.joint_names)?;
        check_unique("actuated_joints", &self.actuated_joints)?;
        Ok(())
    }

    /// The largest valid label value under this manifest.
    pub(crate) fn max_label(&self) -> usize {
        usize::from(FIRST_PART) + self.label_names.len() - 1
    }
}

/// Fails when `names` holds a name twice.
fn check_unique(what: &str, names: &[String]) -> Result<(), String> {
    let mut seen = BTreeSet::new();
    for name in names {
        if !seen.insert(name.as_str()) {
            return Err(format!("{what} lists '{name}' twice"));
        }
    }
    Ok(())
}
