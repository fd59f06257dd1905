//! Shared set-ups for the benchmarks, so that the criterion benches and the comparison scripts
//! measure exactly the same work.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};

use armpose_render::{DepthCamera, DepthImage, Intrinsics, RenderScene, SensorModel};
use armpose_robot::spatial::look_at;
use armpose_robot::{JointConfig, Robot};
use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};

/// The third-party Panda description used for the render comparison (`ARMPOSE_PANDA_URDF`
/// overrides it).
pub fn panda_urdf() -> PathBuf {
    std::env::var_os("ARMPOSE_PANDA_URDF")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(armpose_models::PANDA_URDF))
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
    let robot = Robot::load(panda_urdf()).expect("the Panda URDF loads (models/franka_panda)");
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

/// One frame of a depth request (`render-panda depth`): joint values by name (the actuated joints
/// that are not named stay at zero; names the robot does not actuate, such as the Panda's mimic
/// finger, are ignored) and the optical frame's pose in the base frame (x right, y down,
/// z forward) as a row-major 4 x 4 matrix.
#[derive(Debug, Clone, serde::Deserialize)]
pub struct DepthRequest {
    pub joints: BTreeMap<String, f64>,
    pub camera_pose: [[f64; 4]; 4],
}

/// A row-major 4 x 4 rigid transform as an isometry (the rotation re-orthonormalised).
pub fn isometry_from_rows(m: &[[f64; 4]; 4]) -> Isometry3<f64> {
    let r = Matrix3::from_fn(|i, j| m[i][j]);
    let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix(&r));
    Isometry3::from_parts(Translation3::new(m[0][3], m[1][3], m[2][3]), rot)
}

/// The ideal depth (z along the optical axis, metres, 0 = nothing) of `robot` at the request's
/// joints seen from its camera.
pub fn render_ideal_depth(
    robot: &Robot,
    scene: &RenderScene,
    camera: &DepthCamera,
    req: &DepthRequest,
) -> anyhow::Result<DepthImage> {
    let named = req
        .joints
        .iter()
        .filter(|(n, _)| robot.actuated_names().contains(&n.as_str()))
        .map(|(n, v)| (n.clone(), *v))
        .collect();
    let q = JointConfig::from_named(robot, &JointConfig::zeros(robot), &named)?;
    let poses = scene.world_poses(&robot.forward(&q)?);
    Ok(camera.capture(scene, &poses, &isometry_from_rows(&req.camera_pose), 1, 0))
}

/// Writes a little-endian float32 array in NumPy's .npy format (version 1.0, C order).
pub fn write_npy_f32(path: &Path, shape: &[usize], data: &[f32]) -> std::io::Result<()> {
    assert_eq!(shape.iter().product::<usize>(), data.len(), "npy shape");
    let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
    let dims = if dims.len() == 1 {
        format!("{},", dims[0])
    } else {
        dims.join(", ")
    };
    let mut header = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': ({dims}), }}");
    // Magic (6) + version (2) + header length (2) + header + newline, padded to 64 bytes.
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(' ');
    }
    header.push('\n');
    let mut f = std::io::BufWriter::new(std::fs::File::create(path)?);
    f.write_all(b"\x93NUMPY\x01\x00")?;
    f.write_all(&(header.len() as u16).to_le_bytes())?;
    f.write_all(header.as_bytes())?;
    for v in data {
        f.write_all(&v.to_le_bytes())?;
    }
    f.flush()
}

/// What a benchmark's results file says about the machine it ran on.
pub use armpose_metrics::machine;
