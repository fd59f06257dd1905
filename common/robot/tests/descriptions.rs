//! The part table of the default robot, description errors, and the table hash.

mod common;

use std::collections::BTreeSet;
use std::path::Path;

use armpose_robot::{PartTable, Robot, RobotError, label};
use common::{dual_wam, dual_wam_dir};

fn names(robot: &Robot, ids: &[usize]) -> BTreeSet<String> {
    ids.iter().map(|&j| robot.joints[j].name.clone()).collect()
}

fn set(items: &[&str]) -> BTreeSet<String> {
    items.iter().map(|s| s.to_string()).collect()
}

fn part<'a>(robot: &'a Robot, name: &str) -> &'a armpose_robot::Part {
    robot
        .parts
        .parts
        .iter()
        .find(|p| p.name == name)
        .unwrap_or_else(|| panic!("no part {name}"))
}

#[test]
fn default_robot_counts() {
    let robot = dual_wam();
    assert_eq!(robot.name, "dual_wam");
    // 7 parts per arm: upper arm, forearm, lower wrist, upper wrist, three fingers.
    assert_eq!(robot.parts.parts.len(), 14);
    // Per arm: 7 arm joints + 2 spread + 3 proximal + 3 distal = 15, so 30; the head is not estimated.
    assert_eq!(robot.parts.estimated.len(), 30);
    assert!(!names(&robot, &robot.parts.estimated).contains("head_pan"));
    assert!(!names(&robot, &robot.parts.estimated).contains("head_tilt"));
    // Actuated: per arm 7 + 1 spread (f2 mimics f1) + 3 proximal (distal mimic) = 11, so 22, + 2 head = 24.
    assert_eq!(robot.actuated.len(), 24);
    assert_eq!(
        robot
            .actuated_names()
            .iter()
            .filter(|n| n.starts_with("head_"))
            .count(),
        2
    );
    assert_eq!(robot.camera_link, robot.link("camera_optical"));
    assert!(robot.camera_link.is_some());
    // Estimated joints are in URDF order.
    let mut sorted = robot.parts.estimated.clone();
    sorted.sort_unstable();
    assert_eq!(sorted, robot.parts.estimated);
    // Roles from the description.
    assert_eq!(
        names(&robot, &robot.parts.roles["elbow"]),
        set(&["left_j4", "right_j4"])
    );
    assert_eq!(robot.parts.roles.len(), 4);
    // The arm joints whose angle errors eval pools: J1-J7 of both arms.
    let arm = names(&robot, &robot.parts.roles["arm"]);
    assert_eq!(arm.len(), 14);
    assert!(arm.contains("left_j1") && arm.contains("right_j7"));
    // Synthetic-data hints: six head poses.
    assert_eq!(robot.synth_hints.camera_poses.len(), 6);
    // Motion ranges are narrower than the joints' limits, and name actuated joints.
    assert!(!robot.synth_hints.motion_ranges_deg.is_empty());
    for (name, [lo, hi]) in &robot.synth_hints.motion_ranges_deg {
        let j = &robot.joints[robot.joint(name).unwrap()];
        assert!(j.is_actuated(), "{name}");
        assert!(
            lo < hi && lo.to_radians() >= j.limits.0 && hi.to_radians() <= j.limits.1,
            "{name}: [{lo}, {hi}] deg vs {:?} rad",
            j.limits
        );
    }
}

#[test]
fn part_labels() {
    let robot = dual_wam();
    let t = &robot.parts;
    // Part k has label 3 + k; the order is the description's.
    assert_eq!(t.parts[0].name, "left_upper_arm");
    assert_eq!(t.parts[1].name, "left_forearm");
    assert_eq!(t.link_label(robot.link("left_forearm_link").unwrap()), 4);
    assert_eq!(
        t.link_label(robot.link("left_inner_upper_arm_link").unwrap()),
        label::FIRST_PART
    );
    assert_eq!(PartTable::part_label(13), 16);
    assert_eq!(t.link_label(robot.link("right_f2_link3").unwrap()), 16);
    // Links in no part are static robot, not background.
    for l in [
        "base_link",
        "torso",
        "left_arm_mount",
        "head_tilt_link",
        "camera_optical",
    ] {
        assert_eq!(
            t.link_label(robot.link(l).unwrap()),
            label::ROBOT_STATIC,
            "{l}"
        );
    }
    // Each joint's part is its child's.
    assert_eq!(t.joint_part[robot.joint("left_j4").unwrap()], Some(1));
    assert_eq!(t.joint_part[robot.joint("head_pan").unwrap()], None);
}

#[test]
fn votes_for_own_and_neighbouring_joints() {
    let robot = dual_wam();
    // The forearm (child of J4) neighbours the upper arm (J1..J3's links, via J4) and the lower
    // wrist (via J5); J6, J7 and the fingers are further away.
    assert_eq!(
        names(&robot, &part(&robot, "left_forearm").votes_for),
        set(&["left_j1", "left_j2", "left_j3", "left_j4", "left_j5"])
    );
    // The upper arm: own J1..J3 and the forearm's J4; it has no part above it.
    assert_eq!(
        names(&robot, &part(&robot, "left_upper_arm").votes_for),
        set(&["left_j1", "left_j2", "left_j3", "left_j4"])
    );
    // The middle finger: own prox + dist, and the upper wrist's J6, J7 (the palm joint is fixed).
    assert_eq!(
        names(&robot, &part(&robot, "left_finger_middle").votes_for),
        set(&["left_f3_prox", "left_f3_dist", "left_j6", "left_j7"])
    );
    // The upper wrist: J6, J7, the lower wrist's J5, and all three fingers' joints.
    assert_eq!(
        names(&robot, &part(&robot, "left_upper_wrist").votes_for),
        set(&[
            "left_j5",
            "left_j6",
            "left_j7",
            "left_f1_spread",
            "left_f1_prox",
            "left_f1_dist",
            "left_f2_spread",
            "left_f2_prox",
            "left_f2_dist",
            "left_f3_prox",
            "left_f3_dist",
        ])
    );
    // No part votes for the other arm.
    for p in &robot.parts.parts {
        let side = if p.name.starts_with("left") {
            "left"
        } else {
            "right"
        };
        for n in names(&robot, &p.votes_for) {
            assert!(n.starts_with(side), "part {} votes for {n}", p.name);
        }
    }
}

/// Writes a one-joint robot and a description into `dir`.
fn tiny_robot(dir: &Path, description: &str) -> std::path::PathBuf {
    std::fs::write(
        dir.join("tiny.urdf"),
        r#"<robot name="tiny"><link name="base"/><link name="arm"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="arm"/><axis xyz="0 0 1"/>
    <limit lower="-1" upper="1" effort="1" velocity="1"/></joint></robot>"#,
    )
    .unwrap();
    let desc = dir.join("armpose.toml");
    std::fs::write(&desc, format!("urdf = \"tiny.urdf\"\n{description}")).unwrap();
    desc
}

fn description_error(dir: &Path, description: &str, needle: &str) {
    let desc = tiny_robot(dir, description);
    match Robot::load(dir) {
        Err(e @ RobotError::Description { .. }) => {
            let RobotError::Description { path, .. } = &e else {
                unreachable!()
            };
            assert_eq!(path, &desc);
            let msg = e.to_string();
            assert!(
                msg.contains(&desc.display().to_string()),
                "message does not name the file: {msg}"
            );
            assert!(
                msg.contains(needle),
                "message does not name '{needle}': {msg}"
            );
        }
        other => panic!("expected a Description error for {description:?}, got {other:?}"),
    }
}

#[test]
fn description_errors_name_the_file_and_the_element() {
    let dir = tempfile::tempdir().unwrap();
    description_error(
        dir.path(),
        "[[part]]\nname = \"p\"\nlinks = [\"no_such_link\"]\n",
        "no_such_link",
    );
    description_error(dir.path(), "camera_link = \"lens\"\n", "lens");
    description_error(dir.path(), "not_estimated = [\"j9\"]\n", "j9");
    description_error(dir.path(), "[roles]\nelbow = [\"j7\"]\n", "j7");
    description_error(
        dir.path(),
        "[[part]]\nname = \"p\"\nlinks = [\"arm\"]\n[[part]]\nname = \"q\"\nlinks = [\"arm\"]\n",
        "arm",
    );
    description_error(
        dir.path(),
        "[[part]]\nname = \"p\"\nlinks = [\"arm\"]\nvotes_for = [\"ghost\"]\n",
        "ghost",
    );
    description_error(
        dir.path(),
        "[synth.motion_ranges_deg]\nelbow9 = [0.0, 1.0]\n",
        "elbow9",
    );
    // Not valid TOML for a description: an unknown key.
    description_error(dir.path(), "colour = \"red\"\n", "colour");
}

#[test]
fn description_beside_a_urdf_applies_when_loading_the_urdf() {
    let dir = tempfile::tempdir().unwrap();
    tiny_robot(
        dir.path(),
        "[[part]]\nname = \"whole_arm\"\nlinks = [\"arm\"]\n",
    );
    for path in [
        dir.path().to_path_buf(),
        dir.path().join("armpose.toml"),
        dir.path().join("tiny.urdf"),
    ] {
        let robot = Robot::load(&path).unwrap();
        assert_eq!(robot.parts.parts.len(), 1, "{}", path.display());
        assert_eq!(robot.parts.parts[0].name, "whole_arm");
        assert_eq!(names(&robot, &robot.parts.estimated), set(&["j1"]));
    }
    let a = Robot::load(dir.path()).unwrap().table_hash();
    let b = Robot::load(dir.path().join("tiny.urdf"))
        .unwrap()
        .table_hash();
    assert_eq!(a, b);
}

#[test]
fn default_robot_loads_the_same_from_each_path() {
    let dir = dual_wam_dir();
    let h = dual_wam().table_hash();
    assert_eq!(
        Robot::load(dir.join("armpose.toml")).unwrap().table_hash(),
        h
    );
    assert_eq!(
        Robot::load(dir.join("dual_wam.urdf")).unwrap().table_hash(),
        h
    );
}

#[test]
fn table_hash_is_stable_and_tracks_the_table() {
    let a = dual_wam();
    let b = dual_wam();
    let h = a.table_hash();
    assert_eq!(h.len(), 64);
    assert!(
        h.chars()
            .all(|c| c.is_ascii_hexdigit() && !c.is_ascii_uppercase()),
        "{h}"
    );
    assert_eq!(h, b.table_hash());
    // The canonical text holds the joints and parts it claims to.
    let text = armpose_robot::hash::canonical_table(&a);
    assert!(
        text.contains(
            "joint left_j4 revolute axis 0.000000 0.000000 1.000000 limits -0.872665 3.141593"
        ),
        "{text}"
    );
    assert!(
        text.contains("mimic left_f1_spread -1.000000 0.000000"),
        "{text}"
    );

    // The same files elsewhere: same hash (the path is not part of the table).
    let src = dual_wam_dir();
    let urdf = std::fs::read_to_string(src.join("dual_wam.urdf")).unwrap();
    let desc = std::fs::read_to_string(src.join("armpose.toml")).unwrap();
    let copy = tempfile::tempdir().unwrap();
    std::fs::write(copy.path().join("dual_wam.urdf"), &urdf).unwrap();
    std::fs::write(copy.path().join("armpose.toml"), &desc).unwrap();
    assert_eq!(Robot::load(copy.path()).unwrap().table_hash(), h);

    // One joint limit changed (left_j4's upper limit, 180 deg -> 170 deg): a different hash.
    let old = r#"<limit lower="-0.872665" upper="3.141593""#;
    assert_eq!(
        urdf.matches(old).count(),
        2,
        "left_j4 and right_j4 carry this limit"
    );
    let changed = urdf.replacen(old, r#"<limit lower="-0.872665" upper="2.967060""#, 1);
    let other = tempfile::tempdir().unwrap();
    std::fs::write(other.path().join("dual_wam.urdf"), &changed).unwrap();
    std::fs::write(other.path().join("armpose.toml"), &desc).unwrap();
    let moved = Robot::load(other.path()).unwrap();
    assert!(
        (moved.joints[moved.joint("left_j4").unwrap()].limits.1 - 170f64.to_radians()).abs() < 1e-6
    );
    assert_ne!(moved.table_hash(), h);

    // A different part table (one part fewer): a different hash.
    let fewer = desc.replace("[[part]]\nname = \"right_finger_right\"\nlinks = [\"right_f2_link1\", \"right_f2_link2\", \"right_f2_link3\"]\n", "");
    assert_ne!(fewer, desc);
    std::fs::write(other.path().join("dual_wam.urdf"), &urdf).unwrap();
    std::fs::write(other.path().join("armpose.toml"), &fewer).unwrap();
    let fewer_robot = Robot::load(other.path()).unwrap();
    assert_eq!(fewer_robot.parts.parts.len(), 13);
    assert_ne!(fewer_robot.table_hash(), h);
}

#[test]
fn from_text_matches_loading_from_disk() {
    let dir = dual_wam_dir();
    let urdf = std::fs::read_to_string(dir.join("dual_wam.urdf")).unwrap();
    let desc = std::fs::read_to_string(dir.join("armpose.toml")).unwrap();
    let robot = Robot::from_text("models/dual_wam", &urdf, Some(&desc)).unwrap();
    assert_eq!(robot.table_hash(), dual_wam().table_hash());
    assert_eq!(robot.urdf_path, Path::new("models/dual_wam/dual_wam.urdf"));
    assert_eq!(robot.parts.parts.len(), 14);
    // Without a description: the default table (one part per moving joint, all moving joints estimated).
    let bare = Robot::from_text("models/dual_wam", &urdf, None).unwrap();
    assert_eq!(bare.parts.estimated.len(), 32);
    assert!(bare.camera_link.is_none());
    // Errors name the source.
    match Robot::from_text(
        "embedded/bot",
        &urdf,
        Some("urdf = \"dual_wam.urdf\"\ncamera_link = \"nowhere\"\n"),
    ) {
        Err(e @ RobotError::Description { .. }) => {
            let msg = e.to_string();
            assert!(
                msg.contains("embedded/bot/armpose.toml") && msg.contains("nowhere"),
                "{msg}"
            );
        }
        other => panic!("expected a Description error, got {other:?}"),
    }
    match Robot::from_text(
        "embedded/bot",
        "<robot name=\"x\"><link name=\"a\"></robot>",
        None,
    ) {
        Err(e @ RobotError::Urdf { .. }) => {
            assert!(e.to_string().contains("embedded/bot/robot.urdf"), "{e}")
        }
        other => panic!("expected a Urdf error, got {other:?}"),
    }
}
