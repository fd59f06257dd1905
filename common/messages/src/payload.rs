//! The payloads: depth frames, encoder readings, labels, votes, joint estimates, pose, truth.

use iceoryx2::prelude::ZeroCopySend;

use crate::meta::FrameMeta;
use crate::{MAX_ESTIMATED, MAX_JOINTS};

/// User header of a depth frame; the payload is a `[u16]` slice of `width * height` depths in
/// millimetres, row-major, 0 = no return.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("armpose::DepthHeader")]
#[repr(C)]
pub struct DepthHeader {
    pub meta: FrameMeta,
    pub width: u32,
    pub height: u32,
    /// Pinhole intrinsics in pixels (pixel centres at integer coordinates).
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
}

/// One reading of the robot's joint encoders (actuated joints in URDF order), published by the
/// source or by the robot's own driver at its own rate.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("armpose::EncoderReading")]
#[repr(C)]
pub struct EncoderReading {
    pub version: u32,
    /// Joints in `angles` (the robot's actuated joints).
    pub n_joints: u32,
    /// The publisher's reading counter.
    pub seq: u64,
    /// When the joints were read, nanoseconds since the Unix epoch (matched to depth capture times).
    pub time_ns: u64,
    /// Robot identity ([`crate::robot_hash_u64`]); 0 = not stated.
    pub robot_hash: u64,
    /// Radians (metres for prismatic joints).
    pub angles: [f64; MAX_JOINTS],
}

impl Default for EncoderReading {
    fn default() -> Self {
        EncoderReading {
            version: crate::FORMAT_VERSION,
            n_joints: 0,
            seq: 0,
            time_ns: 0,
            robot_hash: 0,
            angles: [0.0; MAX_JOINTS],
        }
    }
}

/// User header of a label image; the payload is a `[LabelPixel]` slice of `width * height`
/// (the classified grid: the frame divided by `stride`).
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("armpose::LabelHeader")]
#[repr(C)]
pub struct LabelHeader {
    pub meta: FrameMeta,
    pub width: u32,
    pub height: u32,
    pub stride: u32,
    /// Trees in the forest that classified it.
    pub n_trees: u32,
}

/// One classified pixel: dataset label value (0 no return, 1 background, 3 + k part k) and the
/// forest's confidence in it (0..=255).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("armpose::LabelPixel")]
#[repr(C)]
pub struct LabelPixel {
    pub label: u8,
    pub confidence: u8,
}

/// User header of a votes message; the payload is a `[Vote]` slice of `n_joints * per_joint`:
/// joint j's votes are `[j * per_joint, j * per_joint + counts[j])`.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("armpose::VotesHeader")]
#[repr(C)]
pub struct VotesHeader {
    pub meta: FrameMeta,
    /// Estimated joints (the robot's, in its order).
    pub n_joints: u32,
    /// Capacity per joint (K).
    pub per_joint: u32,
    /// Votes present per joint.
    pub counts: [u32; MAX_ESTIMATED],
}

impl Default for VotesHeader {
    fn default() -> Self {
        VotesHeader {
            meta: FrameMeta::default(),
            n_joints: 0,
            per_joint: 0,
            counts: [0; MAX_ESTIMATED],
        }
    }
}

/// One vote for a joint: a 3D point in the camera frame (metres) and its weight. The forest casts
/// them (`armpose_forest::vote`) and the votes message carries them as they are.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("armpose::Vote")]
#[repr(C)]
pub struct Vote {
    /// The voted joint position: the pixel's 3D point plus the leaf's offset, metres.
    pub point: [f32; 3],
    /// The leaf's vote weight (times the pixel's depth squared when so weighted).
    pub weight: f32,
}

/// A joint's estimate from its votes: a mode of them (the strongest, unless the bones chose
/// another). The forest's mean-shift makes them (with `valid` 1) and the joint-estimates message
/// carries them as they are.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("armpose::JointEstimate")]
#[repr(C)]
pub struct JointEstimate {
    /// Camera frame, metres.
    pub position: [f32; 3],
    /// The chosen mode's weight, lowered where it misfits the robot's bones (0 when there is no
    /// estimate); only ratios between a frame's estimates, and between frames, mean anything.
    pub confidence: f32,
    /// Vote bins (voxels of half the mean-shift bandwidth) in the mode.
    pub support: u32,
    /// 1 when the joint has an estimate.
    pub valid: u32,
}

impl JointEstimate {
    /// An estimate at `position` (camera frame, metres) with its mode's weight and vote bins.
    pub fn new(position: [f32; 3], confidence: f32, support: u32) -> Self {
        JointEstimate {
            position,
            confidence,
            support,
            valid: 1,
        }
    }

    /// The estimate's position and confidence, if the joint has one that a consumer may use:
    /// marked valid, with a positive confidence. Every reader of the message decides this here.
    pub fn get(&self) -> Option<([f32; 3], f32)> {
        (self.valid != 0 && self.confidence > 0.0).then_some((self.position, self.confidence))
    }
}

/// The joint estimates of a frame, per estimated joint of the robot.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("armpose::JointEstimates")]
#[repr(C)]
pub struct JointEstimates {
    pub meta: FrameMeta,
    pub n_joints: u32,
    pub _reserved: u32,
    pub joints: [JointEstimate; MAX_ESTIMATED],
}

impl Default for JointEstimates {
    fn default() -> Self {
        JointEstimates {
            meta: FrameMeta::default(),
            n_joints: 0,
            _reserved: 0,
            joints: [JointEstimate::default(); MAX_ESTIMATED],
        }
    }
}

/// Where a frame's pose comes from: how far the correction got before a check rejected it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum PoseStatus {
    /// The dense fit to the depth pixels converged with plausible residuals: the pose explains
    /// the image.
    Converged = 0,
    /// The dense fit was rejected (or not run): the pose is the joint-estimate correction's.
    EstimatesOnly = 1,
    /// Every correction was rejected (too few estimates, implausible residuals): the pose is the
    /// encoders' (plus the learned bias when tracking).
    Encoders = 2,
    /// No encoder reading near the frame's capture time: the pose is the last corrected one.
    NoEncoders = 3,
}

impl PoseStatus {
    /// The status of a raw value (unknown values read as `None`).
    pub fn from_u32(v: u32) -> Option<PoseStatus> {
        [
            PoseStatus::Converged,
            PoseStatus::EstimatesOnly,
            PoseStatus::Encoders,
            PoseStatus::NoEncoders,
        ]
        .into_iter()
        .find(|s| *s as u32 == v)
    }

    /// The status's name, as consumers print it.
    pub fn as_str(self) -> &'static str {
        match self {
            PoseStatus::Converged => "converged",
            PoseStatus::EstimatesOnly => "estimates_only",
            PoseStatus::Encoders => "encoders",
            PoseStatus::NoEncoders => "no_encoders",
        }
    }
}

/// The corrected pose of a frame: the pipeline's output. For an external camera, its
/// `meta.camera_pose` is the camera pose that goes with the corrected joints (fitted to the
/// frame, or the recorded one with the error learned over frames), not the recorded one.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("armpose::Pose")]
#[repr(C)]
pub struct Pose {
    pub meta: FrameMeta,
    /// Actuated joints in `corrected` and `encoders`.
    pub n_joints: u32,
    /// Estimated joints in `points`.
    pub n_points: u32,
    /// Corrected joint angles (actuated joints, URDF order).
    pub corrected: [f64; MAX_JOINTS],
    /// The encoder angles the correction started from (matched to the capture time).
    pub encoders: [f64; MAX_JOINTS],
    /// Capture time of the encoder reading used (interpolated readings: the frame's own time).
    pub encoder_time_ns: u64,
    /// Estimated joints' positions of the corrected pose, camera frame, metres.
    pub points: [[f32; 3]; MAX_ESTIMATED],
    /// Confidence-weighted RMS distance of the used estimates to the corrected pose, metres.
    pub residual_m: f32,
    /// Iterations of the joint-estimate correction.
    pub iterations: u32,
    /// Joint estimates used.
    pub used: u32,
    /// A [`PoseStatus`] value.
    pub status: u32,
    /// RMS distance of the dense fit's robot points to the model, metres (0 when it did not run).
    pub dense_rms_m: f32,
    /// Share of the dense fit's robot points near the model (0 when it did not run).
    pub dense_inliers: f32,
    /// The learned encoder bias per actuated joint (radians; add it to the encoders), 0 outside
    /// tracking.
    pub bias: [f64; MAX_JOINTS],
    /// Its standard deviation per joint.
    pub bias_sigma: [f64; MAX_JOINTS],
}

impl Default for Pose {
    fn default() -> Self {
        Pose {
            meta: FrameMeta::default(),
            n_joints: 0,
            n_points: 0,
            corrected: [0.0; MAX_JOINTS],
            encoders: [0.0; MAX_JOINTS],
            encoder_time_ns: 0,
            points: [[0.0; 3]; MAX_ESTIMATED],
            residual_m: 0.0,
            iterations: 0,
            used: 0,
            status: 0,
            dense_rms_m: 0.0,
            dense_inliers: 0.0,
            bias: [0.0; MAX_JOINTS],
            bias_sigma: [0.0; MAX_JOINTS],
        }
    }
}

/// Ground truth of a frame, published by sources that know it (synthetic, replay of a synthetic
/// recording). Read by evaluators only, never by the pipeline's stages.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("armpose::Truth")]
#[repr(C)]
pub struct Truth {
    pub meta: FrameMeta,
    pub n_joints: u32,
    pub n_points: u32,
    /// True actuated joint values.
    pub angles: [f64; MAX_JOINTS],
    /// True estimated-joint positions, camera frame, metres.
    pub points: [[f32; 3]; MAX_ESTIMATED],
    /// Per estimated joint, pixels of its part in the label image.
    pub visible_pixels: [u32; MAX_ESTIMATED],
    /// True camera pose in the robot base frame: translation xyz (m), rotation xyzw.
    pub camera_pose: [f64; 7],
}

impl Default for Truth {
    fn default() -> Self {
        Truth {
            meta: FrameMeta::default(),
            n_joints: 0,
            n_points: 0,
            angles: [0.0; MAX_JOINTS],
            points: [[0.0; 3]; MAX_ESTIMATED],
            visible_pixels: [0; MAX_ESTIMATED],
            camera_pose: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0],
        }
    }
}

/// Bytes for a robot's joint names in [`RobotInfo`], NUL after each.
pub const ROBOT_NAMES_BYTES: usize = 4096;

/// The robot a namespace's pipeline runs: its name, table hash and its actuated joints' names in
/// the order of [`Pose::corrected`] and [`Pose::encoders`], so that a consumer names the angles
/// without loading the URDF. Published with history by the kinematics stage.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("armpose::RobotInfo")]
#[repr(C)]
pub struct RobotInfo {
    /// [`crate::FORMAT_VERSION`] of the writer.
    pub version: u32,
    /// Actuated joints named in `joint_names`.
    pub n_joints: u32,
    /// [`crate::robot_hash_u64`] of the table hash, as frames carry it.
    pub robot_hash: u64,
    /// The robot's name, UTF-8, NUL-padded.
    pub name: [u8; 64],
    /// The robot's table hash, 64 hex digits.
    pub table_hash: [u8; 64],
    /// The actuated joints' names, UTF-8, each followed by a NUL.
    pub joint_names: [u8; ROBOT_NAMES_BYTES],
}

impl RobotInfo {
    /// The message of a robot; `None` when a name does not fit (a robot name over 64 bytes, joint
    /// names over [`ROBOT_NAMES_BYTES`] together, a NUL in a name, more than
    /// [`crate::MAX_JOINTS`] joints).
    pub fn new(name: &str, table_hash: &str, joints: &[&str]) -> Option<RobotInfo> {
        let mut info = RobotInfo {
            version: crate::FORMAT_VERSION,
            n_joints: joints.len() as u32,
            robot_hash: crate::robot_hash_u64(table_hash),
            name: [0; 64],
            table_hash: [0; 64],
            joint_names: [0; ROBOT_NAMES_BYTES],
        };
        let fits = |s: &str, cap: usize| s.len() <= cap && !s.contains('\0');
        if joints.len() > MAX_JOINTS || !fits(name, 64) || !fits(table_hash, 64) {
            return None;
        }
        info.name[..name.len()].copy_from_slice(name.as_bytes());
        info.table_hash[..table_hash.len()].copy_from_slice(table_hash.as_bytes());
        let mut at = 0;
        for j in joints {
            if !fits(j, ROBOT_NAMES_BYTES) || at + j.len() + 1 > ROBOT_NAMES_BYTES {
                return None;
            }
            info.joint_names[at..at + j.len()].copy_from_slice(j.as_bytes());
            at += j.len() + 1;
        }
        Some(info)
    }

    /// The robot's name.
    pub fn name(&self) -> String {
        nul_terminated(&self.name)
    }

    /// The robot's table hash.
    pub fn table_hash(&self) -> String {
        nul_terminated(&self.table_hash)
    }

    /// The actuated joints' names, in the order of a pose's angles.
    pub fn joint_names(&self) -> Vec<String> {
        self.joint_names
            .split(|&b| b == 0)
            .take(self.n_joints as usize)
            .map(|s| String::from_utf8_lossy(s).into_owned())
            .collect()
    }
}

fn nul_terminated(b: &[u8]) -> String {
    let end = b.iter().position(|&c| c == 0).unwrap_or(b.len());
    String::from_utf8_lossy(&b[..end]).into_owned()
}

#[cfg(test)]
mod robot_info_tests {
    use super::*;

    #[test]
    fn a_robots_names_read_back_in_order_and_what_does_not_fit_is_refused() {
        let hash = "ab".repeat(32);
        let info = RobotInfo::new("dual_wam", &hash, &["left_j1", "left_j2", "head_pan"]).unwrap();
        assert_eq!(info.name(), "dual_wam");
        assert_eq!(info.table_hash(), hash);
        assert_eq!(info.joint_names(), ["left_j1", "left_j2", "head_pan"]);
        assert_eq!(info.robot_hash, crate::robot_hash_u64(&hash));
        let long = "j".repeat(ROBOT_NAMES_BYTES);
        assert!(RobotInfo::new("r", &hash, &[&long]).is_none());
        assert!(RobotInfo::new(&"r".repeat(65), &hash, &[]).is_none());
        assert!(RobotInfo::new("r", &hash, &["a\0b"]).is_none());
    }
}
