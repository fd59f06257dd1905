//! From ROS 2 messages to armpose frames, for every source of them: a recording replayed (which
//! reads its file twice, first what the frames need, then the images) and a live ROS 2 source
//! (whose messages arrive one by one). Each message is given as its CDR bytes, encapsulation
//! header first, as MCAP stores it and as DDS delivers it.
//!
//! A [`FrameMapper`] is fed the messages as they come: the camera info ([`FrameMapper::camera_info`],
//! refusing a change of camera), the joint states ([`FrameMapper::joint_state`], matched to the
//! robot's joints by name and kept in time order), `/tf` and `/tf_static` ([`FrameMapper::tf`])
//! and the ground truth of a generated recording ([`FrameMapper::truth`]). It then makes each depth
//! image a frame ([`FrameMapper::frame`]): the depth in millimetres, each encoder's reading
//! interpolated to the image's stamp ([`stamp_of`]), and the camera's pose as
//! [`FrameMapper::camera_pose_source`] found it: on the robot (its camera link, which the encoders
//! place) or an external camera that the transform tree places in the robot's base frame.

use std::collections::{BTreeMap, BTreeSet};

use armpose_dataset::{FrameRecord, PoseRecord, Truth};
use armpose_robot::{Intrinsics, Robot};
use nalgebra::Isometry3;

use crate::error::Ros2Error;
use crate::msg::{CameraInfo, Header, Image, JointState, StringMsg, TfMessage};
use crate::schema::RosMessage;
use crate::tf::TfBuffer;
use crate::{cdr, convert};

/// How far from the identity (metres, radians) a camera's mount on its link may be and still be
/// taken as none: the images are then in the camera link's own frame. Above rounding: a URDF
/// written with `1.5707963` against a driver's exact pi/2 differs by 3e-8 rad.
pub const MOUNT_TOLERANCE: f64 = 1e-6;

/// How far a joint state may be stamped before the newest reading and still belong to the same
/// sequence (readings of one sequence come out of order by milliseconds, not by a second).
pub const JUMP_BACK_NS: u64 = 1_000_000_000;

/// A message's stamp, nanoseconds since the Unix epoch: its header's, or its log time (when it was
/// recorded or received) when the header has none.
pub fn stamp_of(header: &Header, log_time_ns: u64) -> u64 {
    match header.stamp.to_ns() {
        0 => log_time_ns,
        t => t,
    }
}

/// Whether transforms on `topic` are static (valid at every time): `/tf_static`, or a topic
/// ending in `tf_static` (a namespaced one).
pub fn is_static_tf_topic(topic: &str) -> bool {
    topic.ends_with("tf_static")
}

/// The error of what `topic` carries.
fn content(topic: &str, what: String) -> Ros2Error {
    Ros2Error::Content {
        topic: topic.to_string(),
        what,
    }
}

/// The first fields of a `sensor_msgs/msg/Image`: its header, size and encoding, read without
/// copying its pixels.
#[derive(Debug, Clone, PartialEq, serde::Deserialize)]
pub struct ImageHead {
    pub header: Header,
    pub height: u32,
    pub width: u32,
    pub encoding: String,
}

impl ImageHead {
    /// The image's stamp ([`stamp_of`]).
    pub fn stamp(&self, log_time_ns: u64) -> u64 {
        stamp_of(&self.header, log_time_ns)
    }
}

/// What a camera info message told of the camera.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CameraChange {
    /// The first camera info: the camera is now known.
    First(Intrinsics),
    /// The camera already known (a driver sends its camera info with every image).
    Same,
}

/// Where each frame's camera pose comes from.
#[derive(Debug, Clone, PartialEq)]
pub enum CameraPoseSource {
    /// The camera rides on the robot: its camera link, which the encoders (and the fit) place.
    /// `mount` is `camera_link_T_image` when the images are in a frame of their own that
    /// `/tf_static` fixes to the camera link or to a link the robot's fixed joints hold to it (a
    /// driver's optical frame under the camera's housing link), `None` when that is the identity
    /// (within [`MOUNT_TOLERANCE`]) or the images are in the camera link's frame.
    OnRobot { mount: Option<Isometry3<f64>> },
    /// An external camera, which the transform tree places: `base_T_camera` =
    /// `base_t_anchor * anchor_T_camera(t)`, with `anchor_T_camera` from `/tf` and `/tf_static` at
    /// each image's stamp. `anchor` is the robot's base, or a link the robot's fixed joints hold
    /// to it (`base_t_anchor` from the robot model); `/tf` between the robot's own links is never
    /// used.
    External {
        base: String,
        anchor: String,
        base_t_anchor: Isometry3<f64>,
        camera: String,
    },
}

/// Whether `iso` is the identity within [`MOUNT_TOLERANCE`].
fn is_identity(iso: &Isometry3<f64>) -> bool {
    iso.translation.vector.norm() <= MOUNT_TOLERANCE && iso.rotation.angle() <= MOUNT_TOLERANCE
}

/// Where a link is among the links that the robot's fixed joints hold together.
#[derive(Debug, Clone, Copy)]
struct Rigid {
    /// The top link of its group: the base, or the child of a joint that moves.
    top: usize,
    /// `top_T_link`, from the fixed joints' origins.
    pose: Isometry3<f64>,
}

/// What of the robot the mapping needs.
#[derive(Debug, Clone)]
struct RobotFrames {
    name: String,
    /// The actuated joints' names, which the encoders give.
    needed: Vec<String>,
    /// Each link by name, in its rigid group.
    links: BTreeMap<String, Rigid>,
    root: usize,
    base: String,
    camera_link: Option<String>,
}

impl RobotFrames {
    fn of(robot: &Robot) -> RobotFrames {
        let rigid = |mut link: usize| {
            let mut pose = Isometry3::identity();
            while let Some(j) = robot.links[link].parent_joint {
                let joint = &robot.joints[j];
                if joint.kind != armpose_robot::JointKind::Fixed {
                    break;
                }
                pose = joint.origin * pose;
                link = joint.parent;
            }
            Rigid { top: link, pose }
        };
        RobotFrames {
            name: robot.name.clone(),
            needed: robot
                .actuated
                .iter()
                .map(|&j| robot.joints[j].name.clone())
                .collect(),
            links: (0..robot.links.len())
                .map(|l| (robot.links[l].name.clone(), rigid(l)))
                .collect(),
            root: robot.root,
            base: robot.links[robot.root].name.clone(),
            camera_link: robot.camera_link.map(|l| robot.links[l].name.clone()),
        }
    }
}

/// The mapping from one robot's ROS 2 messages to its frames, fed message by message.
#[derive(Debug, Clone)]
pub struct FrameMapper {
    robot: RobotFrames,
    camera: Option<Intrinsics>,
    /// Per joint the robot needs: (stamp ns, position) in time order.
    joints: BTreeMap<String, Vec<(u64, f64)>>,
    /// The other joints the joint states name (with a finite position), for error messages.
    other_joints: BTreeSet<String>,
    tf: TfBuffer,
    /// Ground truth by log time (a recording `armpose export` made of a generated dataset
    /// records it at its depth image's log time).
    truth: BTreeMap<u64, Truth>,
}

impl FrameMapper {
    /// A mapper for `robot`'s messages, knowing nothing yet.
    pub fn new(robot: &Robot) -> FrameMapper {
        FrameMapper {
            robot: RobotFrames::of(robot),
            camera: None,
            joints: BTreeMap::new(),
            other_joints: BTreeSet::new(),
            tf: TfBuffer::default(),
            truth: BTreeMap::new(),
        }
    }

    /// The depth camera, once a camera info has come.
    pub fn camera(&self) -> Option<Intrinsics> {
        self.camera
    }

    /// The transforms received so far (`/tf` and `/tf_static`).
    pub fn transforms(&self) -> &TfBuffer {
        &self.tf
    }

    /// A `sensor_msgs/msg/CameraInfo` on `topic`: the first gives the camera; a later one of
    /// another camera is refused (a forest fits one camera), as is one that is distorted, binned
    /// or no pinhole camera's ([`convert::intrinsics`]).
    pub fn camera_info(&mut self, topic: &str, cdr: &[u8]) -> Result<CameraChange, Ros2Error> {
        let info: CameraInfo = cdr::decode(cdr, topic)?;
        let c = convert::intrinsics(&info).map_err(|e| content(topic, e.to_string()))?;
        match &self.camera {
            None => {
                self.camera = Some(c);
                Ok(CameraChange::First(c))
            }
            Some(prev) if !prev.same_camera(&c) => Err(content(
                topic,
                format!("the camera changes during the recording: {prev}, then {c}"),
            )),
            Some(_) => Ok(CameraChange::Same),
        }
    }

    /// A `sensor_msgs/msg/JointState` on `topic`, recorded or received at `log_time_ns`: each
    /// named joint's position at the message's stamp ([`stamp_of`]), in any order of names and
    /// of arrival. Positions that are not finite are left out; a message whose names and
    /// positions differ in number is refused. A message stamped more than [`JUMP_BACK_NS`] before
    /// the newest reading starts a new sequence (a driver restarted, a recording played in a
    /// loop): the readings of the old one are forgotten, so that no frame of the new one takes
    /// a joint's value from the old.
    pub fn joint_state(
        &mut self,
        topic: &str,
        cdr: &[u8],
        log_time_ns: u64,
    ) -> Result<(), Ros2Error> {
        let js: JointState = cdr::decode(cdr, topic)?;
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
        let t = stamp_of(&js.header, log_time_ns);
        let newest = self
            .joints
            .values()
            .filter_map(|h| h.last().map(|&(s, _)| s))
            .max();
        if newest.is_some_and(|n| t.saturating_add(JUMP_BACK_NS) < n) {
            self.joints.clear();
        }
        for (name, &q) in js.name.iter().zip(&js.position) {
            if !q.is_finite() {
                continue;
            }
            if !self.robot.needed.contains(name) {
                if !self.other_joints.contains(name) {
                    self.other_joints.insert(name.clone());
                }
                continue;
            }
            let h = self.joints.entry(name.clone()).or_default();
            let at = h.partition_point(|(s, _)| *s <= t);
            h.insert(at, (t, q));
        }
        Ok(())
    }

    /// A `tf2_msgs/msg/TFMessage` on `topic`; `is_static`: from `/tf_static`
    /// ([`is_static_tf_topic`]), valid at every time.
    pub fn tf(&mut self, topic: &str, cdr: &[u8], is_static: bool) -> Result<(), Ros2Error> {
        let msg: TfMessage = cdr::decode(cdr, topic)?;
        self.tf.add(&msg, is_static);
        Ok(())
    }

    /// A `std_msgs/msg/String` holding a dataset's truth record as JSON (`/armpose/truth`),
    /// recorded at `log_time_ns`: the truth of the depth image recorded at the same time.
    pub fn truth(&mut self, topic: &str, cdr: &[u8], log_time_ns: u64) -> Result<(), Ros2Error> {
        let msg: StringMsg = cdr::decode(cdr, topic)?;
        let t: Truth = serde_json::from_str(&msg.data)
            .map_err(|e| content(topic, format!("not a truth record: {e}")))?;
        self.truth.insert(log_time_ns, t);
        Ok(())
    }

    /// The error naming the joints the robot needs that no joint state on `joints_topic` has
    /// given yet, and those they gave; `None` when none is lacking.
    pub fn lacking_joints(&self, joints_topic: &str) -> Option<Ros2Error> {
        let lacking: Vec<&str> = self
            .robot
            .needed
            .iter()
            .map(String::as_str)
            .filter(|n| !self.joints.contains_key(*n))
            .collect();
        if lacking.is_empty() {
            return None;
        }
        let has: BTreeSet<&str> = self
            .joints
            .keys()
            .chain(&self.other_joints)
            .map(String::as_str)
            .collect();
        Some(content(
            joints_topic,
            format!(
                "the joint states lack joints robot {} needs: {} (they have: {})",
                self.robot.name,
                lacking.join(", "),
                if has.is_empty() {
                    "none".into()
                } else {
                    has.into_iter().collect::<Vec<_>>().join(", ")
                }
            ),
        ))
    }

    /// The newest time up to which every joint the robot needs has been read: the least of each
    /// one's newest stamp (an image stamped at or before it has its encoders interpolated, not
    /// held from an older reading). `None` while a joint has no reading; `u64::MAX` for a robot
    /// without moving joints.
    pub fn newest_joint_stamp(&self) -> Option<u64> {
        self.robot
            .needed
            .iter()
            .map(|n| self.joints.get(n).and_then(|h| h.last()).map(|&(t, _)| t))
            .try_fold(u64::MAX, |least, t| t.map(|t| least.min(t)))
    }

    /// The joints the robot needs whose newest reading is older than `t_ns` (or that have none),
    /// for a live source to say which joints hold an image back.
    pub fn joints_read_before(&self, t_ns: u64) -> Vec<&str> {
        self.robot
            .needed
            .iter()
            .filter(|n| {
                self.joints
                    .get(n.as_str())
                    .and_then(|h| h.last())
                    .is_none_or(|&(t, _)| t < t_ns)
            })
            .map(String::as_str)
            .collect()
    }

    /// Forgets what no frame stamped at or after `t_ns` needs (a bound on memory for a live
    /// source): per joint and per transform, the readings before `t_ns` but the latest of them;
    /// the truth records logged before `t_ns`.
    pub fn prune_before(&mut self, t_ns: u64) {
        for h in self.joints.values_mut() {
            let older = h.partition_point(|(s, _)| *s < t_ns);
            h.drain(..older.saturating_sub(1));
        }
        self.tf.prune_before(t_ns);
        self.truth = self.truth.split_off(&t_ns);
    }

    /// Each joint the robot needs (that has a reading) at `t`: linear between the readings
    /// around it, the nearest one before the first or after the last.
    pub fn encoders_at(&self, t: u64) -> BTreeMap<String, f64> {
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

    /// The header, size and encoding of a depth image on `topic`, read without its pixels. An
    /// encoding that is no depth (16UC1, mono16, 32FC1) is refused, and so is a size other than
    /// the camera's, once the camera is known.
    pub fn image_head(&self, topic: &str, cdr: &[u8]) -> Result<ImageHead, Ros2Error> {
        let head: ImageHead = cdr::decode_as(cdr, topic, Image::NAME)?;
        if let Some(c) = &self.camera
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
        Ok(head)
    }

    /// How the camera's pose is known for images in frame `frame_id` (on `depth_topic`, which
    /// errors name), from the transforms received so far at `at_ns`; evaluate it again when new
    /// transforms may change it (a live `/tf_static` can come after the first images).
    ///
    /// - The robot's camera link: on the robot.
    /// - Another of the robot's links: refused (name it camera_link in the robot's description).
    /// - A frame of its own: the transforms above it, up to the first of the robot's links they
    ///   reach. `/tf_static` fixing it to the camera link, or to a link the robot's fixed joints
    ///   hold to the camera link: on the robot, with that mount (a driver's optical frame;
    ///   [`FrameMapper::mount_error`] for a pipeline that cannot use a mount other than the
    ///   identity). The base, or a link the robot's fixed joints hold to it: an external camera.
    ///   Another link (one that moves), or a hop to the camera's links through `/tf`: refused.
    ///   Reaching no link of the robot: an external camera if the tree connects the robot's base
    ///   to the frame, else refused.
    ///
    /// `/tf` between the robot's own links (a robot_state_publisher's, from the encoders) never
    /// places the camera.
    pub fn camera_pose_source(
        &self,
        frame_id: &str,
        at_ns: u64,
        depth_topic: &str,
    ) -> Result<CameraPoseSource, Ros2Error> {
        let r = &self.robot;
        let frame = frame_id;
        let camera_link = r.camera_link.as_deref();
        if camera_link == Some(frame) {
            return Ok(CameraPoseSource::OnRobot { mount: None });
        }
        if r.links.contains_key(frame) {
            return Err(content(
                depth_topic,
                format!(
                    "the images are in frame {frame}, a link of robot {} but not its camera link \
                     ({}); name it camera_link in the robot's armpose.toml",
                    r.name,
                    camera_link.unwrap_or("none")
                ),
            ));
        }
        let external = |anchor: &str, base_t_anchor: Isometry3<f64>| CameraPoseSource::External {
            base: r.base.clone(),
            anchor: anchor.to_string(),
            base_t_anchor,
            camera: frame.to_string(),
        };
        // The first link of the robot above the frame, and how the frame hangs from it.
        let attached = self
            .tf
            .ancestors(frame, at_ns)
            .into_iter()
            .find_map(|a| r.links.get(&a.frame).map(|rigid| (a, *rigid)));
        if let Some((a, link)) = attached {
            let camera = camera_link.and_then(|c| r.links.get(c).map(|rigid| (c, *rigid)));
            // A link the robot's fixed joints hold to the camera link (the camera link itself,
            // or the link of the camera's housing): on the robot.
            if let Some((c, cam)) = camera
                && cam.top == link.top
            {
                if !a.fixed {
                    let on = if a.frame == c {
                        format!("the camera link {c}")
                    } else {
                        format!("link {}, which holds its camera link {c}", a.frame)
                    };
                    return Err(content(
                        depth_topic,
                        format!(
                            "the images are in frame {frame:?}, which /tf (not only /tf_static) \
                             places on {on} of robot {}: a camera on the robot is fixed to its \
                             link; publish that transform on /tf_static",
                            r.name
                        ),
                    ));
                }
                // camera_T_image = (top_T_camera)^-1 top_T_link link_T_image
                let mount = cam.pose.inverse() * link.pose * a.pose;
                let mount = (!is_identity(&mount)).then_some(mount);
                return Ok(CameraPoseSource::OnRobot { mount });
            }
            if link.top == r.root {
                return Ok(external(&a.frame, link.pose));
            }
            let how = if a.fixed {
                "/tf_static fixes to"
            } else {
                "/tf places on"
            };
            return Err(content(
                depth_topic,
                format!(
                    "the images are in frame {frame:?}, which {how} link {} of robot {}, a link \
                     that moves with the joints but is not its camera link ({}): add the \
                     camera's frame to the robot's URDF (a fixed joint from {} to a link {frame}) \
                     and name it camera_link in the robot's armpose.toml",
                    a.frame,
                    r.name,
                    camera_link.unwrap_or("none"),
                    a.frame
                ),
            ));
        }
        if self.tf.lookup(&r.base, frame, at_ns).is_none() {
            return Err(content(
                depth_topic,
                format!(
                    "the images are in frame {frame:?}, which is not on robot {}, and /tf and \
                     /tf_static have no path from its base {} to it (frames there: {})",
                    r.name,
                    r.base,
                    {
                        let names = self.tf.frame_names();
                        if names.is_empty() {
                            "none".into()
                        } else {
                            names.join(", ")
                        }
                    }
                ),
            ));
        }
        Ok(external(&r.base, Isometry3::identity()))
    }

    /// The error for images in frame `frame_id` that `/tf_static` fixes to the robot's camera
    /// link with `mount` (`camera_link_T_image`, not the identity), for a pipeline that places
    /// the camera at its link's own frame: it names the frames and the offset, as the URDF joint
    /// that would make the frame a link of the robot.
    pub fn mount_error(
        &self,
        frame_id: &str,
        mount: &Isometry3<f64>,
        depth_topic: &str,
    ) -> Ros2Error {
        let link = self.robot.camera_link.as_deref().unwrap_or("none");
        let p = mount.translation.vector;
        let (roll, pitch, yaw) = mount.rotation.euler_angles();
        content(
            depth_topic,
            format!(
                "the images are in frame {frame_id:?}, which /tf_static fixes to the camera link \
                 {link} of robot {} with an offset, but the pipeline places the camera at its \
                 link's own frame: add the frame to the robot's URDF, a link {frame_id} with a \
                 fixed joint from {link} at <origin xyz=\"{} {} {}\" rpy=\"{roll} {pitch} {yaw}\"/>, \
                 and name it camera_link in its armpose.toml",
                self.robot.name, p.x, p.y, p.z
            ),
        )
    }

    /// Frame `seq` of a depth image (a `sensor_msgs/msg/Image` on `topic`, recorded or received
    /// at `log_time_ns`): its record (time since `origin_ns`, the encoders at its stamp, the
    /// camera pose of an external camera, the truth logged with it) and its depth in millimetres.
    /// On the robot, the record has no camera pose, whatever the mount: the caller decides
    /// whether it can use a mount. Errors name what is wrong with the image, not the image.
    pub fn frame(
        &self,
        seq: u64,
        origin_ns: u64,
        topic: &str,
        cdr: &[u8],
        log_time_ns: u64,
        camera_pose: &CameraPoseSource,
    ) -> Result<(FrameRecord, Vec<u16>), String> {
        let camera = self
            .camera
            .ok_or_else(|| "no camera info has come yet".to_string())?;
        let img: Image = cdr::decode(cdr, topic).map_err(|e| e.to_string())?;
        if (img.width, img.height) != (camera.width, camera.height) {
            return Err(format!(
                "a {}x{} image of a {}x{} camera",
                img.width, img.height, camera.width, camera.height
            ));
        }
        let depth = convert::depth_mm(&img).map_err(|e| e.to_string())?;
        let t = stamp_of(&img.header, log_time_ns);
        let camera_pose = match camera_pose {
            CameraPoseSource::OnRobot { .. } => None,
            CameraPoseSource::External {
                anchor,
                base_t_anchor,
                camera,
                ..
            } => {
                let iso = self
                    .tf
                    .lookup(anchor, camera, t)
                    .map(|anchor_t_camera| base_t_anchor * anchor_t_camera)
                    .ok_or_else(|| {
                        format!("no transform from {anchor} to {camera} at this time")
                    })?;
                let (p, q) = (iso.translation.vector, iso.rotation.coords);
                Some(PoseRecord {
                    translation: [p.x, p.y, p.z],
                    rotation_xyzw: [q.x, q.y, q.z, q.w],
                })
            }
        };
        let record = FrameRecord {
            seq,
            timestamp_s: t.saturating_sub(origin_ns) as f64 / 1e9,
            encoders: self.encoders_at(t),
            camera_pose,
            truth: self.truth.get(&log_time_ns).cloned(),
        };
        Ok((record, depth))
    }
}

#[cfg(test)]
mod tests;
