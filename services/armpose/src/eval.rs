//! `armpose eval`: the paper's evaluation of a forest on a dataset, with pictures.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, bail};
use armpose_forest::classify::{Classification, Classifier};
use armpose_forest::pieces::PieceParams;
use armpose_forest::skeleton::SkeletonEstimator;
use armpose_forest::vote::{VoteParams, cast_votes};
use armpose_forest::{class_of_label, label_of_class};
use armpose_metrics::ap::{JointFrame, average_precision, default_thresholds, map_curve};
use armpose_metrics::confusion::Confusion;
use armpose_metrics::parts::{mean_f1, part_scores};
use clap::Args;

/// Arguments of `armpose eval`.
#[derive(Args)]
pub struct EvalArgs {
    #[command(flatten)]
    scoring: crate::robot_arg::ScoringArgs,
    /// Output directory for report.json and the pictures.
    #[arg(long)]
    out: PathBuf,
    /// Write into an --out folder that already holds files (replacing the ones eval writes).
    #[arg(long)]
    overwrite: bool,
    /// Classify every n-th pixel in x and y.
    #[arg(long, default_value_t = 1)]
    stride: u32,
    /// Votes kept per joint at most.
    #[arg(long, default_value_t = 1024)]
    max_votes: usize,
    /// Kinematic correction: prior on the encoders' error, degrees.
    #[arg(long, default_value_t = armpose_robot::CorrectParams::default().prior_sigma_rad.to_degrees())]
    encoder_sigma_deg: f64,
    /// Kinematic correction: expected error of a joint estimate, metres (default: the forest's
    /// scale from `armpose tune-votes`, else the correction's default).
    #[arg(long)]
    position_sigma: Option<f64>,
    /// Kinematic correction: robust (Cauchy) scale of the estimate residuals, metres.
    #[arg(long, default_value_t = armpose_robot::CorrectParams::default().robust_scale_m)]
    robust_scale: f64,
    /// Let every pixel cast all its leaves' votes, also those for other parts' joints (the
    /// default casts only the votes for the joints of the pixel's own part).
    #[arg(long)]
    all_leaf_votes: bool,
    /// Leaf votes longer than this are not cast, metres, for every joint (default: the forest's
    /// per-joint lengths from `armpose tune-votes`, else 0.12 m).
    #[arg(long)]
    max_vote_offset: Option<f32>,
    /// Every part that may vote for a joint does (the class table's), also where `armpose
    /// tune-votes` chose fewer.
    #[arg(long)]
    every_vote_source: bool,
    /// Each joint's strongest vote mode as its estimate (the paper's), instead of the choice among
    /// the strongest modes that best fits the robot's bones.
    #[arg(long)]
    no_skeleton: bool,
    /// Keep the forest's labels as they are (the paper's): no clean-up by connected pieces.
    #[arg(long)]
    no_cleanup: bool,
    /// Clean-up: no left/right consistency of connected pieces.
    #[arg(long)]
    no_side_consistency: bool,
    /// Clean-up: pieces of fewer pixels become background (0: keep all).
    #[arg(long, default_value_t = PieceParams::default().min_piece_px)]
    min_piece_px: u32,
    /// Label overlays written for the first frames.
    #[arg(long, default_value_t = 4)]
    overlays: usize,
    /// Evaluate at most this many frames.
    #[arg(long)]
    frames: Option<usize>,
    /// Diagnostic: the pixels vote, and the dense fit chooses its pixels, with their true part
    /// labels instead of the forest's (the leaves they reached and their votes unchanged), to
    /// bound what a better classification alone could reach; the part scores stay the forest's.
    #[arg(long)]
    true_labels: bool,
    /// Evaluate the frames in order as one sequence and score the tracked estimate (the dense
    /// fit with the encoders' bias learned over frames) from the warm-up's end on.
    #[arg(long)]
    sequence: bool,
    /// The arm joints whose angle errors `arm_angles_deg` pools (default: the description's
    /// `arm` role, else every estimated revolute joint).
    #[arg(long, value_delimiter = ',')]
    arm_joints: Option<Vec<String>>,
    #[command(flatten)]
    fit: armpose_kinematics::FitArgs,
}

/// The median (0 for no values): the one the pose errors use.
fn median(v: &mut [f64]) -> f64 {
    armpose_metrics::stats::median(v).unwrap_or(0.0)
}

/// Runs `armpose eval`.
pub fn run(args: EvalArgs) -> anyhow::Result<()> {
    crate::output::refuse_existing(&args.out, args.overwrite)?;
    if args.max_vote_offset.is_some_and(|m| m.is_nan() || m <= 0.0) {
        bail!("--max-vote-offset must be a positive length in metres");
    }
    let crate::robot_arg::Scoring {
        dataset: ds,
        manifest: m,
        robot,
        forest,
        forest_name,
    } = crate::robot_arg::open_scoring(&args.scoring, true, "evaluation")?;
    let classes = forest.header.classes.clone();
    let with_bg = forest.header.with_background;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let camera = m.camera;
    let mut classifier = Classifier::new(forest, camera.width, camera.height, args.stride);
    let cleanup = (!args.no_cleanup).then(|| PieceParams {
        sides: !args.no_side_consistency,
        min_piece_px: args.min_piece_px,
        ..PieceParams::default()
    });
    classifier.set_cleanup(cleanup);
    let mut vote_params = VoteParams {
        max_votes_per_joint: args.max_votes,
        own_joints_only: !args.all_leaf_votes,
        ..VoteParams::default()
    }
    .tuned_for(&classifier.forest, args.max_vote_offset);
    if args.every_vote_source {
        vote_params.per_joint_sources.clear();
    }
    let n = args.frames.unwrap_or(ds.len()).min(ds.len());
    let nj = classes.n_joints();
    let mut conf = Confusion::new(classes.n_classes());
    let mut per_joint: Vec<Vec<JointFrame>> = vec![Vec::with_capacity(n); nj];
    // The same, counting a joint only where it also projects inside the image (beyond the paper:
    // a part can be in view while its joint lies outside the frame).
    let mut per_joint_in_view: Vec<Vec<JointFrame>> = vec![Vec::with_capacity(n); nj];
    // Every frame's strongest proposal per joint, for a look beyond the averages.
    let mut proposals_csv = String::from(
        "frame,joint,visible,confidence,error_m,x_m,y_m,z_m,true_x_m,true_y_m,true_z_m,support,votes,vote_weight\n",
    );
    // Per joint, the signed errors (estimate - truth, camera frame) where the joint is visible.
    let mut signed: Vec<[Vec<f64>; 3]> = vec![Default::default(); nj];
    let (mut t_class, mut t_votes, mut t_ms) = (Vec::new(), Vec::new(), Vec::new());
    let mut skipped = Vec::new();
    let position_sigma = args
        .position_sigma
        .unwrap_or_else(|| forest_position_sigma(&classifier.forest));
    let position_sigma_from = match (
        args.position_sigma,
        classifier.forest.header.position_sigma_m,
    ) {
        (Some(_), _) => "--position-sigma",
        (None, Some(_)) => "the forest",
        (None, None) => "the default",
    };
    let mut estimator = armpose_fit::EstimatorParams {
        votes: armpose_robot::CorrectParams {
            prior_sigma_rad: args.encoder_sigma_deg.to_radians(),
            position_sigma_m: position_sigma,
            robust_scale_m: args.robust_scale,
            ..Default::default()
        },
        ..Default::default()
    };
    args.fit.apply(&mut estimator);
    let mut scoring = crate::pose_scoring::PoseScoring::new(
        &robot,
        &estimator,
        args.sequence,
        args.arm_joints.as_deref(),
    )?;
    // Classified pixels, and those whose label the u8 leaf histograms could have changed.
    let (mut n_classified, mut n_uncertain) = (0u64, 0u64);
    let mut skeleton = SkeletonEstimator::for_robot(&robot, !args.no_skeleton);
    let mut est = Vec::with_capacity(nj);
    let bar = crate::progress::frames_bar(n as u64, "evaluating");
    for i in 0..n {
        bar.set_position(i as u64);
        let mut f = match ds.frame(i) {
            Ok(f) => f,
            Err(e) => {
                eprintln!("skipping frame {i}: {e}");
                skipped.push(e.to_string());
                continue;
            }
        };
        let (Some(labels), Some(truth)) = (f.labels.as_ref(), f.record.truth.as_ref()) else {
            skipped.push(format!("frame {i}: no labels or truth"));
            continue;
        };
        // A forest without a background class is the paper's model of pre-segmented data: it sees
        // the robot's pixels only (the true labels segment the frame).
        if !with_bg {
            armpose_forest::training_set::presegment(&mut f.depth_mm, labels);
        }
        let t0 = Instant::now();
        let c = classifier.classify(&f.depth_mm)?;
        let t1 = Instant::now();
        let oracle = args
            .true_labels
            .then(|| with_true_labels(&c, labels, camera.width));
        let voting = oracle.as_ref().unwrap_or(&c);
        let votes = cast_votes(
            &classifier.forest,
            voting,
            &f.depth_mm,
            &camera,
            &vote_params,
        );
        let t2 = Instant::now();
        skeleton.estimate_into(&votes, &vote_params, &mut est);
        let t3 = Instant::now();
        t_class.push((t1 - t0).as_secs_f64() * 1e3);
        t_votes.push((t2 - t1).as_secs_f64() * 1e3);
        t_ms.push((t3 - t2).as_secs_f64() * 1e3);
        if let Err(e) = scoring.frame(&robot, &f.record, truth, &camera, &f.depth_mm, voting, &est)
        {
            skipped.push(format!("frame {i}: kinematic correction: {e:#}"));
        }
        for gy in 0..c.height {
            for gx in 0..c.width {
                let (x, y) = (gx * c.stride, gy * c.stride);
                let p = (y * camera.width + x) as usize;
                if f.depth_mm[p] == 0 {
                    continue;
                }
                let truth_class = class_of_label(labels[p]);
                if !with_bg && truth_class == armpose_forest::class::BACKGROUND {
                    continue;
                }
                let g = (gy * c.width + gx) as usize;
                conf.add(truth_class, class_of_label(c.labels[g]));
                // `None`: decided as background before the last tree, beyond any rounding.
                n_classified += 1;
                n_uncertain +=
                    (c.label_within_rounding(&classifier.forest, g) == Some(true)) as u64;
            }
        }
        for (j, name) in classes.joint_names.iter().enumerate() {
            let visible = truth.visible_pixels.get(name).copied().unwrap_or(0) > 10;
            let true_position = truth.joint_positions.get(name);
            let proposal = match (est[j], true_position) {
                (Some(e), Some(t)) => {
                    let d = ((e.position[0] as f64 - t[0]).powi(2)
                        + (e.position[1] as f64 - t[1]).powi(2)
                        + (e.position[2] as f64 - t[2]).powi(2))
                    .sqrt();
                    if visible {
                        for (a, v) in signed[j].iter_mut().enumerate() {
                            v.push(e.position[a] as f64 - t[a]);
                        }
                    }
                    Some((e.confidence as f64, d, e.position, *t, e.support))
                }
                _ => None,
            };
            if let Some((conf, d, e, t, support)) = proposal {
                use std::fmt::Write;
                // What the ranking could use beside the confidence: the mode's vote bins, and all
                // the votes the joint got.
                let cast = votes.per_joint.get(j).map_or(&[][..], |v| &v[..]);
                let weight: f64 = cast.iter().map(|v| v.weight as f64).sum();
                let _ = writeln!(
                    proposals_csv,
                    "{i},{name},{},{conf},{d:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{support},{},{weight}",
                    visible as u8,
                    e[0],
                    e[1],
                    e[2],
                    t[0],
                    t[1],
                    t[2],
                    cast.len()
                );
            }
            let proposal = proposal.map(|(conf, d, _, _, _)| (conf, d));
            per_joint[j].push(JointFrame { visible, proposal });
            let in_view = visible && true_position.is_some_and(|t| camera.in_view(*t));
            per_joint_in_view[j].push(JointFrame {
                visible: in_view,
                proposal,
            });
        }
        if i < args.overlays {
            // Predicted labels at full resolution (nearest grid pixel).
            let pred: Vec<u8> = (0..camera.height)
                .flat_map(|y| (0..camera.width).map(move |x| (x, y)))
                .map(|(x, y)| {
                    if f.depth_mm[(y * camera.width + x) as usize] == 0 {
                        0
                    } else {
                        c.labels[((y / c.stride).min(c.height - 1) * c.width
                            + (x / c.stride).min(c.width - 1))
                            as usize]
                    }
                })
                .collect();
            let path = args.out.join(format!("overlay_{i:04}.png"));
            armpose_metrics::overlay::label_overlay_png(
                &path,
                camera.width,
                camera.height,
                &f.depth_mm,
                labels,
                &pred,
            )?;
        }
    }
    bar.finish_and_clear();

    let scores = part_scores(&conf, &classes.class_names);
    let fg_f1 = mean_f1(&scores, &[armpose_forest::class::BACKGROUND]);
    let joint_ap: Vec<Option<f64>> = per_joint
        .iter()
        .map(|fr| average_precision(fr, 0.05))
        .collect();
    let joint_ap_in_view: Vec<Option<f64>> = per_joint_in_view
        .iter()
        .map(|fr| average_precision(fr, 0.05))
        .collect();
    let thresholds = default_thresholds();
    let curve = map_curve(&per_joint, &thresholds);
    let map05 = curve
        .iter()
        .find(|(t, _)| (*t - 0.05).abs() < 1e-9)
        .and_then(|(_, m)| *m);
    let roles: serde_json::Value = robot
        .parts
        .roles
        .iter()
        .map(|(role, js)| {
            let aps: Vec<serde_json::Value> = js
                .iter()
                .filter_map(|j| robot.parts.estimated.iter().position(|e| e == j))
                .map(|k| serde_json::json!({"joint": classes.joint_names[k], "ap": joint_ap[k], "ap_in_view": joint_ap_in_view[k]}))
                .collect();
            (role.clone(), serde_json::Value::Array(aps))
        })
        .collect::<serde_json::Map<_, _>>()
        .into();
    let (med_class, med_votes, med_ms) = (
        median(&mut t_class),
        median(&mut t_votes),
        median(&mut t_ms),
    );
    let mut correction = scoring.report(&robot);
    correction["position_sigma_m"] = position_sigma.into();
    correction["position_sigma_from"] = position_sigma_from.into();
    let report = serde_json::json!({
        "dataset": args.scoring.data.display().to_string(),
        "forest": forest_name,
        "robot": robot.name,
        "frames": n - skipped.len(),
        "skipped_frames": skipped,
        "stride": args.stride,
        "cleanup": cleanup.map(|p| serde_json::json!({"side_consistency": p.sides, "min_piece_px": p.min_piece_px})),
        "own_joint_votes_only": !args.all_leaf_votes,
        "skeleton": (!args.no_skeleton).then(|| serde_json::json!({"bones": skeleton.n_bones(), "params": skeleton.params()})),
        "max_vote_offset_m": vote_params.max_offset_m,
        "vote_lengths_m": (!vote_params.per_joint_max_offset_m.is_empty()).then_some(&vote_params.per_joint_max_offset_m),
        // Per joint, the parts whose pixels cast its votes where `tune-votes` chose them.
        "vote_sources": (!vote_params.per_joint_sources.is_empty()).then(|| classes.joint_names.iter().zip(&vote_params.per_joint_sources).filter(|(_, s)| !s.is_empty()).map(|(j, s)| (j.clone(), s.iter().map(|&c| classes.class_names[c as usize].clone()).collect::<Vec<_>>())).collect::<std::collections::BTreeMap<_, _>>()),
        "with_background": with_bg,
        "input_presegmented_by_truth": !with_bg,
        "votes_with_true_labels": args.true_labels,
        "mean_f1": fg_f1,
        "parts": scores,
        "joints": classes.joint_names.iter().zip(&joint_ap).zip(&per_joint).zip(signed.iter_mut()).zip(joint_ap_in_view.iter().zip(&per_joint_in_view)).map(|((((n, ap), fr), sg), (ap_iv, fr_iv))| {
            // Median distance of the strongest proposal where the joint is visible.
            let mut d: Vec<f64> = fr.iter().filter(|f| f.visible).filter_map(|f| f.proposal.map(|p| p.1)).collect();
            let visible = fr.iter().filter(|f| f.visible).count();
            // Median signed error per camera axis: a systematic offset shows here.
            let bias: Vec<f64> = sg.iter_mut().map(|v| median(v)).collect();
            let in_view = fr_iv.iter().filter(|f| f.visible).count();
            serde_json::json!({"name": n, "ap": ap, "median_error_m": (!d.is_empty()).then(|| median(&mut d)), "median_offset_m": bias, "visible_frames": visible, "proposals": d.len(), "ap_in_view": ap_iv, "in_view_frames": in_view})
        }).collect::<Vec<_>>(),
        "roles": roles,
        "map_0.05": map05,
        "map_curve": curve.iter().map(|(t, m)| serde_json::json!({"threshold": t, "map": m})).collect::<Vec<_>>(),
        "confusion": {"classes": classes.class_names, "rows_truth_cols_predicted": conf.to_rows()},
        "pose_correction": correction,
        "compaction": {
            "classified_pixels": n_classified,
            "labels_the_u8_histograms_could_change": n_uncertain,
            "share": n_uncertain as f64 / n_classified.max(1) as f64,
            "vote_offset_rounding_max_mm": 0.5 * 3f64.sqrt(),
        },
        "timings_ms": {
            "classify_median": med_class,
            "votes_median": med_votes,
            "meanshift_median": med_ms,
            "threads": rayon::current_num_threads(),
        },
    });
    let proposals_path = args.out.join("proposals.csv");
    std::fs::write(&proposals_path, &proposals_csv)
        .with_context(|| format!("writing {}", proposals_path.display()))?;
    let report_path = args.out.join("report.json");
    std::fs::write(&report_path, serde_json::to_string_pretty(&report)?)
        .with_context(|| format!("writing {}", report_path.display()))?;

    let part_names: Vec<String> = scores.iter().map(|s| s.name.clone()).collect();
    armpose_metrics::plots::bar_chart(
        args.out.join("part_f1.png"),
        "Per-part F1",
        "F1",
        &part_names,
        &scores.iter().map(|s| s.f1).collect::<Vec<_>>(),
        (0.0, 1.0),
    )?;
    armpose_metrics::plots::bar_chart(
        args.out.join("joint_ap.png"),
        "Per-joint AP at 0.05 m",
        "AP",
        &classes.joint_names,
        &joint_ap,
        (0.0, 1.0),
    )?;
    let series: Vec<(f64, f64)> = curve
        .iter()
        .filter_map(|(t, m)| m.map(|m| (*t, m)))
        .collect();
    armpose_metrics::plots::line_chart(
        args.out.join("map_curve.png"),
        "Mean AP vs distance threshold",
        "threshold (m)",
        "mAP",
        &[("mAP".to_string(), series)],
    )?;

    scoring.plot(&args.out.join("pose_error_vs_time.png"))?;
    scoring.write_poses(&args.out.join("poses.jsonl"))?;
    println!("{}", scoring.summary());
    let wrist = &correction["wrist_position_m"];
    if let Some(b) = wrist["encoders"].as_f64() {
        let cell = |k: &str| {
            wrist[k]
                .as_f64()
                .map(|v| format!(", {k} {:.1} cm", v * 100.0))
                .unwrap_or_default()
        };
        println!(
            "median wrist position error (position scale {position_sigma} m, {position_sigma_from}): encoders {:.1} cm{}{}{}",
            b * 100.0,
            cell("votes"),
            cell("dense"),
            cell("tracked")
        );
    }
    // AP of the role joints (shoulder, elbow, wrist), and where the joint is in the image.
    for (role, js) in &robot.parts.roles {
        let cells: Vec<String> = js
            .iter()
            .filter_map(|j| robot.parts.estimated.iter().position(|e| e == j))
            .map(|k| {
                let f = |v: Option<f64>| v.map_or("n/a".into(), |v| format!("{v:.2}"));
                format!(
                    "{} {} (in view {})",
                    classes.joint_names[k],
                    f(joint_ap[k]),
                    f(joint_ap_in_view[k])
                )
            })
            .collect();
        println!("AP@0.05 {role}: {}", cells.join(", "));
    }
    println!(
        "compaction: {:.3} % of the pixel labels could change with full-precision leaf histograms; vote offsets within {:.2} mm",
        100.0 * n_uncertain as f64 / n_classified.max(1) as f64,
        0.5 * 3f64.sqrt()
    );
    println!(
        "{} frames: mean part F1 {}, mAP@0.05 {}; classify {:.1} ms, votes {:.1} ms, mean-shift {:.1} ms (median); report in {}",
        n - skipped.len(),
        fg_f1.map_or("n/a".into(), |v| format!("{v:.3}")),
        map05.map_or("n/a".into(), |v| format!("{v:.3}")),
        med_class,
        med_votes,
        med_ms,
        report_path.display()
    );
    Ok(())
}

/// `c` with each classified pixel's label replaced by the true one (`truth`: full-resolution
/// label image of row length `width`); pixels with no depth keep theirs.
fn with_true_labels(c: &Classification, truth: &[u8], width: u32) -> Classification {
    let mut out = c.clone();
    for gy in 0..c.height {
        for gx in 0..c.width {
            let g = (gy * c.width + gx) as usize;
            if c.labels[g] == 0 {
                continue;
            }
            let p = ((gy * c.stride) * width + gx * c.stride) as usize;
            out.labels[g] = label_of_class(class_of_label(truth[p]));
        }
    }
    out
}

/// Encoder, corrected and true angles and joint positions of one frame (camera frame, metres).
type FrameErrors = (
    Vec<f64>,
    Vec<f64>,
    Vec<f64>,
    Vec<[f64; 3]>,
    Vec<[f64; 3]>,
    Vec<[f64; 3]>,
);

/// The actuated joints' values (actuated order) from a map by joint name; `None` when one lacks.
pub fn actuated_values(
    robot: &armpose_robot::Robot,
    by_name: &std::collections::BTreeMap<String, f64>,
) -> Option<Vec<f64>> {
    robot
        .actuated
        .iter()
        .map(|&j| by_name.get(&robot.joints[j].name).copied())
        .collect()
}

/// The estimated joints' true positions (camera frame; NaN where the truth has none).
pub fn true_points(robot: &armpose_robot::Robot, truth: &armpose_dataset::Truth) -> Vec<[f64; 3]> {
    robot
        .parts
        .estimated
        .iter()
        .map(|&j| {
            truth
                .joint_positions
                .get(&robot.joints[j].name)
                .copied()
                .unwrap_or([f64::NAN; 3])
        })
        .collect()
}

/// The kinematic correction's position scale for a forest: the one `armpose tune-votes` stored in
/// its header, else the correction's default.
pub fn forest_position_sigma(forest: &armpose_forest::Forest) -> f64 {
    forest
        .header
        .position_sigma_m
        .unwrap_or_else(|| armpose_robot::CorrectParams::default().position_sigma_m)
}

/// Empty pose errors for `robot`'s actuated (angles) and estimated (positions) joints.
pub fn pose_errors_of(robot: &armpose_robot::Robot) -> armpose_metrics::PoseErrors {
    let names = |ids: &[usize]| ids.iter().map(|&j| robot.joints[j].name.clone()).collect();
    armpose_metrics::PoseErrors::new(names(&robot.actuated), names(&robot.parts.estimated))
}

/// Runs the kinematic correction of a frame from its encoders and joint estimates and adds its
/// errors to `errors`; returns the correction's time in ms, `None` when the frame lacks encoders.
pub fn add_correction_errors(
    robot: &armpose_robot::Robot,
    corrector: &mut armpose_robot::Corrector,
    record: &armpose_dataset::FrameRecord,
    truth: &armpose_dataset::Truth,
    est: &[Option<armpose_forest::JointEstimate>],
    errors: &mut armpose_metrics::PoseErrors,
) -> anyhow::Result<Option<f64>> {
    Ok(
        correction_errors(robot, corrector, record, truth, est)?.map(|(e, ms)| {
            errors.add(&e.0, &e.1, &e.2, &e.3, &e.4, &e.5);
            ms
        }),
    )
}

/// Runs the kinematic correction of a frame from its encoders and joint estimates; returns what
/// the pose errors need and the correction's time in ms. `None` when the frame lacks encoders.
fn correction_errors(
    robot: &armpose_robot::Robot,
    corrector: &mut armpose_robot::Corrector,
    record: &armpose_dataset::FrameRecord,
    truth: &armpose_dataset::Truth,
    est: &[Option<armpose_forest::JointEstimate>],
) -> anyhow::Result<Option<(FrameErrors, f64)>> {
    let (Some(enc), Some(true_angles)) = (
        actuated_values(robot, &record.encoders),
        actuated_values(robot, &truth.joint_angles),
    ) else {
        return Ok(None);
    };
    let theta0 = armpose_robot::JointConfig(enc.clone());
    let camera = record
        .camera_pose
        .map(|p| armpose_robot::spatial::pose_from_array(&p.to_array()));
    let obs: Vec<Option<armpose_robot::JointObservation>> = est
        .iter()
        .map(|e| {
            e.map(|e| armpose_robot::JointObservation {
                position: e.position.map(|c| c as f64),
                confidence: e.confidence as f64,
            })
        })
        .collect();
    let t0 = Instant::now();
    let c = corrector.correct(robot, &theta0, &obs, camera.as_ref())?;
    let ms = t0.elapsed().as_secs_f64() * 1e3;
    let enc_pts = armpose_robot::joint_positions_in_camera(robot, &theta0, camera.as_ref())?;
    let cor_pts = armpose_robot::joint_positions_in_camera(robot, &c.config, camera.as_ref())?;
    let true_pts = true_points(robot, truth);
    Ok(Some((
        (enc, c.config.0, true_angles, enc_pts, cor_pts, true_pts),
        ms,
    )))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn true_labels_replace_the_classified_pixels_labels_on_the_stride_grid_and_nothing_else() {
        // A 6 x 1 image classified at stride 2: grid pixels at image pixels 0, 2 and 4. The first
        // two were classified as part 0 (label 3); the third had no depth (label 0).
        let c = Classification {
            width: 3,
            height: 1,
            stride: 2,
            labels: vec![3, 3, 0],
            confidence: vec![200, 150, 0],
            leaves: vec![7, 9, u32::MAX],
            n_trees: 1,
        };
        // The truth: pixel 0 is part 4 (label 7), pixel 2 part 1 (label 4); the pixels between
        // them are other parts, which the grid does not see.
        let truth = [7u8, 5, 4, 6, 9, 1];
        let t = with_true_labels(&c, &truth, 6);
        assert_eq!(
            t.labels,
            vec![7, 4, 0],
            "the grid's own pixels; no depth stays no depth"
        );
        assert_eq!(t.leaves, c.leaves, "the leaves reached are the forest's");
        assert_eq!(t.confidence, c.confidence);
        // A true background pixel (label 1, or the static robot body, 2) votes as background.
        let t2 = with_true_labels(&c, &[2, 0, 1, 0, 0, 0], 6);
        assert_eq!(t2.labels, vec![1, 1, 0]);
    }
}
