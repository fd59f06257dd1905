//! Per-frame records: what frames.jsonl holds for each frame, and a decoded frame.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

/// A rigid pose: the child frame expressed in the parent frame (`p_parent = R * p_child + t`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PoseRecord {
    /// Child origin in the parent frame, metres.
    pub translation: [f64; 3],
    /// Child orientation in the parent frame, unit quaternion (x, y, z, w).
    pub rotation_xyzw: [f64; 4],
}

impl PoseRecord {
    /// The identity pose.
    pub const IDENTITY: PoseRecord = PoseRecord {
        translation: [0.0; 3],
        rotation_xyzw: [0.0, 0.0, 0.0, 1.0],
    };

    /// The pose as 7 numbers: translation, then the quaternion x, y, z, w (as a frame's
    /// `camera_pose` carries it on the wire).
    pub fn to_array(&self) -> [f64; 7] {
        let (t, r) = (self.translation, self.rotation_xyzw);
        [t[0], t[1], t[2], r[0], r[1], r[2], r[3]]
    }

    /// The pose of 7 numbers in [`PoseRecord::to_array`]'s order.
    pub fn from_array(a: &[f64; 7]) -> PoseRecord {
        PoseRecord {
            translation: [a[0], a[1], a[2]],
            rotation_xyzw: [a[3], a[4], a[5], a[6]],
        }
    }
}

/// Everything known about one frame besides its images.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FrameRecord {
    /// Sequence number: 0, 1, 2, ... in file order.
    pub seq: u64,
    /// Capture time, seconds from the start of the sequence (no wall clock).
    pub timestamp_s: f64,
    /// Joint encoder readings by joint name (radians / metres).
    pub encoders: BTreeMap<String, f64>,
    /// Camera optical frame in the robot base frame, when known independently of the encoders
    /// (a fixed external camera); `None` when the camera rides on the robot.
    #[serde(default)]
    pub camera_pose: Option<PoseRecord>,
    /// Ground truth, for generated data.
    #[serde(default)]
    pub truth: Option<Truth>,
}

/// Ground truth of a generated frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Truth {
    /// Every moving joint's true value (radians / metres).
    pub joint_angles: BTreeMap<String, f64>,
    /// Estimated joints' axis points in the camera frame, metres.
    pub joint_positions: BTreeMap<String, [f64; 3]>,
    /// Per estimated joint: pixels of its part in the label image.
    pub visible_pixels: BTreeMap<String, u32>,
    /// True camera pose in the robot base frame.
    pub camera_pose: PoseRecord,
}

/// One decoded frame: its record and pixels (row-major, `width * height` each).
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// The frame's record from frames.jsonl.
    pub record: FrameRecord,
    /// Depth in millimetres, 0 = no return.
    pub depth_mm: Vec<u16>,
    /// Part labels, when the dataset has labels.
    pub labels: Option<Vec<u8>>,
}

/// One line of frames.jsonl: the record plus its image paths relative to the dataset directory.
#[derive(Debug, Serialize, Deserialize)]
pub(crate) struct FrameLine {
    pub seq: u64,
    pub timestamp_s: f64,
    pub depth: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub labels: Option<String>,
    pub encoders: BTreeMap<String, f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub camera_pose: Option<PoseRecord>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub truth: Option<Truth>,
}

impl FrameLine {
    /// Splits the line into the record and its (depth, labels) paths.
    pub fn into_parts(self) -> (FrameRecord, String, Option<String>) {
        let FrameLine {
            seq,
            timestamp_s,
            depth,
            labels,
            encoders,
            camera_pose,
            truth,
        } = self;
        (
            FrameRecord {
                seq,
                timestamp_s,
                encoders,
                camera_pose,
                truth,
            },
            depth,
            labels,
        )
    }
}

/// The file stem of frame `seq`: its sequence number zero-padded to 6 digits (more when needed).
pub fn frame_file_stem(seq: u64) -> String {
    format!("{seq:06}")
}

/// The depth image path of frame `seq`, relative to the dataset directory (`depth/000000.png`).
pub fn depth_rel_path(seq: u64) -> String {
    format!("depth/{}.png", frame_file_stem(seq))
}

/// The label image path of frame `seq`, relative to the dataset directory (`labels/000000.png`).
pub fn labels_rel_path(seq: u64) -> String {
    format!("labels/{}.png", frame_file_stem(seq))
}

/// The first non-finite number in a record, as (what, value), e.g. ("encoder 'joint1'", NaN).
pub(crate) fn first_non_finite(r: &FrameRecord) -> Option<(String, f64)> {
    fn pose(what: &str, p: &PoseRecord) -> Option<(String, f64)> {
        let t = p
            .translation
            .iter()
            .enumerate()
            .map(|(i, &v)| (format!("{what} translation[{i}]"), v));
        let q = p
            .rotation_xyzw
            .iter()
            .enumerate()
            .map(|(i, &v)| (format!("{what} rotation_xyzw[{i}]"), v));
        t.chain(q).find(|(_, v)| !v.is_finite())
    }
    if !r.timestamp_s.is_finite() {
        return Some(("timestamp_s".to_string(), r.timestamp_s));
    }
    if let Some((name, &v)) = r.encoders.iter().find(|(_, v)| !v.is_finite()) {
        return Some((format!("encoder of joint '{name}'"), v));
    }
    if let Some(found) = r.camera_pose.as_ref().and_then(|p| pose("camera_pose", p)) {
        return Some(found);
    }
    let t = r.truth.as_ref()?;
    if let Some((name, &v)) = t.joint_angles.iter().find(|(_, v)| !v.is_finite()) {
        return Some((format!("truth angle of joint '{name}'"), v));
    }
    for (name, p) in &t.joint_positions {
        if let Some((i, &v)) = p.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Some((format!("truth position[{i}] of joint '{name}'"), v));
        }
    }
    pose("truth camera_pose", &t.camera_pose)
}
