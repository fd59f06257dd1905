//! A real third-party robot: the Franka Panda, vendored in models/franka_panda.

mod common;

use std::path::{Path, PathBuf};

use armpose_robot::{JointConfig, JointKind, Robot, Shape, label};
use common::{assert_point, assert_vec};
use nalgebra::{Point3, Vector3};

use armpose_models::PANDA_DIR;

fn panda() -> (Robot, PathBuf) {
    let dir = Path::new(PANDA_DIR);
    assert!(
        dir.join("panda.urdf").is_file(),
        "the Panda test needs {PANDA_DIR}/panda.urdf (models/franka_panda); it is missing from this checkout"
    );
    let robot =
        Robot::load(dir.join("panda.urdf")).unwrap_or_else(|e| panic!("loading the Panda: {e}"));
    (robot, dir.to_path_buf())
}

#[test]
fn panda_loads_with_package_meshes() {
    let (robot, dir) = panda();
    assert_eq!(robot.name, "panda");
    assert_eq!(robot.links[robot.root].name, "panda_link0");
    // Every visual is an OBJ mesh resolved from package://meshes/... to <dir>/meshes/...
    let mut n_meshes = 0;
    for l in &robot.links {
        for v in &l.visuals {
            let Shape::Mesh { mesh, source } = &v.shape else {
                panic!("{}: non-mesh visual", l.name)
            };
            assert!(
                source.starts_with(dir.join("meshes")),
                "{}: {}",
                l.name,
                source.display()
            );
            assert_eq!(source.extension().unwrap(), "obj");
            assert!(source.is_file());
            assert!(!mesh.is_empty());
            n_meshes += 1;
        }
    }
    // Visuals on link0..link7, hand and both fingers; link8 and grasptarget have none.
    assert_eq!(n_meshes, 11);
    let link1 = &robot.links[robot.link("panda_link1").unwrap()].visuals[0];
    let Shape::Mesh { source, .. } = &link1.shape else {
        unreachable!()
    };
    assert_eq!(source, &dir.join("meshes/visual/link1.obj"));
    // The two fingers share one file: one loaded mesh.
    let finger = |n: &str| match &robot.links[robot.link(n).unwrap()].visuals[0].shape {
        Shape::Mesh { mesh, .. } => mesh.clone(),
        _ => unreachable!(),
    };
    assert!(std::sync::Arc::ptr_eq(
        &finger("panda_leftfinger"),
        &finger("panda_rightfinger")
    ));
    let tris = robot.mesh_triangles();
    assert!(tris > 50_000, "only {tris} triangles");
}

#[test]
fn panda_joints() {
    let (robot, _) = panda();
    let moving: Vec<&str> = robot
        .joints
        .iter()
        .filter(|j| j.kind != JointKind::Fixed)
        .map(|j| j.name.as_str())
        .collect();
    assert_eq!(moving.len(), 9, "{moving:?}");
    let f2 = &robot.joints[robot.joint("panda_finger_joint2").unwrap()];
    assert_eq!(f2.kind, JointKind::Prismatic);
    let m = f2
        .mimic
        .expect("panda_finger_joint2 mimics panda_finger_joint1");
    assert_eq!(robot.joints[m.target].name, "panda_finger_joint1");
    // <mimic joint="..."/> without attributes: multiplier 1, offset 0.
    assert_eq!((m.multiplier, m.offset), (1.0, 0.0));
    let actuated = robot.actuated_names();
    assert_eq!(actuated.len(), 8);
    assert!(!actuated.contains(&"panda_finger_joint2"));
    assert_eq!(actuated[7], "panda_finger_joint1");
    // Limits straight from the file.
    #[expect(clippy::approx_constant, reason = "the URDF's own limit, not pi")]
    let joint4_lower = -3.1416;
    assert_eq!(
        robot.joints[robot.joint("panda_joint4").unwrap()].limits,
        (joint4_lower, 0.0)
    );
    assert_eq!(
        robot.joints[robot.joint("panda_finger_joint1").unwrap()].limits,
        (0.0, 0.04)
    );
}

#[test]
fn panda_default_part_table() {
    let (robot, _) = panda();
    let t = &robot.parts;
    // No armpose.toml: one part per moving joint, named after its child link, in tree order;
    // links attached by fixed joints join their parent's part; links rigid with the root are in none.
    let part_names: Vec<&str> = t.parts.iter().map(|p| p.name.as_str()).collect();
    assert_eq!(
        part_names,
        [
            "panda_link1",
            "panda_link2",
            "panda_link3",
            "panda_link4",
            "panda_link5",
            "panda_link6",
            "panda_link7",
            "panda_leftfinger",
            "panda_rightfinger"
        ]
    );
    let link_names = |p: usize| {
        t.parts[p]
            .links
            .iter()
            .map(|&l| robot.links[l].name.as_str())
            .collect::<Vec<_>>()
    };
    assert_eq!(link_names(0), ["panda_link1"]);
    // panda_link8 (fixed joint8), panda_hand (fixed hand joint) and the grasp target ride on link7.
    assert_eq!(
        link_names(6),
        [
            "panda_link7",
            "panda_link8",
            "panda_hand",
            "panda_grasptarget"
        ]
    );
    assert_eq!(link_names(7), ["panda_leftfinger"]);
    assert_eq!(t.link_part[robot.link("panda_link0").unwrap()], None);
    assert_eq!(
        t.link_label(robot.link("panda_link0").unwrap()),
        label::ROBOT_STATIC
    );
    assert_eq!(
        t.link_label(robot.link("panda_hand").unwrap()),
        label::FIRST_PART + 6
    );
    // Every moving joint is estimated, in URDF order.
    let est: Vec<&str> = t
        .estimated
        .iter()
        .map(|&j| robot.joints[j].name.as_str())
        .collect();
    assert_eq!(
        est,
        [
            "panda_joint1",
            "panda_joint2",
            "panda_joint3",
            "panda_joint4",
            "panda_joint5",
            "panda_joint6",
            "panda_joint7",
            "panda_finger_joint1",
            "panda_finger_joint2"
        ]
    );
    // Default votes: own joint plus neighbours'. link4 neighbours link3 and link5.
    let votes = |p: usize| {
        t.parts[p]
            .votes_for
            .iter()
            .map(|&j| robot.joints[j].name.as_str())
            .collect::<Vec<_>>()
    };
    assert_eq!(votes(3), ["panda_joint3", "panda_joint4", "panda_joint5"]);
    // link7 (with the hand) neighbours link6 and both fingers.
    assert_eq!(
        votes(6),
        [
            "panda_joint6",
            "panda_joint7",
            "panda_finger_joint1",
            "panda_finger_joint2"
        ]
    );
    // A finger neighbours only link7's part.
    assert_eq!(votes(8), ["panda_joint7", "panda_finger_joint2"]);
    assert!(robot.camera_link.is_none());
    assert!(t.roles.is_empty());
}

#[test]
fn panda_forward_kinematics_at_zero() {
    let (robot, _) = panda();
    let q = JointConfig::zeros(&robot);
    let fwd = robot.forward(&q).unwrap();
    let p = |n: &str| fwd.joint_point(robot.joint(n).unwrap());
    // joint1 at (0, 0, 0.333); joint2 at the same point, frame Rx(-pi/2) (y -> -z... z -> y).
    assert_point("joint1", p("panda_joint1"), [0.0, 0.0, 0.333], 1e-9);
    assert_point("joint2", p("panda_joint2"), [0.0, 0.0, 0.333], 1e-9);
    // joint3: Rx(-pi/2)(0, -0.316, 0) = (0, 0, 0.316) -> (0, 0, 0.649); frame Rx(-pi/2) Rx(pi/2) = I.
    assert_point("joint3", p("panda_joint3"), [0.0, 0.0, 0.649], 1e-9);
    // joint4: + (0.0825, 0, 0); frame Rx(pi/2).
    assert_point("joint4", p("panda_joint4"), [0.0825, 0.0, 0.649], 1e-9);
    // joint5: + Rx(pi/2)(-0.0825, 0.384, 0) = (-0.0825, 0, 0.384) -> (0, 0, 1.033); frame I.
    assert_point("joint5", p("panda_joint5"), [0.0, 0.0, 1.033], 1e-9);
    // joint6: same point, frame Rx(pi/2); joint7: + Rx(pi/2)(0.088, 0, 0) = (0.088, 0, 0); frame Rx(pi).
    assert_point("joint6", p("panda_joint6"), [0.0, 0.0, 1.033], 1e-9);
    assert_point("joint7", p("panda_joint7"), [0.088, 0.0, 1.033], 1e-9);
    assert_vec(
        "joint7 axis",
        fwd.joint_axis(&robot, robot.joint("panda_joint7").unwrap()),
        [0.0, 0.0, -1.0],
        1e-9,
    );
    // Flange (link8): + Rx(pi)(0, 0, 0.107) = (0, 0, -0.107) -> (0.088, 0, 0.926).
    let link8 = fwd.links[robot.link("panda_link8").unwrap()];
    assert_point(
        "link8",
        Point3::from(link8.translation.vector),
        [0.088, 0.0, 0.926],
        1e-9,
    );
    // Finger joints: + Rx(pi)(0, 0, 0.0584) -> (0.088, 0, 0.8676).
    assert_point(
        "finger joint1",
        p("panda_finger_joint1"),
        [0.088, 0.0, 0.8676],
        1e-9,
    );
}

#[test]
fn panda_fingers_open_symmetrically() {
    let (robot, _) = panda();
    let mut q = JointConfig::zeros(&robot);
    *q.0.last_mut().unwrap() = 0.03; // panda_finger_joint1
    let fwd = robot.forward(&q).unwrap();
    // The hand is Rx(pi) Rz(-pi/4) in the base frame: its y axis is
    // Rx(pi) Rz(-pi/4) (0, 1, 0) = Rx(pi) (sin 45, cos 45, 0) = (0.7071068, -0.7071068, 0).
    let h = std::f64::consts::FRAC_1_SQRT_2;
    let hand_y = fwd.links[robot.link("panda_hand").unwrap()].rotation * Vector3::y();
    assert_vec("hand y", hand_y, [h, -h, 0.0], 1e-9);
    // Left finger moves +0.03 along hand y, right finger (axis -y, mimic x 1) -0.03 along it.
    let left = fwd.links[robot.link("panda_leftfinger").unwrap()]
        .translation
        .vector;
    let right = fwd.links[robot.link("panda_rightfinger").unwrap()]
        .translation
        .vector;
    assert_vec(
        "left finger",
        left,
        [0.088 + 0.03 * h, -0.03 * h, 0.8676],
        1e-9,
    );
    assert_vec(
        "right finger",
        right,
        [0.088 - 0.03 * h, 0.03 * h, 0.8676],
        1e-9,
    );
    let named = q.to_named(&robot);
    assert_eq!(named["panda_finger_joint2"], 0.03);
    // Jacobian of a point on the right finger w.r.t. finger_joint1: -hand_y (through the mimic).
    let jac = fwd.point_jacobian(
        &robot,
        &Point3::from(right),
        robot.link("panda_rightfinger").unwrap(),
        None,
    );
    assert_vec(
        "d right / d finger1",
        jac.column(7).into(),
        [-h, h, 0.0],
        1e-9,
    );
}
