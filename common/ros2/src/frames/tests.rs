//! The mapping's unit tests: messages as a driver, robot_state_publisher and a recorder send them.

use nalgebra::{Translation3, UnitQuaternion, Vector3 as V3};

use super::*;
use crate::msg::{Quaternion, Time, Transform, TransformStamped, Vector3};

/// A two-joint arm on a base, with a plate the base holds by a fixed joint, the camera link
/// `camera_optical` fixed on the arm's last link, and a tool link beside it.
const URDF: &str = r#"<?xml version="1.0"?>
<robot name="mapbot">
  <link name="base"/>
  <link name="plate"/>
  <link name="link1"/>
  <link name="link2"/>
  <link name="camera_optical"/>
  <link name="tool"/>
  <joint name="plate_joint" type="fixed">
<parent link="base"/><child link="plate"/>
<origin xyz="0.2 0 0.1" rpy="0 0 1.5707963267948966"/>
  </joint>
  <joint name="j1" type="continuous">
<parent link="base"/><child link="link1"/>
<origin xyz="0 0 0.5" rpy="0 0 0"/><axis xyz="0 0 1"/>
  </joint>
  <joint name="j2" type="revolute">
<parent link="link1"/><child link="link2"/>
<origin xyz="0 0 0.3" rpy="0 0 0"/><axis xyz="0 1 0"/>
<limit lower="-2.0" upper="2.0" effort="1" velocity="1"/>
  </joint>
  <joint name="camera_joint" type="fixed">
<parent link="link2"/><child link="camera_optical"/>
<origin xyz="0.05 0 0.05" rpy="-1.5707963267948966 0 -1.5707963267948966"/>
  </joint>
  <joint name="tool_joint" type="fixed">
<parent link="link2"/><child link="tool"/>
<origin xyz="0 0 0.2" rpy="0 0 0"/>
  </joint>
</robot>"#;

const S: u64 = 1_000_000_000;

fn robot(camera_link: bool) -> Robot {
    let desc = if camera_link {
        "urdf = \"mapbot.urdf\"\ncamera_link = \"camera_optical\"\n"
    } else {
        "urdf = \"mapbot.urdf\"\n"
    };
    Robot::from_text("test/mapbot", URDF, Some(desc)).unwrap()
}

fn header(stamp_ns: u64, frame: &str) -> Header {
    Header {
        stamp: Time::from_ns(stamp_ns),
        frame_id: frame.into(),
    }
}

fn joints(stamp_ns: u64, named: &[(&str, f64)]) -> Vec<u8> {
    cdr::encode(&JointState {
        header: header(stamp_ns, ""),
        name: named.iter().map(|(n, _)| n.to_string()).collect(),
        position: named.iter().map(|(_, q)| *q).collect(),
        ..Default::default()
    })
    .unwrap()
}

fn transform(parent: &str, child: &str, stamp_ns: u64, iso: &Isometry3<f64>) -> TransformStamped {
    let (p, q) = (iso.translation.vector, iso.rotation.coords);
    TransformStamped {
        header: header(stamp_ns, parent),
        child_frame_id: child.into(),
        transform: Transform {
            translation: Vector3 {
                x: p.x,
                y: p.y,
                z: p.z,
            },
            rotation: Quaternion {
                x: q.x,
                y: q.y,
                z: q.z,
                w: q.w,
            },
        },
    }
}

fn tf_message(transforms: Vec<TransformStamped>) -> Vec<u8> {
    cdr::encode(&TfMessage { transforms }).unwrap()
}

fn iso(x: f64, y: f64, z: f64, roll: f64, pitch: f64, yaw: f64) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_euler_angles(roll, pitch, yaw),
    )
}

fn info(c: &Intrinsics) -> Vec<u8> {
    cdr::encode(&convert::camera_info(Header::default(), c)).unwrap()
}

fn tiny_camera() -> Intrinsics {
    Intrinsics {
        width: 2,
        height: 1,
        fx: 100.0,
        fy: 100.0,
        cx: 1.0,
        cy: 0.5,
    }
}

fn depth(stamp_ns: u64, frame: &str) -> Vec<u8> {
    cdr::encode(&convert::depth_image(
        header(stamp_ns, frame),
        2,
        1,
        &[1000, 0],
    ))
    .unwrap()
}

/// A mapper for `robot` that knows the tiny camera and both joints.
fn mapper(robot: &Robot) -> FrameMapper {
    let mut m = FrameMapper::new(robot);
    m.camera_info("/info", &info(&tiny_camera())).unwrap();
    m.joint_state("/js", &joints(S, &[("j1", 0.0), ("j2", 0.0)]), 0)
        .unwrap();
    m
}

/// A robot_state_publisher's `/tf` at `stamp_ns`: the robot's own links from the encoders,
/// here numbers far from the robot model's so that their use would show.
fn robot_state_tf(stamp_ns: u64) -> Vec<u8> {
    tf_message(vec![
        transform(
            "base",
            "link1",
            stamp_ns,
            &iso(3.0, 0.0, 0.0, 0.0, 0.0, 1.0),
        ),
        transform(
            "link1",
            "link2",
            stamp_ns,
            &iso(0.0, 4.0, 0.0, 0.5, 0.0, 0.0),
        ),
        transform(
            "link2",
            "camera_optical",
            stamp_ns,
            &iso(0.0, 0.0, 5.0, 0.0, 0.2, 0.0),
        ),
    ])
}

#[test]
fn joints_are_matched_by_name_in_any_order_and_interpolated_to_the_stamp() {
    // Readings a tenth of a second apart: out of order, but of one sequence.
    const T: u64 = S / 10;
    let r = robot(true);
    let mut m = FrameMapper::new(&r);
    assert_eq!(m.newest_joint_stamp(), None);
    // The second reading arrives first, with its names in another order and a joint the
    // robot lacks; a non-finite position is left out.
    m.joint_state(
        "/js",
        &joints(3 * T, &[("other", 9.0), ("j2", -1.0), ("j1", 0.4)]),
        0,
    )
    .unwrap();
    m.joint_state("/js", &joints(T, &[("j1", 0.0), ("j2", 1.0)]), 0)
        .unwrap();
    m.joint_state("/js", &joints(2 * T, &[("j1", f64::NAN)]), 0)
        .unwrap();
    let at = m.encoders_at(2 * T);
    assert_eq!(
        at.keys().collect::<Vec<_>>(),
        ["j1", "j2"],
        "only the robot's joints"
    );
    assert!((at["j1"] - 0.2).abs() < 1e-12, "{at:?}");
    assert!(at["j2"].abs() < 1e-12, "{at:?}");
    assert_eq!(m.encoders_at(0)["j1"], 0.0, "before the first: the first");
    assert_eq!(m.encoders_at(9 * T)["j2"], -1.0, "after the last: the last");
    assert_eq!(m.newest_joint_stamp(), Some(3 * T));
    m.joint_state("/js", &joints(5 * T, &[("j1", 1.0)]), 0)
        .unwrap();
    assert_eq!(m.newest_joint_stamp(), Some(3 * T), "j2 is read up to 3 s");

    // Pruning keeps the reading before the time, so that frames from then on interpolate
    // as before.
    let before = m.encoders_at(4 * T);
    m.prune_before(4 * T);
    assert_eq!(m.joints["j1"].len(), 2);
    assert_eq!(m.encoders_at(4 * T), before);

    // As many names as positions, or the message is refused.
    let bad = cdr::encode(&JointState {
        name: vec!["j1".into(), "j2".into()],
        position: vec![0.0],
        ..Default::default()
    })
    .unwrap();
    let e = m.joint_state("/js", &bad, 0).unwrap_err().to_string();
    assert_eq!(e, "/js: a joint state of 2 names and 1 positions");
}

#[test]
fn readings_stamped_well_before_the_newest_start_a_new_sequence() {
    let r = robot(true);
    let mut m = FrameMapper::new(&r);
    m.joint_state("/js", &joints(10 * S, &[("j1", 0.5), ("j2", 0.5)]), 0)
        .unwrap();
    // Out of order within a sequence: kept beside.
    m.joint_state(
        "/js",
        &joints(10 * S - S / 2, &[("j1", 0.4), ("j2", 0.4)]),
        0,
    )
    .unwrap();
    assert_eq!(m.joints["j1"].len(), 2);
    // A driver restarted, its stamps from the start again, and without j2 now: the old
    // readings are gone, so j2 is lacking rather than held from the old sequence.
    m.joint_state("/js", &joints(S, &[("j1", 0.1)]), 0).unwrap();
    assert_eq!(m.encoders_at(S)["j1"], 0.1);
    assert!(
        m.lacking_joints("/js")
            .is_some_and(|e| e.to_string().contains("j2"))
    );
    assert_eq!(m.joints_read_before(2 * S), ["j1", "j2"]);
}

#[test]
fn a_stamp_is_the_headers_else_the_log_time() {
    assert_eq!(stamp_of(&header(7 * S + 5, "f"), 99), 7 * S + 5);
    assert_eq!(stamp_of(&Header::default(), 99), 99);
    // A time before the epoch is no stamp either.
    let before = Header {
        stamp: Time {
            sec: -1,
            nanosec: 0,
        },
        frame_id: String::new(),
    };
    assert_eq!(stamp_of(&before, 42), 42);
    // Joint states and images take it alike: a reading logged at 2 s without a stamp.
    let r = robot(true);
    let mut m = FrameMapper::new(&r);
    m.camera_info("/info", &info(&tiny_camera())).unwrap();
    m.joint_state("/js", &joints(0, &[("j1", 1.0), ("j2", 0.0)]), 2 * S)
        .unwrap();
    m.joint_state("/js", &joints(4 * S, &[("j1", 3.0), ("j2", 0.0)]), 9 * S)
        .unwrap();
    let head = m.image_head("/d", &depth(0, "camera_optical")).unwrap();
    assert_eq!(head.stamp(3 * S), 3 * S);
    let (record, mm) = m
        .frame(
            4,
            S,
            "/d",
            &depth(0, "camera_optical"),
            3 * S,
            &CameraPoseSource::OnRobot { mount: None },
        )
        .unwrap();
    assert_eq!(mm, vec![1000, 0]);
    assert_eq!(record.seq, 4);
    assert_eq!(record.timestamp_s, 2.0);
    assert!((record.encoders["j1"] - 2.0).abs() < 1e-12, "{record:?}");
    assert_eq!(record.camera_pose, None);
}

#[test]
fn a_change_of_camera_is_refused() {
    let r = robot(true);
    let mut m = FrameMapper::new(&r);
    let c = tiny_camera();
    assert_eq!(
        m.camera_info("/info", &info(&c)).unwrap(),
        CameraChange::First(c)
    );
    assert_eq!(
        m.camera_info("/info", &info(&c)).unwrap(),
        CameraChange::Same
    );
    let other = Intrinsics { fx: 200.0, ..c };
    let e = m
        .camera_info("/info", &info(&other))
        .unwrap_err()
        .to_string();
    assert!(
        e.starts_with("/info: the camera changes during the recording: ")
            && e.contains(&c.to_string())
            && e.contains(&other.to_string()),
        "{e}"
    );
    assert_eq!(m.camera(), Some(c), "the first camera stays");
    // An image of another size than the camera's is refused at its header.
    let big = cdr::encode(&convert::depth_image(header(S, "f"), 3, 1, &[0; 3])).unwrap();
    let e = m.image_head("/d", &big).unwrap_err().to_string();
    assert_eq!(e, "/d: a 3x1 image, but the camera info is of a 2x1 camera");
}

#[test]
fn the_joints_the_robot_needs_and_the_messages_lack_are_named() {
    let r = robot(true);
    let mut m = FrameMapper::new(&r);
    let e = m.lacking_joints("/js").unwrap().to_string();
    assert_eq!(
        e,
        "/js: the joint states lack joints robot mapbot needs: j1, j2 (they have: none)"
    );
    m.joint_state(
        "/js",
        &joints(S, &[("zeta", 0.0), ("j2", 0.0), ("alpha", 1.0)]),
        0,
    )
    .unwrap();
    let e = m.lacking_joints("/js").unwrap().to_string();
    assert_eq!(
        e,
        "/js: the joint states lack joints robot mapbot needs: j1 (they have: alpha, j2, zeta)"
    );
    m.joint_state("/js", &joints(S, &[("j1", 0.0)]), 0).unwrap();
    assert!(m.lacking_joints("/js").is_none());
}

#[test]
fn a_drivers_optical_frame_fixed_to_the_camera_link_rides_on_the_robot() {
    let r = robot(true);
    // camera_optical (the robot's camera link) -> camera_link -> camera_depth_optical_frame,
    // as a camera driver publishes them: two hops that are not the identity, and whose
    // product is.
    let hop = iso(0.01, -0.02, 0.03, 0.1, -0.2, 0.3);
    let identity_mount = |m: &mut FrameMapper| {
        let hops = tf_message(vec![
            transform("camera_optical", "camera_link", 0, &hop),
            transform(
                "camera_link",
                "camera_depth_optical_frame",
                0,
                &hop.inverse(),
            ),
        ]);
        m.tf("/tf_static", &hops, true).unwrap();
    };
    let mut m = mapper(&r);
    identity_mount(&mut m);
    let source = m
        .camera_pose_source("camera_depth_optical_frame", S, "/d")
        .unwrap();
    assert_eq!(source, CameraPoseSource::OnRobot { mount: None });

    // Hops whose product is not the identity: the mount is returned.
    let mut m = mapper(&r);
    let quarter = std::f64::consts::FRAC_PI_2;
    let second = iso(0.0, 0.015, 0.0, -quarter, 0.0, -quarter);
    let hops = tf_message(vec![
        transform("camera_optical", "camera_link", 0, &hop),
        transform("camera_link", "camera_depth_optical_frame", 0, &second),
    ]);
    m.tf("/tf_static", &hops, true).unwrap();
    let source = m
        .camera_pose_source("camera_depth_optical_frame", S, "/d")
        .unwrap();
    let CameraPoseSource::OnRobot { mount: Some(mount) } = source else {
        panic!("{source:?}");
    };
    let want = hop * second;
    assert!((mount.to_homogeneous() - want.to_homogeneous()).norm() < 1e-12);
    let (record, _) = m
        .frame(
            0,
            S,
            "/d",
            &depth(S, "camera_depth_optical_frame"),
            S,
            &source,
        )
        .unwrap();
    assert_eq!(record.camera_pose, None, "the encoders place the camera");
    let e = m
        .mount_error("camera_depth_optical_frame", &mount, "/d")
        .to_string();
    assert!(
        e.starts_with("/d: the images are in frame \"camera_depth_optical_frame\"")
            && e.contains("camera link camera_optical of robot mapbot")
            && e.contains(&format!("<origin xyz=\"{} ", mount.translation.vector.x))
            && e.contains("name it camera_link in its armpose.toml"),
        "{e}"
    );
    // The rpy the error gives is the mount's, as a URDF joint origin reads it.
    let (roll, pitch, yaw) = mount.rotation.euler_angles();
    let back = UnitQuaternion::from_euler_angles(roll, pitch, yaw);
    assert!(back.angle_to(&mount.rotation) < 1e-12);

    // A mount on the camera link through /tf, which may change, is refused.
    let mut m = mapper(&r);
    m.tf(
        "/tf",
        &tf_message(vec![transform("camera_optical", "camera_link", S, &hop)]),
        false,
    )
    .unwrap();
    let e = m
        .camera_pose_source("camera_link", S, "/d")
        .unwrap_err()
        .to_string();
    assert!(e.contains("publish that transform on /tf_static"), "{e}");
}

#[test]
fn a_drivers_frame_under_a_link_fixed_to_the_camera_link_rides_on_the_robot() {
    let r = robot(true);
    // tool and camera_optical are both fixed to link2: a driver's frame hung on tool where
    // the camera link is is the camera link's frame; elsewhere, a mount from it.
    let link2_t_tool = Isometry3::translation(0.0, 0.0, 0.2);
    let quarter = std::f64::consts::FRAC_PI_2;
    let link2_t_camera = iso(0.05, 0.0, 0.05, -quarter, 0.0, -quarter);
    let tool_t_camera = link2_t_tool.inverse() * link2_t_camera;
    let mut m = mapper(&r);
    m.tf("/tf", &robot_state_tf(S), false).unwrap();
    let offset = Isometry3::translation(0.01, 0.0, 0.0);
    m.tf(
        "/tf_static",
        &tf_message(vec![
            transform("tool", "housing", 0, &offset),
            transform(
                "housing",
                "depth_optical",
                0,
                &(offset.inverse() * tool_t_camera),
            ),
            transform("tool", "other_optical", 0, &Isometry3::identity()),
        ]),
        true,
    )
    .unwrap();
    let source = m.camera_pose_source("depth_optical", S, "/d").unwrap();
    assert_eq!(source, CameraPoseSource::OnRobot { mount: None });
    let source = m.camera_pose_source("other_optical", S, "/d").unwrap();
    let CameraPoseSource::OnRobot { mount: Some(mount) } = source else {
        panic!("{source:?}");
    };
    let want = tool_t_camera.inverse();
    assert!((mount.to_homogeneous() - want.to_homogeneous()).norm() < 1e-12);
    // Through /tf, which may change: refused, naming the link.
    m.tf(
        "/tf",
        &tf_message(vec![transform("tool", "moving_optical", S, &tool_t_camera)]),
        false,
    )
    .unwrap();
    let e = m
        .camera_pose_source("moving_optical", S, "/d")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("/tf (not only /tf_static) places on link tool, which holds its camera link camera_optical"),
        "{e}"
    );
}

#[test]
fn the_robots_own_transforms_never_place_a_camera_on_the_robot() {
    let r = robot(true);
    let mut m = mapper(&r);
    m.tf("/tf", &robot_state_tf(S), false).unwrap();
    m.tf("/tf", &robot_state_tf(2 * S), false).unwrap();
    // Images in the camera link's frame: on the robot, although /tf reaches it from the base.
    let source = m.camera_pose_source("camera_optical", S, "/d").unwrap();
    assert_eq!(source, CameraPoseSource::OnRobot { mount: None });
    // Images in a driver's frame fixed to it: on the robot too, not an external camera that
    // /tf places through the robot's links.
    m.tf(
        "/tf_static",
        &tf_message(vec![
            transform("camera_optical", "camera_link", 0, &Isometry3::identity()),
            transform(
                "camera_link",
                "camera_depth_optical_frame",
                0,
                &Isometry3::identity(),
            ),
        ]),
        true,
    )
    .unwrap();
    let source = m
        .camera_pose_source("camera_depth_optical_frame", S, "/d")
        .unwrap();
    assert_eq!(source, CameraPoseSource::OnRobot { mount: None });
    let (record, _) = m
        .frame(
            0,
            S,
            "/d",
            &depth(S, "camera_depth_optical_frame"),
            S,
            &source,
        )
        .unwrap();
    assert_eq!(record.camera_pose, None);
    // A frame fixed to a link that moves but is not the camera link is refused, naming it;
    // so is a link of the robot that is not its camera link.
    m.tf(
        "/tf_static",
        &tf_message(vec![transform(
            "link1",
            "elbow_camera",
            0,
            &Isometry3::identity(),
        )]),
        true,
    )
    .unwrap();
    let e = m
        .camera_pose_source("elbow_camera", S, "/d")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("\"elbow_camera\", which /tf_static fixes to link link1 of robot mapbot")
            && e.contains("not its camera link (camera_optical)"),
        "{e}"
    );
    let e = m
        .camera_pose_source("link2", S, "/d")
        .unwrap_err()
        .to_string();
    assert_eq!(
        e,
        "/d: the images are in frame link2, a link of robot mapbot but not its camera link \
         (camera_optical); name it camera_link in the robot's armpose.toml"
    );
    // A robot without a camera link: a camera fixed to its moving links is refused, never
    // placed by the encoders' /tf.
    let bare = robot(false);
    let mut m = mapper(&bare);
    m.tf("/tf", &robot_state_tf(S), false).unwrap();
    m.tf(
        "/tf_static",
        &tf_message(vec![transform(
            "camera_optical",
            "cam",
            0,
            &Isometry3::identity(),
        )]),
        true,
    )
    .unwrap();
    let e = m
        .camera_pose_source("cam", S, "/d")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("link camera_optical of robot mapbot, a link that moves"),
        "{e}"
    );
}

#[test]
fn an_external_camera_is_placed_by_the_transforms_at_each_stamp() {
    let r = robot(false);
    let mut m = mapper(&r);
    let e = m
        .camera_pose_source("ext", S, "/d")
        .unwrap_err()
        .to_string();
    assert_eq!(
        e,
        "/d: the images are in frame \"ext\", which is not on robot mapbot, and /tf and \
         /tf_static have no path from its base base to it (frames there: none)"
    );
    // world -> base fixed, world -> ext moving; the robot's own /tf beside them.
    let world_t_base = iso(1.0, 2.0, 0.0, 0.0, 0.0, 0.5);
    m.tf(
        "/tf_static",
        &tf_message(vec![transform("world", "base", 0, &world_t_base)]),
        true,
    )
    .unwrap();
    m.tf("/tf", &robot_state_tf(S), false).unwrap();
    let at = |s: u64| iso(0.1 * s as f64, 0.0, 1.5, 0.0, 0.3, 0.0);
    for s in [1, 2] {
        m.tf(
            "/tf",
            &tf_message(vec![transform("world", "ext", s * S, &at(s))]),
            false,
        )
        .unwrap();
    }
    let source = m.camera_pose_source("ext", S, "/d").unwrap();
    assert_eq!(
        source,
        CameraPoseSource::External {
            base: "base".into(),
            anchor: "base".into(),
            base_t_anchor: Isometry3::identity(),
            camera: "ext".into(),
        }
    );
    for s in [1, 2] {
        let (record, _) = m
            .frame(0, S, "/d", &depth(s * S, "ext"), 0, &source)
            .unwrap();
        let p = record.camera_pose.unwrap();
        let want = world_t_base.inverse() * at(s);
        let got = Isometry3::from_parts(
            Translation3::from(V3::from(p.translation)),
            UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                p.rotation_xyzw[3],
                p.rotation_xyzw[0],
                p.rotation_xyzw[1],
                p.rotation_xyzw[2],
            )),
        );
        assert!(
            (got.to_homogeneous() - want.to_homogeneous()).norm() < 1e-9,
            "at {s} s: {got} vs {want}"
        );
    }

    // A camera calibrated to a link the robot's fixed joints hold to the base: placed
    // through the robot model, not through /tf between the robot's links.
    let plate_t_cam = iso(0.0, 0.5, 0.3, 0.2, 0.0, 0.0);
    m.tf(
        "/tf_static",
        &tf_message(vec![
            transform("plate", "mount", 0, &plate_t_cam),
            transform("mount", "plate_cam", 0, &Isometry3::identity()),
        ]),
        true,
    )
    .unwrap();
    let source = m.camera_pose_source("plate_cam", S, "/d").unwrap();
    let CameraPoseSource::External {
        anchor,
        base_t_anchor,
        ..
    } = &source
    else {
        panic!("{source:?}");
    };
    assert_eq!(anchor, "plate");
    let base_t_plate = iso(0.2, 0.0, 0.1, 0.0, 0.0, std::f64::consts::FRAC_PI_2);
    assert!((base_t_anchor.to_homogeneous() - base_t_plate.to_homogeneous()).norm() < 1e-12);
    let (record, _) = m
        .frame(0, S, "/d", &depth(S, "plate_cam"), 0, &source)
        .unwrap();
    let want = base_t_plate * plate_t_cam;
    let p = record.camera_pose.unwrap();
    for k in 0..3 {
        assert!((p.translation[k] - want.translation.vector[k]).abs() < 1e-12);
    }

    // Pruning a live source's transforms keeps what a frame at the time needs.
    m.prune_before(2 * S);
    let (record, _) = m
        .frame(
            0,
            S,
            "/d",
            &depth(2 * S, "ext"),
            0,
            &m.camera_pose_source("ext", 2 * S, "/d").unwrap(),
        )
        .unwrap();
    assert!(record.camera_pose.is_some());
}
