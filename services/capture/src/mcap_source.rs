//! Replay of a ROS 2 recording: the depth topic's images (16UC1 or 32FC1) become the frames, with
//! the intrinsics of the camera info topic; the joint states become each frame's encoder readings,
//! by joint name, interpolated to the depth image's stamp; `/tf` and `/tf_static` give an external
//! camera's pose in the robot's base frame. Each frame keeps its image's header stamp.
//!
//! The mapping from messages to frames is [`armpose_ros2::frames::FrameMapper`], which a live
//! ROS 2 source shares; this reads the file twice: once for what the frames need (camera, joint
//! states, transforms, truth; the images' headers), then the images, one frame each. A camera
//! that `/tf_static` fixes to the robot's camera link with an offset is refused for now: the
//! pipeline places the camera at its link's own frame.

use std::path::Path;
use std::sync::Arc;

use armpose_robot::{Intrinsics, Robot};
use armpose_ros2::frames::{CameraPoseSource, FrameMapper, is_static_tf_topic};
use armpose_ros2::msg::{CameraInfo, Image, JointState, StringMsg, TfMessage};
use armpose_ros2::{Recording, Ros2Error, RosMessage, topics as names};

use crate::producer::Produced;

/// The topics of a recording to read (`None`: the one topic of the type).
#[derive(Debug, Clone, Default)]
pub struct McapTopics {
    pub depth: Option<String>,
    pub camera_info: Option<String>,
    pub joints: Option<String>,
}

/// A recording opened for replay, checked against the robot.
pub struct McapSource {
    recording: Recording,
    depth_topic: String,
    camera: Intrinsics,
    /// What the frames need of the recording's other topics: the joint states, transforms and
    /// truth.
    mapper: FrameMapper,
    camera_pose: CameraPoseSource,
    /// The first image's stamp: frame times are counted from it.
    origin_ns: u64,
    frames: usize,
    rate_hz: f64,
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

        let mut mapper = FrameMapper::new(robot);
        let (mut frames, mut first, mut last) = (0usize, None::<u64>, 0u64);
        let mut camera_frame = String::new();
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
                let head = mapper.image_head(topic, &m.data)?;
                let t = head.stamp(m.log_time_ns);
                first.get_or_insert(t);
                last = t;
                if frames == 0 {
                    camera_frame = head.header.frame_id;
                }
                frames += 1;
            } else if topic == info_topic {
                mapper.camera_info(topic, &m.data)?;
            } else if topic == joints_topic {
                mapper.joint_state(topic, &m.data, m.log_time_ns)?;
            } else if topic == names::TRUTH {
                mapper.truth(topic, &m.data, m.log_time_ns)?;
            } else {
                mapper.tf(topic, &m.data, is_static_tf_topic(topic))?;
            }
        }
        let camera = mapper.camera().ok_or_else(|| {
            recording.missing("camera info message on its topic", CameraInfo::NAME)
        })?;
        let Some(origin_ns) = first else {
            return Err(Ros2Error::Content {
                topic: depth_topic,
                what: "no depth image in the recording".into(),
            });
        };
        if let Some(e) = mapper.lacking_joints(&joints_topic) {
            return Err(e);
        }
        let camera_pose = mapper.camera_pose_source(&camera_frame, origin_ns, &depth_topic)?;
        // The pipeline places a camera on the robot at its camera link's own frame.
        if let CameraPoseSource::OnRobot { mount: Some(mount) } = &camera_pose {
            return Err(mapper.mount_error(&camera_frame, mount, &depth_topic));
        }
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
            mapper,
            camera_pose,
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
                .mapper
                .frame(
                    i as u64,
                    self.origin_ns,
                    &self.depth_topic,
                    &m.data,
                    m.log_time_ns,
                    &self.camera_pose,
                )
                .map(|(record, depth)| Produced {
                    name: name.clone(),
                    record: Arc::new(record),
                    depth_mm: depth.into(),
                    stamp_ns: None,
                });
            if !each(r.map_err(|e| format!("{name}: {e}"))) {
                break;
            }
        }
        Ok(())
    }
}
