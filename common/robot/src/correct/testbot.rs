//! The robot of the correction's unit tests and the inputs they share: a 4-joint arm with a finger
//! and a pan/tilt head, with the camera on the head or fixed in the base frame.

use std::collections::BTreeMap;

use nalgebra::{Isometry3, Point3, Vector3};

use super::{CorrectParams, Corrector, joint_positions_in_camera};
use crate::kinematics::JointConfig;
use crate::model::Robot;
use crate::spatial::look_at;

/// Parameters for exact estimates: the position term dominates the encoder prior.
pub(super) fn exact_params() -> CorrectParams {
    CorrectParams {
        position_sigma_m: 0.005,
        ..CorrectParams::default()
    }
}

/// A 4-joint arm (j1 continuous about z, j2 and j3 about y, j4 roll about z) with a finger,
/// and a pan/tilt head carrying an optical camera frame that looks along +x.
pub(super) const URDF: &str = include_str!("../../tests/data/testbot.urdf");

/// The camera rides on the head; the arm joints are estimated.
pub(super) const DESC_HEAD_CAMERA: &str = include_str!("../../tests/data/testbot_head_camera.toml");

/// No camera link: the caller gives the camera pose.
pub(super) const DESC_FIXED_CAMERA: &str =
    include_str!("../../tests/data/testbot_fixed_camera.toml");

/// The test robot with its camera on the head.
pub(super) fn head_robot() -> Robot {
    Robot::from_text("test/testbot", URDF, Some(DESC_HEAD_CAMERA)).unwrap()
}

/// The test robot without a camera link.
pub(super) fn fixed_robot() -> Robot {
    Robot::from_text("test/testbot", URDF, Some(DESC_FIXED_CAMERA)).unwrap()
}

/// A camera in the base frame, looking at the arm (for [`fixed_robot`]).
pub(super) fn external_camera() -> Isometry3<f64> {
    look_at(
        Point3::new(0.0, -0.4, 1.3),
        Point3::new(0.6, 0.0, 0.8),
        Vector3::z(),
    )
}

/// `robot`'s configuration with the named joints set, the others at zero.
pub(super) fn config(robot: &Robot, values: &[(&str, f64)]) -> JointConfig {
    let named: BTreeMap<String, f64> = values.iter().map(|(n, v)| (n.to_string(), *v)).collect();
    JointConfig::from_named(robot, &JointConfig::zeros(robot), &named).unwrap()
}

/// The pose the tests' estimates come from: every joint away from zero, the arm in view.
pub(super) fn truth(robot: &Robot) -> JointConfig {
    config(
        robot,
        &[
            ("head_pan", 0.1),
            ("head_tilt", 0.7),
            ("j1", 0.3),
            ("j2", 0.6),
            ("j3", 0.8),
            ("j4", 0.4),
            ("finger", 0.2),
        ],
    )
}

/// The fixtures are what the tests assume, and the unknowns are the joints that move what is
/// observed.
#[test]
fn setup_of_the_test_robots() {
    let robot = head_robot();
    let names = robot.estimated_names();
    assert_eq!(names, ["j1", "j2", "j3", "j4"]);
    assert_eq!(robot.camera_link, robot.link("camera_optical"));
    // The camera looks along +x of the base at zero tilt (optical z forward), y down.
    let fwd = robot.forward(&JointConfig::zeros(&robot)).unwrap();
    let cam = fwd.links[robot.camera_link.unwrap()];
    assert!((cam.rotation * Vector3::z() - Vector3::x()).norm() < 1e-12);
    assert!((cam.rotation * Vector3::y() + Vector3::z()).norm() < 1e-12);
    // Every arm joint is in front of the camera at the test pose.
    for p in joint_positions_in_camera(&robot, &truth(&robot), None).unwrap() {
        assert!(p[2] > 0.2, "{p:?}");
    }
    // The unknowns: the head (it moves the camera) and j1..j3; j4 and the finger move no
    // estimated joint point.
    let c = Corrector::new(&robot, exact_params()).unwrap();
    let unknowns: Vec<&str> = c
        .unknowns()
        .iter()
        .map(|&i| robot.joints[robot.actuated[i]].name.as_str())
        .collect();
    assert_eq!(unknowns, ["head_pan", "head_tilt", "j1", "j2", "j3"]);
    let fixed = fixed_robot();
    let c = Corrector::new(&fixed, exact_params()).unwrap();
    let unknowns: Vec<&str> = c
        .unknowns()
        .iter()
        .map(|&i| fixed.joints[fixed.actuated[i]].name.as_str())
        .collect();
    assert_eq!(unknowns, ["j1", "j2", "j3"]);
}
