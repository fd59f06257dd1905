//! Frames made ahead of time on a thread of their own (decoded from a dataset or rendered live),
//! so that decoding and rendering are not on the publishing clock.

use std::cell::Cell;
use std::sync::Arc;
use std::sync::mpsc::{Receiver, RecvError, SyncSender, TryRecvError, sync_channel};

use anyhow::anyhow;
use armpose_dataset::{Dataset, FrameRecord, Intrinsics};
use armpose_robot::Robot;
use armpose_stage::ConfigError;
use armpose_synth::{Generator, SynthConfig};

use crate::mcap_source::{McapSource, McapTopics};
use crate::ros2_source::{Latest, Ros2Source};
use crate::{Args, SourceKind};

/// A frame ready to publish (shared, so that a preloaded frame is handed out again without a copy
/// or an allocation).
#[derive(Clone)]
pub struct Produced {
    /// Names the frame in logs (its file, or its synthetic index).
    pub name: Arc<str>,
    pub record: Arc<FrameRecord>,
    pub depth_mm: Arc<[u16]>,
    /// The sensor time the source gave the frame, kept as it is (a live ROS 2 image's header
    /// stamp); `None`: the capture stage's clock stamps it from the record's time.
    pub stamp_ns: Option<u64>,
}

/// Where frames come from.
pub enum Source {
    Replay { dataset: Dataset },
    Synthetic { cfg: SynthConfig },
    Mcap { recording: Box<McapSource> },
    Ros2 { live: Box<Ros2Source> },
}

impl Source {
    /// The source the options ask for, checked against the robot; `None` when the stage was
    /// asked to end while a live source waited for its topics.
    pub fn from_args(
        args: &Args,
        robot: &Robot,
        shutdown: &armpose_stage::Shutdown,
    ) -> anyhow::Result<Option<Source>> {
        match args.source.kind {
            SourceKind::Replay => {
                let dir = args
                    .source
                    .data
                    .as_ref()
                    .ok_or_else(|| ConfigError::new("--source replay needs --data DIR"))?;
                let dataset = Dataset::open(dir)
                    .map_err(|e| ConfigError::new(format!("opening {}: {e}", dir.display())))?;
                dataset
                    .check_robot(&robot.name, &robot.table_hash())
                    .map_err(|e| ConfigError::new(e.to_string()))?;
                if dataset.is_empty() {
                    return Err(ConfigError::new(format!("{} has no frames", dir.display())));
                }
                Ok(Some(Source::Replay { dataset }))
            }
            SourceKind::Synthetic => {
                let mut cfg = SynthConfig::defaults_for(robot);
                cfg.seed = args.source.seed;
                cfg.fps = args.source.rate_hz.unwrap_or(5.0);
                cfg.frames = if args.source.frames > 0 {
                    args.source.frames
                } else {
                    u32::MAX as u64
                };
                cfg.background = args.background;
                cfg.validate()
                    .map_err(|e| ConfigError::new(e.to_string()))?;
                Ok(Some(Source::Synthetic { cfg }))
            }
            SourceKind::Mcap => {
                let path = args
                    .source
                    .data
                    .as_ref()
                    .ok_or_else(|| ConfigError::new("--source mcap needs --data FILE.mcap"))?;
                let topics = McapTopics {
                    depth: args.source.depth_topic.clone(),
                    camera_info: args.source.camera_info_topic.clone(),
                    joints: args.source.joints_topic.clone(),
                };
                let recording = McapSource::open(path, &topics, robot)
                    .map_err(|e| ConfigError::new(e.to_string()))?;
                tracing::info!(
                    "{}: {} depth images at {:.1} Hz",
                    path.display(),
                    recording.len(),
                    recording.rate_hz()
                );
                Ok(Some(Source::Mcap {
                    recording: Box::new(recording),
                }))
            }
            SourceKind::Ros2 => {
                let topics = McapTopics {
                    depth: args.source.depth_topic.clone(),
                    camera_info: args.source.camera_info_topic.clone(),
                    joints: args.source.joints_topic.clone(),
                };
                let opts = args
                    .dds
                    .options()
                    .map_err(|e| ConfigError::new(e.to_string()))?;
                Ok(
                    Ros2Source::connect(&opts, &topics, robot, shutdown)?.map(|live| {
                        Source::Ros2 {
                            live: Box::new(live),
                        }
                    }),
                )
            }
        }
    }

    /// A recording's first frame time (ns since the Unix epoch), which its frames' times count
    /// from: their sensor time is kept as recorded. `None`: frame times are rebased onto the
    /// clock.
    pub fn recorded_origin_ns(&self) -> Option<u64> {
        match self {
            Source::Mcap { recording } => Some(recording.origin_ns()),
            _ => None,
        }
    }

    /// The rate frames come at when no `--rate` is given.
    pub fn default_rate(&self) -> f64 {
        match self {
            Source::Replay { dataset } => dataset.manifest().frame_rate_hz,
            Source::Synthetic { cfg } => cfg.fps,
            Source::Mcap { recording } => recording.rate_hz(),
            // Live: a frame is published as it comes; the rate only sets the status's reckoning.
            Source::Ros2 { .. } => 30.0,
        }
    }

    /// The frames' camera: image size and intrinsics.
    pub fn camera(&self) -> Intrinsics {
        match self {
            Source::Replay { dataset } => dataset.manifest().camera,
            Source::Synthetic { cfg } => cfg.intrinsics,
            Source::Mcap { recording } => recording.camera(),
            Source::Ros2 { live } => live.camera(),
        }
    }

    /// How many frames to publish before ending (`None`: endless).
    pub fn frame_limit(&self, frames: u64, looping: bool) -> Option<u64> {
        match (frames, self) {
            (n, _) if n > 0 => Some(n),
            (_, Source::Replay { dataset }) if !looping => Some(dataset.len() as u64),
            (_, Source::Mcap { recording }) if !looping => Some(recording.len() as u64),
            _ => None,
        }
    }
}

/// Where the publisher takes its frames from: the producer thread, or frames decoded at start-up.
pub enum Frames {
    /// Made on the producer thread.
    Streamed {
        rx: Receiver<anyhow::Result<Produced>>,
        finished: Cell<bool>,
    },
    /// The whole dataset, decoded once; handed out in order (again and again when looping).
    Preloaded {
        frames: Vec<Produced>,
        next: Cell<usize>,
        looping: bool,
    },
    /// A live graph's newest frame, made on the thread that takes its messages.
    Latest { latest: Arc<Latest> },
}

impl Frames {
    /// The next frame: waits for it when `block`, else only if it is ready. `None` when none is
    /// ready or the source has finished ([`Frames::finished`]).
    pub fn next(&self, block: bool) -> anyhow::Result<Option<Produced>> {
        let (rx, finished) = match self {
            Frames::Streamed { rx, finished } => (rx, finished),
            Frames::Latest { latest } => return Ok(latest.take()),
            Frames::Preloaded {
                frames,
                next,
                looping,
            } => {
                let mut i = next.get();
                if i >= frames.len() && *looping {
                    i = 0;
                }
                return Ok(frames.get(i).map(|f| {
                    next.set(i + 1);
                    f.clone()
                }));
            }
        };
        let r = if block {
            rx.recv().map_err(|RecvError| TryRecvError::Disconnected)
        } else {
            rx.try_recv()
        };
        match r {
            Ok(p) => p.map(Some),
            Err(TryRecvError::Empty) => Ok(None),
            Err(TryRecvError::Disconnected) => {
                finished.set(true);
                Ok(None)
            }
        }
    }

    /// True once the source has made its last frame and it was taken.
    pub fn finished(&self) -> bool {
        match self {
            Frames::Streamed { finished, .. } => finished.get(),
            Frames::Preloaded {
                frames,
                next,
                looping,
            } => !looping && next.get() >= frames.len(),
            Frames::Latest { .. } => false,
        }
    }

    /// A live source's counts: frames replaced before they were published, images that made
    /// no frame.
    pub fn live_counts(&self) -> Option<(u64, u64)> {
        match self {
            Frames::Latest { latest } => Some((latest.replaced(), latest.skipped())),
            _ => None,
        }
    }

    /// True when the frames were decoded at start-up.
    pub fn preloaded(&self) -> bool {
        matches!(self, Frames::Preloaded { .. })
    }
}

/// Starts the source: a replay whose depth fits in `preload_bytes` is decoded here and now (frames
/// that cannot be read are logged and left out; none readable is an error); any other source runs
/// on a producer thread, `ahead` frames ahead.
pub fn start(
    source: Source,
    robot: Robot,
    ahead: usize,
    looping: bool,
    preload_bytes: u64,
) -> anyhow::Result<Frames> {
    if let Source::Replay { dataset } = &source {
        let bytes = dataset.manifest().camera.pixel_count() * 2 * dataset.len() as u64;
        if bytes <= preload_bytes {
            return preload(dataset, looping);
        }
        tracing::info!(
            "{} frames of depth are {} MiB, more than --preload-mb: decoding them as they are \
             published (one buffer per frame)",
            dataset.len(),
            bytes >> 20
        );
    }
    if let Source::Ros2 { live } = source {
        let latest = Arc::new(Latest::default());
        let taker = latest.clone();
        std::thread::Builder::new()
            .name("ros2".into())
            .spawn(move || live.run(&taker))
            .map_err(|e| anyhow!("spawning the ROS 2 thread: {e}"))?;
        return Ok(Frames::Latest { latest });
    }
    let (tx, rx) = sync_channel(ahead);
    std::thread::Builder::new()
        .name("producer".into())
        .spawn(move || match source {
            Source::Replay { dataset } => replay(&dataset, looping, &tx),
            Source::Synthetic { cfg } => synthetic(&robot, cfg, &tx),
            Source::Mcap { recording } => play_recording(&recording, looping, &tx),
            Source::Ros2 { .. } => unreachable!("a live source runs on its own thread"),
        })
        .map_err(|e| anyhow!("spawning the producer thread: {e}"))?;
    Ok(Frames::Streamed {
        rx,
        finished: Cell::new(false),
    })
}

/// Decodes every frame of the dataset.
fn preload(dataset: &Dataset, looping: bool) -> anyhow::Result<Frames> {
    let t0 = std::time::Instant::now();
    let mut frames = Vec::with_capacity(dataset.len());
    for i in 0..dataset.len() {
        match read_frame(dataset, i) {
            Ok(p) => frames.push(p),
            Err(e) => tracing::error!("skipping a frame that cannot be read: {e}"),
        }
    }
    if frames.is_empty() {
        return Err(anyhow!(
            "no frame of {} can be read",
            dataset.dir().display()
        ));
    }
    tracing::info!(
        "decoded {} frames of {} in {:.1} s; publishing from memory",
        frames.len(),
        dataset.dir().display(),
        t0.elapsed().as_secs_f64()
    );
    Ok(Frames::Preloaded {
        frames,
        next: Cell::new(0),
        looping,
    })
}

/// Frame `i` of the dataset, ready to publish.
fn read_frame(dataset: &Dataset, i: usize) -> Result<Produced, armpose_dataset::DatasetError> {
    let name = dataset
        .depth_path(i)
        .map(|p| p.display().to_string())
        .unwrap_or_else(|| format!("frame {i}"));
    dataset.frame(i).map(|f| Produced {
        name: name.into(),
        record: Arc::new(f.record),
        depth_mm: f.depth_mm.into(),
        stamp_ns: None,
    })
}

/// Decodes the dataset's frames in order (again and again when looping). A frame that cannot be
/// decoded is logged with its file and skipped; the others go on.
fn replay(dataset: &Dataset, looping: bool, tx: &SyncSender<anyhow::Result<Produced>>) {
    let mut good_in_pass = 0;
    loop {
        for i in 0..dataset.len() {
            match read_frame(dataset, i) {
                Ok(p) => {
                    good_in_pass += 1;
                    if tx.send(Ok(p)).is_err() {
                        return;
                    }
                }
                Err(e) => tracing::error!("skipping a frame that cannot be read: {e}"),
            }
        }
        if !looping {
            return;
        }
        if good_in_pass == 0 {
            let _ = tx.send(Err(anyhow!(
                "no frame of {} can be read",
                dataset.dir().display()
            )));
            return;
        }
        good_in_pass = 0;
    }
}

/// Decodes a recording's frames in order (again and again when looping). An image that cannot be
/// used is logged and skipped; the others go on.
fn play_recording(
    recording: &McapSource,
    looping: bool,
    tx: &SyncSender<anyhow::Result<Produced>>,
) {
    loop {
        let (mut good, mut stopped) = (0usize, false);
        let r = recording.for_each_frame(|f| match f {
            Ok(p) => {
                good += 1;
                stopped = tx.send(Ok(p)).is_err();
                !stopped
            }
            Err(e) => {
                tracing::error!("skipping a frame that cannot be read: {e}");
                true
            }
        });
        if let Err(e) = r {
            let _ = tx.send(Err(anyhow!("reading the recording: {e}")));
            return;
        }
        if stopped || !looping {
            return;
        }
        if good == 0 {
            let _ = tx.send(Err(anyhow!("no depth image of the recording can be used")));
            return;
        }
    }
}

/// Renders the robot along its trajectory, frame after frame.
fn synthetic(robot: &Robot, cfg: SynthConfig, tx: &SyncSender<anyhow::Result<Produced>>) {
    let frames = cfg.frames;
    let generator = match Generator::new(robot, cfg) {
        Ok(g) => g,
        Err(e) => {
            let _ = tx.send(Err(anyhow!("setting up the renderer: {e}")));
            return;
        }
    };
    for i in 0..frames {
        let r = generator.frame(i).map(|f| Produced {
            name: format!("synthetic frame {i}").into(),
            record: Arc::new(armpose_synth::write::frame_record(robot, &f)),
            depth_mm: f.image.depth_mm().into(),
            stamp_ns: None,
        });
        if tx
            .send(r.map_err(|e| anyhow!("rendering frame {i}: {e}")))
            .is_err()
        {
            return;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(seq: u64) -> Produced {
        Produced {
            name: format!("frame {seq}").into(),
            record: Arc::new(FrameRecord {
                seq,
                timestamp_s: seq as f64,
                encoders: Default::default(),
                camera_pose: None,
                truth: None,
            }),
            depth_mm: vec![seq as u16; 4].into(),
            stamp_ns: None,
        }
    }

    fn preloaded(looping: bool) -> Frames {
        Frames::Preloaded {
            frames: vec![frame(0), frame(1)],
            next: Cell::new(0),
            looping,
        }
    }

    #[test]
    fn preloaded_frames_come_in_order_once_or_again_and_again() {
        let once = preloaded(false);
        let seqs: Vec<u64> = std::iter::from_fn(|| once.next(false).unwrap())
            .map(|p| p.record.seq)
            .collect();
        assert_eq!(seqs, [0, 1]);
        assert!(once.finished() && once.preloaded());
        let looping = preloaded(true);
        let seqs: Vec<u64> = (0..5)
            .map(|_| looping.next(true).unwrap().unwrap().record.seq)
            .collect();
        assert_eq!(seqs, [0, 1, 0, 1, 0]);
        assert!(!looping.finished());
        // A frame handed out again is the same memory, not a copy.
        let (a, b) = (
            looping.next(false).unwrap().unwrap(),
            looping.next(false).unwrap().unwrap(),
        );
        let c = looping.next(false).unwrap().unwrap();
        assert!(Arc::ptr_eq(&a.depth_mm, &c.depth_mm) && !Arc::ptr_eq(&a.depth_mm, &b.depth_mm));
    }

    /// A small dataset of `n` frames on disk; the depth files of the frames in `corrupt` are
    /// replaced by bytes that are no PNG.
    fn dataset_on_disk(dir: &std::path::Path, n: u64, corrupt: &[u64]) -> Dataset {
        use armpose_dataset::{DatasetWriter, Manifest, RobotRef, encode_frame};
        let camera = Intrinsics {
            width: 8,
            height: 6,
            fx: 6.0,
            fy: 6.0,
            cx: 3.5,
            cy: 2.5,
        };
        let robot = RobotRef {
            name: "test".into(),
            hash: "ab".repeat(32),
            source: None,
        };
        let mut w = DatasetWriter::create(dir, Manifest::new(robot, camera, 30.0)).unwrap();
        for seq in 0..n {
            let frame = encode_frame(8, 6, &[1000 + seq as u16; 48], None).unwrap();
            w.write_frame(frame_record(seq), &frame).unwrap();
        }
        w.finish().unwrap();
        let ds = Dataset::open(dir).unwrap();
        for &i in corrupt {
            std::fs::write(ds.depth_path(i as usize).unwrap(), b"not a PNG").unwrap();
        }
        ds
    }

    fn frame_record(seq: u64) -> FrameRecord {
        FrameRecord {
            seq,
            timestamp_s: seq as f64 / 30.0,
            encoders: Default::default(),
            camera_pose: None,
            truth: None,
        }
    }

    #[test]
    fn preloading_skips_unreadable_frames_and_refuses_a_dataset_without_a_readable_one() {
        let tmp = tempfile::tempdir().unwrap();
        let some = tmp.path().join("some");
        let frames = preload(&dataset_on_disk(&some, 3, &[1]), false).unwrap();
        let seqs: Vec<u64> = std::iter::from_fn(|| frames.next(false).unwrap())
            .map(|p| p.record.seq)
            .collect();
        assert_eq!(
            seqs,
            [0, 2],
            "the unreadable frame 1 is skipped, the others kept in order"
        );

        let none = tmp.path().join("none");
        let e = preload(&dataset_on_disk(&none, 2, &[0, 1]), true)
            .err()
            .expect("a dataset without a readable frame is refused");
        let msg = format!("{e:#}");
        assert!(
            msg.contains("no frame of") && msg.contains(none.to_str().unwrap()),
            "the error names the dataset: {msg}"
        );
    }
}
