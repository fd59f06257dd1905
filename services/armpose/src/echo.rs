//! `armpose echo TOPIC`: prints a topic's messages, one line each.

use std::time::{Duration, Instant};

use anyhow::bail;
use armpose_messages::{
    DepthHeader, EncoderReading, FrameMeta, JointEstimates, LabelHeader, LabelPixel, Pose,
    RobotInfo, TopicKind, Truth, Vote, VotesHeader, now_ns, topics,
};
use armpose_stage::{Ports, Shutdown};

use armpose::pipeline::watch::StallWatch;
use clap::Args;

/// Arguments of `armpose echo`.
#[derive(Args)]
pub struct EchoArgs {
    /// The topic: depth, encoders, labels, votes, joints, pose or truth.
    topic: String,
    /// Namespace of the pipeline.
    #[arg(long, env = "ARMPOSE_NAMESPACE", default_value = armpose_messages::DEFAULT_NAMESPACE)]
    namespace: String,
    /// End after this many messages.
    #[arg(long)]
    count: Option<u64>,
    /// End after this many seconds.
    #[arg(long)]
    seconds: Option<f64>,
    /// Print each pose as one JSON object (every field at full precision) instead of a summary
    /// line; for the pose topic.
    #[arg(long)]
    json: bool,
}

/// A pose as one JSON line: its header, status and every per-joint array over its joints, and the
/// joints' names when the robot topic gave them.
fn pose_json(p: &Pose, names: Option<&[String]>) -> String {
    let n = (p.n_joints as usize).min(p.corrected.len());
    let np = (p.n_points as usize).min(p.points.len());
    serde_json::json!({
        "seq": p.meta.seq,
        "joint_names": names,
        "capture_time_ns": p.meta.capture_time_ns,
        "status": armpose_messages::PoseStatus::from_u32(p.status).map_or("unknown", |s| s.as_str()),
        "corrected": &p.corrected[..n],
        "encoders": &p.encoders[..n],
        "encoder_time_ns": p.encoder_time_ns,
        "points": &p.points[..np],
        "residual_m": p.residual_m,
        "iterations": p.iterations,
        "used": p.used,
        "dense_rms_m": p.dense_rms_m,
        "dense_inliers": p.dense_inliers,
        "bias": &p.bias[..n],
        "bias_sigma": &p.bias_sigma[..n],
    })
    .to_string()
}

/// A pose as a summary line: status, residuals, the four best-known encoder biases (by joint name
/// when the robot topic gave the names) and the latency.
fn pose_line(p: &Pose, names: Option<&[String]>) -> String {
    let n = (p.n_joints as usize).min(p.bias.len());
    let mut known: Vec<usize> = (0..n).filter(|&i| p.bias_sigma[i] > 0.0).collect();
    known.sort_by(|&a, &b| p.bias_sigma[a].total_cmp(&p.bias_sigma[b]));
    let bias: Vec<String> = known
        .iter()
        .take(4)
        .map(|&i| {
            let joint = names
                .and_then(|n| n.get(i).cloned())
                .unwrap_or_else(|| i.to_string());
            format!(
                "{joint}:{:+.2}+-{:.2}deg",
                p.bias[i].to_degrees(),
                p.bias_sigma[i].to_degrees()
            )
        })
        .collect();
    format!(
        "pose seq {} status {} used {} iterations {} residual {:.3} m dense rms {:.1} mm inliers {:.2} bias [{}] latency {:.1} ms",
        p.meta.seq,
        armpose_messages::PoseStatus::from_u32(p.status).map_or("unknown", |s| s.as_str()),
        p.used,
        p.iterations,
        p.residual_m,
        p.dense_rms_m * 1e3,
        p.dense_inliers,
        bias.join(" "),
        age_ms(&p.meta)
    )
}

fn age_ms(meta: &FrameMeta) -> f64 {
    now_ns().saturating_sub(meta.published_at_source_ns()) as f64 / 1e6
}

pub fn run(args: EchoArgs) -> anyhow::Result<()> {
    let Some(topic) = topics::by_name(&args.topic) else {
        let names: Vec<&str> = topics::ALL.iter().map(|t| t.name).collect();
        bail!(
            "unknown topic {:?}; the topics are {}",
            args.topic,
            names.join(", ")
        );
    };
    if args.json && topic.kind != TopicKind::Pose {
        bail!(
            "--json prints the pose topic; {} has summary lines only",
            topic.name
        );
    }
    let shutdown = Shutdown::install()?;
    let ports = Ports::new("armpose-echo", &args.namespace)?;
    let start = Instant::now();
    let mut n = 0u64;
    let done = |n: u64| {
        args.count.is_some_and(|c| n >= c)
            || args
                .seconds
                .is_some_and(|s| start.elapsed().as_secs_f64() >= s)
    };
    let service = topic.service_name(&args.namespace);
    eprintln!("listening on {service}");
    let mut stall = StallWatch::new(Duration::from_secs(1));
    // Says on stderr when messages stop for more than a second, and when they come again.
    let mut watch = |got: bool| {
        if got {
            if let Some(gap) = stall.arrived() {
                eprintln!(
                    "messages on {service} again after {:.1} s",
                    gap.as_secs_f64()
                );
            }
        } else if let Some(gap) = stall.stall_began() {
            eprintln!(
                "stalled: no message on {service} for {:.1} s",
                gap.as_secs_f64()
            );
        }
    };
    macro_rules! fixed {
        ($t:ty, $key:expr, $line:expr) => {{
            let input = ports.input::<$t>(topic, $key)?;
            ports.run(
                &shutdown,
                &[input.listener()],
                Duration::from_millis(100),
                |_| {
                    let got = input.drain(|m| {
                        if !done(n) {
                            println!("{}", $line(m));
                            n += 1;
                        }
                    })?;
                    watch(got > 0);
                    Ok(!done(n))
                },
            )?;
        }};
    }
    macro_rules! slice {
        ($t:ty, $h:ty, $line:expr) => {{
            let input = ports.slice_input::<$t, $h>(topic, |h| h.meta.seq_key())?;
            ports.run(
                &shutdown,
                &[input.listener()],
                Duration::from_millis(100),
                |_| {
                    let newest = input.newest()?;
                    if let Some(s) = &newest {
                        println!("{}", $line(s.user_header(), s.payload()));
                        n += 1;
                    }
                    watch(newest.is_some());
                    Ok(!done(n))
                },
            )?;
        }};
    }
    match topic.kind {
        TopicKind::Depth => slice!(u16, DepthHeader, |h: &DepthHeader, d: &[u16]| {
            let valid = d.iter().filter(|&&v| v > 0).count();
            format!(
                "depth seq {} {}x{} valid {:.1}% age {:.1} ms",
                h.meta.seq,
                h.width,
                h.height,
                100.0 * valid as f64 / d.len().max(1) as f64,
                age_ms(&h.meta)
            )
        }),
        TopicKind::Labels => slice!(
            LabelPixel,
            LabelHeader,
            |h: &LabelHeader, d: &[LabelPixel]| {
                let parts = d
                    .iter()
                    .filter(|p| armpose_robot::label::is_part(p.label))
                    .count();
                format!(
                    "labels seq {} {}x{} stride {} robot-part pixels {parts}",
                    h.meta.seq, h.width, h.height, h.stride
                )
            }
        ),
        TopicKind::Votes => slice!(Vote, VotesHeader, |h: &VotesHeader, _d: &[Vote]| {
            let total: u32 = h.counts[..h.n_joints as usize].iter().sum();
            format!(
                "votes seq {} joints {} votes {total} (at most {} per joint)",
                h.meta.seq, h.n_joints, h.per_joint
            )
        }),
        TopicKind::Encoders => fixed!(EncoderReading, |e| (e.seq, 0), |e: &EncoderReading| {
            format!(
                "encoders seq {} joints {} first {:?}",
                e.seq,
                e.n_joints,
                &e.angles[..(e.n_joints as usize).min(4)]
            )
        }),
        TopicKind::Joints => fixed!(
            JointEstimates,
            |m| m.meta.seq_key(),
            |m: &JointEstimates| {
                let valid = m.joints[..m.n_joints as usize]
                    .iter()
                    .filter(|j| j.get().is_some())
                    .count();
                format!(
                    "joints seq {} estimated {valid}/{} age {:.1} ms",
                    m.meta.seq,
                    m.n_joints,
                    age_ms(&m.meta)
                )
            }
        ),
        TopicKind::Pose => {
            let input = ports.input::<Pose>(topic, |p| p.meta.seq_key())?;
            // The joints' names, from the robot topic (the last one sent, at once).
            let robot_in = ports.input::<RobotInfo>(topics::ROBOT, |_| (0, 0))?;
            let mut names: Option<Vec<String>> = None;
            ports.run(
                &shutdown,
                &[input.listener(), robot_in.listener()],
                Duration::from_millis(100),
                |_| {
                    robot_in.drain(|r| names = Some(r.joint_names()))?;
                    let got = input.drain(|p| {
                        if !done(n) {
                            let names = names.as_deref();
                            if args.json {
                                println!("{}", pose_json(p, names));
                            } else {
                                println!("{}", pose_line(p, names));
                            }
                            n += 1;
                        }
                    })?;
                    watch(got > 0);
                    Ok(!done(n))
                },
            )?;
        }
        TopicKind::Truth => fixed!(Truth, |t| t.meta.seq_key(), |t: &Truth| {
            format!(
                "truth seq {} joints {} points {}",
                t.meta.seq, t.n_joints, t.n_points
            )
        }),
        TopicKind::Recorded => fixed!(FrameMeta, |m| m.seq_key(), |m: &FrameMeta| {
            format!(
                "recorded seq {} capture time {} ns",
                m.seq, m.capture_time_ns
            )
        }),
        TopicKind::Robot => fixed!(RobotInfo, |_| (0, 0), |r: &RobotInfo| {
            format!(
                "robot {} table {:.12} joints {}",
                r.name(),
                r.table_hash(),
                r.joint_names().join(" ")
            )
        }),
    }
    Ok(())
}
