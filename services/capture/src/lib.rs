//! `armpose-capture`: the pipeline's source. Replays a dataset directory (frames decoded ahead of
//! time, at the recorded or a given rate, optionally looping) or renders the robot live along a
//! trajectory with simulated encoders. Publishes encoder readings, the truth (when known) and depth
//! frames; a replayed frame carries its recorded time (`clock`). It never waits for a slow
//! downstream, except in `--lockstep` mode (tests and benchmarks), where frame n+1 goes out once
//! the pose of frame n has arrived.

mod clock;
pub mod mcap_source;
mod options;
mod producer;
pub mod records;
pub mod ros2_source;

use std::time::{Duration, Instant};

use anyhow::Context;
use armpose_messages::{
    DepthHeader, EncoderReading, FrameMeta, Pose, StageId, Truth, flags, now_ns, topics,
};
use armpose_robot::{Intrinsics, Robot};
use armpose_stage::{
    ConfigError, Input, Output, Ports, Runner, SliceOutput, StageArgs, Step, Wake, frames,
};
use armpose_synth::Background;

use producer::{Produced, Source};

pub use options::{DEFAULT_SEED, DdsSettings, RATE_HZ, SourceKind, SourceOptions};

/// Publishes depth frames, encoder readings and truth from a recording or a live renderer.
#[derive(clap::Parser, Debug)]
#[command(name = "armpose-capture", version)]
pub struct Args {
    #[command(flatten)]
    stage: StageArgs,
    #[command(flatten)]
    source: SourceOptions,
    /// ros2: how the stage joins the ROS 2 graph.
    #[command(flatten)]
    dds: DdsSettings,
    /// Lockstep: send the next frame anyway after this many seconds without a pose.
    #[arg(long, default_value_t = 5.0, value_parser = armpose_stage::values::within(0.01, 3600.0))]
    lockstep_timeout: f64,
    /// Live renderer: what surrounds the robot.
    #[arg(long, value_enum, default_value_t = Background::Room)]
    background: Background,
    /// Frames decoded or rendered ahead of time, 1-1024.
    #[arg(long, default_value_t = 8, value_parser = armpose_stage::values::count(1, 1024))]
    ahead: usize,
    /// Replay: decode the whole dataset at start-up when its depth fits in this many MiB, and
    /// publish from memory (no decoding and no allocation per frame); larger ones stream (0: always
    /// stream).
    #[arg(long, default_value_t = 1024)]
    preload_mb: u64,
}

/// Runs the stage until Ctrl-C, SIGTERM or (for a finite source) its end.
pub fn run(args: Args) -> anyhow::Result<()> {
    let (shutdown, robot, robot_id) = args
        .stage
        .start(armpose_models::default_robot)?
        .into_parts();
    let Some(source) = Source::from_args(&args, &robot, &shutdown)? else {
        tracing::info!("asked to end while waiting for the ROS 2 graph");
        return Ok(());
    };
    let live = matches!(source, Source::Ros2 { .. });
    let source_is_replay = !matches!(source, Source::Synthetic { .. } | Source::Ros2 { .. });
    let recorded_origin = source.recorded_origin_ns();
    // A given --rate is checked as it is parsed; a dataset's recorded rate here.
    let rate = args.source.rate_hz.unwrap_or(source.default_rate());
    if !(RATE_HZ.contains(&rate)) {
        return Err(ConfigError::new(format!(
            "the recorded rate {rate:?} Hz is not {} to {} frames per second; give --rate",
            RATE_HZ.start(),
            RATE_HZ.end()
        )));
    }
    let camera = source.camera();
    let (width, height) = (camera.width, camera.height);
    let frames_limit = source.frame_limit(args.source.frames, args.source.looping);
    let rx = producer::start(
        source,
        robot.clone(),
        args.ahead,
        args.source.looping,
        args.preload_mb.saturating_mul(1 << 20),
    )?;

    let ports = Ports::new("armpose-capture", &args.stage.namespace)?;
    let pose = ports.input::<Pose>(topics::POSE, |p| p.meta.seq_key())?;
    let lockstep = args.source.lockstep;
    let recorded = (lockstep && args.source.lockstep_recorder)
        .then(|| ports.input::<FrameMeta>(topics::RECORDED, |m| m.seq_key()))
        .transpose()?;
    tracing::info!(
        "publishing {width}x{height} depth at {rate} Hz{} on {}/*",
        match (lockstep, recorded.is_some()) {
            (true, true) => " in lockstep with the pipeline and a recorder",
            (true, false) => " in lockstep",
            _ => "",
        },
        ports.namespace()
    );
    let mut capture = Capture {
        depth: ports.slice_output::<u16, DepthHeader>(topics::DEPTH, (width * height) as usize)?,
        encoders: ports.output::<EncoderReading>(topics::ENCODERS)?,
        truth: ports.output::<Truth>(topics::TRUTH)?,
        pose: &pose,
        recorded: recorded.as_ref(),
        awaited: (false, false),
        rx,
        robot: &robot,
        hash: robot_id.hash,
        camera,
        lockstep,
        live,
        lockstep_timeout: Duration::from_secs_f64(args.lockstep_timeout),
        rate,
        frames_limit,
        clock: clock::SensorClock::new(source_is_replay, rate, recorded_origin),
        seq: 0,
        waiting_for: None,
        last_sent: None,
        pipeline_up: false,
        late: 0,
        ended: false,
        allocs: armpose_stage::AllocMeter::default(),
    };
    Runner {
        ports: &ports,
        shutdown: &shutdown,
        robot_id: &robot_id,
        status_every: args.stage.status_every,
        also_wake_on: std::iter::once(pose.listener())
            .chain(recorded.as_ref().map(|r| r.listener()))
            .collect(),
    }
    .run_source(&mut capture)
}

/// The capture stage as a [`armpose_stage::Source`]: frames from the producer, published on the
/// source's clock or, in lockstep, once the pose of the last one has arrived.
struct Capture<'a> {
    depth: SliceOutput<u16, DepthHeader>,
    encoders: Output<EncoderReading>,
    truth: Output<Truth>,
    pose: &'a Input<Pose>,
    /// Lockstep with a recorder (`--lockstep-recorder`): its acknowledgements of written frames.
    recorded: Option<&'a Input<FrameMeta>>,
    /// Of the awaited frame: whether its pose came, and whether the recorder wrote it.
    awaited: (bool, bool),
    rx: producer::Frames,
    robot: &'a Robot,
    hash: u64,
    camera: Intrinsics,
    lockstep: bool,
    /// A live graph's frames: each published as soon as it is made.
    live: bool,
    lockstep_timeout: Duration,
    rate: f64,
    frames_limit: Option<u64>,
    clock: clock::SensorClock,
    seq: u64,
    /// Lockstep: the frame whose pose is awaited, since when.
    waiting_for: Option<(u64, Instant)>,
    /// Lockstep: the frame last sent (sent again while the stages start) and its stamp.
    last_sent: Option<(Produced, u64)>,
    /// Lockstep: whether any pose came.
    pipeline_up: bool,
    /// Ticks without a frame ready.
    late: u64,
    ended: bool,
    allocs: armpose_stage::AllocMeter,
}

impl Capture<'_> {
    /// Publishes frame `p` as `seq`; `stamp` is its sensor time (the recorded one for a replay),
    /// the trace the wall clock.
    fn publish(&self, p: &Produced, seq: u64, stamp: u64) -> anyhow::Result<()> {
        let (robot, hash) = (self.robot, self.hash);
        let mut meta = FrameMeta::new(seq, stamp, hash);
        meta.trace.received_ns[StageId::Capture as usize] = now_ns();
        if self.lockstep {
            meta.flags |= flags::LOCKSTEP;
        }
        frames::set_camera_pose(&mut meta, p.record.camera_pose.map(|c| c.to_array()));
        let enc = frames::encoder_message(robot, hash, seq, stamp, &p.record.encoders)
            .map_err(|e| anyhow::anyhow!("frame {}: {e}", p.name))?;
        self.encoders.send(&enc)?;
        if let Some(t) = &p.record.truth {
            match records::truth_message(robot, meta, t) {
                Ok(msg) => self.truth.send(&msg)?,
                Err(e) => tracing::warn!("frame {}: truth not published: {e}", p.name),
            }
        }
        self.depth.send_copy(
            frames::depth_header(meta, &self.camera),
            &p.depth_mm[..],
            |h| h.meta.trace.published_ns[StageId::Capture as usize] = now_ns(),
        )
    }

    /// Lockstep: whether the awaited frame is through: its pose came and, with a recorder in the
    /// lockstep, the recorder has written it.
    fn awaited_frame_done(&mut self) -> anyhow::Result<bool> {
        let Some((s, _)) = self.waiting_for else {
            return Ok(true);
        };
        let mut posed = false;
        self.pose.drain(|p| posed |= p.meta.seq >= s)?;
        if posed {
            self.pipeline_up = true;
            self.awaited.0 = true;
        }
        if let Some(recorded) = self.recorded {
            let mut written = false;
            recorded.drain(|m| written |= m.seq >= s)?;
            self.awaited.1 |= written;
        } else {
            self.awaited.1 = true;
        }
        Ok(self.awaited.0 && self.awaited.1)
    }

    /// Lockstep: whether the next frame is due (the awaited frame is through, or its time ran
    /// out).
    fn lockstep_due(&mut self) -> anyhow::Result<bool> {
        let arrived = self.awaited_frame_done()?;
        Ok(match self.waiting_for {
            None => true,
            Some(_) if arrived => true,
            // Until the first pose, the stages may still be starting and subscribing: the
            // frame is sent again (same sequence number) every second, so none is lost.
            Some((s, t)) if !self.pipeline_up && t.elapsed() >= Duration::from_secs(1) => {
                if let Some((p, stamp)) = &self.last_sent {
                    tracing::info!("lockstep: no pose for frame {s} yet; sending it again");
                    self.publish(p, s, *stamp)?;
                }
                self.waiting_for = Some((s, Instant::now()));
                false
            }
            Some((s, t)) if t.elapsed() >= self.lockstep_timeout => {
                let missing = if self.awaited.0 {
                    "recorder's acknowledgement"
                } else {
                    "pose"
                };
                tracing::warn!(
                    "lockstep: no {missing} for frame {s} within {:?}; sending the next",
                    self.lockstep_timeout
                );
                true
            }
            Some(_) => false,
        })
    }
}

impl armpose_stage::Source for Capture<'_> {
    const VERB: &'static str = "published";

    fn tick(&self) -> Duration {
        if self.live {
            // A frame goes out at most this long after it was made.
            Duration::from_millis(1)
        } else if self.lockstep {
            Duration::from_millis(20)
        } else {
            Duration::from_secs_f64(1.0 / self.rate)
        }
    }

    fn step(&mut self, wake: &Wake) -> anyhow::Result<Step> {
        if self.frames_limit.is_some_and(|n| self.seq >= n) || self.ended {
            // Lockstep: wait for the last pose (or the time-out) before ending.
            if let Some((_, t)) = self.waiting_for {
                if self.awaited_frame_done()? {
                    self.waiting_for = None;
                }
                if self.waiting_for.is_some() && t.elapsed() < self.lockstep_timeout {
                    return Ok(Step::Idle);
                }
            }
            tracing::info!("source ended after {} frames", self.seq);
            return Ok(Step::Ended);
        }
        let send_now = if self.lockstep {
            self.lockstep_due()?
        } else {
            wake.tick
        };
        if !send_now {
            return Ok(Step::Idle);
        }
        match next_frame(&self.rx, self.lockstep)? {
            Some(p) => {
                let stamp = match p.stamp_ns {
                    Some(t) => t,
                    None => self.clock.stamp(p.record.timestamp_s, now_ns()),
                };
                self.publish(&p, self.seq, stamp)?;
                if self.lockstep {
                    self.waiting_for = Some((self.seq, Instant::now()));
                    self.awaited = (false, false);
                    self.last_sent = Some((p, stamp));
                }
                self.seq += 1;
                self.allocs.frame_done(self.seq);
                Ok(Step::Sent)
            }
            None if rx_done(&self.rx) => {
                self.ended = true;
                Ok(Step::Idle)
            }
            None => {
                self.late += 1;
                Ok(Step::Idle)
            }
        }
    }

    fn status(&self) -> String {
        if let Some((replaced, skipped)) = self.rx.live_counts() {
            return format!(
                "; {replaced} frames replaced by a newer one before they were published, {skipped} \
                 images that made no frame"
            );
        }
        format!(
            "; {} ticks without a frame ready; allocations per frame {}{}",
            self.late,
            self.allocs
                .per_frame(self.seq)
                .map_or("(warming up)".to_string(), |a| format!("{a:.1}")),
            if self.rx.preloaded() {
                ""
            } else {
                " (frames decoded or rendered as they go)"
            }
        )
    }
}

/// The next produced frame: waits for it in lockstep, takes it if ready otherwise.
fn next_frame(rx: &producer::Frames, block: bool) -> anyhow::Result<Option<Produced>> {
    rx.next(block).context("the frame producer failed")
}

fn rx_done(rx: &producer::Frames) -> bool {
    rx.finished()
}
