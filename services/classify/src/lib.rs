//! `armpose-classify`: classifies every pixel of the newest depth frame with the forest (rayon
//! workers) and publishes the label image and the joint votes (at most K per joint).

use std::path::PathBuf;
use std::time::Instant;

use armpose_forest::Classification;
use armpose_forest::vote::{VoteParams, Votes, cast_votes_into};
use armpose_forest::{Classifier, Forest};
use armpose_messages::{DepthHeader, LabelHeader, LabelPixel, StageId, Vote, VotesHeader, topics};
use armpose_stage::checks::{check_camera, check_depth};
use armpose_stage::iceoryx2::prelude::ipc;
use armpose_stage::iceoryx2::sample::Sample;
use armpose_stage::{
    ConfigError, Frame, Outcome, Ports, Runner, SliceInput, SliceOutput, Stage, StageArgs, frames,
};

pub mod stride;

use stride::{StrideControl, StrideLimits};

/// Labels depth pixels with robot parts and casts joint votes.
#[derive(clap::Parser, Debug)]
#[command(name = "armpose-classify", version)]
pub struct Args {
    #[command(flatten)]
    stage: StageArgs,
    /// The forest file (default: the shipped forest of the default robot).
    #[arg(long)]
    forest: Option<PathBuf>,
    /// Classify every n-th pixel in x and y (the finest step, with `--max-stride`).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=64))]
    stride: u32,
    /// The coarsest step when frames take longer than `--budget-ms` (default: `--stride`, a
    /// fixed step).
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=64))]
    max_stride: Option<u32>,
    /// The time a frame may take, milliseconds (classify, votes, publishing): while frames take
    /// longer the step grows, up to `--max-stride`, and once the finer step fits again it shrinks.
    #[arg(long, value_parser = armpose_stage::values::positive)]
    budget_ms: Option<f64>,
    /// Votes per joint at most (K): the votes message's capacity.
    #[arg(long, default_value_t = armpose_messages::DEFAULT_VOTES_PER_JOINT,
          value_parser = armpose_stage::values::count(1, 1 << 20))]
    votes_per_joint: usize,
    /// Leaf votes longer than this are not cast, metres, for every joint (default: the forest's
    /// per-joint lengths from `armpose tune-votes`, else 0.12 m).
    #[arg(long, value_parser = armpose_stage::values::positive_f32)]
    max_vote_offset: Option<f32>,
    /// Publish the forest's labels as they are: no clean-up by connected pieces (specks to
    /// background, left/right consistency).
    #[arg(long)]
    no_cleanup: bool,
}

/// Runs the stage until Ctrl-C, SIGTERM or (for a finite source) its end.
pub fn run(args: Args) -> anyhow::Result<()> {
    let (shutdown, robot, robot_id) = args
        .stage
        .start(armpose_models::default_robot)?
        .into_parts();
    let (forest, source) = armpose_models::forest_for(args.forest.as_deref(), &robot)
        .map_err(|e| ConfigError::new(format!("the forest does not fit this pipeline: {e}")))?;
    let limits = stride_limits(&args)?;
    let n_joints = forest.header.classes.n_joints();
    if n_joints != robot.parts.estimated.len() {
        return Err(ConfigError::new(format!(
            "forest {source} votes for {n_joints} joints; robot '{}' estimates {}",
            robot.name,
            robot.parts.estimated.len()
        )));
    }
    tracing::info!(
        "forest {source}: {} trees, robot '{}', stride {}, {} threads",
        forest.trees.len(),
        robot.name,
        if limits.max > limits.min {
            format!(
                "{}-{} (coarser while a frame takes over {} ms)",
                limits.min, limits.max, limits.budget_ms
            )
        } else {
            limits.min.to_string()
        },
        args.stage.threads
    );
    let params = VoteParams {
        max_votes_per_joint: args.votes_per_joint,
        ..VoteParams::default()
    }
    .tuned_for(&forest, args.max_vote_offset);
    let k = args.votes_per_joint;

    let ports = Ports::new("armpose-classify", &args.stage.namespace)?;
    let depth = ports.slice_input::<u16, DepthHeader>(topics::DEPTH, |h| h.meta.seq_key())?;
    let mut stage = ClassifyStage {
        // Room for a VGA frame's grid at this stride at first; a larger frame's grid grows it.
        labels: ports.slice_output::<LabelPixel, LabelHeader>(
            topics::LABELS,
            (640u32.div_ceil(args.stride) * 480u32.div_ceil(args.stride)) as usize,
        )?,
        votes: ports.slice_output::<Vote, VotesHeader>(topics::VOTES, n_joints * k)?,
        classifier: None,
        classification: Classification::default(),
        cast: Votes::default(),
        forest,
        control: StrideControl::new(limits),
        limits,
        params,
        k,
        n_joints,
        cleanup: !args.no_cleanup,
    };
    // Compiled now for the camera the forest was trained for, so that the first frame does not
    // wait for it (another camera's frames are skipped anyway).
    if let Some(c) = stage.forest.header.camera {
        stage.classifier = Some(make_classifier(
            &stage.forest,
            c.width,
            c.height,
            stage.control.stride(),
            stage.cleanup,
        ));
    }
    Runner {
        ports: &ports,
        shutdown: &shutdown,
        robot_id: &robot_id,
        status_every: args.stage.status_every,
        also_wake_on: Vec::new(),
    }
    .run(&depth, &mut stage)
}

/// The classify stage: a frame's labels and joint votes.
struct ClassifyStage {
    labels: SliceOutput<LabelPixel, LabelHeader>,
    votes: SliceOutput<Vote, VotesHeader>,
    /// Compiled for the frames' size at the first frame (and again if it changes).
    classifier: Option<Classifier>,
    // Reused every frame: no allocation in the steady state.
    classification: Classification,
    cast: Votes,
    forest: Forest,
    control: StrideControl,
    limits: StrideLimits,
    params: VoteParams,
    k: usize,
    n_joints: usize,
    cleanup: bool,
}

impl Stage for ClassifyStage {
    const ID: StageId = StageId::Classify;
    const VERB: &'static str = "classified";
    const INPUT: &'static str = "the depth frame";
    type Input = SliceInput<u16, DepthHeader>;

    fn process(
        &mut self,
        sample: &Sample<ipc::Service, [u16], DepthHeader>,
        frame: &Frame,
    ) -> anyhow::Result<Outcome> {
        let t0 = Instant::now();
        let h = *sample.user_header();
        let px = sample.payload();
        if let Err(e) = check_depth(&h, px.len())
            .and_then(|()| check_camera(&h, self.forest.header.camera.as_ref()))
        {
            return Ok(Outcome::skipped(e.kind(), e));
        }
        let step = self.control.stride();
        let (forest, cleanup) = (&self.forest, self.cleanup);
        let c = self
            .classifier
            .get_or_insert_with(|| make_classifier(forest, h.width, h.height, step, cleanup));
        if c.size() != (h.width, h.height) {
            *c = make_classifier(forest, h.width, h.height, step, cleanup);
        }
        if let Err(e) = c.classify_into(px, &mut self.classification) {
            return Ok(Outcome::skipped("classification", e));
        }
        let camera = frames::camera_of(&h);
        cast_votes_into(
            &c.forest,
            &self.classification,
            px,
            &camera,
            &self.params,
            &mut self.cast,
        );
        let meta = frame.meta;
        // The labels first: the kinematics stage fits them when the frame's joint estimates
        // arrive, a stage later, so they must be out before the votes are.
        let grid = &self.classification;
        self.labels.send_from_fn(
            LabelHeader {
                meta,
                width: grid.width,
                height: grid.height,
                stride: grid.stride,
                n_trees: grid.n_trees as u32,
            },
            grid.labels.len(),
            |i| LabelPixel {
                label: grid.labels[i],
                confidence: grid.confidence[i],
            },
            |h| frame.stamp(&mut h.meta),
        )?;
        // Then the votes, which the next stage waits for.
        let (k, n_joints) = (self.k, self.n_joints);
        let mut header = VotesHeader {
            meta,
            n_joints: n_joints as u32,
            per_joint: k as u32,
            ..Default::default()
        };
        for (j, v) in self.cast.per_joint.iter().enumerate() {
            header.counts[j] = v.len().min(k) as u32;
        }
        let cast = &self.cast;
        self.votes.send_from_fn(
            header,
            n_joints * k,
            |i| {
                let (j, n) = (i / k, i % k);
                cast.per_joint[j].get(n).copied().unwrap_or_default()
            },
            |h| frame.stamp(&mut h.meta),
        )?;
        if let Some(ch) = self.control.record(t0.elapsed().as_secs_f64() * 1e3) {
            c.set_stride(ch.to);
            // Coarser is a loss of detail the operator should hear of; finer is the config's own
            // step coming back.
            if ch.to > ch.from {
                tracing::warn!(
                    "stride {} -> {}: a frame took {:.1} ms (median) against a budget of {} ms",
                    ch.from,
                    ch.to,
                    ch.median_ms,
                    self.limits.budget_ms
                );
            } else {
                tracing::info!(
                    "stride {} -> {}: a frame took {:.1} ms (median), the finer step fits the budget of {} ms",
                    ch.from,
                    ch.to,
                    ch.median_ms,
                    self.limits.budget_ms
                );
            }
        }
        Ok(Outcome::Done)
    }
}

/// The stride's limits from the arguments; a budget and a coarsest step come together.
fn stride_limits(args: &Args) -> anyhow::Result<StrideLimits> {
    let min = args.stride;
    let max = args.max_stride.unwrap_or(min);
    if max < min {
        return Err(ConfigError::new(format!(
            "--max-stride {max} is finer than --stride {min}"
        )));
    }
    let budget_ms = match args.budget_ms {
        Some(_) if max == min => {
            return Err(ConfigError::new(format!(
                "--budget-ms needs a --max-stride coarser than --stride {min}"
            )));
        }
        Some(b) => b,
        None if max > min => {
            return Err(ConfigError::new(format!(
                "--max-stride {max} needs --budget-ms: the time a frame may take before the stride grows"
            )));
        }
        None => f64::INFINITY,
    };
    Ok(StrideLimits {
        min,
        max,
        budget_ms,
    })
}

fn make_classifier(
    forest: &Forest,
    width: u32,
    height: u32,
    stride: u32,
    cleanup: bool,
) -> Classifier {
    tracing::info!("compiling the forest for {width}x{height} frames");
    let mut c = Classifier::new(forest.clone(), width, height, stride);
    if !cleanup {
        c.set_cleanup(None);
    }
    c
}
