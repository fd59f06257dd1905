//! Broken URDFs give a typed error that names the file and the element at fault, never a panic.

use std::path::{Path, PathBuf};

use armpose_robot::{Robot, RobotError};

/// Writes `body` inside `<robot name="t">...</robot>` to `<dir>/<name>` and returns the path.
fn write_urdf(dir: &Path, name: &str, body: &str) -> PathBuf {
    let path = dir.join(name);
    std::fs::write(
        &path,
        format!("<?xml version=\"1.0\"?>\n<robot name=\"t\">\n{body}\n</robot>\n"),
    )
    .unwrap();
    path
}

const LIMIT: &str = r#"<limit lower="-1" upper="1" effort="1" velocity="1"/>"#;

fn revolute(name: &str, parent: &str, child: &str) -> String {
    format!(
        r#"<joint name="{name}" type="revolute"><parent link="{parent}"/><child link="{child}"/><axis xyz="0 0 1"/>{LIMIT}</joint>"#
    )
}

/// Loads and expects an error; returns it with its Display text, which must name the file.
fn load_err(path: &Path) -> (RobotError, String) {
    match Robot::load(path) {
        Ok(r) => panic!(
            "{} loaded ({} links) but should not",
            path.display(),
            r.links.len()
        ),
        Err(e) => {
            let msg = e.to_string();
            assert!(
                msg.contains(&path.display().to_string()),
                "message does not name the file {}: {msg}",
                path.display()
            );
            (e, msg)
        }
    }
}

#[test]
fn missing_mesh_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_urdf(
        dir.path(),
        "mesh.urdf",
        r#"<link name="base"><visual><geometry><mesh filename="meshes/not_there.stl"/></geometry></visual></link>"#,
    );
    let (e, msg) = load_err(&path);
    match &e {
        RobotError::MeshNotFound {
            urdf,
            link,
            uri,
            tried,
        } => {
            assert_eq!(urdf, &path);
            assert_eq!(link, "base");
            assert_eq!(uri, "meshes/not_there.stl");
            assert_eq!(tried, &vec![dir.path().join("meshes/not_there.stl")]);
        }
        other => panic!("expected MeshNotFound, got {other:?}"),
    }
    assert!(
        msg.contains("'base'") && msg.contains("meshes/not_there.stl"),
        "{msg}"
    );
}

#[test]
fn missing_package_mesh_lists_the_places_tried() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_urdf(
        dir.path(),
        "pkg.urdf",
        r#"<link name="base"><visual><geometry><mesh filename="package://my_robot/meshes/base.dae"/></geometry></visual></link>"#,
    );
    let (e, msg) = load_err(&path);
    let RobotError::MeshNotFound {
        link, uri, tried, ..
    } = &e
    else {
        panic!("expected MeshNotFound, got {e:?}")
    };
    assert_eq!(link, "base");
    assert_eq!(uri, "package://my_robot/meshes/base.dae");
    // The URDF's own folder is among the candidates (as <dir>/my_robot/meshes/base.dae).
    assert!(
        tried.contains(&dir.path().join("my_robot/meshes/base.dae")),
        "{tried:?}"
    );
    assert!(msg.contains("package://my_robot/meshes/base.dae"), "{msg}");
}

#[test]
fn unreadable_mesh_file_is_an_error_not_a_panic() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("empty.stl"), b"").unwrap();
    std::fs::write(dir.path().join("cloud.ply"), b"ply\n").unwrap();
    for file in ["empty.stl", "cloud.ply"] {
        let path = write_urdf(
            dir.path(),
            "bad_mesh.urdf",
            &format!(
                r#"<link name="base"><visual><geometry><mesh filename="{file}"/></geometry></visual></link>"#
            ),
        );
        let (e, msg) = load_err(&path);
        let RobotError::MeshLoad {
            link, path: mesh, ..
        } = &e
        else {
            panic!("{file}: expected MeshLoad, got {e:?}")
        };
        assert_eq!(link, "base");
        assert_eq!(mesh, &dir.path().join(file));
        assert!(msg.contains(file), "{msg}");
    }
}

#[test]
fn unknown_joint_type() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_urdf(
        dir.path(),
        "type.urdf",
        r#"<link name="a"/><link name="b"/>
           <joint name="hinge1" type="hinge"><parent link="a"/><child link="b"/></joint>"#,
    );
    let (e, msg) = load_err(&path);
    match &e {
        RobotError::UnknownJointType { joint, kind, .. } => {
            assert_eq!(joint, "hinge1");
            assert_eq!(kind, "hinge");
        }
        other => panic!("expected UnknownJointType, got {other:?}"),
    }
    assert!(msg.contains("'hinge1'") && msg.contains("'hinge'"), "{msg}");
}

#[test]
fn unsupported_joint_type() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_urdf(
        dir.path(),
        "float.urdf",
        r#"<link name="a"/><link name="b"/>
           <joint name="free" type="floating"><parent link="a"/><child link="b"/></joint>"#,
    );
    let (e, msg) = load_err(&path);
    assert!(
        matches!(&e, RobotError::UnsupportedJointType { joint, kind, .. } if joint == "free" && kind == "floating"),
        "{e:?}"
    );
    assert!(msg.contains("'free'"), "{msg}");
}

#[test]
fn joint_naming_an_unknown_link() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_urdf(
        dir.path(),
        "link.urdf",
        &format!(r#"<link name="a"/>{}"#, revolute("j1", "a", "ghost")),
    );
    let (e, msg) = load_err(&path);
    match &e {
        RobotError::UnknownLink {
            joint, role, link, ..
        } => {
            assert_eq!(joint, "j1");
            assert_eq!(*role, "child");
            assert_eq!(link, "ghost");
        }
        other => panic!("expected UnknownLink, got {other:?}"),
    }
    assert!(msg.contains("'j1'") && msg.contains("'ghost'"), "{msg}");

    let path = write_urdf(
        dir.path(),
        "link2.urdf",
        &format!(r#"<link name="b"/>{}"#, revolute("j2", "nobody", "b")),
    );
    let (e, _) = load_err(&path);
    assert!(
        matches!(&e, RobotError::UnknownLink { role: "parent", link, .. } if link == "nobody"),
        "{e:?}"
    );
}

#[test]
fn two_roots() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_urdf(
        dir.path(),
        "roots.urdf",
        &format!(
            r#"<link name="a"/><link name="b"/><link name="island"/>{}"#,
            revolute("j1", "a", "b")
        ),
    );
    let (e, msg) = load_err(&path);
    match &e {
        RobotError::Roots { roots, .. } => {
            assert_eq!(roots, &vec!["a".to_string(), "island".to_string()])
        }
        other => panic!("expected Roots, got {other:?}"),
    }
    assert!(msg.contains("a, island"), "{msg}");
}

#[test]
fn link_with_two_parents() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_urdf(
        dir.path(),
        "two_parents.urdf",
        &format!(
            r#"<link name="a"/><link name="b"/><link name="c"/>{}{}{}"#,
            revolute("j1", "a", "b"),
            revolute("j2", "a", "c"),
            revolute("j3", "b", "c")
        ),
    );
    let (e, msg) = load_err(&path);
    assert!(
        matches!(&e, RobotError::TwoParents { link, first, second, .. } if link == "c" && first == "j2" && second == "j3"),
        "{e:?}"
    );
    assert!(msg.contains("'c'"), "{msg}");
}

#[test]
fn cycle() {
    let dir = tempfile::tempdir().unwrap();
    // A cycle beside a proper root: root -> a, and b <-> c, which the root cannot reach.
    let path = write_urdf(
        dir.path(),
        "cycle.urdf",
        &format!(
            r#"<link name="root"/><link name="a"/><link name="b"/><link name="c"/>{}{}{}"#,
            revolute("j1", "root", "a"),
            revolute("j2", "b", "c"),
            revolute("j3", "c", "b")
        ),
    );
    let (e, msg) = load_err(&path);
    assert!(
        matches!(&e, RobotError::Cycle { link, .. } if link == "b" || link == "c"),
        "{e:?}"
    );
    assert!(msg.contains("cycle"), "{msg}");

    // A cycle through every link: no root at all.
    let path = write_urdf(
        dir.path(),
        "loop.urdf",
        &format!(
            r#"<link name="a"/><link name="b"/>{}{}"#,
            revolute("j1", "a", "b"),
            revolute("j2", "b", "a")
        ),
    );
    let (e, _) = load_err(&path);
    assert!(
        matches!(&e, RobotError::Cycle { link, .. } if link == "a" || link == "b"),
        "{e:?}"
    );
}

#[test]
fn mimic_of_an_unknown_joint() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_urdf(
        dir.path(),
        "mimic.urdf",
        &format!(
            r#"<link name="a"/><link name="b"/><link name="c"/>{}
               <joint name="follower" type="revolute"><parent link="b"/><child link="c"/><axis xyz="0 0 1"/>{LIMIT}
                 <mimic joint="leader" multiplier="2"/></joint>"#,
            revolute("j1", "a", "b")
        ),
    );
    let (e, msg) = load_err(&path);
    assert!(
        matches!(&e, RobotError::UnknownMimic { joint, target, .. } if joint == "follower" && target == "leader"),
        "{e:?}"
    );
    assert!(
        msg.contains("'follower'") && msg.contains("'leader'"),
        "{msg}"
    );
}

#[test]
fn mimic_of_a_mimic_or_a_fixed_joint() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_urdf(
        dir.path(),
        "chain_mimic.urdf",
        &format!(
            r#"<link name="a"/><link name="b"/><link name="c"/><link name="d"/>{}
               <joint name="m1" type="revolute"><parent link="b"/><child link="c"/><axis xyz="0 0 1"/>{LIMIT}<mimic joint="j1"/></joint>
               <joint name="m2" type="revolute"><parent link="c"/><child link="d"/><axis xyz="0 0 1"/>{LIMIT}<mimic joint="m1"/></joint>"#,
            revolute("j1", "a", "b")
        ),
    );
    let (e, _) = load_err(&path);
    assert!(
        matches!(&e, RobotError::BadMimic { joint, target, .. } if joint == "m2" && target == "m1"),
        "{e:?}"
    );

    let path = write_urdf(
        dir.path(),
        "fixed_mimic.urdf",
        r#"<link name="a"/><link name="b"/><link name="c"/>
           <joint name="weld" type="fixed"><parent link="a"/><child link="b"/></joint>
           <joint name="m" type="revolute"><parent link="b"/><child link="c"/><axis xyz="0 0 1"/><limit lower="0" upper="1" effort="1" velocity="1"/><mimic joint="weld"/></joint>"#,
    );
    let (e, _) = load_err(&path);
    assert!(
        matches!(&e, RobotError::BadMimic { joint, target, .. } if joint == "m" && target == "weld"),
        "{e:?}"
    );
}

#[test]
fn zero_axis_and_bad_limits() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_urdf(
        dir.path(),
        "axis.urdf",
        &format!(
            r#"<link name="a"/><link name="b"/><joint name="j" type="revolute"><parent link="a"/><child link="b"/><axis xyz="0 0 0"/>{LIMIT}</joint>"#
        ),
    );
    let (e, _) = load_err(&path);
    assert!(
        matches!(&e, RobotError::ZeroAxis { joint, .. } if joint == "j"),
        "{e:?}"
    );

    let path = write_urdf(
        dir.path(),
        "limits.urdf",
        r#"<link name="a"/><link name="b"/><joint name="j" type="revolute"><parent link="a"/><child link="b"/><axis xyz="0 0 1"/><limit lower="1" upper="-1" effort="1" velocity="1"/></joint>"#,
    );
    let (e, msg) = load_err(&path);
    assert!(
        matches!(&e, RobotError::BadLimits { joint, lower, upper, .. } if joint == "j" && *lower == 1.0 && *upper == -1.0),
        "{e:?}"
    );
    assert!(msg.contains("'j'"), "{msg}");
}

#[test]
fn malformed_xml() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("broken.urdf");
    std::fs::write(&path, "<robot name=\"t\"><link name=\"a\"></robot>").unwrap();
    let (e, _) = load_err(&path);
    assert!(
        matches!(&e, RobotError::Urdf { path: p, .. } if p == &path),
        "{e:?}"
    );

    // Well-formed XML that is not a robot.
    let path = dir.path().join("not_robot.urdf");
    std::fs::write(&path, "<model name=\"t\"/>").unwrap();
    let (e, msg) = load_err(&path);
    assert!(matches!(&e, RobotError::Urdf { .. }), "{e:?}");
    assert!(msg.contains("<model>"), "{msg}");
}

#[test]
fn duplicate_names() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_urdf(
        dir.path(),
        "dup.urdf",
        r#"<link name="a"/><link name="a"/>"#,
    );
    let (e, msg) = load_err(&path);
    assert!(matches!(&e, RobotError::Urdf { .. }), "{e:?}");
    assert!(msg.contains("'a'"), "{msg}");
}

#[test]
fn missing_file_and_empty_directory() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("nothing.urdf");
    let (e, _) = load_err(&path);
    assert!(matches!(&e, RobotError::Io { .. }), "{e:?}");
    let (e, _) = load_err(dir.path());
    assert!(matches!(&e, RobotError::Io { .. }), "{e:?}");
}

#[test]
fn a_number_that_is_not_finite_is_refused_naming_the_element() {
    let dir = tempfile::tempdir().unwrap();
    let link = |n: &str| format!(r#"<link name="{n}"/>"#);
    let cases = [
        (
            "origin.urdf",
            format!(
                r#"{}{}<joint name="j1" type="revolute"><parent link="a"/><child link="b"/><origin xyz="0 NaN 0"/><axis xyz="0 0 1"/>{LIMIT}</joint>"#,
                link("a"),
                link("b")
            ),
            "joint 'j1' <origin xyz>",
        ),
        (
            "rpy.urdf",
            format!(
                r#"{}{}<joint name="j1" type="fixed"><parent link="a"/><child link="b"/><origin rpy="inf 0 0"/></joint>"#,
                link("a"),
                link("b")
            ),
            "joint 'j1' <origin rpy>",
        ),
        (
            "box.urdf",
            r#"<link name="a"><visual><geometry><box size="0.1 inf 0.1"/></geometry></visual></link>"#
                .to_string(),
            "link 'a' <visual> <geometry>",
        ),
        (
            "visual.urdf",
            r#"<link name="a"><visual><origin xyz="nan 0 0"/><geometry><sphere radius="0.1"/></geometry></visual></link>"#
                .to_string(),
            "link 'a' <visual> <origin xyz>",
        ),
    ];
    for (name, body, element) in cases {
        let path = write_urdf(dir.path(), name, &body);
        let (e, msg) = load_err(&path);
        assert!(
            matches!(&e, RobotError::NotFinite { element: el, .. } if el == element),
            "{name}: {e:?}"
        );
        assert!(msg.contains(element), "{name}: {msg}");
    }
}

/// Files that would exhaust the stack or the memory are refused with the limit they pass.
#[test]
fn a_urdf_too_deep_too_long_or_too_large_is_refused_not_a_crash() {
    let dir = tempfile::tempdir().unwrap();
    // 3 MB of nested elements (a stack overflow in a recursive reader).
    let n = 300_000;
    let deep = format!(
        r#"<link name="a">{}{}</link>"#,
        "<link>".repeat(n),
        "</link>".repeat(n)
    );
    let path = write_urdf(dir.path(), "deep.urdf", &deep);
    let (e, msg) = load_err(&path);
    assert!(
        matches!(e, RobotError::TooLarge { what, .. } if what.contains("nesting")),
        "{msg}"
    );
    // A chain of 40 000 joints.
    let mut chain = String::from(r#"<link name="l0"/>"#);
    for i in 1..=40_000 {
        chain += &format!(r#"<link name="l{i}"/>"#);
        chain += &revolute(&format!("j{i}"), &format!("l{}", i - 1), &format!("l{i}"));
    }
    let path = write_urdf(dir.path(), "chain.urdf", &chain);
    let (e, msg) = load_err(&path);
    assert!(
        matches!(e, RobotError::TooLarge { what, found: 40_001, .. } if what.contains("links")),
        "{msg}"
    );
    // More bytes than any robot needs.
    let padding = " ".repeat(armpose_robot::MAX_URDF_BYTES as usize + 1);
    let path = write_urdf(
        dir.path(),
        "large.urdf",
        &format!(r#"<link name="a"/>{padding}"#),
    );
    let (e, msg) = load_err(&path);
    assert!(
        matches!(e, RobotError::TooLarge { what, .. } if what.contains("bytes")),
        "{msg}"
    );
}

/// A mesh path that leads out of the robot's folders with `..` is refused; the ROS layout's
/// `../meshes` beside `urdf/` is not.
#[test]
fn a_mesh_path_leading_out_of_the_robots_folders_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let robot_dir = dir.path().join("my_robot");
    std::fs::create_dir_all(robot_dir.join("urdf")).unwrap();
    std::fs::create_dir_all(robot_dir.join("meshes")).unwrap();
    // A one-triangle ASCII STL, written here (not by the loader's own code).
    let stl = "solid t\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 0.1 0 0\nvertex 0 0.1 0\nendloop\nendfacet\nendsolid t\n";
    std::fs::write(robot_dir.join("meshes/a.stl"), stl).unwrap();
    std::fs::write(dir.path().join("secret.stl"), stl).unwrap();
    let mesh = |uri: &str| {
        format!(
            r#"<link name="base"><visual><geometry><mesh filename="{uri}"/></geometry></visual></link>"#
        )
    };
    let urdf_dir = robot_dir.join("urdf");
    let ok = write_urdf(&urdf_dir, "ok.urdf", &mesh("../meshes/a.stl"));
    Robot::load(&ok).unwrap_or_else(|e| panic!("the ROS layout is refused: {e}"));
    for (name, uri) in [
        ("up2.urdf", "../../secret.stl".to_string()),
        ("pkg.urdf", "package://my_robot/../secret.stl".to_string()),
        (
            "abs.urdf",
            format!("file://{}/../secret.stl", robot_dir.display()),
        ),
    ] {
        let path = write_urdf(&urdf_dir, name, &mesh(&uri));
        let (e, msg) = load_err(&path);
        assert!(
            matches!(&e, RobotError::MeshOutside { uri: u, .. } if *u == uri),
            "{name}: {e:?}"
        );
        assert!(msg.contains("--allow-outside-meshes"), "{msg}");
    }
}
