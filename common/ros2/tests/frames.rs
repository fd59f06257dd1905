//! A recording as a camera driver, a robot_state_publisher and a joint state publisher write it,
//! mapped to frames as the replay does (two passes over the file) and as a live source does
//! (message by message, its `/tf_static` late, its memory pruned).

use std::path::Path;

use armpose_robot::{Intrinsics, Robot};
use armpose_ros2::frames::{CameraPoseSource, FrameMapper, is_static_tf_topic};
use armpose_ros2::msg::{
    CameraInfo, Header, Image, JointState, Quaternion, TfMessage, Time, Transform,
    TransformStamped, Vector3,
};
use armpose_ros2::{Recording, RecordingWriter, RosMessage, convert};
use nalgebra::{Isometry3, Translation3, UnitQuaternion};

/// An arm of one joint carrying the camera link.
const URDF: &str = r#"<?xml version="1.0"?>
<robot name="onejoint">
  <link name="base"/>
  <link name="link1"/>
  <link name="camera_optical"/>
  <joint name="j1" type="continuous">
    <parent link="base"/><child link="link1"/>
    <origin xyz="0 0 0.5" rpy="0 0 0"/><axis xyz="0 0 1"/>
  </joint>
  <joint name="camera_joint" type="fixed">
    <parent link="link1"/><child link="camera_optical"/>
    <origin xyz="0.1 0 0" rpy="0 0 0"/>
  </joint>
</robot>"#;

const MS: u64 = 1_000_000;
const T0: u64 = 1_700_000_000_000_000_000;
const DEPTH: &str = "/camera/depth/image_rect_raw";
const INFO: &str = "/camera/depth/camera_info";
const JOINTS: &str = "/joint_states";
const OPTICAL: &str = "camera_depth_optical_frame";

fn robot() -> Robot {
    Robot::from_text(
        "test/onejoint",
        URDF,
        Some("urdf = \"onejoint.urdf\"\ncamera_link = \"camera_optical\"\n"),
    )
    .unwrap()
}

fn header(stamp_ns: u64, frame: &str) -> Header {
    Header {
        stamp: Time::from_ns(stamp_ns),
        frame_id: frame.into(),
    }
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

fn camera() -> Intrinsics {
    Intrinsics {
        width: 4,
        height: 2,
        fx: 200.0,
        fy: 200.0,
        cx: 2.0,
        cy: 1.0,
    }
}

/// j1's true angle at `t_ns`: 0.1 rad a second from T0.
fn angle(t_ns: u64) -> f64 {
    (t_ns - T0) as f64 * 1e-10
}

/// One second of the driver's depth at 10 Hz (stamped 3 ms after each 100 ms, logged 20 ms
/// later), joint states at 50 Hz naming another joint first, the robot_state_publisher's /tf at
/// 50 Hz, and the driver's /tf_static (two hops, not the identity, whose product is) once, after
/// the first images (as a live source may get it).
fn write_recording(path: &Path) {
    let mut w = RecordingWriter::create(path).unwrap();
    let mut depth = w.channel::<Image>(DEPTH, false).unwrap();
    let mut info = w.channel::<CameraInfo>(INFO, false).unwrap();
    let mut joints = w.channel::<JointState>(JOINTS, false).unwrap();
    let mut tf = w.channel::<TfMessage>("/tf", false).unwrap();
    let mut tf_static = w.channel::<TfMessage>("/tf_static", true).unwrap();
    let hop = Isometry3::from_parts(
        Translation3::new(0.0, 0.015, 0.0),
        UnitQuaternion::from_euler_angles(-0.4, 0.1, -1.2),
    );
    for k in 0..50u64 {
        let t = T0 + k * 20 * MS;
        let js = JointState {
            header: header(t, ""),
            name: vec!["gripper".into(), "j1".into()],
            position: vec![0.02, angle(t)],
            ..Default::default()
        };
        w.write(&mut joints, &js, t + MS).unwrap();
        // The encoders' transforms, far from the robot model's, so that their use would show.
        let rsp = TfMessage {
            transforms: vec![
                transform("base", "link1", t, &Isometry3::translation(5.0, 0.0, 0.0)),
                transform(
                    "link1",
                    "camera_optical",
                    t,
                    &Isometry3::translation(0.0, 7.0, 0.0),
                ),
            ],
        };
        w.write(&mut tf, &rsp, t + MS).unwrap();
        if k % 5 == 0 {
            let stamp = t + 3 * MS;
            w.write(
                &mut info,
                &convert::camera_info(header(stamp, OPTICAL), &camera()),
                t + 20 * MS,
            )
            .unwrap();
            let img = convert::depth_image(header(stamp, OPTICAL), 4, 2, &[k as u16 + 1; 8]);
            w.write(&mut depth, &img, t + 20 * MS).unwrap();
        }
        if k == 12 {
            let statics = TfMessage {
                transforms: vec![
                    transform("camera_optical", "camera_link", 0, &hop),
                    transform("camera_link", OPTICAL, 0, &hop.inverse()),
                ],
            };
            w.write(&mut tf_static, &statics, t).unwrap();
        }
    }
    w.finish().unwrap();
}

#[test]
fn a_drivers_recording_replays_on_the_robot_with_encoders_at_each_stamp() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("driver.mcap");
    write_recording(&file);
    let robot = robot();
    let rec = Recording::open(&file).unwrap();

    // The replay: what the frames need first, then the images.
    let mut mapper = FrameMapper::new(&robot);
    let (mut first, mut frame_id) = (None, String::new());
    for m in rec.messages(&[]).unwrap() {
        let m = m.unwrap();
        let topic = m.channel.topic.as_str();
        match m.channel.schema.as_ref().map(|s| s.name.as_str()) {
            Some(Image::NAME) => {
                let head = mapper.image_head(topic, &m.data).unwrap();
                first.get_or_insert(head.stamp(m.log_time_ns));
                frame_id = head.header.frame_id;
            }
            Some(CameraInfo::NAME) => {
                mapper.camera_info(topic, &m.data).unwrap();
            }
            Some(JointState::NAME) => mapper.joint_state(topic, &m.data, m.log_time_ns).unwrap(),
            Some(TfMessage::NAME) => mapper
                .tf(topic, &m.data, is_static_tf_topic(topic))
                .unwrap(),
            other => panic!("{other:?}"),
        }
    }
    assert!(mapper.lacking_joints(JOINTS).is_none());
    let origin = first.unwrap();
    let source = mapper.camera_pose_source(&frame_id, origin, DEPTH).unwrap();
    assert_eq!(source, CameraPoseSource::OnRobot { mount: None });
    let mut n = 0;
    for (i, m) in rec.messages(&[DEPTH]).unwrap().enumerate() {
        let m = m.unwrap();
        let (record, mm) = mapper
            .frame(i as u64, origin, DEPTH, &m.data, m.log_time_ns, &source)
            .unwrap();
        let stamp = T0 + i as u64 * 100 * MS + 3 * MS;
        assert_eq!(record.timestamp_s, (stamp - origin) as f64 / 1e9);
        assert_eq!(record.encoders.keys().collect::<Vec<_>>(), ["j1"]);
        assert!(
            (record.encoders["j1"] - angle(stamp)).abs() < 1e-12,
            "{record:?}"
        );
        assert_eq!(record.camera_pose, None);
        assert_eq!(mm, vec![i as u16 * 5 + 1; 8]);
        n += 1;
    }
    assert_eq!(n, 10);
}

#[test]
fn a_live_source_maps_each_image_once_its_joints_and_transforms_have_come() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("driver.mcap");
    write_recording(&file);
    let robot = robot();
    let rec = Recording::open(&file).unwrap();

    // Messages one by one, as DDS delivers them: an image waits for a joint reading at or after
    // its stamp; its camera pose is found again until the driver's /tf_static has come.
    let mut mapper = FrameMapper::new(&robot);
    let mut waiting: Vec<(Vec<u8>, u64, u64)> = Vec::new();
    let (mut origin, mut source, mut refused, mut made) = (None, None, 0, 0);
    for m in rec.messages(&[]).unwrap() {
        let m = m.unwrap();
        let topic = m.channel.topic.as_str();
        match topic {
            DEPTH => {
                let head = mapper.image_head(topic, &m.data).unwrap();
                let stamp = head.stamp(m.log_time_ns);
                origin.get_or_insert(stamp);
                if !matches!(source, Some(CameraPoseSource::OnRobot { .. })) {
                    match mapper.camera_pose_source(&head.header.frame_id, stamp, DEPTH) {
                        Ok(s) => source = Some(s),
                        Err(e) => {
                            assert!(e.to_string().contains("no path from its base"), "{e}");
                            refused += 1;
                            continue;
                        }
                    }
                }
                waiting.push((m.data.to_vec(), m.log_time_ns, stamp));
            }
            INFO => {
                mapper.camera_info(topic, &m.data).unwrap();
            }
            JOINTS => mapper.joint_state(topic, &m.data, m.log_time_ns).unwrap(),
            _ => mapper
                .tf(topic, &m.data, is_static_tf_topic(topic))
                .unwrap(),
        }
        let ready = mapper.newest_joint_stamp().unwrap_or(0);
        while waiting.first().is_some_and(|(_, _, stamp)| *stamp <= ready) {
            let (data, log, stamp) = waiting.remove(0);
            let (record, _) = mapper
                .frame(
                    made,
                    origin.unwrap(),
                    DEPTH,
                    &data,
                    log,
                    source.as_ref().unwrap(),
                )
                .unwrap();
            assert!(
                (record.encoders["j1"] - angle(stamp)).abs() < 1e-12,
                "{record:?}"
            );
            assert_eq!(record.camera_pose, None);
            made += 1;
            // What no later image needs is let go.
            mapper.prune_before(stamp);
        }
    }
    assert_eq!(refused, 3, "the images before /tf_static came");
    assert_eq!(made, 7);
    // Of the 102 transforms: per moving frame, its latest before the last image and the four
    // after it; the two static hops.
    assert_eq!(mapper.transforms().len(), 2 * 5 + 2);
}
