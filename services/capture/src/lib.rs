//! `armpose-capture`: the pipeline's source. Replays a dataset directory (frames decoded ahead of
//! time, at the recorded or a given rate, optionally looping) or renders the robot live along a
//! trajectory with simulated encoders. Publishes encoder readings, the truth (when known) and depth
//! frames; a replayed frame carries its recorded time (`clock`). It never waits for a slow
//! downstream, except in `--lockstep` mode (tests and benchmarks), where frame n+1 goes out once
//! the pose of frame n has arrived.

mod clock;
mod options;
mod producer;

use std::time::{Duration, Instant};

use anyhow::Context;
use armpose_messages::{
    DepthHeader, EncoderReading, FrameMeta, Pose, StageId, Truth, flags, now_ns, topics,
};
use armpose_stage::{ConfigError, Ports, StageArgs, frames};
use armpose_synth::Background;

use producer::{Produced, Source};

pub use options::{DEFAULT_SEED, RATE_HZ, SourceKind, SourceOptions};

/// Publishes depth frames, encoder readings and truth from a recording or a live renderer.
#[derive(clap::Parser, Debug)]
#[command(name = "armpose-capture", version)]
pub struct Args {
    #[command(flatten)]
    stage: StageArgs,
    #[command(flatten)]
    source: SourceOptions,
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
    let armpose_stage::StageStart {
        shutdown,
        robot,
        robot_id,
    } = args.stage.start()?;
    let source = Source::from_args(&args, &robot)?;
    let source_is_replay = matches!(source, Source::Replay { .. });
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
    let depth = ports.slice_output::<u16, DepthHeader>(topics::DEPTH, (width * height) as usize)?;
    let encoders = ports.output::<EncoderReading>(topics::ENCODERS)?;
    let truth = ports.output::<Truth>(topics::TRUTH)?;
    let pose = ports.input::<Pose>(topics::POSE, |p| p.meta.seq_key())?;
    let hash = robot_id.hash;
    tracing::info!(
        "publishing {width}x{height} depth at {rate} Hz{} on {}/*",
        if args.source.lockstep {
            " in lockstep"
        } else {
            ""
        },
        ports.namespace()
    );

    let mut seq = 0u64;
    let mut waiting_for: Option<(u64, Instant)> = None;
    // Lockstep: the frame last sent (sent again while the stages start) and whether any pose came.
    let mut last_sent: Option<(Produced, u64)> = None;
    let mut pipeline_up = false;
    let mut late = 0u64;
    let lockstep_timeout = Duration::from_secs_f64(args.lockstep_timeout);
    let tick = if args.source.lockstep {
        Duration::from_millis(20)
    } else {
        Duration::from_secs_f64(1.0 / rate)
    };
    let mut last_status = Instant::now();
    let status_every = Duration::from_secs_f64(args.stage.status_every.max(0.1));
    let mut ended = false;
    let mut allocs = armpose_stage::AllocMeter::default();

    let mut clock = clock::SensorClock::new(source_is_replay, rate);
    // `stamp` is the frame's sensor time (the recorded one for a replay), `trace` the wall clock.
    let publish = |p: &Produced, seq: u64, stamp: u64| -> anyhow::Result<()> {
        let captured = now_ns();
        let mut meta = FrameMeta::new(seq, stamp, hash);
        meta.trace.received_ns[StageId::Capture as usize] = captured;
        if args.source.lockstep {
            meta.flags |= flags::LOCKSTEP;
        }
        frames::set_camera_pose(&mut meta, p.record.camera_pose.as_ref());
        let enc = frames::encoder_message(&robot, hash, seq, stamp, &p.record.encoders)
            .map_err(|e| anyhow::anyhow!("frame {}: {e}", p.name))?;
        encoders.send(&enc)?;
        if let Some(t) = &p.record.truth {
            match frames::truth_message(&robot, meta, t) {
                Ok(msg) => truth.send(&msg)?,
                Err(e) => tracing::warn!("frame {}: truth not published: {e}", p.name),
            }
        }
        depth.send_copy(frames::depth_header(meta, &camera), &p.depth_mm[..], |h| {
            h.meta.trace.published_ns[StageId::Capture as usize] = now_ns()
        })
    };

    ports.run(&shutdown, &[pose.listener()], tick, |wake| {
        if frames_limit.is_some_and(|n| seq >= n) || ended {
            // Lockstep: wait for the last pose (or the time-out) before ending.
            if let Some((s, t)) = waiting_for {
                let _ = pose.drain(|p| {
                    if p.meta.seq >= s {
                        waiting_for = None;
                    }
                });
                if waiting_for.is_some() && t.elapsed() < lockstep_timeout {
                    return Ok(true);
                }
            }
            tracing::info!("source ended after {seq} frames");
            return Ok(false);
        }
        let send_now = if args.source.lockstep {
            let mut arrived = false;
            pose.drain(|p| {
                if waiting_for.is_some_and(|(s, _)| p.meta.seq >= s) {
                    arrived = true;
                }
            })?;
            if arrived {
                pipeline_up = true;
            }
            match waiting_for {
                None => true,
                Some(_) if arrived => true,
                // Until the first pose, the stages may still be starting and subscribing: the
                // frame is sent again (same sequence number) every second, so none is lost.
                Some((s, t)) if !pipeline_up && t.elapsed() >= Duration::from_secs(1) => {
                    if let Some((p, stamp)) = &last_sent {
                        tracing::info!("lockstep: no pose for frame {s} yet; sending it again");
                        publish(p, s, *stamp)?;
                    }
                    waiting_for = Some((s, Instant::now()));
                    false
                }
                Some((s, t)) if t.elapsed() >= lockstep_timeout => {
                    tracing::warn!("lockstep: no pose for frame {s} within {lockstep_timeout:?}; sending the next");
                    true
                }
                Some(_) => false,
            }
        } else {
            wake.tick
        };
        if send_now {
            match next_frame(&rx, args.source.lockstep)? {
                Some(p) => {
                    let stamp = clock.stamp(p.record.timestamp_s, now_ns());
                    publish(&p, seq, stamp)?;
                    if args.source.lockstep {
                        waiting_for = Some((seq, Instant::now()));
                        last_sent = Some((p, stamp));
                    }
                    seq += 1;
                    allocs.frame_done(seq);
                }
                None if rx_done(&rx) => ended = true,
                None => late += 1,
            }
        }
        if last_status.elapsed() >= status_every && args.stage.status_every > 0.0 {
            tracing::info!(
                "published {seq} frames; {late} ticks without a frame ready; allocations per frame {}{}",
                allocs
                    .per_frame(seq)
                    .map_or("(warming up)".to_string(), |a| format!("{a:.1}")),
                if rx.preloaded() {
                    ""
                } else {
                    " (frames decoded or rendered as they go)"
                }
            );
            last_status = Instant::now();
        }
        Ok(true)
    })?;
    Ok(())
}

/// The next produced frame: waits for it in lockstep, takes it if ready otherwise.
fn next_frame(rx: &producer::Frames, block: bool) -> anyhow::Result<Option<Produced>> {
    rx.next(block).context("the frame producer failed")
}

fn rx_done(rx: &producer::Frames) -> bool {
    rx.finished()
}
