//! Shared set-ups for the benchmarks, so that the criterion benches and the comparison scripts
//! measure exactly the same work.

use std::path::PathBuf;

use armpose_render::{DepthCamera, Intrinsics, RenderScene, SensorModel};
use armpose_robot::spatial::look_at;
use armpose_robot::{JointConfig, Robot};
use nalgebra::{Isometry3, Point3, Vector3};

/// The third-party Panda description used for the render comparison.
pub fn panda_urdf() -> PathBuf {
    std::env::var_os("ARMPOSE_PANDA_URDF")
        .map(PathBuf::from)
        .unwrap_or_else(|| {
            PathBuf::from(env!("CARGO_MANIFEST_DIR"))
                .join("../../shared/robots/franka_panda/panda.urdf")
        })
}

/// The Panda's joint values for the comparison (the same values the pybullet script sets).
pub const PANDA_JOINTS: [(&str, f64); 9] = [
    ("panda_joint1", 0.3),
    ("panda_joint2", -0.4),
    ("panda_joint3", 0.2),
    ("panda_joint4", -2.0),
    ("panda_joint5", 0.1),
    ("panda_joint6", 1.7),
    ("panda_joint7", 0.8),
    ("panda_finger_joint1", 0.03),
    ("panda_finger_joint2", 0.03),
];

/// The camera of the comparison: eye, target, up in the base frame.
pub const PANDA_EYE: [f64; 3] = [1.4, 0.6, 0.9];
pub const PANDA_TARGET: [f64; 3] = [0.0, 0.0, 0.45];

/// A ready-to-render Panda frame: scene, body poses, camera pose and the depth camera.
pub struct PandaFrame {
    pub robot: Robot,
    pub q: JointConfig,
    pub scene: RenderScene,
    pub poses: Vec<Isometry3<f64>>,
    pub camera_pose: Isometry3<f64>,
    pub camera: DepthCamera,
}

/// The Panda at [`PANDA_JOINTS`] seen from [`PANDA_EYE`] at 640 x 480, ideal sensor.
pub fn panda_frame() -> PandaFrame {
    let robot =
        Robot::load(panda_urdf()).expect("the Panda URDF loads (shared/robots/franka_panda)");
    let named = PANDA_JOINTS
        .iter()
        .filter(|(n, _)| robot.actuated_names().contains(n))
        .map(|(n, v)| (n.to_string(), *v))
        .collect();
    let q = JointConfig::from_named(&robot, &JointConfig::zeros(&robot), &named)
        .expect("Panda joint names");
    let fk = robot.forward(&q).expect("forward kinematics");
    let scene = RenderScene::robot(&robot);
    let poses = scene.world_poses(&fk);
    let camera_pose = look_at(
        Point3::from(PANDA_EYE),
        Point3::from(PANDA_TARGET),
        Vector3::z(),
    );
    let camera = DepthCamera::new(Intrinsics::xtion(), SensorModel::ideal());
    PandaFrame {
        robot,
        q,
        scene,
        poses,
        camera_pose,
        camera,
    }
}
