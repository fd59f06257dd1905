//! `armpose record --format mcap`: the pipeline's frames as a ROS 2 recording that Foxglove opens
//! and `ros2 bag play` plays. Per frame whose pose arrived: the depth image and its camera info,
//! the labels (`mono8` label values and an `rgb8` colour view), the joint estimates as spheres
//! coloured by confidence, the corrected pose and the encoders as joint states, and `/tf` of the
//! corrected robot; once, latched, the robot's URDF. Every message carries the frame's sensor
//! time (a replayed ROS 2 recording's own header stamp). [`stream`] sends the same to any
//! [`MessageSink`] under a [`Naming`]: the recording's (also `armpose view`'s) or the ROS 2
//! graph's (`armpose bridge ros2`).

use std::collections::BTreeMap;
use std::path::Path;
use std::time::{Duration, Instant};

use armpose_messages::{DepthHeader, JointEstimates, LabelHeader, LabelPixel, Pose, topics};
use armpose_robot::{Forward, Robot};
use armpose_ros2::msg::{
    ColorRgba, Header, Image, JointState, Marker, MarkerArray, Point, Quaternion, StringMsg,
    TfMessage, Time, Transform, TransformStamped, Vector3,
};
use armpose_ros2::write::{Channel, MessageSink};
use armpose_ros2::{RecordingWriter, convert, topics as names};
use armpose_stage::{Ports, Shutdown, frames};
use nalgebra::Isometry3;

/// Frames kept while their pose is awaited.
const PENDING: usize = 64;

/// What arrived of a frame before its pose.
#[derive(Default)]
struct Pending {
    depth: Option<(DepthHeader, Vec<u16>)>,
    labels: Option<(LabelHeader, Vec<LabelPixel>)>,
    joints: Option<JointEstimates>,
}

/// The channels of a frame's messages.
struct Channels {
    depth: Channel<Image>,
    info: Channel<armpose_ros2::msg::CameraInfo>,
    labels: Channel<Image>,
    colour: Channel<Image>,
    markers: Channel<MarkerArray>,
    corrected: Channel<JointState>,
    encoders: Channel<JointState>,
    tf: Channel<TfMessage>,
}

/// Records the namespace's frames to `out` until `frames` were written, `seconds` passed or
/// Ctrl-C.
pub fn run(
    out: &Path,
    namespace: &str,
    robot: &Robot,
    frames_wanted: Option<u64>,
    seconds: Option<f64>,
) -> anyhow::Result<()> {
    let mut w = RecordingWriter::create(out)?;
    eprintln!(
        "recording {namespace}/{{depth,labels,joints,pose}} to {}",
        out.display()
    );
    let written = stream(
        &mut w,
        "armpose-record",
        namespace,
        robot,
        &Naming::RECORDING,
        Limits {
            frames: frames_wanted,
            seconds,
            acknowledge: true,
        },
    )?;
    let n = w.messages();
    w.finish()?;
    eprintln!(
        "recorded {written} frames ({n} messages) to {}",
        out.display()
    );
    Ok(())
}

/// The topics [`stream`] sends on, and the prefix of every frame name in its messages.
pub struct Naming {
    /// Depth images, `Image` (`16UC1`).
    pub depth: &'static str,
    /// The depth camera, `CameraInfo`.
    pub camera_info: &'static str,
    /// Part labels, `Image` (`mono8`).
    pub labels: &'static str,
    /// Part labels in colour, `Image` (`rgb8`).
    pub labels_colour: &'static str,
    /// The joint estimates as spheres, `MarkerArray`.
    pub markers: &'static str,
    /// The corrected pose, `JointState`.
    pub corrected: &'static str,
    /// The encoders, `JointState`.
    pub encoders: &'static str,
    /// The corrected robot's transforms, `TFMessage`.
    pub tf: &'static str,
    /// The URDF, `String`, latched.
    pub robot_description: &'static str,
    /// Put before every frame name (the images' and markers' `frame_id`, both ends of every
    /// transform, the URDF's link names); with one, `/tf` also joins the robot's unprefixed
    /// root link to the prefixed one (identity), so that the corrected robot is drawn where
    /// the encoders' robot is.
    pub frame_prefix: &'static str,
}

impl Naming {
    /// A recording's topics (`record --format mcap`, `view`), frames as the robot names them.
    pub const RECORDING: Naming = Naming {
        depth: names::DEPTH,
        camera_info: names::CAMERA_INFO,
        labels: names::LABELS,
        labels_colour: names::LABELS_COLOUR,
        markers: names::JOINTS,
        corrected: names::CORRECTED,
        encoders: names::ENCODERS,
        tf: names::TF,
        robot_description: names::ROBOT_DESCRIPTION,
        frame_prefix: "",
    };

    /// A live ROS 2 graph's (`bridge ros2`): everything under `/armpose/` but `/tf`, and every
    /// frame under `armpose/`, so that nothing clashes with the robot's own `/joint_states`,
    /// `/robot_description` and transforms.
    pub const ROS_GRAPH: Naming = Naming {
        depth: "/armpose/depth/image",
        camera_info: "/armpose/depth/camera_info",
        labels: "/armpose/labels/image",
        labels_colour: "/armpose/labels/colour",
        markers: "/armpose/markers",
        corrected: "/armpose/joint_states",
        encoders: "/armpose/encoder_joint_states",
        tf: "/tf",
        robot_description: "/armpose/robot_description",
        frame_prefix: "armpose/",
    };

    /// Frame `name` as this naming's messages call it.
    fn frame(&self, name: &str) -> String {
        format!("{}{name}", self.frame_prefix)
    }
}

/// `urdf` with `prefix` before every link's name (the `<link>` elements of `<robot>` and the
/// `<parent>` and `<child>` of its joints); the rest of the text as it was.
fn prefix_links(urdf: &str, prefix: &str) -> anyhow::Result<String> {
    use quick_xml::events::attributes::Attribute;
    use quick_xml::events::{BytesStart, Event};
    let mut reader = quick_xml::Reader::from_str(urdf);
    let mut writer = quick_xml::Writer::new(Vec::with_capacity(urdf.len() + 256));
    // the names of the open elements
    let mut open: Vec<Vec<u8>> = Vec::new();
    loop {
        let event = reader
            .read_event()
            .map_err(|e| anyhow::anyhow!("the robot's URDF: {e}"))?;
        let renamed =
            |e: &BytesStart, open: &[Vec<u8>]| -> anyhow::Result<Option<BytesStart<'static>>> {
                let name = e.name();
                let target: &[u8] = match (open, name.as_ref()) {
                    ([robot], b"link") if robot.as_slice() == b"robot" => b"name",
                    ([robot, joint], b"parent" | b"child")
                        if robot.as_slice() == b"robot" && joint.as_slice() == b"joint" =>
                    {
                        b"link"
                    }
                    _ => return Ok(None),
                };
                let mut out = BytesStart::new(String::from_utf8_lossy(name.as_ref()).into_owned());
                for a in e.attributes() {
                    let a = a.map_err(|e| anyhow::anyhow!("the robot's URDF: {e}"))?;
                    let value = if a.key.as_ref() == target {
                        [prefix.as_bytes(), &a.value].concat()
                    } else {
                        a.value.into_owned()
                    };
                    out.push_attribute(Attribute {
                        key: a.key,
                        value: value.into(),
                    });
                }
                Ok(Some(out.into_owned()))
            };
        let done = matches!(event, Event::Eof);
        match &event {
            Event::Start(e) => {
                let new = renamed(e, &open)?;
                open.push(e.name().as_ref().to_vec());
                match new {
                    Some(n) => writer.write_event(Event::Start(n))?,
                    None => writer.write_event(event.borrow())?,
                }
            }
            Event::Empty(e) => match renamed(e, &open)? {
                Some(n) => writer.write_event(Event::Empty(n))?,
                None => writer.write_event(event.borrow())?,
            },
            Event::End(_) => {
                open.pop();
                writer.write_event(event.borrow())?;
            }
            Event::Eof => {}
            _ => writer.write_event(event.borrow())?,
        }
        if done {
            break;
        }
    }
    Ok(String::from_utf8(writer.into_inner())?)
}

/// How long [`stream`] goes on, and whether it acknowledges what it wrote.
pub struct Limits {
    /// End after this many frames.
    pub frames: Option<u64>,
    /// End after this many seconds.
    pub seconds: Option<f64>,
    /// Publish each written frame's header on the `recorded` topic, for a source in lockstep
    /// with the recorder (`--lockstep-recorder`).
    pub acknowledge: bool,
}

/// Sends the namespace's frames, as ROS 2 messages named by `naming`, to `sink` (as node `node`)
/// until the limits or Ctrl-C; returns the frames sent.
pub fn stream(
    sink: &mut dyn MessageSink,
    node: &str,
    namespace: &str,
    robot: &Robot,
    naming: &Naming,
    limits: Limits,
) -> anyhow::Result<u64> {
    let Limits {
        frames: frames_wanted,
        seconds,
        acknowledge,
    } = limits;
    let robot_id = frames::RobotId::of(robot);
    let shutdown = Shutdown::install()?;
    let ports = Ports::new(node, namespace)?;
    let depth = ports.slice_input::<u16, DepthHeader>(topics::DEPTH, |h| h.meta.seq_key())?;
    let labels =
        ports.slice_input::<LabelPixel, LabelHeader>(topics::LABELS, |h| h.meta.seq_key())?;
    let joints = ports.input::<JointEstimates>(topics::JOINTS, |j| j.meta.seq_key())?;
    let pose = ports.input::<Pose>(topics::POSE, |p| p.meta.seq_key())?;
    let recorded = acknowledge
        .then(|| ports.output::<armpose_messages::FrameMeta>(topics::RECORDED))
        .transpose()?;
    let mut description = Channel::<StringMsg>::add(sink, naming.robot_description, true)?;
    let mut ch = Channels {
        depth: Channel::add(sink, naming.depth, false)?,
        info: Channel::add(sink, naming.camera_info, false)?,
        labels: Channel::add(sink, naming.labels, false)?,
        colour: Channel::add(sink, naming.labels_colour, false)?,
        markers: Channel::add(sink, naming.markers, false)?,
        corrected: Channel::add(sink, naming.corrected, false)?,
        encoders: Channel::add(sink, naming.encoders, false)?,
        tf: Channel::add(sink, naming.tf, false)?,
    };
    let mut urdf = crate::robot_arg::urdf_text(robot)?;
    if !naming.frame_prefix.is_empty() {
        urdf = prefix_links(&urdf, naming.frame_prefix)?;
    }
    let mut pending: BTreeMap<u64, Pending> = BTreeMap::new();
    let mut written = 0u64;
    let mut described = false;
    let start = Instant::now();
    let done = |n: u64| {
        frames_wanted.is_some_and(|f| n >= f)
            || seconds.is_some_and(|s| start.elapsed().as_secs_f64() >= s)
    };
    let mut fk = Forward::for_robot(robot);
    let mut foreign = armpose_stage::SkipLog::default();
    let mut error: Option<anyhow::Error> = None;
    ports.run(
        &shutdown,
        &[
            depth.listener(),
            labels.listener(),
            joints.listener(),
            pose.listener(),
        ],
        Duration::from_millis(100),
        |_| {
            depth.drain(|h, px| {
                pending.entry(h.meta.seq).or_default().depth = Some((*h, px.to_vec()));
            })?;
            labels.drain(|h, px| {
                pending.entry(h.meta.seq).or_default().labels = Some((*h, px.to_vec()));
            })?;
            joints.drain(|j| pending.entry(j.meta.seq).or_default().joints = Some(*j))?;
            let mut poses = Vec::new();
            pose.drain(|p| poses.push(*p))?;
            for p in poses {
                if let Err(e) = robot_id.check("the pose", p.meta.robot_hash) {
                    foreign.skip(format_args!("frame {}: {e}; not recorded", p.meta.seq));
                    continue;
                }
                let Some(frame) = pending.remove(&p.meta.seq) else {
                    continue;
                };
                let Some((dh, depth_mm)) = &frame.depth else {
                    continue;
                };
                let t = p.meta.capture_time_ns;
                if !described {
                    description.write(sink, &StringMsg { data: urdf.clone() }, t)?;
                    described = true;
                }
                if let Err(e) = write_frame(
                    sink, &mut ch, robot, naming, &mut fk, &p, dh, depth_mm, &frame,
                ) {
                    error = Some(e);
                    return Ok(false);
                }
                if let Some(out) = &recorded {
                    out.send(&p.meta)?;
                }
                written += 1;
                if done(written) {
                    return Ok(false);
                }
            }
            while pending.len() > PENDING {
                pending.pop_first();
            }
            Ok(!done(written))
        },
    )?;
    match error {
        Some(e) => Err(e),
        None => Ok(written),
    }
}

fn header(t: u64, frame_id: &str) -> Header {
    Header {
        stamp: Time::from_ns(t),
        frame_id: frame_id.to_string(),
    }
}

fn transform(iso: &Isometry3<f64>) -> Transform {
    let (p, q) = (iso.translation.vector, iso.rotation.coords);
    Transform {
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
    }
}

/// The frame the images are in: the robot's camera link, or the external camera's frame.
fn camera_frame(robot: &Robot, external: bool) -> String {
    match robot.camera_link {
        Some(l) if !external => robot.links[l].name.clone(),
        _ => names::EXTERNAL_CAMERA_FRAME.to_string(),
    }
}

/// A sphere's colour for a confidence in 0..1: red (low) through yellow to green (high).
fn confidence_colour(c: f32) -> ColorRgba {
    let c = c.clamp(0.0, 1.0);
    ColorRgba {
        r: (2.0 * (1.0 - c)).min(1.0),
        g: (2.0 * c).min(1.0),
        b: 0.0,
        a: 0.9,
    }
}

#[expect(
    clippy::too_many_arguments,
    reason = "one frame's parts, written together"
)]
fn write_frame(
    w: &mut dyn MessageSink,
    ch: &mut Channels,
    robot: &Robot,
    naming: &Naming,
    fk: &mut Forward,
    p: &Pose,
    dh: &DepthHeader,
    depth_mm: &[u16],
    frame: &Pending,
) -> anyhow::Result<()> {
    let t = p.meta.capture_time_ns;
    let camera_pose = p.meta.camera_pose();
    let cam = naming.frame(&camera_frame(robot, camera_pose.is_some()));
    let camera = frames::camera_of(dh);
    ch.info
        .write(w, &convert::camera_info(header(t, &cam), &camera), t)?;
    ch.depth.write(
        w,
        &convert::depth_image(header(t, &cam), dh.width, dh.height, depth_mm),
        t,
    )?;
    if let Some((lh, px)) = &frame.labels {
        let ids: Vec<u8> = px.iter().map(|l| l.label).collect();
        let rgb: Vec<u8> = px
            .iter()
            .flat_map(|l| armpose_metrics::overlay::label_colour(l.label))
            .collect();
        ch.labels.write(
            w,
            &convert::byte_image(header(t, &cam), lh.width, lh.height, "mono8", ids),
            t,
        )?;
        ch.colour.write(
            w,
            &convert::byte_image(header(t, &cam), lh.width, lh.height, "rgb8", rgb),
            t,
        )?;
    }
    if let Some(j) = &frame.joints {
        let mut markers = vec![Marker {
            header: header(t, &cam),
            ns: "armpose_joints".into(),
            action: Marker::DELETEALL,
            ..Default::default()
        }];
        for (k, e) in j.joints[..j.n_joints as usize].iter().enumerate() {
            let Some((position, _)) = e.get() else {
                continue;
            };
            let [x, y, z] = position.map(f64::from);
            markers.push(Marker {
                header: header(t, &cam),
                ns: "armpose_joints".into(),
                id: k as i32,
                kind: Marker::SPHERE,
                action: Marker::ADD,
                pose: armpose_ros2::msg::Pose {
                    position: Point { x, y, z },
                    orientation: Quaternion::default(),
                },
                scale: Vector3 {
                    x: 0.04,
                    y: 0.04,
                    z: 0.04,
                },
                color: confidence_colour(e.confidence),
                ..Default::default()
            });
        }
        ch.markers.write(w, &MarkerArray { markers }, t)?;
    }
    let n = robot.actuated.len();
    let joint_names: Vec<String> = robot
        .actuated
        .iter()
        .map(|&j| robot.joints[j].name.clone())
        .collect();
    for (channel, values) in [
        (&mut ch.corrected, &p.corrected[..n]),
        (&mut ch.encoders, &p.encoders[..n]),
    ] {
        channel.write(
            w,
            &JointState {
                header: header(t, ""),
                name: joint_names.clone(),
                position: values.to_vec(),
                ..Default::default()
            },
            t,
        )?;
    }
    // The corrected robot: each joint's parent link to its child link.
    let q = frames::config_of(robot, &p.corrected);
    let mut transforms = Vec::new();
    if robot.forward_into(&q, fk).is_ok() {
        for j in &robot.joints {
            let rel = fk.links[j.parent].inverse() * fk.links[j.child];
            transforms.push(TransformStamped {
                header: header(t, &naming.frame(&robot.links[j.parent].name)),
                child_frame_id: naming.frame(&robot.links[j.child].name),
                transform: transform(&rel),
            });
        }
    }
    let root = &robot.links[robot.root].name;
    if !naming.frame_prefix.is_empty() {
        transforms.push(TransformStamped {
            header: header(t, root),
            child_frame_id: naming.frame(root),
            transform: transform(&Isometry3::identity()),
        });
    }
    if let Some(c) = camera_pose {
        let iso = armpose_robot::spatial::pose_from_array(&c);
        transforms.push(TransformStamped {
            header: header(t, &naming.frame(root)),
            child_frame_id: cam,
            transform: transform(&iso),
        });
    }
    ch.tf.write(w, &TfMessage { transforms }, t)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn prefixed_links_keep_the_robot_and_rename_only_links() {
        let urdf = r#"<?xml version="1.0"?>
<!-- a comment -->
<robot name="r">
  <link name="base"><visual><geometry><box size="1 1 1"/></geometry></visual></link>
  <link name="arm &amp; co"/>
  <joint name="j" type="revolute">
    <parent link="base"/><child link="arm &amp; co"/>
    <limit lower="-1" upper="1" effort="1" velocity="1"/>
  </joint>
  <gazebo reference="base"/>
</robot>
"#;
        let out = prefix_links(urdf, "armpose/").unwrap();
        assert_eq!(
            out,
            urdf.replace(r#"link name=""#, r#"link name="armpose/"#)
                .replace(r#"parent link=""#, r#"parent link="armpose/"#)
                .replace(r#"child link=""#, r#"child link="armpose/"#)
        );
        assert!(
            out.contains(r#"<joint name="j""#) && out.contains(r#"<gazebo reference="base"/>"#)
        );
    }

    #[test]
    fn the_default_robot_prefixed_is_the_same_robot_with_prefixed_links() {
        let robot = armpose_models::default_robot().unwrap();
        let text = prefix_links(armpose_models::DEFAULT_ROBOT_URDF, "armpose/").unwrap();
        let prefixed = Robot::from_text("prefixed", &text, None).unwrap();
        let names = |r: &Robot| r.links.iter().map(|l| l.name.clone()).collect::<Vec<_>>();
        let want: Vec<String> = names(&robot)
            .iter()
            .map(|n| format!("armpose/{n}"))
            .collect();
        assert_eq!(names(&prefixed), want);
        assert_eq!(prefixed.joints.len(), robot.joints.len());
        for (a, b) in prefixed.joints.iter().zip(&robot.joints) {
            assert_eq!((&a.name, a.parent, a.child), (&b.name, b.parent, b.child));
        }
    }
}
