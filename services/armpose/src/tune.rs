//! `armpose tune-votes`: per joint, the longest vote to cast at run time, chosen for the best AP at
//! 0.05 m on a validation set (Shotton et al. learn their per-joint offsets the same way), the
//! parts whose pixels cast the joint's votes, chosen the same way, and the kinematic correction's
//! position scale that fits the forest's estimates, chosen for the least median joint position
//! error after correction; all stored in the forest's header.

use std::path::PathBuf;

use anyhow::{Context, bail};
use armpose_forest::classify::Classifier;
use armpose_forest::model_file;
use armpose_forest::skeleton::SkeletonEstimator;
use armpose_forest::vote::{VoteParams, cast_votes_into, estimate_joints_into};
use armpose_metrics::ap::{JointFrame, average_precision};
use clap::Args;

/// Arguments of `armpose tune-votes`.
#[derive(Args)]
pub struct TuneArgs {
    #[command(flatten)]
    scoring: crate::robot_arg::ScoringArgs,
    /// Where to write the tuned forest (the input file may be named, with --overwrite).
    #[arg(long)]
    out: PathBuf,
    /// Replace an existing file (also the input forest, when --out names it).
    #[arg(long)]
    overwrite: bool,
    /// Candidate vote lengths, metres.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "0.04,0.06,0.08,0.1,0.12,0.15,0.2,0.3",
        value_parser = armpose_stage::values::positive_f32
    )]
    lengths: Vec<f32>,
    /// Candidate position scales of the kinematic correction (the expected error of a correct
    /// joint estimate), metres.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "0.005,0.01,0.015,0.02,0.03,0.05,0.08,0.12",
        value_parser = armpose_stage::values::positive
    )]
    position_sigmas: Vec<f64>,
    /// A joint's votes come from one part alone (instead of every part that may vote for it)
    /// only if that gains more than this AP at 0.05 m on the validation frames: about what 200
    /// frames can tell apart.
    #[arg(long, default_value_t = 0.025, value_parser = armpose_stage::values::non_negative)]
    source_min_gain: f64,
    /// Classify every n-th pixel in x and y.
    #[arg(long, default_value_t = 1)]
    stride: u32,
    /// Use at most this many frames.
    #[arg(long)]
    frames: Option<usize>,
}

/// Runs `armpose tune-votes`.
pub fn run(args: TuneArgs) -> anyhow::Result<()> {
    crate::output::refuse_existing(&args.out, args.overwrite)?;
    // Each value is checked as it is parsed; a list needs one at least.
    if args.lengths.is_empty() || args.position_sigmas.is_empty() {
        bail!("--lengths and --position-sigmas need a value each at least");
    }
    let crate::robot_arg::Scoring {
        dataset: ds,
        manifest: m,
        forest,
        robot,
        ..
    } = crate::robot_arg::open_scoring(&args.scoring, false, "tuning")?;
    let names = forest.header.classes.joint_names.clone();
    let nj = names.len();
    let camera = m.camera;
    let mut classifier = Classifier::new(forest, camera.width, camera.height, args.stride);
    let n = args.frames.unwrap_or(ds.len()).min(ds.len());
    // Per candidate length and joint, every frame's strongest proposal.
    let mut per: Vec<Vec<Vec<JointFrame>>> =
        vec![vec![Vec::with_capacity(n); nj]; args.lengths.len()];
    let (mut c, mut votes, mut est) = Default::default();
    let bar = crate::progress::frames_bar(n as u64, "tuning");
    let mut used = 0;
    for i in 0..n {
        bar.set_position(i as u64);
        let f = match ds.frame(i) {
            Ok(f) => f,
            Err(e) => {
                eprintln!("skipping frame {i}: {e}");
                continue;
            }
        };
        let Some(truth) = f.record.truth.as_ref() else {
            eprintln!("skipping frame {i}: no truth");
            continue;
        };
        classifier.classify_into(&f.depth_mm, &mut c)?;
        used += 1;
        for (k, &len) in args.lengths.iter().enumerate() {
            let params = VoteParams {
                max_offset_m: len,
                ..VoteParams::default()
            };
            cast_votes_into(
                &classifier.forest,
                &c,
                &f.depth_mm,
                &camera,
                &params,
                &mut votes,
            );
            estimate_joints_into(&votes, &params, &mut est);
            for (j, name) in names.iter().enumerate() {
                per[k][j].push(joint_frame(est[j], truth, name));
            }
        }
    }
    bar.finish_and_clear();
    if used == 0 {
        bail!("{}: no frame could be used", args.scoring.data.display());
    }
    let default = VoteParams::default().max_offset_m;
    let default_k = args.lengths.iter().position(|&l| l == default);
    let mut chosen = Vec::with_capacity(nj);
    let (mut sum_tuned, mut sum_default, mut counted) = (0.0, 0.0, 0);
    println!(
        "{:<20} {:>10} {:>9} {:>14}",
        "joint", "length m", "AP@0.05", "AP at default"
    );
    for (j, name) in names.iter().enumerate() {
        let aps: Vec<Option<f64>> = (0..args.lengths.len())
            .map(|k| average_precision(&per[k][j], 0.05))
            .collect();
        // The first of the best (lengths in the order given); a joint never visible keeps the
        // default.
        let best = first_best(&aps);
        let len = best.map_or(default, |k| args.lengths[k]);
        chosen.push(len);
        let at_default = default_k.and_then(|k| aps[k]);
        if let (Some(k), Some(d)) = (best, at_default) {
            sum_tuned += aps[k].unwrap_or(0.0);
            sum_default += d;
            counted += 1;
        }
        let fmt = |v: Option<f64>| v.map_or("n/a".to_string(), |v| format!("{v:.3}"));
        println!(
            "{name:<20} {len:>10.2} {:>9} {:>14}",
            fmt(best.and_then(|k| aps[k])),
            fmt(at_default)
        );
    }
    classifier.forest.header.vote_lengths_m = chosen;
    if counted > 0 {
        println!(
            "{used} validation frames: mAP@0.05 {:.3} with the chosen lengths, {:.3} with {default} m for every joint ({counted} joints)",
            sum_tuned / counted as f64,
            sum_default / counted as f64
        );
    }
    classifier.forest.header.vote_sources =
        choose_vote_sources(&mut classifier, &ds, n, args.source_min_gain)?;
    let sigma = choose_position_sigma(&mut classifier, &robot, &ds, n, &args.position_sigmas)?;
    let mut forest = classifier.forest;
    forest.header.position_sigma_m = sigma;
    let bytes = model_file::save(&forest, &args.out)?;
    println!(
        "wrote {} ({:.1} MB) with per-joint vote lengths and sources, and the position scale",
        args.out.display(),
        bytes as f64 / 1e6
    );
    Ok(())
}

/// Per joint, the classes whose pixels cast its votes: every class the table names (an empty
/// entry), or the one of them alone that gives the best AP at 0.05 m on the first `n` frames
/// with the forest's vote lengths, if it beats every class together by more than `min_gain`.
/// Prints each joint's choice.
fn choose_vote_sources(
    classifier: &mut Classifier,
    ds: &armpose_dataset::Dataset,
    n: usize,
    min_gain: f64,
) -> anyhow::Result<Vec<Vec<u16>>> {
    let table = classifier.forest.header.classes.clone();
    let nj = table.n_joints();
    // Per joint, the classes the table lets vote for it.
    let voters: Vec<Vec<u16>> = (0..nj)
        .map(|j| {
            (0..table.n_classes() as u16)
                .filter(|&c| table.votes_for[c as usize].contains(&(j as u16)))
                .collect()
        })
        .collect();
    // Candidate 0: every voter; candidate m: the m-th voter alone (joints with fewer voters keep
    // every voter there, and their AP is not read).
    let n_candidates = 1 + voters.iter().map(Vec::len).max().unwrap_or(0);
    let sources_of = |m: usize| -> Vec<Vec<u16>> {
        voters
            .iter()
            .map(|v| match m {
                0 => Vec::new(),
                m => v.get(m - 1).map(|&c| vec![c]).unwrap_or_default(),
            })
            .collect()
    };
    let params: Vec<VoteParams> = (0..n_candidates)
        .map(|m| VoteParams {
            per_joint_sources: sources_of(m),
            ..VoteParams::default().tuned_for(&classifier.forest, None)
        })
        .collect();
    let mut per: Vec<Vec<Vec<JointFrame>>> = vec![vec![Vec::with_capacity(n); nj]; n_candidates];
    let camera = ds.manifest().camera;
    let (mut votes, mut est) = Default::default();
    each_classified_frame(classifier, ds, n, "vote sources", |forest, c, f, truth| {
        for (m, params) in params.iter().enumerate() {
            cast_votes_into(forest, c, &f.depth_mm, &camera, params, &mut votes);
            estimate_joints_into(&votes, params, &mut est);
            for (j, name) in table.joint_names.iter().enumerate() {
                per[m][j].push(joint_frame(est[j], truth, name));
            }
        }
        Ok(())
    })?;
    println!(
        "{:<20} {:<36} {:>9} {:>14}",
        "joint", "votes from", "AP@0.05", "AP from all"
    );
    let mut chosen = Vec::with_capacity(nj);
    for (j, name) in table.joint_names.iter().enumerate() {
        let aps: Vec<Option<f64>> = (0..=voters[j].len())
            .map(|m| average_precision(&per[m][j], 0.05))
            .collect();
        // The best single part, if it beats every part together by more than the margin.
        let single = first_best(&aps[1..]).map(|m| m + 1);
        let best = match (single, aps[0]) {
            (Some(m), Some(all)) if aps[m].unwrap_or(-1.0) > all + min_gain => m,
            _ => 0,
        };
        let sources = match best {
            0 => Vec::new(),
            m => vec![voters[j][m - 1]],
        };
        let named = if sources.is_empty() {
            "every part it may".to_string()
        } else {
            sources
                .iter()
                .map(|&c| table.class_names[c as usize].as_str())
                .collect::<Vec<_>>()
                .join(", ")
        };
        let fmt = |v: Option<f64>| v.map_or("n/a".to_string(), |v| format!("{v:.3}"));
        println!(
            "{name:<20} {named:<36} {:>9} {:>14}",
            fmt(aps[best]),
            fmt(aps[0])
        );
        chosen.push(sources);
    }
    Ok(chosen)
}

/// The index of the first of the highest APs (`None` where none was scored).
fn first_best(aps: &[Option<f64>]) -> Option<usize> {
    (0..aps.len()).fold(None, |b: Option<usize>, k| match (b, aps[k]) {
        (_, None) => b,
        (None, Some(_)) => Some(k),
        (Some(bk), Some(a)) if a > aps[bk].unwrap_or(-1.0) => Some(k),
        _ => b,
    })
}

/// Runs `f` on each of the first `n` frames that has ground truth, with its classification, under
/// a progress bar named `what` (frames that cannot be read were named in the first pass).
fn each_classified_frame(
    classifier: &mut Classifier,
    ds: &armpose_dataset::Dataset,
    n: usize,
    what: &str,
    mut f: impl FnMut(
        &armpose_forest::Forest,
        &armpose_forest::classify::Classification,
        &armpose_dataset::Frame,
        &armpose_dataset::Truth,
    ) -> anyhow::Result<()>,
) -> anyhow::Result<()> {
    let mut c = Default::default();
    let bar = crate::progress::frames_bar(n as u64, what);
    for i in 0..n {
        bar.set_position(i as u64);
        let Ok(frame) = ds.frame(i) else { continue };
        let Some(truth) = frame.record.truth.as_ref() else {
            continue;
        };
        classifier.classify_into(&frame.depth_mm, &mut c)?;
        f(&classifier.forest, &c, &frame, truth).with_context(|| format!("frame {i}"))?;
    }
    bar.finish_and_clear();
    Ok(())
}

/// A frame's strongest proposal for joint `name` against the truth, for AP.
fn joint_frame(
    est: Option<armpose_forest::vote::JointEstimate>,
    truth: &armpose_dataset::Truth,
    name: &str,
) -> JointFrame {
    let visible = truth.visible_pixels.get(name).copied().unwrap_or(0) > 10;
    let proposal = est.zip(truth.joint_positions.get(name)).map(|(e, t)| {
        let d = (0..3)
            .map(|a| (e.position[a] as f64 - t[a]).powi(2))
            .sum::<f64>()
            .sqrt();
        (e.confidence as f64, d)
    });
    JointFrame { visible, proposal }
}

/// The candidate position scale with the least median position error over all estimated joints
/// after the kinematic correction, on the first `n` frames with encoders, with the run-time
/// estimates (the forest's vote lengths, the choice of modes by the bones); `None` when no frame
/// has encoders. Prints each candidate's error.
fn choose_position_sigma(
    classifier: &mut Classifier,
    robot: &armpose_robot::Robot,
    ds: &armpose_dataset::Dataset,
    n: usize,
    candidates: &[f64],
) -> anyhow::Result<Option<f64>> {
    let params = VoteParams::default().tuned_for(&classifier.forest, None);
    let mut skeleton = SkeletonEstimator::for_robot(robot, true);
    let mut correctors = candidates
        .iter()
        .map(|&s| {
            armpose_robot::Corrector::new(
                robot,
                armpose_robot::CorrectParams {
                    position_sigma_m: s,
                    ..Default::default()
                },
            )
        })
        .collect::<Result<Vec<_>, _>>()?;
    let mut errors: Vec<_> = candidates
        .iter()
        .map(|_| crate::eval::pose_errors_of(robot))
        .collect();
    let camera = ds.manifest().camera;
    let (mut votes, mut est) = Default::default();
    each_classified_frame(
        classifier,
        ds,
        n,
        "position scale",
        |forest, c, f, truth| {
            cast_votes_into(forest, c, &f.depth_mm, &camera, &params, &mut votes);
            skeleton.estimate_into(&votes, &params, &mut est);
            for (corrector, e) in correctors.iter_mut().zip(&mut errors) {
                crate::eval::add_correction_errors(robot, corrector, &f.record, truth, &est, e)
                    .context("kinematic correction")?;
            }
            Ok(())
        },
    )?;
    let names: Vec<&str> = robot
        .parts
        .estimated
        .iter()
        .map(|&j| robot.joints[j].name.as_str())
        .collect();
    let mut best: Option<(f64, f64)> = None;
    println!("{:>18} {:>28}", "position scale m", "median joint error cm");
    for (&s, e) in candidates.iter().zip(&errors) {
        let Some((before, after)) = e.pooled_points(&names) else {
            continue;
        };
        println!(
            "{s:>18.3} {:>28}",
            format!("{:.2} (encoders {:.2})", after * 100.0, before * 100.0)
        );
        if best.is_none_or(|(_, b)| after < b) {
            best = Some((s, after));
        }
    }
    match best {
        Some((s, _)) => println!("position scale: {s} m"),
        None => println!("position scale: not chosen (no frame has encoder readings)"),
    }
    Ok(best.map(|(s, _)| s))
}
