//! `armpose demo`: the README's main job. Starts the default service set (live synthetic source,
//! default robot, shipped forest) for a fixed time and prints per-stage latency and the pose error
//! before and after the kinematic correction.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Duration;

use anyhow::bail;
use armpose_messages::{Pose, Stage, Truth};
use armpose_metrics::PoseErrors;
use armpose_robot::{JointConfig, Robot};
use clap::Args;
use hdrhistogram::Histogram;

use crate::pipeline::watch::HOPS;
use crate::pipeline::{PipelineConfig, ServeOptions, serve};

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
        cfg.source.kind,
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
    if !summary.config_errors.is_empty() {
        bail!(
            "stage(s) {} stopped with a configuration error",
            summary.config_errors.join(", ")
        );
    }
    let errors = pose_errors(&robot, &poses, &truths)?;
    let report = Report::new(&robot, &summary.stats, &errors, args.seconds);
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
    for p in poses {
        let Some(t) = truths.get(&p.meta.seq) else {
            continue;
        };
        if p.status == armpose_messages::PoseStatus::NoEncoders as u32 {
            continue;
        }
        let camera = p
            .meta
            .camera_pose()
            .map(|a| armpose_stage::frames::isometry_of(&a));
        let enc = JointConfig(p.encoders[..n].to_vec());
        let enc_pts = armpose_robot::joint_positions_in_camera(robot, &enc, camera.as_ref())?;
        let f = |a: &[[f32; 3]]| -> Vec<[f64; 3]> {
            a.iter()
                .map(|q| [q[0] as f64, q[1] as f64, q[2] as f64])
                .collect()
        };
        let ne = robot.parts.estimated.len();
        errors.add(
            &p.encoders[..n],
            &p.corrected[..n],
            &t.angles[..n],
            &enc_pts,
            &f(&p.points[..ne]),
            &f(&t.points[..ne]),
        );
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
        s: &crate::pipeline::watch::PoseStats,
        e: &PoseErrors,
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
        for st in Stage::ALL {
            lines.push(row(st.name(), &s.stage_us[st as usize]));
            json_stages.insert(st.name().into(), serde_json::json!({"p50_ms": ms(&s.stage_us[st as usize], 0.5), "p99_ms": ms(&s.stage_us[st as usize], 0.99)}));
        }
        for (i, h) in HOPS.iter().enumerate() {
            lines.push(row(&format!("hop {h}"), &s.hop_us[i]));
            json_stages.insert(format!("hop {h}"), serde_json::json!({"p50_ms": ms(&s.hop_us[i], 0.5), "p99_ms": ms(&s.hop_us[i], 0.99)}));
        }
        lines.push(String::new());
        lines.push(format!(
            "  {:<26}{:>10}{:>11}{:>8}   ({} frames with truth)",
            "pose error vs truth",
            "encoders",
            "corrected",
            "ratio",
            e.frames()
        ));
        let mut json_err = serde_json::Map::new();
        let name_of = |ids: &[usize]| -> Vec<String> {
            ids.iter().map(|&j| robot.joints[j].name.clone()).collect()
        };
        for (role, ids) in &robot.parts.roles {
            let names = name_of(ids);
            let refs: Vec<&str> = names.iter().map(String::as_str).collect();
            if let Some((b, a)) = e.pooled_points(&refs) {
                lines.push(format!(
                    "  {:<26}{:>8.1} cm{:>8.1} cm{:>8.2}",
                    format!("{role} position (median)"),
                    b * 100.0,
                    a * 100.0,
                    a / b.max(1e-9)
                ));
                json_err.insert(
                    format!("{role}_position_m"),
                    serde_json::json!({"encoders": b, "corrected": a}),
                );
            }
        }
        let all: Vec<String> = robot
            .parts
            .estimated
            .iter()
            .map(|&j| robot.joints[j].name.clone())
            .collect();
        let refs: Vec<&str> = all.iter().map(String::as_str).collect();
        if let Some((b, a)) = e.pooled_points(&refs) {
            lines.push(format!(
                "  {:<26}{:>8.1} cm{:>8.1} cm{:>8.2}",
                "all joints position",
                b * 100.0,
                a * 100.0,
                a / b.max(1e-9)
            ));
            json_err.insert(
                "all_position_m".into(),
                serde_json::json!({"encoders": b, "corrected": a}),
            );
        }
        if let Ok((arm, from)) = crate::pose_scoring::arm_joints(robot, None) {
            let names: Vec<String> = arm
                .iter()
                .map(|&i| robot.joints[robot.actuated[i]].name.clone())
                .collect();
            let refs: Vec<&str> = names.iter().map(String::as_str).collect();
            if let Some((b, a)) = e.pooled_angles(&refs) {
                lines.push(format!(
                    "  {:<26}{:>8.2} deg{:>7.2} deg{:>6.2}",
                    "arm angles (median)",
                    b.to_degrees(),
                    a.to_degrees(),
                    a / b.max(1e-12)
                ));
                json_err.insert(
                    "arm_angles_rad".into(),
                    serde_json::json!({"encoders": b, "corrected": a, "joints": from}),
                );
            }
        }
        let actuated: Vec<String> = robot
            .actuated
            .iter()
            .map(|&j| robot.joints[j].name.clone())
            .collect();
        let refs: Vec<&str> = actuated.iter().map(String::as_str).collect();
        if let Some((b, a)) = e.pooled_angles(&refs) {
            lines.push(format!(
                "  {:<26}{:>8.2} deg{:>7.2} deg{:>6.2}",
                "joint angles (median)",
                b.to_degrees(),
                a.to_degrees(),
                a / b.max(1e-12)
            ));
            json_err.insert(
                "angles_rad".into(),
                serde_json::json!({"encoders": b, "corrected": a}),
            );
        }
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
