//! An alternative vote stage to copy: instead of mean-shift, each joint's estimate is the weighted
//! centroid of its votes in the heaviest voxel neighbourhood. Built on the project's `Stage` trait,
//! so it is only what it computes, takes the standard stage options and can replace
//! `armpose-vote` through the pipeline config:
//!
//! ```toml
//! [stages.vote]
//! exec = "target/release/armpose-vote-centroid"
//! ```

use armpose_forest::meanshift::voxel_centroids;
use armpose_messages::{JointEstimate, JointEstimates, StageId, Vote, VotesHeader, topics};
use armpose_stage::iceoryx2::prelude::ipc;
use armpose_stage::iceoryx2::sample::Sample;
use armpose_stage::{
    Frame, Outcome, Output, Ports, Runner, SliceInput, Stage, StageArgs, main_with,
};
use clap::Parser;

/// Joint estimates as vote centroids.
#[derive(Parser, Debug)]
#[command(name = "armpose-vote-centroid", version)]
struct Args {
    #[command(flatten)]
    stage: StageArgs,
    /// Voxel size of the vote histogram, metres.
    #[arg(long, default_value_t = 0.1)]
    voxel: f32,
}

/// The stage: what it keeps between frames.
struct Centroids {
    voxel: f32,
    n_est: usize,
    output: Output<JointEstimates>,
}

impl Stage for Centroids {
    // It takes the vote stage's place in the frames' trace.
    const ID: StageId = StageId::Vote;
    const VERB: &'static str = "estimated";
    const INPUT: &'static str = "the votes message";
    type Input = SliceInput<Vote, VotesHeader>;

    /// One frame: the robot, the message format, the stamps and the skip counts are the runner's.
    fn process(
        &mut self,
        sample: &Sample<ipc::Service, [Vote], VotesHeader>,
        frame: &Frame,
    ) -> anyhow::Result<Outcome> {
        let h = sample.user_header();
        let (nj, k) = (h.n_joints as usize, h.per_joint as usize);
        if nj != self.n_est || sample.payload().len() != nj * k {
            return Ok(Outcome::skipped(
                "votes size",
                "the votes message does not fit the robot",
            ));
        }
        let mut msg = JointEstimates {
            meta: frame.meta,
            n_joints: nj as u32,
            ..Default::default()
        };
        for j in 0..nj {
            let n = (h.counts[j] as usize).min(k);
            let votes = &sample.payload()[j * k..j * k + n];
            let bins = voxel_centroids(votes.iter().map(|v| (v.point, v.weight)), self.voxel);
            if let Some((p, w)) = bins.into_iter().max_by(|a, b| a.1.total_cmp(&b.1)) {
                msg.joints[j] = JointEstimate::new(p, w as f32, 1);
            }
        }
        frame.stamp(&mut msg.meta);
        self.output.send(&msg)?;
        Ok(Outcome::Done)
    }
}

fn main() -> std::process::ExitCode {
    main_with("vote-centroid", || run(Args::parse()))
}

fn run(args: Args) -> anyhow::Result<()> {
    let (shutdown, robot, robot_id) = args
        .stage
        .start(armpose_models::default_robot)?
        .into_parts();
    let ports = Ports::new("armpose-vote-centroid", &args.stage.namespace)?;
    let input = ports.slice_input::<Vote, VotesHeader>(topics::VOTES, |h| h.meta.seq_key())?;
    let mut stage = Centroids {
        voxel: args.voxel,
        n_est: robot.parts.estimated.len(),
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
