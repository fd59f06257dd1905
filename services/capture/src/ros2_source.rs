//! A live ROS 2 graph as the source (`--source ros2`): the camera driver's depth images and
//! camera info, the arm driver's joint states (by name, interpolated to each image's stamp),
//! `/tf` and `/tf_static` for an external camera, taken over DDS as they come and mapped to
//! frames by the same code as a recording ([`armpose_ros2::frames`]). Each frame keeps its
//! image's header stamp, to the nanosecond. When the set is slower than the camera, the newest
//! image wins and the others are counted as skipped.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use armpose_dds::{DdsOptions, GraphEvent, OfferedTopic, Participant, RawReader, ReaderQos};
use armpose_robot::{Intrinsics, Robot};
use armpose_ros2::frames::{CameraChange, CameraPoseSource, FrameMapper};
use armpose_ros2::msg::{CameraInfo, Image, JointState, TfMessage};
use armpose_ros2::{Ros2Error, RosMessage};
use armpose_stage::Shutdown;

use crate::mcap_source::McapTopics;
use crate::producer::Produced;

/// How long an image waits for a joint reading at or after its stamp; then it is skipped and
/// counted. An arm driver publishes at 100 Hz or more and a reading crosses the graph in a few
/// milliseconds, so a reading this late means the arm driver has stalled.
pub const JOINT_WAIT: Duration = Duration::from_millis(100);

/// How far back, before the newest image, joint readings and transforms are kept.
const KEEP_NS: u64 = 2_000_000_000;

/// How often a wait is said again in the log.
const SAY_EVERY: Duration = Duration::from_secs(5);

/// Where armpose's own outputs live on the graph: never taken as a source's input.
const OWN_PREFIX: &str = "/armpose/";

/// The newest frame made and not yet published, shared between the thread that takes the graph's
/// messages and the stage that publishes.
#[derive(Default)]
pub struct Latest {
    frame: Mutex<Option<Produced>>,
    /// Frames made but replaced by a newer one before they were published.
    replaced: AtomicU64,
    /// Images skipped: no joint reading came in time, or they could not be used.
    skipped: AtomicU64,
    /// Set when the stage ends: the taking thread stops.
    stop: AtomicBool,
}

impl Latest {
    /// The newest frame, if one came since the last call.
    pub fn take(&self) -> Option<Produced> {
        self.frame.lock().unwrap_or_else(|e| e.into_inner()).take()
    }

    fn put(&self, p: Produced) {
        let old = self
            .frame
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .replace(p);
        if old.is_some() {
            self.replaced.fetch_add(1, Ordering::Relaxed);
        }
    }

    /// Frames replaced before they were published (the set was slower than the camera).
    pub fn replaced(&self) -> u64 {
        self.replaced.load(Ordering::Relaxed)
    }

    /// Images that made no frame (no joint reading in time, or not usable).
    pub fn skipped(&self) -> u64 {
        self.skipped.load(Ordering::Relaxed)
    }

    /// Asks the taking thread to end.
    pub fn stop(&self) {
        self.stop.store(true, Ordering::Relaxed);
    }
}

/// The readers of the topics a frame needs.
struct Readers {
    depth: RawReader,
    info: RawReader,
    joints: RawReader,
    tf: RawReader,
    tf_static: RawReader,
}

/// A live ROS 2 source, joined to the graph, its topics found and its camera known.
pub struct Ros2Source {
    participant: Participant,
    domain_id: u16,
    readers: Readers,
    mapper: FrameMapper,
    camera: Intrinsics,
    /// Camera infos that cannot be used (a driver sends one with every image: said at most
    /// every few seconds).
    info_problems: armpose_stage::SkipLog,
}

/// Says `what` in the log at most every [`SAY_EVERY`] (and the first time at once).
struct Every {
    last: Option<Instant>,
}

impl Every {
    fn new() -> Self {
        Every { last: None }
    }

    fn due(&mut self) -> bool {
        let due = self.last.is_none_or(|t| t.elapsed() >= SAY_EVERY);
        if due {
            self.last = Some(Instant::now());
        }
        due
    }
}

/// The topic of `ros_type` to read: the one chosen (once a writer offers it), or the only one a
/// remote writer offers outside armpose's own outputs; `Err` says what is awaited.
fn pick(
    offered: &[OfferedTopic],
    chosen: Option<&str>,
    ros_type: &str,
) -> Result<OfferedTopic, String> {
    match chosen {
        Some(t) => offered
            .iter()
            .find(|o| o.topic == t)
            .map(|o| {
                if o.ros_type == ros_type {
                    Ok(o.clone())
                } else {
                    Err(format!("{t} carries {}, not {ros_type}", o.ros_type))
                }
            })
            .unwrap_or_else(|| Err(format!("{t} ({ros_type})"))),
        None => {
            let of_type: Vec<&OfferedTopic> = offered
                .iter()
                .filter(|o| o.ros_type == ros_type && !o.topic.starts_with(OWN_PREFIX))
                .collect();
            match of_type.as_slice() {
                [one] => Ok((*one).clone()),
                [] => Err(format!("a {ros_type} topic")),
                many => Err(format!(
                    "one {ros_type} topic, but the graph has {}: choose one with its option",
                    many.iter()
                        .map(|o| o.topic.as_str())
                        .collect::<Vec<_>>()
                        .join(", ")
                )),
            }
        }
    }
}

/// The camera info topic beside a depth topic (`/camera/depth/image_raw` ->
/// `/camera/depth/camera_info`), as camera drivers name it.
fn sibling_camera_info(depth: &str) -> String {
    match depth.rsplit_once('/') {
        Some((dir, _)) if !dir.is_empty() => format!("{dir}/camera_info"),
        _ => "/camera_info".to_string(),
    }
}

impl Ros2Source {
    /// Joins the graph and waits, saying what for every few seconds, until the depth, camera
    /// info and joint state topics have writers and a camera info has come. `None` when the stage
    /// was asked to end meanwhile.
    pub fn connect(
        opts: &DdsOptions,
        topics: &McapTopics,
        robot: &Robot,
        shutdown: &Shutdown,
    ) -> anyhow::Result<Option<Ros2Source>> {
        let mut participant = Participant::new(opts, "armpose_capture")?;
        let domain = opts.domain_id;
        tracing::info!(
            "on ROS 2 domain {domain} ({})",
            opts.interfaces
                .iter()
                .map(|i| i.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        );
        let mut say = Every::new();
        let (depth, info, joints) = loop {
            if shutdown.requested() {
                return Ok(None);
            }
            let offered = participant.offered();
            let depth = pick(&offered, topics.depth.as_deref(), Image::NAME);
            let info_topic = topics
                .camera_info
                .clone()
                .or_else(|| depth.as_ref().ok().map(|d| sibling_camera_info(&d.topic)));
            let info = match &info_topic {
                Some(t) => pick(&offered, Some(t), CameraInfo::NAME),
                None => Err(format!(
                    "the camera info beside the depth topic ({})",
                    CameraInfo::NAME
                )),
            };
            let joints = pick(&offered, topics.joints.as_deref(), JointState::NAME);
            match (depth, info, joints) {
                (Ok(d), Ok(i), Ok(j)) => break (d, i, j),
                (d, i, j) => {
                    if say.due() {
                        let awaited: Vec<String> =
                            [d.err(), i.err(), j.err()].into_iter().flatten().collect();
                        tracing::info!("waiting for {} on domain {domain}", awaited.join(", "));
                    }
                }
            }
            std::thread::sleep(Duration::from_millis(50));
        };
        for o in [&depth, &info, &joints] {
            tracing::info!(
                "reading {} ({}, {})",
                o.topic,
                o.ros_type,
                if o.reliable {
                    "reliable"
                } else {
                    "best effort"
                }
            );
        }
        let tf_qos = ReaderQos {
            reliable: false,
            transient_local: false,
            depth: 100,
        };
        let static_qos = ReaderQos {
            reliable: true,
            transient_local: true,
            depth: 100,
        };
        let readers = Readers {
            depth: participant.reader(&depth.topic, Image::NAME, ReaderQos::matching(&depth, 2))?,
            info: participant.reader(
                &info.topic,
                CameraInfo::NAME,
                ReaderQos::matching(&info, 2),
            )?,
            joints: participant.reader(
                &joints.topic,
                JointState::NAME,
                ReaderQos::matching(&joints, 100),
            )?,
            tf: participant.reader("/tf", TfMessage::NAME, tf_qos)?,
            tf_static: participant.reader("/tf_static", TfMessage::NAME, static_qos)?,
        };
        let mut source = Ros2Source {
            participant,
            domain_id: domain,
            readers,
            mapper: FrameMapper::new(robot),
            camera: Intrinsics::xtion(),
            info_problems: armpose_stage::SkipLog::default(),
        };
        // The camera: the first camera info.
        let mut say = Every::new();
        loop {
            if shutdown.requested() {
                return Ok(None);
            }
            if let Some(c) = source.take_camera_info() {
                source.camera = c;
                tracing::info!("camera {c} from {}", source.readers.info.topic());
                return Ok(Some(source));
            }
            if say.due() {
                tracing::info!(
                    "waiting for a camera info on {} on domain {domain}",
                    source.readers.info.topic()
                );
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    /// The depth camera (the first camera info's).
    pub fn camera(&self) -> Intrinsics {
        self.camera
    }

    /// Takes the camera infos that came; the camera, when one gave it first.
    fn take_camera_info(&mut self) -> Option<Intrinsics> {
        let mut first = None;
        let topic = self.readers.info.topic().to_string();
        loop {
            match self.readers.info.take() {
                Ok(Some(cdr)) => match self.mapper.camera_info(&topic, &cdr) {
                    Ok(CameraChange::First(c)) => first = Some(c),
                    Ok(CameraChange::Same) => {}
                    Err(e) => self.info_problems.skip(e),
                },
                Ok(None) => return first,
                Err(e) => {
                    self.info_problems.skip(format!("reading {topic}: {e}"));
                    return first;
                }
            }
        }
    }

    /// Makes frames as the graph's messages come, keeping the newest in `latest`, until
    /// [`Latest::stop`]. Nothing here ends the stage: a message that cannot be used, a driver
    /// that stops, a joint the robot needs and the readings lack are said in the log (each kind
    /// at most every few seconds) and the source waits on.
    pub fn run(mut self, latest: &Latest) {
        let mut problems: BTreeMap<&'static str, armpose_stage::SkipLog> = BTreeMap::new();
        let depth_topic = self.readers.depth.topic().to_string();
        let joints_topic = self.readers.joints.topic().to_string();
        let ours = [
            depth_topic.clone(),
            self.readers.info.topic().to_string(),
            joints_topic.clone(),
        ];
        // The newest image not yet made into a frame: its bytes, when it was taken, since when it
        // waits for its joint reading.
        let mut pending: Option<(Vec<u8>, u64, Instant)> = None;
        let mut pose_source: Option<(String, CameraPoseSource)> = None;
        let mut static_changed = false;
        let (mut seq, mut origin, mut last_stamp) = (0u64, None::<u64>, None::<u64>);
        while !latest.stop.load(Ordering::Relaxed) {
            let mut busy = false;
            for ev in self.participant.events() {
                match &ev {
                    GraphEvent::WriterLost { topic: Some(t) } if ours.contains(t) => {
                        tracing::warn!(
                            "the writer of {t} has gone (its driver stopped?); the set waits for \
                             it on domain {}",
                            self.domain_id
                        );
                    }
                    GraphEvent::WriterFound(o) if ours.contains(&o.topic) => {
                        tracing::info!("a writer of {} is there ({})", o.topic, o.ros_type);
                    }
                    GraphEvent::QosMismatch { .. } => tracing::warn!("{ev}"),
                    _ => {}
                }
            }
            if let Some(c) = self.take_camera_info()
                && c != self.camera
            {
                self.camera = c;
            }
            while let Some(cdr) = take(&mut self.readers.joints, &mut problems) {
                busy = true;
                if let Err(e) =
                    self.mapper
                        .joint_state(&joints_topic, &cdr, armpose_messages::now_ns())
                {
                    problem(&mut problems, "joint state", e);
                }
            }
            for (is_static, reader) in [
                (false, &mut self.readers.tf),
                (true, &mut self.readers.tf_static),
            ] {
                let topic = reader.topic().to_string();
                while let Some(cdr) = take(reader, &mut problems) {
                    busy = true;
                    static_changed |= is_static;
                    if let Err(e) = self.mapper.tf(&topic, &cdr, is_static) {
                        problem(&mut problems, "transform", e);
                    }
                }
            }
            while let Some(cdr) = take(&mut self.readers.depth, &mut problems) {
                busy = true;
                if pending
                    .replace((cdr, armpose_messages::now_ns(), Instant::now()))
                    .is_some()
                {
                    latest.skipped.fetch_add(1, Ordering::Relaxed);
                }
            }
            if let Some((cdr, taken_ns, since)) = pending.take() {
                let head = match self.mapper.image_head(&depth_topic, &cdr) {
                    Ok(h) => h,
                    Err(e) => {
                        latest.skipped.fetch_add(1, Ordering::Relaxed);
                        problem(&mut problems, "image", e);
                        continue;
                    }
                };
                let stamp = head.stamp(taken_ns);
                if self.mapper.newest_joint_stamp().is_none_or(|j| j < stamp) {
                    if since.elapsed() < JOINT_WAIT {
                        pending = Some((cdr, taken_ns, since));
                    } else {
                        latest.skipped.fetch_add(1, Ordering::Relaxed);
                        let why = match self.mapper.lacking_joints(&joints_topic) {
                            Some(e) => e.to_string(),
                            None => format!(
                                "no reading of {} on {joints_topic} at or after the image's \
                                 stamp within {JOINT_WAIT:?}: frame skipped",
                                self.mapper.joints_read_before(stamp).join(", ")
                            ),
                        };
                        problems.entry("joints").or_default().skip(why);
                    }
                } else if let Some(e) = self.mapper.lacking_joints(&joints_topic) {
                    latest.skipped.fetch_add(1, Ordering::Relaxed);
                    problems.entry("joints").or_default().skip(e);
                } else {
                    // Where the camera is: found again for another frame id, or when a
                    // /tf_static came after a refusal.
                    let known = pose_source
                        .as_ref()
                        .is_some_and(|(f, _)| *f == head.header.frame_id);
                    if !known || static_changed {
                        static_changed = false;
                        match self.mapper.camera_pose_source(
                            &head.header.frame_id,
                            stamp,
                            &depth_topic,
                        ) {
                            Ok(CameraPoseSource::OnRobot { mount: Some(m) }) => {
                                pose_source = None;
                                problem(
                                    &mut problems,
                                    "camera frame",
                                    self.mapper.mount_error(
                                        &head.header.frame_id,
                                        &m,
                                        &depth_topic,
                                    ),
                                );
                            }
                            Ok(s) => pose_source = Some((head.header.frame_id.clone(), s)),
                            Err(e) => {
                                pose_source = None;
                                problem(&mut problems, "camera frame", e);
                            }
                        }
                    }
                    if let Some((_, source)) = &pose_source {
                        if last_stamp.is_some_and(|l| stamp < l) {
                            tracing::info!(
                                "the images' stamps went back (a driver restarted, or a \
                                 recording looped): a new sequence from here"
                            );
                            origin = None;
                        }
                        last_stamp = Some(stamp);
                        let origin_ns = *origin.get_or_insert(stamp);
                        match self.mapper.frame(
                            seq,
                            origin_ns,
                            &depth_topic,
                            &cdr,
                            taken_ns,
                            source,
                        ) {
                            Ok((record, depth)) => {
                                latest.put(Produced {
                                    name: format!("{depth_topic} image stamped {stamp} ns").into(),
                                    record: Arc::new(record),
                                    depth_mm: depth.into(),
                                    stamp_ns: Some(stamp),
                                });
                                seq += 1;
                            }
                            Err(e) => {
                                latest.skipped.fetch_add(1, Ordering::Relaxed);
                                problems
                                    .entry("image")
                                    .or_default()
                                    .skip(format!("{depth_topic}: {e}"));
                            }
                        }
                        self.mapper.prune_before(stamp.saturating_sub(KEEP_NS));
                    } else {
                        latest.skipped.fetch_add(1, Ordering::Relaxed);
                    }
                }
            }
            if !busy {
                std::thread::sleep(Duration::from_millis(1));
            }
        }
    }
}

/// The next sample of `reader`, if one came; a reader that fails is said in the log.
fn take(
    reader: &mut RawReader,
    problems: &mut BTreeMap<&'static str, armpose_stage::SkipLog>,
) -> Option<Vec<u8>> {
    match reader.take() {
        Ok(s) => s,
        Err(e) => {
            problems
                .entry("reader")
                .or_default()
                .skip(format!("reading {}: {e}", reader.topic()));
            None
        }
    }
}

/// Counts and says (rate-limited, per kind) a message that cannot be used.
fn problem(
    problems: &mut BTreeMap<&'static str, armpose_stage::SkipLog>,
    kind: &'static str,
    e: Ros2Error,
) {
    problems.entry(kind).or_default().skip(e);
}

#[cfg(test)]
mod tests {
    use super::*;

    fn offer(topic: &str, ros_type: &str) -> OfferedTopic {
        OfferedTopic {
            topic: topic.into(),
            ros_type: ros_type.into(),
            reliable: true,
            transient_local: false,
        }
    }

    #[test]
    fn a_topic_is_the_one_chosen_or_the_only_one_of_its_type_outside_armposes_own() {
        let graph = [
            offer("/camera/depth/image_raw", Image::NAME),
            offer("/armpose/labels/image", Image::NAME),
            offer("/joint_states", JointState::NAME),
        ];
        assert_eq!(
            pick(&graph, None, Image::NAME).unwrap().topic,
            "/camera/depth/image_raw"
        );
        assert_eq!(
            pick(&graph, Some("/joint_states"), JointState::NAME)
                .unwrap()
                .topic,
            "/joint_states"
        );
        let wrong = pick(&graph, Some("/joint_states"), Image::NAME).unwrap_err();
        assert!(
            wrong.contains("carries sensor_msgs/msg/JointState"),
            "{wrong}"
        );
        let absent = pick(&graph, Some("/cam/depth"), Image::NAME).unwrap_err();
        assert_eq!(absent, "/cam/depth (sensor_msgs/msg/Image)");
        let two = [
            offer("/a/image", Image::NAME),
            offer("/b/image", Image::NAME),
        ];
        let e = pick(&two, None, Image::NAME).unwrap_err();
        assert!(e.contains("/a/image, /b/image"), "{e}");
        assert_eq!(
            sibling_camera_info("/camera/depth/image_raw"),
            "/camera/depth/camera_info"
        );
    }

    #[test]
    fn the_newest_frame_wins_and_the_replaced_are_counted() {
        let latest = Latest::default();
        let frame = |s: u64| Produced {
            name: "f".into(),
            record: Arc::new(armpose_dataset::FrameRecord {
                seq: s,
                timestamp_s: 0.0,
                encoders: Default::default(),
                camera_pose: None,
                truth: None,
            }),
            depth_mm: vec![0u16; 1].into(),
            stamp_ns: Some(s),
        };
        latest.put(frame(1));
        latest.put(frame(2));
        assert_eq!(latest.take().unwrap().stamp_ns, Some(2));
        assert_eq!(latest.replaced(), 1);
        assert!(latest.take().is_none());
    }
}
