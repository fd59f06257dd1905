//! Replay of a ROS 2 recording: the depth topic's images (16UC1 or 32FC1) become the frames, with
//! the intrinsics of the camera info topic; the joint states become each frame's encoder readings,
//! by joint name, interpolated to the depth image's stamp; `/tf` and `/tf_static` give an external
//! camera's pose in the robot's base frame. Each frame keeps its image's header stamp.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;

use armpose_dataset::{FrameRecord, PoseRecord, Truth};
use armpose_robot::{Intrinsics, Robot};
use armpose_ros2::msg::{CameraInfo, Header, Image, JointState, StringMsg, TfMessage};
use armpose_ros2::tf::TfBuffer;
use armpose_ros2::{Recording, Ros2Error, RosMessage, cdr, convert, topics as names};

use crate::producer::Produced;

/// The topics of a recording to read (`None`: the one topic of the type).
#[derive(Debug, Clone, Default)]
pub struct McapTopics {
    pub depth: Option<String>,
    pub camera_info: Option<String>,
    pub joints: Option<String>,
}

/// The first fields of a `sensor_msgs/msg/Image`, to scan a recording's images without copying
/// their pixels.
#[derive(serde::Deserialize)]
struct ImageHead {
    header: Header,
    height: u32,
    width: u32,
    encoding: String,
}

/// Where a frame's camera pose comes from.
enum CameraPose {
    /// On the robot: the encoders give it.
    OnRobot,
    /// An external camera: `base_T_camera` from the transform tree.
    Tf {
        tf: TfBuffer,
        base: String,
        camera: String,
    },
}

/// A recording opened for replay, checked against the robot.
pub struct McapSource {
    recording: Recording,
    depth_topic: String,
    camera: Intrinsics,
    /// Per joint the robot needs: (stamp ns, position) in time order.
    joints: BTreeMap<String, Vec<(u64, f64)>>,
    camera_pose: CameraPose,
    /// Ground truth by stamp (a recording `armpose export` made of a generated dataset).
    truth: BTreeMap<u64, Truth>,
    /// The first image's stamp: frame times are counted from it.
    origin_ns: u64,
    frames: usize,
    rate_hz: f64,
}

/// A message's stamp: its header's, or its log time when the header has none.
fn stamp_of(header: &Header, log_time_ns: u64) -> u64 {
    match header.stamp.to_ns() {
        0 => log_time_ns,
        t => t,
    }
}

fn content(topic: &str, what: String) -> Ros2Error {
    Ros2Error::Content {
        topic: topic.to_string(),
        what,
    }
}

impl McapSource {
    /// Opens `path` (a `.mcap` file or a rosbag2 folder) and reads what the frames need: the
    /// camera, the joint states and the transforms. A recording that lacks one, or whose joint
    /// states lack a joint the robot needs, is a clear error naming it.
    pub fn open(path: &Path, topics: &McapTopics, robot: &Robot) -> Result<McapSource, Ros2Error> {
        let recording = Recording::open(path)?;
        // The topic of each thing a frame needs: the one chosen, or the one of its type.
        let need = |chosen: &Option<String>, schema: &str, what: &str, option: &str| {
            recording
                .pick_topic(chosen.as_deref(), schema, what, option)?
                .ok_or_else(|| recording.missing(what, schema))
        };
        let depth_topic = need(&topics.depth, Image::NAME, "depth images", "--depth-topic")?;
        let info_topic = need(
            &topics.camera_info,
            CameraInfo::NAME,
            "camera info (the depth camera's intrinsics)",
            "--camera-info-topic",
        )?;
        let joints_topic = need(
            &topics.joints,
            JointState::NAME,
            "joint states (the encoders)",
            "--joints-topic",
        )?;
        let tf_topics: Vec<String> = recording
            .topics_of(TfMessage::NAME)
            .into_iter()
            .map(str::to_string)
            .collect();

        let mut camera: Option<Intrinsics> = None;
        let mut histories: BTreeMap<String, Vec<(u64, f64)>> = BTreeMap::new();
        let mut tf = TfBuffer::default();
        let (mut frames, mut first, mut last) = (0usize, None::<u64>, 0u64);
        let mut camera_frame = String::new();
        let mut truth = BTreeMap::new();
        let mut wanted: Vec<&str> = vec![&depth_topic, &info_topic, &joints_topic];
        wanted.extend(tf_topics.iter().map(String::as_str));
        let has_truth = recording.topics_of(StringMsg::NAME).contains(&names::TRUTH);
        if has_truth {
            wanted.push(names::TRUTH);
        }
        for m in recording.messages(&wanted)? {
            let m = match m {
                Ok(m) => m,
                // A recording cut short (its recorder stopped): the images before the cut play.
                Err(e) if frames > 0 => {
                    tracing::warn!("{e}; replaying the {frames} depth images before it");
                    break;
                }
                Err(e) => return Err(e),
            };
            let topic = m.channel.topic.as_str();
            if topic == depth_topic {
                let head: ImageHead = cdr::decode_as(&m.data, topic, Image::NAME)?;
                if let Some(c) = &camera
                    && (head.width, head.height) != (c.width, c.height)
                {
                    return Err(content(
                        topic,
                        format!(
                            "a {}x{} image, but the camera info is of a {}x{} camera",
                            head.width, head.height, c.width, c.height
                        ),
                    ));
                }
                if !matches!(head.encoding.as_str(), "16UC1" | "mono16" | "32FC1") {
                    return Err(content(
                        topic,
                        convert::ConvertError::Encoding(head.encoding).to_string(),
                    ));
                }
                let t = stamp_of(&head.header, m.log_time_ns);
                first.get_or_insert(t);
                last = t;
                if frames == 0 {
                    camera_frame = head.header.frame_id.clone();
                }
                frames += 1;
            } else if topic == info_topic {
                let info: CameraInfo = cdr::decode(&m.data, topic)?;
                let c = convert::intrinsics(&info).map_err(|e| content(topic, e.to_string()))?;
                match &camera {
                    None => camera = Some(c),
                    Some(prev) if !prev.same_camera(&c) => {
                        return Err(content(
                            topic,
                            format!("the camera changes during the recording: {prev}, then {c}"),
                        ));
                    }
                    Some(_) => {}
                }
            } else if topic == joints_topic {
                let js: JointState = cdr::decode(&m.data, topic)?;
                if js.position.len() != js.name.len() {
                    return Err(content(
                        topic,
                        format!(
                            "a joint state of {} names and {} positions",
                            js.name.len(),
                            js.position.len()
                        ),
                    ));
                }
                let t = stamp_of(&js.header, m.log_time_ns);
                for (name, &q) in js.name.iter().zip(&js.position) {
                    if q.is_finite() {
                        let h = histories.entry(name.clone()).or_default();
                        let at = h.partition_point(|(s, _)| *s <= t);
                        h.insert(at, (t, q));
                    }
                }
            } else if topic == names::TRUTH {
                let msg: StringMsg = cdr::decode(&m.data, topic)?;
                let t: Truth = serde_json::from_str(&msg.data)
                    .map_err(|e| content(topic, format!("not a truth record: {e}")))?;
                truth.insert(m.log_time_ns, t);
            } else {
                let msg: TfMessage = cdr::decode(&m.data, topic)?;
                tf.add(&msg, topic.ends_with("tf_static"));
            }
        }
        let camera = camera.ok_or_else(|| {
            recording.missing("camera info message on its topic", CameraInfo::NAME)
        })?;
        let Some(origin_ns) = first else {
            return Err(content(
                &depth_topic,
                "no depth image in the recording".into(),
            ));
        };

        let needed: Vec<&str> = robot
            .actuated
            .iter()
            .map(|&j| robot.joints[j].name.as_str())
            .collect();
        let lacking: Vec<&str> = needed
            .iter()
            .copied()
            .filter(|n| !histories.contains_key(*n))
            .collect();
        if !lacking.is_empty() {
            let has: Vec<&str> = histories.keys().map(String::as_str).collect();
            return Err(content(
                &joints_topic,
                format!(
                    "the joint states lack joints robot {} needs: {} (they have: {})",
                    robot.name,
                    lacking.join(", "),
                    if has.is_empty() {
                        "none".into()
                    } else {
                        has.join(", ")
                    }
                ),
            ));
        }
        histories.retain(|n, _| needed.contains(&n.as_str()));

        let camera_pose = camera_pose_source(robot, &camera_frame, tf, origin_ns, &depth_topic)?;
        let span_s = (last - origin_ns) as f64 / 1e9;
        let rate_hz = if frames > 1 && span_s > 0.0 {
            (frames - 1) as f64 / span_s
        } else {
            30.0
        };
        Ok(McapSource {
            recording,
            depth_topic,
            camera,
            joints: histories,
            camera_pose,
            truth,
            origin_ns,
            frames,
            rate_hz,
        })
    }

    /// The depth camera.
    pub fn camera(&self) -> Intrinsics {
        self.camera
    }

    /// The depth images' mean rate.
    pub fn rate_hz(&self) -> f64 {
        self.rate_hz
    }

    /// Depth images in the recording (at least one: a recording without is refused at open).
    pub fn len(&self) -> usize {
        self.frames
    }

    /// Whether the recording has no depth images: never once opened (`open` refuses one).
    pub fn is_empty(&self) -> bool {
        self.frames == 0
    }

    /// The first image's stamp, nanoseconds since the Unix epoch: frame `i`'s recorded time is
    /// this plus its `timestamp_s`.
    pub fn origin_ns(&self) -> u64 {
        self.origin_ns
    }

    /// Each encoder's reading at `t`: linear between the readings around it, the nearest one
    /// before the first or after the last.
    fn encoders_at(&self, t: u64) -> BTreeMap<String, f64> {
        self.joints
            .iter()
            .map(|(name, h)| {
                let i = h.partition_point(|(s, _)| *s <= t);
                let q = match (i.checked_sub(1).map(|k| h[k]), h.get(i)) {
                    (Some((t0, q0)), Some(&(t1, q1))) if t1 > t0 => {
                        q0 + (q1 - q0) * (t - t0) as f64 / (t1 - t0) as f64
                    }
                    (Some((_, q0)), _) => q0,
                    (None, Some(&(_, q1))) => q1,
                    (None, None) => f64::NAN,
                };
                (name.clone(), q)
            })
            .collect()
    }

    /// The frames in order, once; `each` takes each one (or the error of an image that cannot be
    /// used) and returns false to stop.
    pub fn for_each_frame(
        &self,
        mut each: impl FnMut(Result<Produced, String>) -> bool,
    ) -> Result<(), Ros2Error> {
        let file = self.recording.path().display().to_string();
        let topics = [self.depth_topic.as_str()];
        // The images the opening scan counted: a recording cut short ends before its cut.
        for (i, m) in self
            .recording
            .messages(&topics)?
            .enumerate()
            .take(self.frames)
        {
            let m = m?;
            let name: Arc<str> = format!("{file} {} image {i}", self.depth_topic).into();
            let r = self
                .frame(i as u64, &m.data, m.log_time_ns)
                .map(|(record, depth)| Produced {
                    name: name.clone(),
                    record: Arc::new(record),
                    depth_mm: depth.into(),
                });
            if !each(r.map_err(|e| format!("{name}: {e}"))) {
                break;
            }
        }
        Ok(())
    }

    fn frame(
        &self,
        seq: u64,
        data: &[u8],
        log_time_ns: u64,
    ) -> Result<(FrameRecord, Vec<u16>), String> {
        let img: Image = cdr::decode(data, &self.depth_topic).map_err(|e| e.to_string())?;
        if (img.width, img.height) != (self.camera.width, self.camera.height) {
            return Err(format!(
                "a {}x{} image of a {}x{} camera",
                img.width, img.height, self.camera.width, self.camera.height
            ));
        }
        let depth = convert::depth_mm(&img).map_err(|e| e.to_string())?;
        let t = stamp_of(&img.header, log_time_ns);
        let camera_pose = match &self.camera_pose {
            CameraPose::OnRobot => None,
            CameraPose::Tf { tf, base, camera } => {
                let iso = tf
                    .lookup(base, camera, t)
                    .ok_or_else(|| format!("no transform from {base} to {camera} at this time"))?;
                let (p, q) = (iso.translation.vector, iso.rotation.coords);
                Some(PoseRecord {
                    translation: [p.x, p.y, p.z],
                    rotation_xyzw: [q.x, q.y, q.z, q.w],
                })
            }
        };
        let record = FrameRecord {
            seq,
            timestamp_s: t.saturating_sub(self.origin_ns) as f64 / 1e9,
            encoders: self.encoders_at(t),
            camera_pose,
            truth: self.truth.get(&log_time_ns).cloned(),
        };
        Ok((record, depth))
    }
}

/// How the camera's pose is known: the robot's camera link (the encoders give it), or an external
/// camera's transform from the robot's base in the recording's transform tree.
fn camera_pose_source(
    robot: &Robot,
    frame: &str,
    tf: TfBuffer,
    at_ns: u64,
    depth_topic: &str,
) -> Result<CameraPose, Ros2Error> {
    let camera_link = robot.camera_link.map(|l| robot.links[l].name.as_str());
    if camera_link == Some(frame) {
        return Ok(CameraPose::OnRobot);
    }
    if robot.link(frame).is_some() {
        return Err(content(
            depth_topic,
            format!(
                "the images are in frame {frame}, a link of robot {} but not its camera link \
                 ({}); name it camera_link in the robot's armpose.toml",
                robot.name,
                camera_link.unwrap_or("none")
            ),
        ));
    }
    let base = robot.links[robot.root].name.clone();
    if tf.lookup(&base, frame, at_ns).is_none() {
        return Err(content(
            depth_topic,
            format!(
                "the images are in frame {frame:?}, which is not on robot {}, and /tf and \
                 /tf_static have no path from its base {base} to it (frames there: {})",
                robot.name,
                {
                    let names = tf.frame_names();
                    if names.is_empty() {
                        "none".into()
                    } else {
                        names.join(", ")
                    }
                }
            ),
        ));
    }
    Ok(CameraPose::Tf {
        tf,
        base,
        camera: frame.to_string(),
    })
}
