//! A dataset frame's records as the wire's messages and back: what capture publishes of a
//! recorded frame, and what `armpose record` writes of the live topics.

use armpose_dataset::{PoseRecord, Truth as TruthRecord};
use armpose_messages::{FrameMeta, Truth};
use armpose_robot::Robot;
use armpose_stage::frames;

/// A truth message from a frame's truth record.
pub fn truth_message(robot: &Robot, meta: FrameMeta, t: &TruthRecord) -> Result<Truth, String> {
    let mut msg = Truth {
        meta,
        n_joints: robot.actuated.len() as u32,
        n_points: robot.parts.estimated.len() as u32,
        angles: frames::joint_array(robot, &t.joint_angles)?,
        camera_pose: t.camera_pose.to_array(),
        ..Default::default()
    };
    for (k, &j) in robot.parts.estimated.iter().enumerate() {
        let name = &robot.joints[j].name;
        let p = t
            .joint_positions
            .get(name)
            .ok_or_else(|| format!("no true position for joint {name}"))?;
        msg.points[k] = [p[0] as f32, p[1] as f32, p[2] as f32];
        msg.visible_pixels[k] = t.visible_pixels.get(name).copied().unwrap_or(0);
    }
    Ok(msg)
}

/// A truth record from a truth message (every moving joint by name, mimics resolved).
pub fn truth_record(robot: &Robot, t: &Truth) -> TruthRecord {
    let q = frames::config_of(robot, &t.angles);
    let names = robot
        .parts
        .estimated
        .iter()
        .map(|&j| robot.joints[j].name.clone());
    TruthRecord {
        joint_angles: q.to_named(robot),
        joint_positions: names
            .clone()
            .zip(t.points.iter())
            .map(|(n, p)| (n, [p[0] as f64, p[1] as f64, p[2] as f64]))
            .collect(),
        visible_pixels: names.zip(t.visible_pixels.iter().copied()).collect(),
        camera_pose: PoseRecord::from_array(&t.camera_pose),
    }
}
