//! `armpose record --format mcap`: the pipeline's frames as a ROS 2 recording that Foxglove opens
//! and `ros2 bag play` plays. Per frame whose pose arrived: the depth image and its camera info,
//! the labels (`mono8` label values and an `rgb8` colour view), the joint estimates as spheres
//! coloured by confidence, the corrected pose and the encoders as joint states, and `/tf` of the
//! corrected robot; once, latched, the robot's URDF. Every message carries the frame's sensor
//! time (a replayed ROS 2 recording's own header stamp).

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

/// Sends the namespace's frames, as ROS 2 messages, to `sink` (as node `node`) until the limits
/// or Ctrl-C; returns the frames sent.
pub fn stream(
    sink: &mut dyn MessageSink,
    node: &str,
    namespace: &str,
    robot: &Robot,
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
    let mut description = Channel::<StringMsg>::add(sink, names::ROBOT_DESCRIPTION, true)?;
    let mut ch = Channels {
        depth: Channel::add(sink, names::DEPTH, false)?,
        info: Channel::add(sink, names::CAMERA_INFO, false)?,
        labels: Channel::add(sink, names::LABELS, false)?,
        colour: Channel::add(sink, names::LABELS_COLOUR, false)?,
        markers: Channel::add(sink, names::JOINTS, false)?,
        corrected: Channel::add(sink, names::CORRECTED, false)?,
        encoders: Channel::add(sink, names::ENCODERS, false)?,
        tf: Channel::add(sink, names::TF, false)?,
    };
    let urdf = crate::robot_arg::urdf_text(robot)?;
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
                if let Err(e) = write_frame(sink, &mut ch, robot, &mut fk, &p, dh, depth_mm, &frame)
                {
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
    fk: &mut Forward,
    p: &Pose,
    dh: &DepthHeader,
    depth_mm: &[u16],
    frame: &Pending,
) -> anyhow::Result<()> {
    let t = p.meta.capture_time_ns;
    let camera_pose = p.meta.camera_pose();
    let cam = camera_frame(robot, camera_pose.is_some());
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
                header: header(t, &robot.links[j.parent].name),
                child_frame_id: robot.links[j.child].name.clone(),
                transform: transform(&rel),
            });
        }
    }
    if let Some(c) = camera_pose {
        let iso = armpose_robot::spatial::pose_from_array(&c);
        transforms.push(TransformStamped {
            header: header(t, &robot.links[robot.root].name),
            child_frame_id: cam,
            transform: transform(&iso),
        });
    }
    ch.tf.write(w, &TfMessage { transforms }, t)?;
    Ok(())
}
