//! Forward kinematics, mimic joints and Jacobians of the default robot, against hand-computed values.
//!
//! Arm geometry (WAM standard DH, T_i = Rz(q_i) Tz(d_i) Tx(a_i) Rx(alpha_i)):
//!   alpha = (-pi/2, pi/2, -pi/2, pi/2, -pi/2, pi/2, 0), a = (0, 0, 0.045, -0.045, 0, 0, 0),
//!   d = (0, 0, 0.55, 0, 0.3, 0, 0.0609); the joint frames of J3 and J5 are shifted 0.3 m and 0.2 m
//!   along their own z axes. Left mount: xyz (0, 0.30, 1.15), rpy (pi, 0, 0), so the mount frame is
//!   Rx(pi): x -> x, y -> -y, z -> -z.
//!
//! DH frames at q = 0, in the base frame (R_i = R_{i-1} Rx(alpha_i), o_i = o_{i-1} + R_{i-1} (a_i, 0, d_i)):
//!   F0: Rx(pi),            o0 = (0, 0.3, 1.15)         z0 = -z   (J1 axis)
//!   F1: Rx(pi) Rx(-pi/2) = Rx(pi/2),  o1 = o0           z1 = -y   (J2 axis)
//!   F2: Rx(pi/2) Rx(pi/2) = Rx(pi),   o2 = o1           z2 = -z   (J3 axis, J3 point = o2 + 0.3 z2)
//!   F3: Rx(pi) Rx(-pi/2) = Rx(pi/2),  o3 = o2 + Rx(pi)(0.045, 0, 0.55) = (0.045, 0.3, 0.6)   z3 = -y (J4)
//!   F4: Rx(pi),            o4 = o3 + Rx(pi/2)(-0.045, 0, 0) = (0, 0.3, 0.6)  z4 = -z (J5 point = o4 + 0.2 z4)
//!   F5: Rx(pi/2),          o5 = o4 + Rx(pi)(0, 0, 0.3) = (0, 0.3, 0.3)       z5 = -y (J6)
//!   F6: Rx(pi),            o6 = o5                                          z6 = -z (J7)
//!   palm (flange): o6 + Rx(pi)(0, 0, 0.0609) = (0, 0.3, 0.2391), orientation Rx(pi).

mod common;

use std::f64::consts::{FRAC_PI_2, PI};

use armpose_robot::{JointConfig, Robot, RobotError};
use common::{Lcg, assert_point, assert_vec, config_deg, dual_wam, random_config};
use nalgebra::{Matrix3xX, Point3};

const TOL: f64 = 1e-6;

fn point(robot: &Robot, q: &JointConfig, joint: &str) -> Point3<f64> {
    let fwd = robot.forward(q).unwrap();
    fwd.joint_point(
        robot
            .joint(joint)
            .unwrap_or_else(|| panic!("no joint {joint}")),
    )
}

#[test]
fn zero_configuration_left_arm_hangs_down() {
    let robot = dual_wam();
    let q = JointConfig::zeros(&robot);
    let fwd = robot.forward(&q).unwrap();
    let p = |n: &str| fwd.joint_point(robot.joint(n).unwrap());
    // J1 = o0, J2 = o1 = o0.
    assert_point("left_j1", p("left_j1"), [0.0, 0.3, 1.15], TOL);
    assert_point("left_j2", p("left_j2"), [0.0, 0.3, 1.15], TOL);
    // J3 = o2 + 0.3 * (-z) = (0, 0.3, 1.15 - 0.3).
    assert_point("left_j3", p("left_j3"), [0.0, 0.3, 0.85], TOL);
    // J4 = o3 = (0 + 0.045, 0.3, 1.15 - 0.55).
    assert_point("left_j4", p("left_j4"), [0.045, 0.3, 0.6], TOL);
    // J5 = o4 + 0.2 * (-z) = (0, 0.3, 0.6 - 0.2).
    assert_point("left_j5", p("left_j5"), [0.0, 0.3, 0.4], TOL);
    // J6 = o5 = (0, 0.3, 0.6 - 0.3), J7 = o6 = o5.
    assert_point("left_j6", p("left_j6"), [0.0, 0.3, 0.3], TOL);
    assert_point("left_j7", p("left_j7"), [0.0, 0.3, 0.3], TOL);
    // Flange (palm link origin) = (0, 0.3, 0.3 - 0.0609).
    let palm = fwd.links[robot.link("left_palm_link").unwrap()];
    assert_point(
        "left palm",
        Point3::from(palm.translation.vector),
        [0.0, 0.3, 0.2391],
        TOL,
    );

    // Joint axes: z0..z6 above.
    let axis = |n: &str| fwd.joint_axis(&robot, robot.joint(n).unwrap());
    for (n, want) in [
        ("left_j1", [0.0, 0.0, -1.0]),
        ("left_j2", [0.0, -1.0, 0.0]),
        ("left_j3", [0.0, 0.0, -1.0]),
        ("left_j4", [0.0, -1.0, 0.0]),
        ("left_j5", [0.0, 0.0, -1.0]),
        ("left_j6", [0.0, -1.0, 0.0]),
        ("left_j7", [0.0, 0.0, -1.0]),
    ] {
        assert_vec(&format!("{n} axis"), axis(n), want, TOL);
    }

    // The right arm is the same arm on a mount at y = -0.30.
    assert_point("right_j4", p("right_j4"), [0.045, -0.3, 0.6], TOL);
    assert_point("right_j6", p("right_j6"), [0.0, -0.3, 0.3], TOL);
}

#[test]
fn left_j2_plus_90_points_the_arm_forward() {
    let robot = dual_wam();
    let q = config_deg(&robot, &[("left_j2", 90.0)]);
    // J2 turns +90 deg about its axis -y through (0, 0.3, 1.15): that is Ry(-90 deg),
    // which maps a vector (vx, vy, vz) relative to the pivot to (-vz, vy, vx).
    // J3: rel (0, 0, -0.3)      -> (0.3, 0, 0)      -> (0.3, 0.3, 1.15)
    // J4: rel (0.045, 0, -0.55) -> (0.55, 0, 0.045) -> (0.55, 0.3, 1.195)
    // J5: rel (0, 0, -0.75)     -> (0.75, 0, 0)     -> (0.75, 0.3, 1.15)
    // J6: rel (0, 0, -0.85)     -> (0.85, 0, 0)     -> (0.85, 0.3, 1.15)
    assert_point(
        "left_j2",
        point(&robot, &q, "left_j2"),
        [0.0, 0.3, 1.15],
        TOL,
    );
    assert_point(
        "left_j3",
        point(&robot, &q, "left_j3"),
        [0.3, 0.3, 1.15],
        TOL,
    );
    assert_point(
        "left_j4",
        point(&robot, &q, "left_j4"),
        [0.55, 0.3, 1.195],
        TOL,
    );
    assert_point(
        "left_j5",
        point(&robot, &q, "left_j5"),
        [0.75, 0.3, 1.15],
        TOL,
    );
    assert_point(
        "left_j6",
        point(&robot, &q, "left_j6"),
        [0.85, 0.3, 1.15],
        TOL,
    );
    assert_point(
        "left_j7",
        point(&robot, &q, "left_j7"),
        [0.85, 0.3, 1.15],
        TOL,
    );
    // The right arm did not move.
    assert_point(
        "right_j6",
        point(&robot, &q, "right_j6"),
        [0.0, -0.3, 0.3],
        TOL,
    );
}

#[test]
fn left_j4_plus_90_bends_the_forearm_forward() {
    let robot = dual_wam();
    let q = config_deg(&robot, &[("left_j4", 90.0)]);
    // J4 turns +90 deg about -y through the elbow (0.045, 0.3, 0.6): (vx, vy, vz) -> (-vz, vy, vx).
    // J5: rel (0 - 0.045, 0, 0.4 - 0.6) = (-0.045, 0, -0.2) -> (0.2, 0, -0.045) -> (0.245, 0.3, 0.555)
    // J6: rel (-0.045, 0, -0.3)                             -> (0.3, 0, -0.045) -> (0.345, 0.3, 0.555)
    assert_point(
        "left_j3",
        point(&robot, &q, "left_j3"),
        [0.0, 0.3, 0.85],
        TOL,
    );
    assert_point(
        "left_j4",
        point(&robot, &q, "left_j4"),
        [0.045, 0.3, 0.6],
        TOL,
    );
    assert_point(
        "left_j5",
        point(&robot, &q, "left_j5"),
        [0.245, 0.3, 0.555],
        TOL,
    );
    assert_point(
        "left_j6",
        point(&robot, &q, "left_j6"),
        [0.345, 0.3, 0.555],
        TOL,
    );
    assert_point(
        "left_j7",
        point(&robot, &q, "left_j7"),
        [0.345, 0.3, 0.555],
        TOL,
    );
}

#[test]
fn left_j1_turns_the_arm_about_the_vertical() {
    let robot = dual_wam();
    // J1 = +90 deg about -z through (0, 0.3, 1.15) is Rz(-90 deg): (vx, vy, vz) -> (vy, -vx, vz).
    // J4: rel (0.045, 0, -0.55) -> (0, -0.045, -0.55) -> (0, 0.255, 0.6). Points on the axis stay.
    let q = config_deg(&robot, &[("left_j1", 90.0)]);
    assert_point(
        "left_j3",
        point(&robot, &q, "left_j3"),
        [0.0, 0.3, 0.85],
        TOL,
    );
    assert_point(
        "left_j4",
        point(&robot, &q, "left_j4"),
        [0.0, 0.255, 0.6],
        TOL,
    );
    assert_point(
        "left_j6",
        point(&robot, &q, "left_j6"),
        [0.0, 0.3, 0.3],
        TOL,
    );

    // J1 = -90 deg and J2 = +90 deg: first the J2 result relative to the shoulder (as in
    // left_j2_plus_90_points_the_arm_forward), then J1's Rz(+90 deg): (vx, vy, vz) -> (-vy, vx, vz).
    // J4: (0.55, 0, 0.045) -> (0, 0.55, 0.045) -> (0, 0.85, 1.195)
    // J6: (0.85, 0, 0)     -> (0, 0.85, 0)     -> (0, 1.15, 1.15)   (the arm points out to the left)
    let q = config_deg(&robot, &[("left_j1", -90.0), ("left_j2", 90.0)]);
    assert_point(
        "left_j4",
        point(&robot, &q, "left_j4"),
        [0.0, 0.85, 1.195],
        TOL,
    );
    assert_point(
        "left_j6",
        point(&robot, &q, "left_j6"),
        [0.0, 1.15, 1.15],
        TOL,
    );
    // And J2's axis turned with J1: -y -> Rz(90)(0, -1, 0) = (1, 0, 0).
    let fwd = robot.forward(&q).unwrap();
    assert_vec(
        "left_j2 axis",
        fwd.joint_axis(&robot, robot.joint("left_j2").unwrap()),
        [1.0, 0.0, 0.0],
        TOL,
    );
}

#[test]
fn head_camera_optical_frame() {
    let robot = dual_wam();
    let cam = robot.camera_link.expect("the default robot has a camera");
    assert_eq!(robot.links[cam].name, "camera_optical");

    // Head geometry (generate.py): a mast fixed at (0, 0, 1.03) in the torso (= base), the pan joint
    // at (-0.45, 0, 0.03) on the mast, the tilt joint 0.6 above it, the camera 0.1 forward and 0.03 up
    // from the tilt axis. The tripwire below says which numbers the hand computation uses if the head
    // is moved again.
    let origin = |n: &str| {
        robot.joints[robot.joint(n).unwrap()]
            .origin
            .translation
            .vector
    };
    assert_vec(
        "head_mast_joint origin (update this test if the head moved)",
        origin("head_mast_joint"),
        [0.0, 0.0, 1.03],
        1e-12,
    );
    assert_vec(
        "head_pan origin (update this test if the head moved)",
        origin("head_pan"),
        [-0.45, 0.0, 0.03],
        1e-12,
    );
    assert_vec(
        "head_tilt origin (update this test if the head moved)",
        origin("head_tilt"),
        [0.0, 0.0, 0.6],
        1e-12,
    );
    assert_vec(
        "camera_joint origin (update this test if the head moved)",
        origin("camera_joint"),
        [0.1, 0.0, 0.03],
        1e-12,
    );
    // Zero: camera at (-0.45 + 0.1, 0, 1.03 + 0.03 + 0.6 + 0.03) = (-0.35, 0, 1.69).
    // Optical rpy (-pi/2, 0, -pi/2): R = Rz(-pi/2) Rx(-pi/2):
    //   z: Rx(-pi/2) z = (0, 1, 0), Rz(-pi/2) (0, 1, 0) = (1, 0, 0)
    //   x: Rx(-pi/2) x = x,         Rz(-pi/2) (1, 0, 0) = (0, -1, 0)
    //   y: Rx(-pi/2) y = (0, 0, -1), unchanged by Rz
    let fwd = robot.forward(&JointConfig::zeros(&robot)).unwrap();
    let t = fwd.links[cam];
    let r = t.rotation.to_rotation_matrix();
    assert_point(
        "camera origin",
        Point3::from(t.translation.vector),
        [-0.35, 0.0, 1.69],
        TOL,
    );
    assert_vec(
        "optical x",
        r.matrix().column(0).into(),
        [0.0, -1.0, 0.0],
        TOL,
    );
    assert_vec(
        "optical y",
        r.matrix().column(1).into(),
        [0.0, 0.0, -1.0],
        TOL,
    );
    assert_vec(
        "optical z",
        r.matrix().column(2).into(),
        [1.0, 0.0, 0.0],
        TOL,
    );

    // The left elbow (0.045, 0.3, 0.6) seen from the camera: rel = (0.395, 0.3, -1.09);
    // camera x = rel . (0,-1,0) = -0.3, y = rel . (0,0,-1) = 1.09, z = rel . (1,0,0) = 0.395.
    let elbow_cam = t.inverse() * fwd.joint_point(robot.joint("left_j4").unwrap());
    assert_point("left elbow in camera", elbow_cam, [-0.3, 1.09, 0.395], TOL);

    // Tilt +30 deg about +y (Ry(30 deg): x -> (cos 30, 0, -sin 30)): looks forward and down.
    // Camera offset (0.1, 0, 0.03) from the tilt axis at (-0.45, 0, 1.66) becomes
    // (0.1 cos30 + 0.03 sin30, 0, -0.1 sin30 + 0.03 cos30) = (0.1016025, 0, -0.0240192).
    let q = config_deg(&robot, &[("head_tilt", 30.0)]);
    let t = robot.forward(&q).unwrap().links[cam];
    let r = t.rotation.to_rotation_matrix();
    let (s, c) = (30f64.to_radians().sin(), 30f64.to_radians().cos());
    assert_vec(
        "tilted optical z",
        r.matrix().column(2).into(),
        [c, 0.0, -s],
        TOL,
    );
    assert_vec(
        "tilted optical x",
        r.matrix().column(0).into(),
        [0.0, -1.0, 0.0],
        TOL,
    );
    // y = z x x = (c, 0, -s) x (0, -1, 0) = (-s, 0, -c)
    assert_vec(
        "tilted optical y",
        r.matrix().column(1).into(),
        [-s, 0.0, -c],
        TOL,
    );
    assert_point(
        "tilted camera origin",
        Point3::from(t.translation.vector),
        [-0.45 + 0.1016025, 0.0, 1.66 - 0.0240192],
        1e-6,
    );

    // Pan +30 deg about +z turns the view to the left: z = (cos 30, sin 30, 0).
    // Camera offset from the pan axis at (-0.45, 0, 1.06): (0.1, 0, 0.63) -> (0.1 cos30, 0.1 sin30, 0.63).
    let q = config_deg(&robot, &[("head_pan", 30.0)]);
    let t = robot.forward(&q).unwrap().links[cam];
    let r = t.rotation.to_rotation_matrix();
    assert_vec(
        "panned optical z",
        r.matrix().column(2).into(),
        [c, s, 0.0],
        TOL,
    );
    assert_point(
        "panned camera origin",
        Point3::from(t.translation.vector),
        [-0.45 + 0.1 * c, 0.1 * s, 1.69],
        TOL,
    );
}

#[test]
fn mimic_joints_follow_their_targets() {
    let robot = dual_wam();
    // Mimic table as in generate.py: distal = prox / 3, f2_spread = -f1_spread.
    for side in ["left", "right"] {
        for f in ["f1", "f2", "f3"] {
            let dist = &robot.joints[robot.joint(&format!("{side}_{f}_dist")).unwrap()];
            let m = dist
                .mimic
                .unwrap_or_else(|| panic!("{} should be a mimic", dist.name));
            assert_eq!(robot.joints[m.target].name, format!("{side}_{f}_prox"));
            assert!(
                (m.multiplier - 1.0 / 3.0).abs() < 1e-9,
                "{}: multiplier {}",
                dist.name,
                m.multiplier
            );
            assert_eq!(m.offset, 0.0);
            assert!(!dist.is_actuated());
        }
        let f2 = &robot.joints[robot.joint(&format!("{side}_f2_spread")).unwrap()];
        let m = f2.mimic.expect("f2_spread is a mimic");
        assert_eq!(robot.joints[m.target].name, format!("{side}_f1_spread"));
        assert_eq!(m.multiplier, -1.0);
    }

    let q = config_deg(
        &robot,
        &[
            ("left_f1_spread", 60.0),
            ("left_f1_prox", 90.0),
            ("left_f2_prox", 45.0),
            ("left_f3_prox", 120.0),
            ("right_f1_spread", 30.0),
        ],
    );
    let named = q.to_named(&robot);
    let deg = |n: &str| {
        named
            .get(n)
            .unwrap_or_else(|| panic!("to_named lacks {n}"))
            .to_degrees()
    };
    let close = |n: &str, want: f64| {
        assert!(
            (deg(n) - want).abs() < 1e-6,
            "{n}: {} deg, want {want}",
            deg(n)
        )
    };
    close("left_f1_spread", 60.0);
    close("left_f2_spread", -60.0); // -1 x 60
    close("left_f1_dist", 30.0); // 90 / 3
    close("left_f2_dist", 15.0); // 45 / 3
    close("left_f3_dist", 40.0); // 120 / 3
    close("right_f2_spread", -30.0);
    close("right_f1_dist", 0.0);
    // Every moving joint is reported (30 arm/hand joints + 2 head joints), no fixed one.
    assert_eq!(named.len(), 32);
    assert!(!named.contains_key("left_palm_joint"));

    // Mimic joints cannot be set directly.
    let mut bad = std::collections::BTreeMap::new();
    bad.insert("left_f1_dist".to_string(), 0.1);
    assert!(matches!(
        JointConfig::from_named(&robot, &q, &bad),
        Err(RobotError::UnknownJoint(_))
    ));
    bad.clear();
    bad.insert("no_such_joint".to_string(), 0.1);
    assert!(
        matches!(JointConfig::from_named(&robot, &q, &bad), Err(RobotError::UnknownJoint(n)) if n == "no_such_joint")
    );
}

#[test]
fn spread_mimic_moves_the_fingers_symmetrically() {
    let robot = dual_wam();
    // Palm at (0, 0.3, 0.2391), orientation Rx(pi). Spread joints at palm (0.025, +-0.025, 0.09) with
    // yaw pi: base position (0.025, 0.3 -+ 0.025, 0.2391 - 0.09) = (0.025, 0.275 / 0.325, 0.1491),
    // orientation Rx(pi) Rz(pi) = Ry(pi): (x, y, z) -> (-x, y, -z).
    // Proximal joint at (0.02, 0, 0.02) in the knuckle link, i.e. Ry(pi) Rz(s) (0.02, 0, 0.02) from it.
    // s = 0:   (0.02, 0, 0.02) -> (-0.02, 0, -0.02): f1_prox = (0.005, 0.275, 0.1291), f2 = (0.005, 0.325, 0.1291)
    let q = JointConfig::zeros(&robot);
    assert_point(
        "left_f1_spread",
        point(&robot, &q, "left_f1_spread"),
        [0.025, 0.275, 0.1491],
        TOL,
    );
    assert_point(
        "left_f1_prox",
        point(&robot, &q, "left_f1_prox"),
        [0.005, 0.275, 0.1291],
        TOL,
    );
    assert_point(
        "left_f2_prox",
        point(&robot, &q, "left_f2_prox"),
        [0.005, 0.325, 0.1291],
        TOL,
    );
    // s1 = +90 deg, s2 = -90 deg (mimic):
    //   f1: Rz(90)(0.02, 0, 0.02) = (0, 0.02, 0.02)   -> Ry(pi) -> (0, 0.02, -0.02)  -> (0.025, 0.295, 0.1291)
    //   f2: Rz(-90)(0.02, 0, 0.02) = (0, -0.02, 0.02) -> Ry(pi) -> (0, -0.02, -0.02) -> (0.025, 0.305, 0.1291)
    let q = config_deg(&robot, &[("left_f1_spread", 90.0)]);
    assert_point(
        "left_f1_prox spread",
        point(&robot, &q, "left_f1_prox"),
        [0.025, 0.295, 0.1291],
        TOL,
    );
    assert_point(
        "left_f2_prox spread",
        point(&robot, &q, "left_f2_prox"),
        [0.025, 0.305, 0.1291],
        TOL,
    );
}

#[test]
fn fingers_close_towards_the_palm_centre() {
    let robot = dual_wam();
    // Fingers 1 and 2 sit on the palm's +x side, finger 3 (middle) on its -x side; closing
    // (positive proximal angle) must bring the tips together over the palm.
    // At zero the distal joints are 0.07 beyond the proximal ones along the palm normal (base -z):
    //   f1_dist = (0.005, 0.275, 0.1291 - 0.07) = (0.005, 0.275, 0.0591)
    //   f3_prox = palm + Rx(pi)(-0.03, 0, 0.09) = (-0.03, 0.3, 0.1491), f3_dist = (-0.03, 0.3, 0.0791)
    let q = JointConfig::zeros(&robot);
    assert_point(
        "left_f1_dist",
        point(&robot, &q, "left_f1_dist"),
        [0.005, 0.275, 0.0591],
        TOL,
    );
    assert_point(
        "left_f3_prox",
        point(&robot, &q, "left_f3_prox"),
        [-0.03, 0.3, 0.1491],
        TOL,
    );
    assert_point(
        "left_f3_dist",
        point(&robot, &q, "left_f3_dist"),
        [-0.03, 0.3, 0.0791],
        TOL,
    );

    // Proximal = 90 deg: the proximal link lies along the palm, pointing at the other side.
    //   f1: from (0.005, 0.275, 0.1291), 0.07 towards palm -x = base -x: (-0.065, 0.275, 0.1291)
    //   f3: from (-0.03, 0.3, 0.1491),   0.07 towards palm +x = base +x: (0.04, 0.3, 0.1491)
    let q = config_deg(&robot, &[("left_f1_prox", 90.0), ("left_f3_prox", 90.0)]);
    assert_point(
        "left_f1_dist closed",
        point(&robot, &q, "left_f1_dist"),
        [-0.065, 0.275, 0.1291],
        TOL,
    );
    assert_point(
        "left_f3_dist closed",
        point(&robot, &q, "left_f3_dist"),
        [0.04, 0.3, 0.1491],
        TOL,
    );
    // The distal link turned a further 90 / 3 = 30 deg: 120 deg from the palm normal (base -z),
    // in the xz plane towards base +x for finger 3: (sin 120, 0, -cos 120) = (0.866025, 0, 0.5).
    let fwd = robot.forward(&q).unwrap();
    let link3 = fwd.links[robot.link("left_f3_link3").unwrap()];
    let z = link3.rotation * nalgebra::Vector3::z();
    assert_vec(
        "left_f3_link3 z",
        z,
        [(120f64).to_radians().sin(), 0.0, 0.5],
        TOL,
    );
}

#[test]
fn forward_refuses_a_configuration_of_the_wrong_length() {
    let robot = dual_wam();
    match robot.forward(&JointConfig(vec![0.0; 3])) {
        Err(RobotError::ConfigLength {
            expected: 24,
            got: 3,
        }) => {}
        other => panic!("expected ConfigLength, got {other:?}"),
    }
    // from_named with a short base configuration: an error, not an index panic in the library.
    let mut named = std::collections::BTreeMap::new();
    named.insert("left_j4".to_string(), 0.5);
    match JointConfig::from_named(&robot, &JointConfig(vec![0.0; 3]), &named) {
        Err(RobotError::ConfigLength {
            expected: 24,
            got: 3,
        }) => {}
        other => panic!("expected ConfigLength, got {other:?}"),
    }
}

#[test]
fn jacobian_column_at_zero_by_hand() {
    let robot = dual_wam();
    let fwd = robot.forward(&JointConfig::zeros(&robot)).unwrap();
    let elbow = robot.joint("left_j4").unwrap();
    let jac = fwd.joint_jacobian(&robot, elbow, None);
    let col = |n: &str| -> nalgebra::Vector3<f64> {
        jac.column(robot.actuated_index[robot.joint(n).unwrap()].unwrap())
            .into()
    };
    // d(J4)/d(q1) = axis1 x (J4 - J1) = (0, 0, -1) x (0.045, 0, -0.55) = (0, -0.045, 0)
    assert_vec("dJ4/dq1", col("left_j1"), [0.0, -0.045, 0.0], TOL);
    // d(J4)/d(q2) = (0, -1, 0) x (0.045, 0, -0.55) = ((-1)(-0.55) - 0, 0 - 0, 0 - (-1)(0.045)) = (0.55, 0, 0.045)
    assert_vec("dJ4/dq2", col("left_j2"), [0.55, 0.0, 0.045], TOL);
    // d(J4)/d(q3) = (0, 0, -1) x (J4 - J3) = (0, 0, -1) x (0.045, 0, -0.25) = (0, -0.045, 0)
    assert_vec("dJ4/dq3", col("left_j3"), [0.0, -0.045, 0.0], TOL);
    // The elbow joint does not move its own point, nor do distal, right-arm or head joints.
    for n in [
        "left_j4",
        "left_j5",
        "left_f1_prox",
        "right_j1",
        "head_pan",
        "head_tilt",
    ] {
        assert_vec(&format!("dJ4/d{n}"), col(n), [0.0; 3], 1e-12);
    }
}

/// Finite-difference Jacobian of joint `j`'s point, in the base frame or in `frame`'s frame.
fn numeric_jacobian(
    robot: &Robot,
    q: &JointConfig,
    j: usize,
    frame: Option<usize>,
    h: f64,
) -> Matrix3xX<f64> {
    let mut jac = Matrix3xX::zeros(robot.actuated.len());
    for i in 0..robot.actuated.len() {
        let at = |delta: f64| {
            let mut qq = q.clone();
            qq.0[i] += delta;
            let fwd = robot.forward(&qq).unwrap();
            let p = fwd.joint_point(j);
            match frame {
                Some(f) => fwd.links[f].inverse() * p,
                None => p,
            }
        };
        jac.set_column(i, &((at(h) - at(-h)) / (2.0 * h)));
    }
    jac
}

#[test]
fn joint_jacobians_match_finite_differences() {
    let robot = dual_wam();
    let cam = robot.camera_link.unwrap();
    let mut rng = Lcg(0x5eed_1234_abcd_0042);
    let col = |n: &str| robot.actuated_index[robot.joint(n).unwrap()].unwrap();
    for trial in 0..3 {
        let q = random_config(&robot, &mut rng);
        let fwd = robot.forward(&q).unwrap();
        for &j in &robot.parts.estimated {
            for frame in [None, Some(cam)] {
                let analytic = fwd.joint_jacobian(&robot, j, frame);
                let numeric = numeric_jacobian(&robot, &q, j, frame, 1e-6);
                assert_eq!(analytic.ncols(), robot.actuated.len());
                for i in 0..robot.actuated.len() {
                    let err = (analytic.column(i) - numeric.column(i)).norm();
                    assert!(
                        err < 1e-6,
                        "trial {trial}, point of {}, column {} ({}), frame {frame:?}: analytic {:?} numeric {:?}",
                        robot.joints[j].name,
                        i,
                        robot.joints[robot.actuated[i]].name,
                        analytic.column(i).as_slice(),
                        numeric.column(i).as_slice()
                    );
                }
            }
        }

        // The comparison above covers these; check they are not trivially zero.
        let f2_dist = robot.joint("left_f2_dist").unwrap();
        let jb = fwd.joint_jacobian(&robot, f2_dist, None);
        // f2_spread follows f1_spread (x -1): the f1_spread column moves f2's distal point.
        assert!(
            jb.column(col("left_f1_spread")).norm() > 1e-3,
            "f1_spread column of f2_dist is zero"
        );
        assert!(
            jb.column(col("left_f2_prox")).norm() > 1e-3,
            "f2_prox column of f2_dist is zero"
        );
        // Base frame: the head does not move an arm point; camera frame: it does.
        let elbow = robot.joint("left_j4").unwrap();
        let jb = fwd.joint_jacobian(&robot, elbow, None);
        let jc = fwd.joint_jacobian(&robot, elbow, Some(cam));
        assert!(jb.column(col("head_pan")).norm() < 1e-12);
        assert!(jc.column(col("head_pan")).norm() > 1e-2);
        assert!(jc.column(col("head_tilt")).norm() > 1e-2);
    }
}

#[test]
fn spread_jacobian_is_mirror_symmetric() {
    // With equal proximal angles the f2 finger is the mirror image of f1 in the palm's xz plane
    // (knuckles at palm y = +-0.025, yaw pi + s and pi - s, since f2_spread = -f1_spread), so in the
    // palm frame d(f2_dist)/d(s) = M d(f1_dist)/d(s) with M = diag(1, -1, 1).
    let robot = dual_wam();
    let q = config_deg(
        &robot,
        &[
            ("left_f1_spread", 40.0),
            ("left_f1_prox", 70.0),
            ("left_f2_prox", 70.0),
        ],
    );
    let fwd = robot.forward(&q).unwrap();
    let palm = robot.link("left_palm_link").unwrap();
    let s = robot.actuated_index[robot.joint("left_f1_spread").unwrap()].unwrap();
    let v1: nalgebra::Vector3<f64> = fwd
        .joint_jacobian(&robot, robot.joint("left_f1_dist").unwrap(), Some(palm))
        .column(s)
        .into();
    let v2: nalgebra::Vector3<f64> = fwd
        .joint_jacobian(&robot, robot.joint("left_f2_dist").unwrap(), Some(palm))
        .column(s)
        .into();
    assert!(v1.norm() > 1e-3);
    assert_vec(
        "f2 spread velocity in palm frame",
        v2,
        [v1.x, -v1.y, v1.z],
        1e-9,
    );
    // And the points themselves are mirror images.
    let p1 = fwd.links[palm].inverse() * fwd.joint_point(robot.joint("left_f1_dist").unwrap());
    let p2 = fwd.links[palm].inverse() * fwd.joint_point(robot.joint("left_f2_dist").unwrap());
    assert_point("f2 dist in palm frame", p2, [p1.x, -p1.y, p1.z], 1e-9);
}

#[test]
fn continuous_and_prismatic_motion() {
    // Not the default robot: a small chain with a continuous and a prismatic joint, by hand.
    let robot = Robot::from_text(
        "slider.urdf",
        r#"<robot name="slider">
  <link name="base"/><link name="turn"/><link name="carriage"/>
  <joint name="spin" type="continuous"><parent link="base"/><child link="turn"/>
    <origin xyz="0 0 1" rpy="0 0 0"/><axis xyz="0 0 1"/></joint>
  <joint name="slide" type="prismatic"><parent link="turn"/><child link="carriage"/>
    <origin xyz="0.5 0 0" rpy="0 0 0"/><axis xyz="1 0 0"/><limit lower="0" upper="0.3" effort="1" velocity="1"/></joint>
</robot>"#,
        None,
    )
    .unwrap();
    assert_eq!(robot.actuated_names(), ["spin", "slide"]);
    assert_eq!(robot.joints[robot.joint("spin").unwrap()].limits, (-PI, PI));
    // spin = 90 deg, slide = 0.2: carriage at Rz(90)(0.5 + 0.2, 0, 0) + (0, 0, 1) = (0, 0.7, 1).
    let q = JointConfig(vec![FRAC_PI_2, 0.2]);
    let fwd = robot.forward(&q).unwrap();
    let carriage = fwd.links[robot.link("carriage").unwrap()];
    assert_point(
        "carriage",
        Point3::from(carriage.translation.vector),
        [0.0, 0.7, 1.0],
        TOL,
    );
    // The slide joint's point (0.5 along the turned x) = (0, 0.5, 1); d(carriage)/d(slide) = (0, 1, 0),
    // d(carriage)/d(spin) = z x (0, 0.7, 0) = (-0.7, 0, 0).
    assert_point(
        "slide point",
        fwd.joint_point(robot.joint("slide").unwrap()),
        [0.0, 0.5, 1.0],
        TOL,
    );
    let jac = fwd.point_jacobian(
        &robot,
        &Point3::from(carriage.translation.vector),
        robot.link("carriage").unwrap(),
        None,
    );
    assert_vec("d/dspin", jac.column(0).into(), [-0.7, 0.0, 0.0], TOL);
    assert_vec("d/dslide", jac.column(1).into(), [0.0, 1.0, 0.0], TOL);
    // mid_range: continuous (-pi, pi) -> 0, prismatic (0, 0.3) -> 0.15.
    let mid = JointConfig::mid_range(&robot);
    assert!(
        (mid.0[0]).abs() < 1e-12 && (mid.0[1] - 0.15).abs() < 1e-12,
        "{mid:?}"
    );
    let mut over = JointConfig(vec![4.0, 0.5]);
    over.clamp_to_limits(&robot);
    assert_eq!(over.0, vec![PI, 0.3]);
}

#[test]
fn bones_link_the_estimated_joints_at_lengths_every_pose_keeps() {
    let robot = dual_wam();
    let bones = robot.estimated_bones();
    let name = |i: usize| robot.joints[robot.parts.estimated[i]].name.as_str();
    let bone = |p: &str, c: &str| {
        bones
            .iter()
            .find(|b| name(b.parent) == p && name(b.child) == c)
            .copied()
            .unwrap_or_else(|| panic!("no bone {p} -> {c} in {bones:?}"))
    };
    // J3's point (0, 0.3, 0.85) to J4's (0.045, 0.3, 0.6), J5's (0, 0.3, 0.4) to J6's (0, 0.3, 0.3).
    assert!((bone("left_j3", "left_j4").length_m - 0.045f64.hypot(0.25)).abs() < TOL);
    assert!((bone("right_j5", "right_j6").length_m - 0.1).abs() < TOL);
    assert!(bone("left_j6", "left_j7").length_m.abs() < TOL);
    bone("left_f1_prox", "left_f1_dist");
    // Above J1 the nearest moving joints are not estimated (none, or the head's).
    assert!(bones.iter().all(|b| !name(b.child).ends_with("_j1")));
    assert_eq!(
        bones
            .iter()
            .filter(|b| name(b.child).starts_with("left_"))
            .count(),
        14
    );
    let mut rng = Lcg(7);
    for _ in 0..20 {
        let fk = robot.forward(&random_config(&robot, &mut rng)).unwrap();
        for b in &bones {
            let (p, c) = (
                robot.parts.estimated[b.parent],
                robot.parts.estimated[b.child],
            );
            let d = (fk.joint_point(c) - fk.joint_point(p)).norm();
            assert!((d - b.length_m).abs() < TOL, "{b:?}: {d}");
        }
    }
}

#[test]
fn no_bone_spans_a_prismatic_joint() {
    // spin (continuous) -> slide (prismatic) -> tilt (revolute): the slide's distance to spin's
    // point stays, tilt's distance to slide's point changes with the slide.
    let robot = Robot::from_text(
        "slider.urdf",
        r#"<robot name="slider">
  <link name="base"/><link name="turn"/><link name="carriage"/><link name="head"/>
  <joint name="spin" type="continuous"><parent link="base"/><child link="turn"/>
    <origin xyz="0 0 1" rpy="0 0 0"/><axis xyz="0 0 1"/></joint>
  <joint name="slide" type="prismatic"><parent link="turn"/><child link="carriage"/>
    <origin xyz="0.5 0 0" rpy="0 0 0"/><axis xyz="1 0 0"/><limit lower="0" upper="0.3" effort="1" velocity="1"/></joint>
  <joint name="tilt" type="revolute"><parent link="carriage"/><child link="head"/>
    <origin xyz="0.1 0 0" rpy="0 0 0"/><axis xyz="0 1 0"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
</robot>"#,
        None,
    )
    .unwrap();
    let names = robot.estimated_names();
    assert_eq!(names, ["spin", "slide", "tilt"]);
    let bones = robot.estimated_bones();
    assert_eq!(bones.len(), 1, "{bones:?}");
    assert_eq!((bones[0].parent, bones[0].child), (0, 1));
    assert!((bones[0].length_m - 0.5).abs() < TOL);
}
