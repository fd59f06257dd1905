//! `armpose-vote`: pools each joint's votes of the newest frame by weighted mean-shift
//! (bandwidth b, bin seeding 2 b, seed threshold the mean vote weight) and publishes the joint
//! estimates with their confidences; among each joint's strongest modes it takes the choice that
//! best fits the robot's bones (`--no-skeleton`: each joint's strongest mode, the paper's).

use std::time::{Duration, Instant};

use armpose_forest::SkeletonEstimator;
use armpose_forest::vote::{self, VoteParams, Votes};
use armpose_messages::{
    FORMAT_VERSION, JointEstimate, JointEstimates, MAX_ESTIMATED, Stage, Vote, VotesHeader, now_ns,
    topics,
};
use armpose_stage::{ConfigError, Ports, StageArgs, StageStatus};

/// Turns joint votes into joint estimates.
#[derive(clap::Parser, Debug)]
#[command(name = "armpose-vote", version)]
pub struct Args {
    #[command(flatten)]
    stage: StageArgs,
    /// Mean-shift bandwidth b, metres.
    #[arg(long, default_value_t = 0.07)]
    bandwidth: f32,
    /// Each joint's strongest mode as its estimate, the bones not considered (the paper's).
    #[arg(long)]
    no_skeleton: bool,
}

/// Runs the stage until Ctrl-C, SIGTERM or (for a finite source) its end.
pub fn run(args: Args) -> anyhow::Result<()> {
    let armpose_stage::StageStart {
        shutdown,
        robot,
        robot_id,
    } = args.stage.start()?;
    if !(args.bandwidth > 0.0 && args.bandwidth.is_finite()) {
        return Err(ConfigError::new(format!(
            "--bandwidth must be positive, got {}",
            args.bandwidth
        )));
    }
    let params = VoteParams {
        bandwidth: args.bandwidth,
        ..VoteParams::default()
    };
    let ports = Ports::new("armpose-vote", &args.stage.namespace)?;
    let input = ports.slice_input::<Vote, VotesHeader>(topics::VOTES, |h| h.meta.seq_key())?;
    let output = ports.output::<JointEstimates>(topics::JOINTS)?;
    let n_est = robot.parts.estimated.len();
    let mut votes = Votes::with_joints(n_est);
    let mut estimates = Vec::with_capacity(n_est);
    let mut skeleton = SkeletonEstimator::for_robot(&robot, !args.no_skeleton);
    let mut status = StageStatus::new("estimated", args.stage.status_every);
    let mut foreign = armpose_stage::SkipLog::default();
    ports.run(&shutdown, &[input.listener()], Duration::from_millis(200), |_| {
        if let Some(sample) = input.newest()? {
            let received = now_ns();
            let t0 = Instant::now();
            let h = *sample.user_header();
            if let Err(e) = robot_id.check("the votes message", h.meta.robot_hash) {
                foreign.skip(format_args!("frame {}: {e}", h.meta.seq));
                return Ok(true);
            }
            let (nj, k) = (h.n_joints as usize, h.per_joint as usize);
            if h.meta.version != FORMAT_VERSION
                || nj != n_est
                || nj > MAX_ESTIMATED
                || sample.payload().len() != nj * k
            {
                tracing::error!(
                    "frame {}: votes message (format {}, {nj} joints x {k}, {} votes) does not fit \
                     robot '{}' ({n_est} estimated joints); skipped",
                    h.meta.seq,
                    h.meta.version,
                    sample.payload().len(),
                    robot.name
                );
                return Ok(true);
            }
            let all = sample.payload();
            for (j, out) in votes.per_joint.iter_mut().enumerate() {
                out.clear();
                let n = (h.counts[j] as usize).min(k);
                out.extend(all[j * k..j * k + n].iter().filter(|v| v.weight.is_finite() && v.point.iter().all(|c| c.is_finite())).map(|v| vote::Vote {
                    point: v.point,
                    weight: v.weight,
                }));
            }
            drop(sample);
            skeleton.estimate_into(&votes, &params, &mut estimates);
            let mut msg = JointEstimates {
                meta: h.meta,
                n_joints: nj as u32,
                ..Default::default()
            };
            for (j, e) in estimates.iter().enumerate() {
                if let Some(e) = e {
                    msg.joints[j] = JointEstimate {
                        position: e.position,
                        confidence: e.confidence,
                        support: e.support,
                        valid: 1,
                    };
                }
            }
            msg.meta.trace.received_ns[Stage::Vote as usize] = received;
            msg.meta.skipped[Stage::Vote as usize] = input.counts().1 as u32;
            msg.meta.trace.published_ns[Stage::Vote as usize] = now_ns();
            output.send(&msg)?;
            status.frame_done(t0);
        }
        status.maybe_log(input.counts());
        Ok(true)
    })
}
