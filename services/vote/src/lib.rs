//! `armpose-vote`: pools each joint's votes of the newest frame by weighted mean-shift
//! (bandwidth b, bin seeding 2 b, seed threshold the mean vote weight) and publishes the joint
//! estimates with their confidences; among each joint's strongest modes it takes the choice that
//! best fits the robot's bones (`--no-skeleton`: each joint's strongest mode, the paper's).

use armpose_forest::SkeletonEstimator;
use armpose_forest::vote::{VoteParams, Votes};
use armpose_messages::{
    JointEstimate, JointEstimates, MAX_ESTIMATED, StageId, Vote, VotesHeader, topics,
};
use armpose_stage::iceoryx2::prelude::ipc;
use armpose_stage::iceoryx2::sample::Sample;
use armpose_stage::{Frame, Outcome, Output, Ports, Runner, SliceInput, Stage, StageArgs};

/// Turns joint votes into joint estimates.
#[derive(clap::Parser, Debug)]
#[command(name = "armpose-vote", version)]
pub struct Args {
    #[command(flatten)]
    stage: StageArgs,
    /// Mean-shift bandwidth b, metres.
    #[arg(long, default_value_t = 0.07, value_parser = armpose_stage::values::positive_f32)]
    bandwidth: f32,
    /// Each joint's strongest mode as its estimate, the bones not considered (the paper's).
    #[arg(long)]
    no_skeleton: bool,
}

/// The vote stage: the joint estimates of a frame's votes.
struct VoteStage {
    params: VoteParams,
    skeleton: SkeletonEstimator,
    votes: Votes,
    estimates: Vec<Option<JointEstimate>>,
    n_est: usize,
    robot_name: String,
    output: Output<JointEstimates>,
}

impl Stage for VoteStage {
    const ID: StageId = StageId::Vote;
    const VERB: &'static str = "estimated";
    const INPUT: &'static str = "the votes message";
    type Input = SliceInput<Vote, VotesHeader>;

    fn process(
        &mut self,
        sample: &Sample<ipc::Service, [Vote], VotesHeader>,
        frame: &Frame,
    ) -> anyhow::Result<Outcome> {
        let h = sample.user_header();
        let (nj, k) = (h.n_joints as usize, h.per_joint as usize);
        if nj != self.n_est || nj > MAX_ESTIMATED || sample.payload().len() != nj * k {
            return Ok(Outcome::skipped(
                "votes size",
                format_args!(
                    "votes message ({nj} joints x {k}, {} votes) does not fit robot '{}' ({} estimated joints)",
                    sample.payload().len(),
                    self.robot_name,
                    self.n_est
                ),
            ));
        }
        let all = sample.payload();
        for (j, out) in self.votes.per_joint.iter_mut().enumerate() {
            out.clear();
            let n = (h.counts[j] as usize).min(k);
            out.extend(
                all[j * k..j * k + n]
                    .iter()
                    .filter(|v| v.weight.is_finite() && v.point.iter().all(|c| c.is_finite())),
            );
        }
        self.skeleton
            .estimate_into(&self.votes, &self.params, &mut self.estimates);
        let mut msg = JointEstimates {
            meta: frame.meta,
            n_joints: nj as u32,
            ..Default::default()
        };
        // A joint without an estimate is sent as the default: `valid` 0.
        for (slot, e) in msg.joints.iter_mut().zip(&self.estimates) {
            *slot = e.unwrap_or_default();
        }
        frame.stamp(&mut msg.meta);
        self.output.send(&msg)?;
        Ok(Outcome::Done)
    }
}

/// Runs the stage until Ctrl-C, SIGTERM or (for a finite source) its end.
pub fn run(args: Args) -> anyhow::Result<()> {
    let (shutdown, robot, robot_id) = args
        .stage
        .start(armpose_models::default_robot)?
        .into_parts();
    let ports = Ports::new("armpose-vote", &args.stage.namespace)?;
    let input = ports.slice_input::<Vote, VotesHeader>(topics::VOTES, |h| h.meta.seq_key())?;
    let n_est = robot.parts.estimated.len();
    let mut stage = VoteStage {
        params: VoteParams {
            bandwidth: args.bandwidth,
            ..VoteParams::default()
        },
        skeleton: SkeletonEstimator::for_robot(&robot, !args.no_skeleton),
        votes: Votes::with_joints(n_est),
        estimates: Vec::with_capacity(n_est),
        n_est,
        robot_name: robot.name.clone(),
        output: ports.output::<JointEstimates>(topics::JOINTS)?,
    };
    Runner {
        ports: &ports,
        shutdown: &shutdown,
        robot_id: &robot_id,
        status_every: args.stage.status_every,
        also_wake_on: Vec::new(),
    }
    .run(&input, &mut stage)
}
