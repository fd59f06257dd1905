//! Between dataset records (the foundation's frame format) and messages: encoder readings, truth,
//! camera poses, in the robot's joint order.

use std::collections::BTreeMap;

use armpose_messages::{DepthHeader, EncoderReading, FrameMeta, MAX_ESTIMATED, MAX_JOINTS, flags};
use armpose_robot::{Intrinsics, JointConfig, Robot};

use crate::error::ConfigError;

/// The robot's identity as messages carry it.
pub fn robot_hash(robot: &Robot) -> u64 {
    armpose_messages::robot_hash_u64(&robot.table_hash())
}

/// Fails (a configuration error) when the robot has more joints than the messages hold.
pub fn check_capacity(robot: &Robot) -> anyhow::Result<()> {
    if robot.actuated.len() > MAX_JOINTS {
        return Err(ConfigError::new(format!(
            "robot '{}' has {} actuated joints; messages hold at most {MAX_JOINTS}",
            robot.name,
            robot.actuated.len()
        )));
    }
    if robot.parts.estimated.len() > MAX_ESTIMATED {
        return Err(ConfigError::new(format!(
            "robot '{}' has {} estimated joints; messages hold at most {MAX_ESTIMATED}",
            robot.name,
            robot.parts.estimated.len()
        )));
    }
    Ok(())
}

/// A robot's identity as messages carry it, computed once (the table hash is costly).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RobotId {
    pub name: String,
    pub hash: u64,
}

impl RobotId {
    /// The identity of `robot`.
    pub fn of(robot: &Robot) -> RobotId {
        RobotId {
            name: robot.name.clone(),
            hash: robot_hash(robot),
        }
    }

    /// Fails when a message states another robot than this one (a stage logs it and skips the
    /// message: a stray publisher must not stop the pipeline).
    pub fn check(&self, what: &str, got: u64) -> anyhow::Result<()> {
        if got != 0 && got != self.hash {
            return Err(ConfigError::new(format!(
                "{what} is of another robot (hash {got:016x}); this stage runs robot '{}' ({:016x})",
                self.name, self.hash
            )));
        }
        Ok(())
    }
}

/// Actuated joint values by name into an array in the robot's order; a joint missing from `named`
/// is an error naming it.
pub fn joint_array(
    robot: &Robot,
    named: &BTreeMap<String, f64>,
) -> Result<[f64; MAX_JOINTS], String> {
    let mut out = [0.0; MAX_JOINTS];
    for (i, &j) in robot.actuated.iter().enumerate() {
        let name = &robot.joints[j].name;
        out[i] = *named
            .get(name)
            .ok_or_else(|| format!("no value for joint {name}"))?;
    }
    Ok(out)
}

/// The robot's configuration from the first `robot.actuated.len()` values of an array.
pub fn config_of(robot: &Robot, values: &[f64; MAX_JOINTS]) -> JointConfig {
    JointConfig(values[..robot.actuated.len()].to_vec())
}

/// Sets the meta's camera pose (an external camera whose pose the source knows), 7 numbers:
/// translation, quaternion x, y, z, w.
pub fn set_camera_pose(meta: &mut FrameMeta, pose: Option<[f64; 7]>) {
    if let Some(p) = pose {
        meta.camera_pose = p;
        meta.flags |= flags::CAMERA_POSE_KNOWN;
    }
}

/// An encoder reading message from joint values by name.
pub fn encoder_message(
    robot: &Robot,
    robot_hash: u64,
    seq: u64,
    time_ns: u64,
    named: &BTreeMap<String, f64>,
) -> Result<EncoderReading, String> {
    Ok(EncoderReading {
        version: armpose_messages::FORMAT_VERSION,
        n_joints: robot.actuated.len() as u32,
        seq,
        time_ns,
        robot_hash,
        angles: joint_array(robot, named)?,
    })
}

/// Joint values by name from an array in the robot's order.
pub fn named_joints(robot: &Robot, values: &[f64; MAX_JOINTS]) -> BTreeMap<String, f64> {
    robot
        .actuated
        .iter()
        .zip(values)
        .map(|(&j, &v)| (robot.joints[j].name.clone(), v))
        .collect()
}

/// The camera of a depth frame's header (the header carries the intrinsics as plain fields).
pub fn camera_of(h: &DepthHeader) -> Intrinsics {
    Intrinsics {
        width: h.width,
        height: h.height,
        fx: h.fx,
        fy: h.fy,
        cx: h.cx,
        cy: h.cy,
    }
}

/// The header of a depth frame taken with `camera`: [`camera_of`]'s inverse.
pub fn depth_header(meta: FrameMeta, camera: &Intrinsics) -> DepthHeader {
    DepthHeader {
        meta,
        width: camera.width,
        height: camera.height,
        fx: camera.fx,
        fy: camera.fy,
        cx: camera.cx,
        cy: camera.cy,
    }
}

/// The joint estimates of a message as the correction takes them, written into `out` (one per
/// estimated joint; `None` where the vote stage found none).
pub fn joint_observations(
    est: &armpose_messages::JointEstimates,
    out: &mut [Option<armpose_robot::JointObservation>],
) {
    for (o, e) in out.iter_mut().zip(&est.joints) {
        *o = e
            .get()
            .map(|(position, confidence)| armpose_robot::JointObservation {
                position: position.map(f64::from),
                confidence: f64::from(confidence),
            });
    }
}
