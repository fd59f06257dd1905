//! `armpose demo`: the README's main job. Starts the default service set (live synthetic source,
//! default robot, shipped forest) for a fixed time and prints per-stage latency and the pose error
//! of the encoders and of the correction's steps: the joint-estimate correction (votes) and the
//! per-frame dense fit, run by the demo on the frames it kept, and the set's own tracked pose.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Duration;

use armpose_messages::{Pose, StageId, Truth};
use armpose_metrics::PoseErrors;
use armpose_robot::{JointConfig, Robot};
use clap::Args;
use hdrhistogram::Histogram;

use armpose::pipeline::watch::HOPS;
use armpose::pipeline::{PipelineConfig, ServeOptions, serve};

/// Arguments of `armpose demo`.
#[derive(Args)]
pub struct DemoArgs {
    /// How long the pipeline runs, seconds.
    #[arg(long, default_value_t = 40.0)]
    seconds: f64,
    /// A pipeline config instead of the default one.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Also write the figures as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
}

pub fn run(args: DemoArgs) -> anyhow::Result<()> {
    let cfg = PipelineConfig::load(args.config.as_deref())?;
    let robot = crate::robot_arg::load(cfg.robot.as_ref())?;
    eprintln!(
        "armpose demo: {:.0} s of the service set ({} source, robot '{}', forest {}); stage logs at warn level",
        args.seconds,
        cfg.source.kind.as_str(),
        robot.name,
        cfg.forest
            .as_ref()
            .map_or(armpose_models::DEFAULT_FOREST_SOURCE.to_string(), |p| p
                .display()
                .to_string())
    );
    let log = std::env::var("RUST_LOG").unwrap_or_else(|_| "warn".into());
    let opts = ServeOptions {
        duration: Some(Duration::from_secs_f64(args.seconds)),
        child_env: vec![("RUST_LOG".into(), log)],
        status: true,
        max_poses: None,
    };
    let mut truths: BTreeMap<u64, Truth> = BTreeMap::new();
    let mut poses: Vec<Pose> = Vec::new();
    let tap = crate::frame_tap::FrameTap::start(&cfg.namespace, robot.parts.estimated.len())?;
    let summary = serve(
        &cfg,
        &opts,
        |p, _| poses.push(*p),
        |t| {
            truths.insert(t.meta.seq, *t);
            while truths.len() > 4096 {
                truths.pop_first();
            }
        },
    )?;
    summary.check()?;
    let errors = pose_errors(&robot, &poses, &truths)?;
    let kept = tap.finish()?;
    let methods = method_errors(&robot, &cfg, &poses, &truths, &kept)?;
    let report = Report::new(&robot, &summary.stats, &errors, &methods, args.seconds);
    report.print();
    if let Some(path) = &args.json {
        std::fs::write(path, serde_json::to_string_pretty(&report.json)?)?;
    }
    Ok(())
}

/// The pose errors of the poses whose truth was seen.
pub fn pose_errors(
    robot: &Robot,
    poses: &[Pose],
    truths: &BTreeMap<u64, Truth>,
) -> anyhow::Result<PoseErrors> {
    let n = robot.actuated.len();
    let mut errors = PoseErrors::new(
        robot
            .actuated
            .iter()
            .map(|&j| robot.joints[j].name.clone())
            .collect(),
        robot
            .parts
            .estimated
            .iter()
            .map(|&j| robot.joints[j].name.clone())
            .collect(),
    );
    let ne = robot.parts.estimated.len();
    for s in scored(robot, poses, truths) {
        let enc = JointConfig(s.pose.encoders[..n].to_vec());
        let enc_pts = armpose_robot::joint_positions_in_camera(robot, &enc, s.camera.as_ref())?;
        errors.add(
            &s.pose.encoders[..n],
            &s.pose.corrected[..n],
            &s.truth.angles[..n],
            &enc_pts,
            &points_f64(&s.pose.points[..ne]),
            &s.true_points,
        );
    }
    Ok(errors)
}

/// A pose that met its truth, with what scoring it needs.
struct Scored<'a> {
    pose: &'a Pose,
    truth: &'a Truth,
    camera: Option<nalgebra::Isometry3<f64>>,
    true_points: Vec<[f64; 3]>,
}

/// The poses whose truth was seen and that had encoders.
fn scored<'a>(
    robot: &Robot,
    poses: &'a [Pose],
    truths: &'a BTreeMap<u64, Truth>,
) -> impl Iterator<Item = Scored<'a>> {
    let ne = robot.parts.estimated.len();
    poses.iter().filter_map(move |p| {
        let t = truths.get(&p.meta.seq)?;
        (p.status != armpose_messages::PoseStatus::NoEncoders as u32).then(|| Scored {
            pose: p,
            truth: t,
            camera: p
                .meta
                .camera_pose()
                .map(|a| armpose_robot::spatial::pose_from_array(&a)),
            true_points: points_f64(&t.points[..ne]),
        })
    })
}

fn points_f64(a: &[[f32; 3]]) -> Vec<[f64; 3]> {
    a.iter()
        .map(|q| [q[0] as f64, q[1] as f64, q[2] as f64])
        .collect()
}

/// The errors of the four methods (`pose_scoring::METHODS`) on the kept frames: the encoders and
/// the tracked pose as the set published them, the votes correction and the dense fit run here on
/// the frame's inputs with the kinematics stage's settings.
fn method_errors(
    robot: &Robot,
    cfg: &PipelineConfig,
    poses: &[Pose],
    truths: &BTreeMap<u64, Truth>,
    kept: &[crate::frame_tap::TappedFrame],
) -> anyhow::Result<PoseErrors> {
    use armpose_fit::{DepthImage, EstimatorParams, FrameInput, LabelGrid, Mode, PoseEstimator};
    let names = |ids: &[usize]| ids.iter().map(|&j| robot.joints[j].name.clone()).collect();
    let mut errors = PoseErrors::with_methods(
        &crate::pose_scoring::METHODS,
        names(&robot.actuated),
        names(&robot.parts.estimated),
    );
    if kept.is_empty() {
        return Ok(errors);
    }
    let position_sigma_m = armpose_models::position_sigma(cfg.forest.as_deref())?;
    let params = |mode| EstimatorParams {
        mode,
        votes: armpose_robot::CorrectParams {
            position_sigma_m,
            ..Default::default()
        },
        ..Default::default()
    };
    let mut dense = PoseEstimator::new(robot, params(Mode::Dense))?;
    let mut estimate = PoseEstimator::empty_estimate(robot);
    let by_seq: BTreeMap<u64, Scored> = scored(robot, poses, truths)
        .map(|s| (s.pose.meta.seq, s))
        .collect();
    let n = robot.actuated.len();
    for f in kept {
        let Some(Scored {
            pose: p,
            truth: t,
            camera,
            true_points,
        }) = by_seq.get(&f.seq)
        else {
            continue;
        };
        let encoders = p.encoders[..n].to_vec();
        let input = FrameInput {
            seq: f.seq,
            time_ns: f.time_ns,
            encoders: &encoders,
            estimates: &f.estimates,
            depth: Some(DepthImage {
                camera: armpose_stage::frames::camera_of(&f.depth),
                depth_mm: &f.depth_mm,
            }),
            labels: Some(LabelGrid {
                width: f.labels.width,
                height: f.labels.height,
                stride: f.labels.stride,
                labels: &f.label_values,
            }),
            camera_pose: camera.as_ref(),
        };
        dense.estimate_into(robot, &input, &mut estimate)?;
        let votes_q = if estimate.votes_accepted {
            estimate.votes.config.0.clone()
        } else {
            encoders.clone()
        };
        let tracked = p.corrected[..n].to_vec();
        for (m, q) in [
            (0, &encoders),
            (1, &votes_q),
            (2, &estimate.config.0),
            (3, &tracked),
        ] {
            let pts = armpose_robot::joint_positions_in_camera(
                robot,
                &JointConfig(q.to_vec()),
                camera.as_ref(),
            )?;
            errors.add_method(m, q, &t.angles[..n], &pts, true_points);
        }
    }
    Ok(errors)
}

/// The demo's table and its JSON.
struct Report {
    lines: Vec<String>,
    json: serde_json::Value,
}

impl Report {
    fn new(
        robot: &Robot,
        s: &armpose::pipeline::watch::PoseStats,
        e: &PoseErrors,
        m: &PoseErrors,
        seconds: f64,
    ) -> Report {
        let mut lines = Vec::new();
        let ms = |h: &Histogram<u64>, q: f64| h.value_at_quantile(q) as f64 / 1000.0;
        let row = |name: &str, h: &Histogram<u64>| {
            format!(
                "  {name:<26}{:>9.2}{:>9.2}{:>9.2}",
                ms(h, 0.5),
                ms(h, 0.99),
                h.max() as f64 / 1000.0
            )
        };
        lines.push(format!(
            "poses: {} in {seconds:.0} s ({:.1} per second); frames skipped: classify {}, vote {}, kinematics {}",
            s.frames, s.fps(), s.skipped[1], s.skipped[2], s.skipped[3]
        ));
        lines.push(String::new());
        lines.push(format!(
            "  {:<26}{:>9}{:>9}{:>9}",
            "latency (ms)", "p50", "p99", "max"
        ));
        lines.push(row("capture -> pose", &s.latency_us));
        let mut json_stages = serde_json::Map::new();
        for st in StageId::ALL {
            lines.push(row(st.name(), &s.stage_us[st as usize]));
            json_stages.insert(st.name().into(), serde_json::json!({"p50_ms": ms(&s.stage_us[st as usize], 0.5), "p99_ms": ms(&s.stage_us[st as usize], 0.99)}));
        }
        for (i, h) in HOPS.iter().enumerate() {
            lines.push(row(&format!("hop {h}"), &s.hop_us[i]));
            json_stages.insert(format!("hop {h}"), serde_json::json!({"p50_ms": ms(&s.hop_us[i], 0.5), "p99_ms": ms(&s.hop_us[i], 0.99)}));
        }
        lines.push(String::new());
        let four = m.frames() > 0;
        lines.push(if four {
            format!(
                "  {:<26}{:>10}{:>10}{:>10}{:>10}   ({} frames with truth; votes and dense run here on {} of them)",
                "pose error vs truth",
                "encoders",
                "votes",
                "dense",
                "tracked",
                e.frames(),
                m.frames()
            )
        } else {
            format!(
                "  {:<26}{:>10}{:>10}   ({} frames with truth)",
                "pose error vs truth",
                "encoders",
                "tracked",
                e.frames()
            )
        });
        let (arm, arm_from) =
            crate::pose_scoring::arm_joints(robot, None).unwrap_or((Vec::new(), "no arm joints"));
        let mut json_err = serde_json::Map::new();
        let mut json_methods = serde_json::Map::new();
        // One row: the measure over all frames (encoders, tracked) for the JSON's `errors`, and
        // over the kept frames per method for the table and `methods`.
        let mut add_row = |label: &str,
                           key: &str,
                           all: Option<(f64, f64)>,
                           of: &dyn Fn(usize) -> Option<f64>,
                           angle: bool| {
            let Some((b, a)) = all else {
                return;
            };
            let mut extra = serde_json::json!({"encoders": b, "corrected": a});
            if key == "arm_angles_rad" {
                extra["joints"] = arm_from.into();
            }
            json_err.insert(key.into(), extra);
            let cell = |v: Option<f64>| match (v, angle) {
                (Some(v), true) => format!("{:>6.2} deg", v.to_degrees()),
                (Some(v), false) => format!("{:>7.1} cm", v * 100.0),
                (None, _) => format!("{:>10}", "-"),
            };
            let vals: Vec<Option<f64>> = if four {
                (0..4).map(of).collect()
            } else {
                vec![Some(b), Some(a)]
            };
            if four {
                json_methods.insert(
                    key.into(),
                    crate::pose_scoring::METHODS
                        .iter()
                        .zip(&vals)
                        .map(|(k, v)| (k.to_string(), (*v).into()))
                        .collect::<serde_json::Map<_, _>>()
                        .into(),
                );
            }
            let cells: Vec<String> = vals.into_iter().map(cell).collect();
            lines.push(format!("  {label:<26}{}", cells.join("")));
        };
        let name_of = |ids: &[usize]| -> Vec<String> {
            ids.iter().map(|&j| robot.joints[j].name.clone()).collect()
        };
        for (role, ids) in &robot.parts.roles {
            let names = name_of(ids);
            let refs: Vec<&str> = names.iter().map(String::as_str).collect();
            add_row(
                &format!("{role} position (median)"),
                &format!("{role}_position_m"),
                e.pooled_points(&refs),
                &|k| m.pooled_points_of(k, &refs),
                false,
            );
        }
        let all = name_of(&robot.parts.estimated);
        let refs: Vec<&str> = all.iter().map(String::as_str).collect();
        add_row(
            "all joints position",
            "all_position_m",
            e.pooled_points(&refs),
            &|k| m.pooled_points_of(k, &refs),
            false,
        );
        let arm_names: Vec<String> = arm
            .iter()
            .map(|&i| robot.joints[robot.actuated[i]].name.clone())
            .collect();
        let refs: Vec<&str> = arm_names.iter().map(String::as_str).collect();
        add_row(
            "arm angles (median)",
            "arm_angles_rad",
            e.pooled_angles(&refs),
            &|k| m.pooled_angles_of(k, &refs),
            true,
        );
        let actuated = name_of(&robot.actuated);
        let refs: Vec<&str> = actuated.iter().map(String::as_str).collect();
        add_row(
            "joint angles (median)",
            "angles_rad",
            e.pooled_angles(&refs),
            &|k| m.pooled_angles_of(k, &refs),
            true,
        );
        let cdf: Vec<serde_json::Value> = (0..=100)
            .map(|k| {
                let q = if k == 100 { 1.0 } else { k as f64 / 100.0 };
                serde_json::json!({"quantile": q, "ms": ms(&s.latency_us, q)})
            })
            .collect();
        let json = serde_json::json!({
            "latency_cdf": cdf,
            "hops_p50_sum_ms": (0..4).map(|i| ms(&s.hop_us[i], 0.5)).sum::<f64>(),
            "poses": s.frames,
            "first_seq": s.first_seq,
            "last_seq": s.last_seq,
            "fps": s.fps(),
            "skipped": {"classify": s.skipped[1], "vote": s.skipped[2], "kinematics": s.skipped[3]},
            "latency_ms": {"p50": ms(&s.latency_us, 0.5), "p99": ms(&s.latency_us, 0.99), "max": s.latency_us.max() as f64 / 1000.0},
            "stages": json_stages,
            "errors": json_err,
            "methods": json_methods,
            "method_frames": m.frames(),
            "angle_rows": e.angle_rows(),
            "point_rows": e.point_rows(),
        });
        Report { lines, json }
    }

    fn print(&self) {
        for l in &self.lines {
            println!("{l}");
        }
    }
}
