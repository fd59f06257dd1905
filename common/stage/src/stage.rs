//! One shape for every stage that a message paces: the stage says what it computes from a frame's
//! message ([`Stage::process`]); [`Runner::run`] owns the rest (the wait set, the robot and format
//! checks, the trace stamps and skip counts, the status line, shutdown).

use std::collections::BTreeMap;
use std::fmt::Debug;
use std::time::{Duration, Instant};

use armpose_messages::{FORMAT_VERSION, FrameMeta, StageId, now_ns};
use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::{ZeroCopySend, ipc};
use iceoryx2::sample::Sample;

use crate::frames::RobotId;
use crate::ports::{Input, Ports, SliceInput};
use crate::run::{Shutdown, Wake};
use crate::skips::SkipLog;
use crate::status::StageStatus;

/// The input that paces a stage: each wake, its newest message is the frame to process.
pub trait Paced {
    /// A received message.
    type Sample;
    /// The newest message, older ones counted as skipped; `None` when there is none new.
    fn newest_sample(&self) -> anyhow::Result<Option<Self::Sample>>;
    /// The frame header of a message.
    fn meta(sample: &Self::Sample) -> &FrameMeta;
    /// Frames received and skipped so far.
    fn received_skipped(&self) -> (u64, u64);
    /// The listener that wakes the stage when a message arrives.
    fn wake_listener(&self) -> &Listener<ipc::Service>;
}

/// A fixed-size message whose header is its first field.
pub trait HasMeta {
    fn frame_meta(&self) -> &FrameMeta;
}

impl<T: HasMeta + Debug + ZeroCopySend + Copy + 'static> Paced for Input<T> {
    type Sample = Sample<ipc::Service, T, ()>;
    fn newest_sample(&self) -> anyhow::Result<Option<Self::Sample>> {
        self.newest()
    }
    fn meta(sample: &Self::Sample) -> &FrameMeta {
        sample.payload().frame_meta()
    }
    fn received_skipped(&self) -> (u64, u64) {
        self.counts()
    }
    fn wake_listener(&self) -> &Listener<ipc::Service> {
        self.listener()
    }
}

impl<T, H> Paced for SliceInput<T, H>
where
    T: Debug + ZeroCopySend + Copy + 'static,
    H: HasMeta + Debug + ZeroCopySend + 'static,
{
    type Sample = Sample<ipc::Service, [T], H>;
    fn newest_sample(&self) -> anyhow::Result<Option<Self::Sample>> {
        self.newest()
    }
    fn meta(sample: &Self::Sample) -> &FrameMeta {
        sample.user_header().frame_meta()
    }
    fn received_skipped(&self) -> (u64, u64) {
        self.counts()
    }
    fn wake_listener(&self) -> &Listener<ipc::Service> {
        self.listener()
    }
}

macro_rules! has_meta {
    ($($t:ty),*) => {
        $(impl HasMeta for $t {
            fn frame_meta(&self) -> &FrameMeta {
                &self.meta
            }
        })*
    };
}
has_meta!(
    armpose_messages::DepthHeader,
    armpose_messages::LabelHeader,
    armpose_messages::VotesHeader,
    armpose_messages::JointEstimates,
    armpose_messages::Pose,
    armpose_messages::Truth
);

/// What became of a frame.
#[derive(Debug)]
pub enum Outcome {
    /// Processed and published.
    Done,
    /// Left out: the kind of problem (each kind is counted and logged, rate-limited, on its own,
    /// so that a new kind is heard however often an old one repeats) and the reason.
    Skipped { kind: &'static str, why: String },
}

impl Outcome {
    /// A frame left out for a problem of `kind`, because `why`.
    pub fn skipped(kind: &'static str, why: impl std::fmt::Display) -> Outcome {
        Outcome::Skipped {
            kind,
            why: why.to_string(),
        }
    }
}

/// The frame being processed: its header as the stage's outputs carry it on (this stage's
/// receive time and skip count already written).
#[derive(Debug, Clone, Copy)]
pub struct Frame {
    pub meta: FrameMeta,
    id: StageId,
}

impl Frame {
    /// Stamps this stage's publish time into an output's header: call it as the output is sent.
    pub fn stamp(&self, meta: &mut FrameMeta) {
        meta.trace.published_ns[self.id as usize] = now_ns();
    }
}

/// A stage of the pipeline: what it computes from one frame's message of its paced input.
pub trait Stage {
    /// Which stage it is (its slot in the frames' trace).
    const ID: StageId;
    /// What the status line calls a processed frame, e.g. "classified".
    const VERB: &'static str;
    /// What the paced input's message is called in errors, e.g. "the depth frame".
    const INPUT: &'static str;
    /// The paced input.
    type Input: Paced;

    /// Called on every wake, before the paced input is read (to read further inputs).
    fn on_wake(&mut self) -> anyhow::Result<()> {
        Ok(())
    }

    /// Computes on one frame's message (of this robot and format version) and publishes.
    fn process(
        &mut self,
        sample: &<Self::Input as Paced>::Sample,
        frame: &Frame,
    ) -> anyhow::Result<Outcome>;
}

/// How a stage is run.
pub struct Runner<'a> {
    pub ports: &'a Ports,
    pub shutdown: &'a Shutdown,
    pub robot_id: &'a RobotId,
    /// Seconds between status lines (0: none).
    pub status_every: f64,
    /// Further inputs whose messages wake the stage (read in [`Stage::on_wake`]).
    pub also_wake_on: Vec<&'a Listener<ipc::Service>>,
}

impl Runner<'_> {
    /// Runs `stage` on `input` until Ctrl-C, SIGTERM or an error.
    pub fn run<S: Stage>(self, input: &S::Input, stage: &mut S) -> anyhow::Result<()> {
        let mut listeners = vec![input.wake_listener()];
        listeners.extend(self.also_wake_on.iter().copied());
        let mut status = StageStatus::new(S::VERB, self.status_every);
        let mut skips: BTreeMap<&'static str, SkipLog> = BTreeMap::new();
        let robot_id = self.robot_id;
        self.ports.run(
            self.shutdown,
            &listeners,
            Duration::from_millis(200),
            |_wake| {
                stage.on_wake()?;
                if let Some(sample) = input.newest_sample()? {
                    let received = now_ns();
                    let t0 = Instant::now();
                    let meta = *S::Input::meta(&sample);
                    if let Err(e) = robot_id.check(S::INPUT, meta.robot_hash) {
                        let log = skips.entry("another robot").or_default();
                        log.skip(format_args!("frame {}: {e}", meta.seq));
                    } else if meta.version != FORMAT_VERSION {
                        let log = skips.entry("message format").or_default();
                        log.skip(format_args!(
                            "frame {}: {} of message format {} (expected {FORMAT_VERSION})",
                            meta.seq,
                            S::INPUT,
                            meta.version
                        ));
                    } else {
                        let mut frame = Frame { meta, id: S::ID };
                        frame.meta.trace.received_ns[S::ID as usize] = received;
                        frame.meta.skipped[S::ID as usize] = input.received_skipped().1 as u32;
                        match stage.process(&sample, &frame)? {
                            Outcome::Done => status.frame_done(t0),
                            Outcome::Skipped { kind, why } => {
                                let log = skips.entry(kind).or_default();
                                log.skip(format_args!("frame {}: {why}", meta.seq))
                            }
                        }
                    }
                }
                status.maybe_log(input.received_skipped());
                Ok(true)
            },
        )
    }
}

/// What a source did on one wake.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Step {
    /// Published a frame.
    Sent,
    /// Nothing was due, or the frame was not ready.
    Idle,
    /// The source has ended (a finite replay, the frame limit): the stage ends cleanly.
    Ended,
}

/// A stage that a clock paces rather than a message: the pipeline's source. It says what it
/// sends on a wake ([`Source::step`]); [`Runner::run_source`] owns the rest (the wait set and
/// the tick, the status line, shutdown).
pub trait Source {
    /// What the status line calls a sent frame, e.g. "published".
    const VERB: &'static str;

    /// The time between ticks (the frame period, or how often to look again in lockstep).
    fn tick(&self) -> Duration;

    /// Sends what is due: on a tick (`wake.tick`) or a message of an input given in
    /// [`Runner::also_wake_on`].
    fn step(&mut self, wake: &Wake) -> anyhow::Result<Step>;

    /// What the status line adds after the frame count.
    fn status(&self) -> String {
        String::new()
    }
}

impl Runner<'_> {
    /// Runs `source` until it ends, Ctrl-C, SIGTERM or an error.
    pub fn run_source<S: Source>(self, source: &mut S) -> anyhow::Result<()> {
        let every = (self.status_every > 0.0).then(|| Duration::from_secs_f64(self.status_every));
        let (mut sent, mut last_status) = (0u64, Instant::now());
        self.ports
            .run(self.shutdown, &self.also_wake_on, source.tick(), |wake| {
                match source.step(wake)? {
                    Step::Sent => sent += 1,
                    Step::Idle => {}
                    Step::Ended => return Ok(false),
                }
                if every.is_some_and(|e| last_status.elapsed() >= e) {
                    tracing::info!("{} {sent} frames{}", S::VERB, source.status());
                    last_status = Instant::now();
                }
                Ok(true)
            })
    }
}
