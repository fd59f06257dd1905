//! An alternative vote stage to copy: instead of mean-shift, each joint's estimate is the weighted
//! centroid of its votes in the heaviest voxel neighbourhood. Built on the project's stage library,
//! so it takes the standard stage options and can replace `armpose-vote` through the pipeline
//! config:
//!
//! ```toml
//! [stages.vote]
//! exec = "target/release/armpose-vote-centroid"
//! ```

use std::time::Duration;

use armpose_forest::meanshift::voxel_centroids;
use armpose_messages::{
    FORMAT_VERSION, JointEstimate, JointEstimates, Stage, Vote, VotesHeader, now_ns, topics,
};
use armpose_stage::{Ports, StageArgs, main_with};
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

fn main() -> std::process::ExitCode {
    main_with("vote-centroid", || run(Args::parse()))
}

fn run(args: Args) -> anyhow::Result<()> {
    let armpose_stage::StageStart {
        shutdown,
        robot,
        robot_id,
    } = args.stage.start()?;
    let ports = Ports::new("armpose-vote-centroid", &args.stage.namespace)?;
    let input = ports.slice_input::<Vote, VotesHeader>(topics::VOTES, |h| h.meta.seq_key())?;
    let output = ports.output::<JointEstimates>(topics::JOINTS)?;
    let n_est = robot.parts.estimated.len();
    let mut foreign = armpose_stage::SkipLog::default();
    ports.run(
        &shutdown,
        &[input.listener()],
        Duration::from_millis(200),
        |_| {
            let Some(sample) = input.newest()? else {
                return Ok(true);
            };
            let received = now_ns();
            let h = *sample.user_header();
            if let Err(e) = robot_id.check("the votes message", h.meta.robot_hash) {
                foreign.skip(format_args!("frame {}: {e}", h.meta.seq));
                return Ok(true);
            }
            let (nj, k) = (h.n_joints as usize, h.per_joint as usize);
            if h.meta.version != FORMAT_VERSION || nj != n_est || sample.payload().len() != nj * k {
                tracing::error!(
                    "frame {}: votes message does not fit the robot; skipped",
                    h.meta.seq
                );
                return Ok(true);
            }
            let mut msg = JointEstimates {
                meta: h.meta,
                n_joints: nj as u32,
                ..Default::default()
            };
            for j in 0..nj {
                let n = (h.counts[j] as usize).min(k);
                let votes = &sample.payload()[j * k..j * k + n];
                let bins = voxel_centroids(votes.iter().map(|v| (v.point, v.weight)), args.voxel);
                if let Some((p, w)) = bins.into_iter().max_by(|a, b| a.1.total_cmp(&b.1)) {
                    msg.joints[j] = JointEstimate {
                        position: p,
                        confidence: w as f32,
                        support: 1,
                        valid: 1,
                    };
                }
            }
            drop(sample);
            msg.meta.trace.received_ns[Stage::Vote as usize] = received;
            msg.meta.skipped[Stage::Vote as usize] = input.counts().1 as u32;
            msg.meta.trace.published_ns[Stage::Vote as usize] = now_ns();
            output.send(&msg)?;
            Ok(true)
        },
    )
}
