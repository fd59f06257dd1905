//! Frames made ahead of time on a thread of their own (decoded from a dataset or rendered live),
//! so that decoding and rendering are not on the publishing clock.

use std::sync::mpsc::{Receiver, RecvError, SyncSender, TryRecvError, sync_channel};

use anyhow::anyhow;
use armpose_dataset::{CameraRecord, Dataset, FrameRecord};
use armpose_robot::Robot;
use armpose_stage::ConfigError;
use armpose_synth::{Background, Generator, SynthConfig};

use crate::Args;

/// A frame ready to publish.
pub struct Produced {
    /// Names the frame in logs (its file, or its synthetic index).
    pub name: String,
    pub record: FrameRecord,
    pub depth_mm: Vec<u16>,
}

/// Where frames come from.
pub enum Source {
    Replay { dataset: Dataset },
    Synthetic { cfg: SynthConfig },
}

impl Source {
    /// The source the options ask for, checked against the robot.
    pub fn from_args(args: &Args, robot: &Robot) -> anyhow::Result<Source> {
        match args.source.as_str() {
            "replay" => {
                let dir = args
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
                Ok(Source::Replay { dataset })
            }
            "synthetic" => {
                let mut cfg = SynthConfig::defaults_for(robot);
                cfg.seed = args.seed;
                cfg.fps = args.rate.unwrap_or(5.0);
                cfg.frames = if args.frames > 0 {
                    args.frames
                } else {
                    u32::MAX as u64
                };
                cfg.background = match args.background.as_str() {
                    "room" => Background::Room,
                    "none" => Background::None,
                    other => {
                        return Err(ConfigError::new(format!(
                            "--background must be room or none, got {other:?}"
                        )));
                    }
                };
                cfg.validate()
                    .map_err(|e| ConfigError::new(e.to_string()))?;
                Ok(Source::Synthetic { cfg })
            }
            other => Err(ConfigError::new(format!(
                "--source must be synthetic or replay, got {other:?}"
            ))),
        }
    }

    /// The rate frames come at when no `--rate` is given.
    pub fn default_rate(&self) -> f64 {
        match self {
            Source::Replay { dataset } => dataset.manifest().frame_rate_hz,
            Source::Synthetic { cfg } => cfg.fps,
        }
    }

    /// Frame size and intrinsics.
    pub fn camera(&self) -> (u32, u32, CameraRecord) {
        let cam = match self {
            Source::Replay { dataset } => dataset.manifest().camera.clone(),
            Source::Synthetic { cfg } => {
                let i = &cfg.intrinsics;
                CameraRecord {
                    width: i.width,
                    height: i.height,
                    fx: i.fx,
                    fy: i.fy,
                    cx: i.cx,
                    cy: i.cy,
                }
            }
        };
        (cam.width, cam.height, cam)
    }

    /// How many frames to publish before ending (`None`: endless).
    pub fn frame_limit(&self, frames: u64, looping: bool) -> Option<u64> {
        match (frames, self) {
            (n, _) if n > 0 => Some(n),
            (_, Source::Replay { dataset }) if !looping => Some(dataset.len() as u64),
            _ => None,
        }
    }
}

/// The receiving end of the producer thread.
pub struct Frames {
    rx: Receiver<anyhow::Result<Produced>>,
    finished: std::cell::Cell<bool>,
}

impl Frames {
    /// The next frame: waits for it when `block`, else only if it is ready. `None` when none is
    /// ready or the producer has finished ([`Frames::finished`]).
    pub fn next(&self, block: bool) -> anyhow::Result<Option<Produced>> {
        let r = if block {
            self.rx
                .recv()
                .map_err(|RecvError| TryRecvError::Disconnected)
        } else {
            self.rx.try_recv()
        };
        match r {
            Ok(p) => p.map(Some),
            Err(TryRecvError::Empty) => Ok(None),
            Err(TryRecvError::Disconnected) => {
                self.finished.set(true);
                Ok(None)
            }
        }
    }

    /// True once the producer has made its last frame and it was taken.
    pub fn finished(&self) -> bool {
        self.finished.get()
    }
}

/// Starts the producer thread, `ahead` frames ahead.
pub fn start(source: Source, robot: Robot, ahead: usize, looping: bool) -> Frames {
    let (tx, rx) = sync_channel(ahead);
    std::thread::Builder::new()
        .name("producer".into())
        .spawn(move || match source {
            Source::Replay { dataset } => replay(&dataset, looping, &tx),
            Source::Synthetic { cfg } => synthetic(&robot, cfg, &tx),
        })
        .expect("spawning the producer thread");
    Frames {
        rx,
        finished: std::cell::Cell::new(false),
    }
}

/// Decodes the dataset's frames in order (again and again when looping). A frame that cannot be
/// decoded is logged with its file and skipped; the others go on.
fn replay(dataset: &Dataset, looping: bool, tx: &SyncSender<anyhow::Result<Produced>>) {
    let mut good_in_pass = 0;
    loop {
        for i in 0..dataset.len() {
            let name = dataset
                .depth_path(i)
                .map(|p| p.display().to_string())
                .unwrap_or_else(|| format!("frame {i}"));
            match dataset.frame(i) {
                Ok(f) => {
                    good_in_pass += 1;
                    let p = Produced {
                        name,
                        record: f.record,
                        depth_mm: f.depth_mm,
                    };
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
            name: format!("synthetic frame {i}"),
            record: armpose_synth::write::frame_record(robot, &f),
            depth_mm: f.image.depth_mm(),
        });
        if tx
            .send(r.map_err(|e| anyhow!("rendering frame {i}: {e}")))
            .is_err()
        {
            return;
        }
    }
}
