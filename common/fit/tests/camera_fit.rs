//! The dense fit of a robot watched by an external camera whose recorded pose is off (a
//! hand-eye calibration's error): the Panda rendered by the project's rasteriser (checked against
//! pybullet's, benches/README.md), from a recorded camera pose 10 mm and 1 degree off and joints
//! 2 degrees off, recovers both the camera pose and the joints.

use armpose_fit::{
    CAMERA_PARAMETERS, DenseFit, DenseParams, DenseResult, DenseStatus, DepthImage, FitFrame,
    LabelGrid, Prior,
};
use armpose_render::{DepthCamera, Intrinsics, RenderScene, SensorModel};
use armpose_robot::spatial::look_at;
use armpose_robot::{JointConfig, JointObservation, Robot};
use nalgebra::{Isometry3, Point3, UnitQuaternion, Vector3};

fn panda() -> Robot {
    Robot::load(armpose_models::PANDA_URDF).unwrap()
}

/// A bent arm, seen from the front right.
fn scene(robot: &Robot) -> (JointConfig, Isometry3<f64>) {
    let mut q = JointConfig::mid_range(robot);
    for (name, deg) in [
        ("panda_joint1", 20.0),
        ("panda_joint2", 25.0),
        ("panda_joint3", -15.0),
        ("panda_joint4", -110.0),
        ("panda_joint5", 30.0),
        ("panda_joint6", 120.0),
        ("panda_joint7", 40.0),
    ] {
        let i = robot.actuated_index[robot.joint(name).unwrap()].unwrap();
        q.0[i] = f64::to_radians(deg);
    }
    let camera = look_at(
        Point3::new(1.3, -0.5, 0.9),
        Point3::new(0.1, 0.0, 0.35),
        Vector3::z(),
    );
    (q, camera)
}

/// The calibration error: `recorded = truth * error`.
fn calibration_error() -> Isometry3<f64> {
    let t = Vector3::new(0.6, -0.5, 0.62).normalize() * 0.010;
    let axis = Vector3::new(-0.3, 0.8, 0.52).normalize();
    Isometry3::from_parts(
        t.into(),
        UnitQuaternion::from_scaled_axis(axis * 1f64.to_radians()),
    )
}

struct Case {
    robot: Robot,
    truth: JointConfig,
    camera: Isometry3<f64>,
    recorded: Isometry3<f64>,
    depth: Vec<u16>,
    labels: Vec<u8>,
    intr: Intrinsics,
    estimates: Vec<Option<JointObservation>>,
}

fn case(sensor: SensorModel) -> Case {
    let robot = panda();
    let (truth, camera) = scene(&robot);
    let intr = Intrinsics::xtion();
    let rs = RenderScene::robot(&robot);
    let fk = robot.forward(&truth).unwrap();
    let img = DepthCamera::new(intr, sensor).capture(&rs, &rs.world_poses(&fk), &camera, 5, 0);
    // The vote stage's estimates: in the true camera's frame (they come from its pixels), 2 cm off.
    let estimates = armpose_robot::joint_positions_in_camera(&robot, &truth, Some(&camera))
        .unwrap()
        .iter()
        .enumerate()
        .map(|(k, p)| {
            let a = k as f64 * 2.4;
            Some(JointObservation {
                position: [
                    p[0] + 0.016 * a.cos(),
                    p[1] + 0.016 * a.sin(),
                    p[2] + if k % 2 == 0 { 0.012 } else { -0.012 },
                ],
                confidence: 1.0,
            })
        })
        .collect();
    Case {
        recorded: camera * calibration_error(),
        depth: img.depth_mm(),
        labels: img.labels.clone(),
        robot,
        truth,
        camera,
        intr,
        estimates,
    }
}

/// The encoders: joints 1-7 2 degrees off each (alternating signs). The fit starts from them.
fn encoders(c: &Case) -> JointConfig {
    let mut encoders = c.truth.clone();
    for (k, v) in encoders.0.iter_mut().enumerate().take(7) {
        *v += f64::to_radians(if k % 2 == 0 { 2.0 } else { -2.0 });
    }
    encoders
}

/// Fits `c` from the encoders, with the camera fitted (a calibration prior of 20 mm / 2 degrees)
/// or taken as recorded.
fn fit(c: &Case, free_camera: bool) -> DenseResult {
    let robot = &c.robot;
    let stride = 2;
    let (gw, gh) = (c.intr.width / stride, c.intr.height / stride);
    let grid: Vec<u8> = (0..gh)
        .flat_map(|y| (0..gw).map(move |x| (x, y)))
        .map(|(x, y)| c.labels[((y * stride) * c.intr.width + x * stride) as usize])
        .collect();
    let frame = FitFrame {
        depth: DepthImage {
            camera: c.intr,
            depth_mm: &c.depth,
        },
        labels: LabelGrid {
            width: gw,
            height: gh,
            stride,
            labels: &grid,
        },
        estimates: &c.estimates,
        camera_pose: Some(&c.recorded),
    };
    let encoders = encoders(c);
    let mut centre = encoders.0.clone();
    let mut sigma = vec![4f64.to_radians(); centre.len()];
    if free_camera {
        centre.extend([0.0; CAMERA_PARAMETERS]);
        sigma.extend([0.02, 0.02, 0.02]);
        sigma.extend([2f64.to_radians(); 3]);
    }
    let mut dense = DenseFit::new(robot, DenseParams::default()).unwrap();
    let mut out = DenseResult::default();
    dense
        .fit_into(
            robot,
            &frame,
            &encoders,
            &Prior {
                centre: &centre,
                sigma: &sigma,
                information: None,
            },
            &mut out,
        )
        .unwrap();
    out
}

/// Errors of a configuration and camera pose against the truth: the largest error of joints 2-7
/// (degrees), joint 1's (degrees), the largest joint position error in the camera frame (mm), and
/// the camera pose's error (mm, degrees). A NaN anywhere makes its maximum NaN.
#[derive(Debug)]
struct Errors {
    joints_2_7: f64,
    joint_1: f64,
    positions_mm: f64,
    camera_mm: f64,
    camera_deg: f64,
}

/// The largest of `values`, NaN when any is (`f64::max` would pass over a NaN).
fn max_or_nan(values: impl IntoIterator<Item = f64>) -> f64 {
    values.into_iter().fold(0.0, |m, v| {
        if m.is_nan() || v.is_nan() {
            f64::NAN
        } else {
            m.max(v)
        }
    })
}

fn errors_at(c: &Case, config: &JointConfig, cam: &Isometry3<f64>) -> Errors {
    let err = |i: usize| (config.0[i] - c.truth.0[i]).abs().to_degrees();
    let truth =
        armpose_robot::joint_positions_in_camera(&c.robot, &c.truth, Some(&c.camera)).unwrap();
    let fitted = armpose_robot::joint_positions_in_camera(&c.robot, config, Some(cam)).unwrap();
    let e = c.camera.inverse() * cam;
    Errors {
        joints_2_7: max_or_nan((1..7).map(err)),
        joint_1: err(0),
        positions_mm: max_or_nan(truth.iter().zip(&fitted).map(|(a, b)| {
            let d = [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
            (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt() * 1e3
        })),
        camera_mm: e.translation.vector.norm() * 1e3,
        camera_deg: e.rotation.angle().to_degrees(),
    }
}

fn errors(c: &Case, out: &DenseResult) -> Errors {
    let cam = out.camera_pose.expect("an external camera's pose");
    errors_at(c, &out.config, &cam)
}

/// One frame pins the arm's shape (joints 2-7), where the joints are relative to the camera, and,
/// through the base's pixels (its rear is longer than its front), the camera's turn about the
/// base's axis, which the arm alone cannot tell from joint 1's.
#[test]
fn an_external_camera_off_by_10_mm_and_1_degree_is_fitted_with_the_joints() {
    // sensor, its name; bounds: joints 2-7 and joint 1 (deg), joint positions (mm), camera (mm,
    // deg). The start is 2, 2 deg, 41.6 mm, 10 mm 1 deg off; the fit reaches 0.09, 0.12 deg,
    // 0.3 mm, 1.8 mm 0.07 deg (ideal) and 0.95, 0.63 deg, 1.5 mm, 6.6 mm 0.40 deg (kinect).
    for (sensor, name, joints_tol, joint1_tol, mm_tol, cam_mm_tol, cam_deg_tol) in [
        (SensorModel::ideal(), "ideal", 0.2, 0.3, 1.0, 4.0, 0.15),
        (SensorModel::kinect(), "kinect", 1.2, 1.0, 3.0, 7.5, 0.5),
    ] {
        let c = case(sensor);
        let start = errors_at(&c, &encoders(&c), &c.recorded);
        let fixed = errors(&c, &fit(&c, false));
        let out = fit(&c, true);
        let e = errors(&c, &out);
        eprintln!(
            "{name}: start: joints 2-7 {:.3} deg, joint 1 {:.3} deg, positions {:.1} mm, camera {:.1} mm {:.2} deg; \
             camera as recorded: joints 2-7 {:.3} deg, joint 1 {:.3} deg, positions {:.1} mm; \
             camera fitted: joints 2-7 {:.3} deg, joint 1 {:.3} deg, positions {:.1} mm, camera {:.1} mm {:.2} deg ({:?}, {} points)",
            start.joints_2_7,
            start.joint_1,
            start.positions_mm,
            start.camera_mm,
            start.camera_deg,
            fixed.joints_2_7,
            fixed.joint_1,
            fixed.positions_mm,
            e.joints_2_7,
            e.joint_1,
            e.positions_mm,
            e.camera_mm,
            e.camera_deg,
            out.status,
            out.points,
        );
        assert_eq!(out.status, DenseStatus::Accepted, "{name}");
        // Each bound (set from what the fit reaches, plus a margin) is well inside the start's
        // error, so that a fit that stays where it started fails; a NaN fails every bound.
        let bounds = [
            (
                "joints 2-7 (deg)",
                e.joints_2_7,
                joints_tol,
                start.joints_2_7,
            ),
            ("joint 1 (deg)", e.joint_1, joint1_tol, start.joint_1),
            (
                "joint positions (mm)",
                e.positions_mm,
                mm_tol,
                start.positions_mm,
            ),
            (
                "camera translation (mm)",
                e.camera_mm,
                cam_mm_tol,
                start.camera_mm,
            ),
            (
                "camera rotation (deg)",
                e.camera_deg,
                cam_deg_tol,
                start.camera_deg,
            ),
        ];
        let mut failed = Vec::new();
        for (what, err, tol, from) in bounds {
            assert!(
                tol < 0.8 * from,
                "{name}: the bound on {what} ({tol}) is not well inside the start's {from:.3}"
            );
            if !(err.is_finite() && err <= tol) {
                failed.push(format!("{what}: {err:.3} (bound {tol}, start {from:.3})"));
            }
        }
        assert!(failed.is_empty(), "{name}: off by {failed:?}");
        assert!(
            fixed.joints_2_7 > 4.0 * e.joints_2_7,
            "{name}: the recorded camera pose should have cost the joints more"
        );
    }
}
