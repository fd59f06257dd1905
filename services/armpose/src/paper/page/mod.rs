//! The page of a paper run: a PNG per figure and `index.md`, each figure beside what the paper
//! found for it and whether ours agrees, with the numbers; `paper.json` holds the same numbers.

use rules::*;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use armpose_metrics::machine;
use armpose_metrics::plots::{grouped_bar_chart, line_chart};
use serde_json::{Value, json};

use super::Evaluations;
use super::plan::Plan;
use super::runner::StepRecord;

/// The minimum samples per leaf the paper chose by its grid search.
const PAPER_LEAF: u32 = 15;

/// One `armpose eval` report.json.
pub struct Report {
    v: Value,
}

impl Report {
    /// Reads a report, naming the file when it cannot.
    pub fn open(path: &Path) -> anyhow::Result<Self> {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        let v: Value = serde_json::from_str(&text)
            .with_context(|| format!("{} is not an evaluation report", path.display()))?;
        if !v["parts"].is_array() || !v["joints"].is_array() {
            bail!(
                "{} is not an evaluation report (no parts or joints)",
                path.display()
            );
        }
        Ok(Report { v })
    }

    /// Mean F1 over the robot's parts.
    pub fn mean_f1(&self) -> Option<f64> {
        self.v["mean_f1"].as_f64()
    }

    /// mAP at 0.05 m.
    fn map05(&self) -> Option<f64> {
        self.v["map_0.05"].as_f64()
    }

    /// The robot's parts (not the background): name, F1, true pixels.
    fn parts(&self) -> Vec<PartRow> {
        self.array("parts")
            .iter()
            .filter(|p| p["name"] != "background")
            .map(|p| {
                (
                    p["name"].as_str().unwrap_or("?").to_string(),
                    p["f1"].as_f64(),
                    p["support"].as_u64().unwrap_or(0),
                )
            })
            .collect()
    }

    /// Per joint, in the class table's order: name and AP at 0.05 m.
    fn joints(&self) -> Vec<(String, Option<f64>)> {
        self.array("joints")
            .iter()
            .map(|j| {
                (
                    j["name"].as_str().unwrap_or("?").to_string(),
                    j["ap"].as_f64(),
                )
            })
            .collect()
    }

    /// mAP against the distance threshold, metres.
    fn map_curve(&self) -> Vec<(f64, f64)> {
        self.array("map_curve")
            .iter()
            .filter_map(|p| Some((p["threshold"].as_f64()?, p["map"].as_f64()?)))
            .collect()
    }

    /// A number at a JSON pointer, e.g. `/pose_correction/arm_angles_deg/dense`.
    fn at(&self, pointer: &str) -> Option<f64> {
        self.v.pointer(pointer).and_then(Value::as_f64)
    }

    fn array(&self, key: &str) -> &[Value] {
        self.v[key].as_array().map_or(&[][..], |a| &a[..])
    }
}

/// A number with `d` decimals, or "n/a".
fn num(v: Option<f64>, d: usize) -> String {
    v.filter(|v| v.is_finite())
        .map_or("n/a".into(), |v| format!("{v:.d$}"))
}

/// A signed number with `d` decimals (`+0.012`), or "n/a".
fn signed(v: Option<f64>, d: usize) -> String {
    v.filter(|v| v.is_finite())
        .map_or("n/a".into(), |v| format!("{v:+.d$}"))
}

/// The page's sections as they are written, and the numbers for paper.json.
struct Page {
    md: String,
    summary: Vec<(String, String, Verdict)>,
    numbers: serde_json::Map<String, Value>,
}

impl Page {
    /// A figure: heading, image, the paper's finding, ours, the verdict.
    fn figure(
        &mut self,
        title: &str,
        image: &str,
        table: &str,
        paper: &str,
        ours: &str,
        v: Verdict,
    ) {
        let _ = write!(
            self.md,
            "## {title}\n\n![{title}]({image})\n\n{table}\n**The paper:** {paper}\n\n**Ours:** {ours}\n\n**Verdict: {}.** {}\n\n",
            v.word(),
            v.why
        );
        self.summary.push((title.to_string(), paper.to_string(), v));
    }
}

/// Writes the figures, index.md and paper.json into `out`; the page's path.
pub fn write(
    plan: &Plan,
    out: &Path,
    e: &Evaluations,
    steps: &[StepRecord],
    run_s: f64,
) -> anyhow::Result<PathBuf> {
    let mut page = Page {
        md: String::new(),
        summary: Vec::new(),
        numbers: serde_json::Map::new(),
    };
    fig6(&mut page, out, e)?;
    let study = Report::open(&e.study)?;
    let unweighted = Report::open(&e.unweighted)?;
    let preseg = Report::open(&e.presegmented)?;
    fig7(&mut page, out, &study, &unweighted)?;
    fig8(&mut page, out, e)?;
    fig9(&mut page, out, &study, &preseg)?;
    fig11(&mut page, out, &study, &preseg)?;
    let beyond = beyond(&mut page, plan, e, &study)?;

    let machine_line = format!(
        "{}, {} cores, {} GiB, Linux {}",
        machine::cpu_model(),
        machine::nproc(),
        num(machine::memory_gib(), 0),
        machine::kernel()
    );
    let step_s: f64 = steps.iter().map(|s| s.wall_s).sum();
    let peak = steps
        .iter()
        .max_by(|a, b| a.max_rss_mb.total_cmp(&b.max_rss_mb));
    let reused = steps.iter().filter(|s| s.reused).count();
    let commit = git_commit();
    // The command line as given (benches/paper.sh passes its own on).
    let command = std::iter::once("armpose".to_string())
        .chain(std::env::args().skip(1))
        .collect::<Vec<_>>()
        .join(" ");

    let mut md = String::new();
    let _ = writeln!(
        md,
        "# Bohg et al. 2014 in one command: the paper's experiments, ours beside its findings\n"
    );
    let _ = writeln!(
        md,
        "Made by `{command}` ({} mode, seed {}; `bash benches/paper.sh` runs it) on {}{}.\n\n\
         - **Machine:** {machine_line}.\n\
         - **Time:** {:.1} min for all {} steps{}; peak memory {} MB ({}).\n",
        plan.mode,
        plan.seed,
        machine::utc_now(),
        commit.map(|c| format!(", commit {c}")).unwrap_or_default(),
        step_s / 60.0,
        steps.len(),
        if reused > 0 {
            format!(
                " (this run {:.1} min; {reused} steps reused from an earlier run)",
                run_s / 60.0
            )
        } else {
            String::new()
        },
        num(peak.map(|p| p.max_rss_mb), 0),
        peak.map_or("-".into(), |p| p.name.clone()),
    );
    let _ = writeln!(
        md,
        "The project's dual-arm robot (two WAM arms with BarrettHands, head camera, the paper's 14 \
         parts and 30 joints), rendered in the room with the structured-light sensor model: a \
         training set of {} frames, a validation set of {} and a test set of {} (seeds {}, {} and \
         {}). Forests of {} trees, depth at most {}, 100 candidate features, 2000 robot and 1000 \
         background pixels per image. Figs. 6 to 11 use the paper's inference: the forest's \
         labels as they are, every leaf's votes, votes up to 0.3 m, each joint's strongest mode \
         (`armpose eval {}`). Unless a figure varies them, a forest is trained on {} frames, \
         classes weighted, with a background class, with the minimum samples per leaf that Fig. \
         6 chose ({}).\n",
        plan.train_frames,
        plan.val_frames,
        plan.test_frames,
        plan.train_seed(),
        plan.train_seed() + 1,
        plan.train_seed() + 2,
        plan.trees,
        plan.max_depth,
        super::PAPER_INFERENCE.join(" "),
        plan.study_frames,
        e.chosen_leaf
    );
    if plan.mode == "quick" {
        let _ = writeln!(
            md,
            "*Quick mode: small sets and forests for a first look; the page committed in \
             benches/results/paper/ is the full run's.*\n"
        );
    }
    let _ = writeln!(md, "| figure | the paper found | ours |\n|---|---|---|");
    for (title, paper, v) in &page.summary {
        let _ = writeln!(md, "| {title} | {paper} | **{}**: {} |", v.word(), v.why);
    }
    md.push('\n');
    md.push_str(&page.md);
    md.push_str(&beyond);

    let _ = writeln!(
        md,
        "## The steps\n\nEach step is one `armpose` command in its own process (logs in \
         `steps/` of the run's folder); a re-run reuses a finished step unless `--fresh`.\n\n\
         | step | wall time | peak memory |\n|---|---|---|"
    );
    for s in steps {
        let _ = writeln!(
            md,
            "| {} | {:.1} s | {:.0} MB |",
            s.name, s.wall_s, s.max_rss_mb
        );
    }

    page.numbers
        .insert("plan".into(), serde_json::to_value(plan)?);
    page.numbers.insert(
        "machine".into(),
        json!({"cpu": machine::cpu_model(), "cores": machine::nproc(), "memory_gib": machine::memory_gib(), "kernel": machine::kernel()}),
    );
    page.numbers
        .insert("date_utc".into(), machine::utc_now().into());
    page.numbers
        .insert("steps".into(), serde_json::to_value(steps)?);
    page.numbers.insert("total_step_s".into(), step_s.into());
    page.numbers.insert(
        "verdicts".into(),
        page.summary
            .iter()
            .map(|(t, _, v)| json!({"figure": t, "verdict": v.word(), "agrees": v.agrees, "why": v.why}))
            .collect(),
    );
    let json_path = out.join("paper.json");
    std::fs::write(&json_path, serde_json::to_string_pretty(&page.numbers)?)
        .with_context(|| format!("writing {}", json_path.display()))?;
    let path = out.join("index.md");
    std::fs::write(&path, md).with_context(|| format!("writing {}", path.display()))?;
    Ok(path)
}

/// Fig. 6: mean part F1 on the validation set against the minimum samples per leaf.
fn fig6(page: &mut Page, out: &Path, e: &Evaluations) -> anyhow::Result<()> {
    let mut rows = Vec::new();
    for (leaf, path) in &e.grid {
        rows.push((*leaf, Report::open(path)?.mean_f1()));
    }
    let pts: Vec<(f64, f64)> = rows
        .iter()
        .filter_map(|(l, f)| Some((f64::from(*l), (*f)?)))
        .collect();
    let chosen: Vec<(f64, f64)> = pts
        .iter()
        .copied()
        .filter(|(l, _)| *l == f64::from(e.chosen_leaf))
        .collect();
    line_chart(
        out.join("fig6_leaf_size.png"),
        "Fig. 6: mean part F1 (validation) vs minimum samples per leaf",
        "minimum samples per leaf",
        "mean part F1",
        &[
            ("mean part F1".to_string(), pts.clone()),
            (format!("chosen: {}", e.chosen_leaf), chosen),
        ],
    )?;
    let mut table =
        String::from("| min samples per leaf | mean part F1 (validation) |\n|---|---|\n");
    for (l, f) in &rows {
        let mark = if *l == e.chosen_leaf { " (chosen)" } else { "" };
        let _ = writeln!(table, "| {l}{mark} | {} |", num(*f, 3));
    }
    let verdict = fig6_verdict(e.chosen_leaf, &rows);
    page.numbers.insert(
        "fig6".into(),
        json!({"leaf_sizes": rows.iter().map(|r| r.0).collect::<Vec<_>>(), "mean_f1": rows.iter().map(|r| r.1).collect::<Vec<_>>(), "chosen": e.chosen_leaf}),
    );
    page.figure(
        "Fig. 6: the minimum samples per leaf",
        "fig6_leaf_size.png",
        &table,
        &format!(
            "chose the minimum number of samples per leaf by a grid search on a validation set: {PAPER_LEAF}"
        ),
        &format!(
            "the same grid search over {} values on the validation set chose {}",
            rows.len(),
            e.chosen_leaf
        ),
        verdict,
    );
    Ok(())
}

/// Per-part F1 of two forests side by side (the parts named by the first); the part names.
fn parts_chart(
    path: &Path,
    title: &str,
    forests: [(&str, &[PartRow]); 2],
) -> anyhow::Result<Vec<String>> {
    let names: Vec<String> = forests[0].1.iter().map(|p| p.0.clone()).collect();
    let series: Vec<(String, Vec<Option<f64>>)> = forests
        .iter()
        .map(|(name, parts)| (name.to_string(), parts.iter().map(|p| p.1).collect()))
        .collect();
    grouped_bar_chart(path, title, "F1", &names, &series, (0.0, 1.0))?;
    Ok(names)
}

/// Fig. 7: per-part F1 with and without class weighting.
fn fig7(page: &mut Page, out: &Path, w: &Report, u: &Report) -> anyhow::Result<()> {
    let (wp, up) = (w.parts(), u.parts());
    let names = parts_chart(
        &out.join("fig7_class_weighting.png"),
        "Fig. 7: per-part F1 with and without class weighting (test set)",
        [("weighted", &wp[..]), ("unweighted", &up[..])],
    )?;
    let WeightingGains {
        small,
        large,
        small_gain: gs,
        large_gain: gl,
    } = weighting_gains(&wp, &up);
    let mut table =
        String::from("| part | test pixels | F1 weighted | F1 unweighted |\n|---|---|---|---|\n");
    for (i, p) in wp.iter().enumerate() {
        let _ = writeln!(
            table,
            "| {} | {} | {} | {} |",
            p.0,
            p.2,
            num(p.1, 3),
            num(up.get(i).and_then(|q| q.1), 3)
        );
    }
    let _ = writeln!(
        table,
        "| **mean** | | **{}** | **{}** |",
        num(w.mean_f1(), 3),
        num(u.mean_f1(), 3)
    );
    let small_names: Vec<&str> = small.iter().map(|&i| wp[i].0.as_str()).collect();
    let why = format!(
        "weighting changes the F1 of the {} smallest parts by {} on average and of the {} largest by {} (mean F1 {} weighted, {} unweighted)",
        small.len(),
        signed(gs, 3),
        large.len(),
        signed(gl, 3),
        num(w.mean_f1(), 3),
        num(u.mean_f1(), 3)
    );
    page.numbers.insert(
        "fig7".into(),
        json!({"parts": names, "weighted": wp.iter().map(|p| p.1).collect::<Vec<_>>(), "unweighted": up.iter().map(|p| p.1).collect::<Vec<_>>(), "small_parts": small_names, "gain_small": gs, "gain_large": gl}),
    );
    page.figure(
        "Fig. 7: class weighting",
        "fig7_class_weighting.png",
        &table,
        "weighting the classes by their inverse frequency helps the small parts (the fingers and wrists)",
        &format!("the smallest parts are {}", small_names.join(", ")),
        Verdict {
            agrees: fig7_agrees(gs, gl),
            why,
        },
    );
    Ok(())
}

/// Fig. 8: mean F1 and mAP@0.05 against the training set's size.
fn fig8(page: &mut Page, out: &Path, e: &Evaluations) -> anyhow::Result<()> {
    let mut rows: Vec<SizeRow> = Vec::new();
    for (n, path) in &e.sizes {
        let r = Report::open(path)?;
        rows.push((*n, r.mean_f1(), r.map05()));
    }
    let series = |k: usize| -> Vec<(f64, f64)> {
        rows.iter()
            .filter_map(|r| Some((r.0 as f64, if k == 0 { r.1? } else { r.2? })))
            .collect()
    };
    line_chart(
        out.join("fig8_training_size.png"),
        "Fig. 8: accuracy vs training-set size (test set)",
        "training images",
        "score",
        &[
            ("mean part F1".into(), series(0)),
            ("mAP at 0.05 m".into(), series(1)),
        ],
    )?;
    let mut table = String::from("| training images | mean part F1 | mAP@0.05 |\n|---|---|---|\n");
    for (n, f, m) in &rows {
        let _ = writeln!(table, "| {n} | {} | {} |", num(*f, 3), num(*m, 3));
    }
    let k = rows.len();
    let trend = training_size_trend(&rows);
    let SizeTrend {
        first,
        last,
        rising,
        flattens,
        big_enough,
    } = trend;
    let mut why = format!(
        "mean F1 {} at {} images to {} at {}; per doubling of the data {} F1 between the two smallest sets, {} between the two largest",
        num(rows[0].1, 3),
        rows[0].0,
        num(rows[k - 1].1, 3),
        rows[k - 1].0,
        signed(first, 3),
        signed(last, 3)
    );
    if big_enough && rising && !flattens {
        let _ = write!(
            why,
            ": still rising at {} images, where the paper saw little gain beyond a few thousand",
            rows[k - 1].0
        );
    }
    if !big_enough {
        why.push_str(
            "; these sets stay far below a few thousand images, so they cannot show where the gains end",
        );
    }
    page.numbers.insert(
        "fig8".into(),
        json!({"sizes": rows.iter().map(|r| r.0).collect::<Vec<_>>(), "mean_f1": rows.iter().map(|r| r.1).collect::<Vec<_>>(), "map_0.05": rows.iter().map(|r| r.2).collect::<Vec<_>>(), "f1_gain_per_doubling_first": first, "f1_gain_per_doubling_last": last}),
    );
    page.figure(
        "Fig. 8: the training set's size",
        "fig8_training_size.png",
        &table,
        "accuracy grows with the training set, but more than a few thousand images adds little",
        &format!(
            "{} sizes from {} to {} images",
            rows.len(),
            rows[0].0,
            rows[k - 1].0
        ),
        Verdict {
            agrees: fig8_agrees(&trend),
            why,
        },
    );
    Ok(())
}

/// Fig. 9: per-part F1 with a background class on raw depth and on pre-segmented depth.
fn fig9(page: &mut Page, out: &Path, bg: &Report, pre: &Report) -> anyhow::Result<()> {
    let (bp, pp) = (bg.parts(), pre.parts());
    let names = parts_chart(
        &out.join("fig9_presegmented.png"),
        "Fig. 9: per-part F1, raw depth with a background class vs pre-segmented depth",
        [("with background", &bp[..]), ("pre-segmented", &pp[..])],
    )?;
    let mut table =
        String::from("| part | F1 with background | F1 pre-segmented |\n|---|---|---|\n");
    let mut better = 0;
    for (i, p) in bp.iter().enumerate() {
        let q = pp.get(i).and_then(|q| q.1);
        better += usize::from(matches!((q, p.1), (Some(a), Some(b)) if a > b));
        let _ = writeln!(table, "| {} | {} | {} |", p.0, num(p.1, 3), num(q, 3));
    }
    let _ = writeln!(
        table,
        "| **mean** | **{}** | **{}** |",
        num(bg.mean_f1(), 3),
        num(pre.mean_f1(), 3)
    );
    page.numbers.insert(
        "fig9".into(),
        json!({"parts": names, "with_background": bp.iter().map(|p| p.1).collect::<Vec<_>>(), "presegmented": pp.iter().map(|p| p.1).collect::<Vec<_>>()}),
    );
    page.figure(
        "Fig. 9: pre-segmented depth",
        "fig9_presegmented.png",
        &table,
        "the forest trained and tested on pre-segmented depth (robot pixels only) labels the parts better than the one with a background class on raw depth",
        "the pre-segmented forest sees the robot's pixels only, cut out by the true labels",
        Verdict {
            agrees: fig9_agrees(pre.mean_f1(), bg.mean_f1()),
            why: format!(
                "mean part F1 {} pre-segmented against {} with background; better on {better} of {} parts",
                num(pre.mean_f1(), 3),
                num(bg.mean_f1(), 3),
                bp.len()
            ),
        },
    );
    Ok(())
}

/// Fig. 11: AP per joint at 0.05 m and mAP against the threshold, for the two forests of Fig. 9.
fn fig11(page: &mut Page, out: &Path, bg: &Report, pre: &Report) -> anyhow::Result<()> {
    let (bj, pj) = (bg.joints(), pre.joints());
    let names: Vec<String> = bj.iter().map(|j| j.0.clone()).collect();
    grouped_bar_chart(
        out.join("fig11_joint_ap.png"),
        "Fig. 11: AP per joint at 0.05 m (test set)",
        "AP",
        &names,
        &[
            ("with background".into(), bj.iter().map(|j| j.1).collect()),
            ("pre-segmented".into(), pj.iter().map(|j| j.1).collect()),
        ],
        (0.0, 1.0),
    )?;
    line_chart(
        out.join("fig11_map_curve.png"),
        "Fig. 11: mean AP vs distance threshold (test set)",
        "threshold (m)",
        "mAP",
        &[
            ("with background".into(), bg.map_curve()),
            ("pre-segmented".into(), pre.map_curve()),
        ],
    )?;
    // The paper's grouping of the joints (its Table I): per arm, the arm's joints, then the hand's.
    let group = |name: &str| {
        let side = name.split('_').next().unwrap_or("");
        let hand = name.contains("_f");
        format!("{side} {}", if hand { "hand" } else { "arm" })
    };
    let mut groups: Vec<String> = Vec::new();
    for n in &names {
        let g = group(n);
        if !groups.contains(&g) {
            groups.push(g);
        }
    }
    let mut table =
        String::from("| joints | mean AP@0.05 with background | pre-segmented |\n|---|---|---|\n");
    for g in &groups {
        let pick = |js: &[(String, Option<f64>)]| {
            mean(js.iter().filter(|j| &group(&j.0) == g).map(|j| j.1))
        };
        let _ = writeln!(
            table,
            "| {g} | {} | {} |",
            num(pick(&bj), 3),
            num(pick(&pj), 3)
        );
    }
    let _ = writeln!(
        table,
        "| **mAP@0.05, all {} joints** | **{}** | **{}** |",
        names.len(),
        num(bg.map05(), 3),
        num(pre.map05(), 3)
    );
    let curve = |r: &Report, t: f64| {
        r.map_curve()
            .into_iter()
            .find(|p| (p.0 - t).abs() < 1e-9)
            .map(|p| p.1)
    };
    let _ = writeln!(
        table,
        "| mAP at 0.02 / 0.10 / 0.20 m | {} / {} / {} | {} / {} / {} |\n\n![Fig. 11: mAP vs threshold](fig11_map_curve.png)\n",
        num(curve(bg, 0.02), 3),
        num(curve(bg, 0.1), 3),
        num(curve(bg, 0.2), 3),
        num(curve(pre, 0.02), 3),
        num(curve(pre, 0.1), 3),
        num(curve(pre, 0.2), 3)
    );
    let gap = match (pre.map05(), bg.map05()) {
        (Some(a), Some(b)) => Some(a - b),
        _ => None,
    };
    page.numbers.insert(
        "fig11".into(),
        json!({"joints": names, "ap_with_background": bj.iter().map(|j| j.1).collect::<Vec<_>>(), "ap_presegmented": pj.iter().map(|j| j.1).collect::<Vec<_>>(), "map_curve_with_background": bg.map_curve(), "map_curve_presegmented": pre.map_curve()}),
    );
    page.figure(
        "Fig. 11: the joints",
        "fig11_joint_ap.png",
        &table,
        "the pre-segmented forest, though it labels better, finds the joints about as well as the one with a background class",
        "the joints in the class table's order: per arm the seven arm joints, then the hand's (the spread, proximal and distal joint of each finger)",
        Verdict {
            agrees: fig11_agrees(gap),
            why: format!(
                "mAP@0.05 {} pre-segmented against {} with background (a difference of {}; about as well: at most 0.05 either way)",
                num(pre.map05(), 3),
                num(bg.map05(), 3),
                signed(gap, 3)
            ),
        },
    );
    Ok(())
}

/// Beyond the paper: this project's inference, the pose correction and the speed; markdown.
fn beyond(page: &mut Page, plan: &Plan, e: &Evaluations, study: &Report) -> anyhow::Result<String> {
    let ours = Report::open(&e.study_ours)?;
    let shipped = Report::open(&e.shipped)?;
    let mut md = String::from("## Beyond the paper\n\n### This project's inference\n\n");
    let _ = writeln!(
        md,
        "On the same test set: the study forest with the paper's inference and with this \
         project's (labels cleaned by connected pieces, a pixel votes for its own part's joints, \
         vote lengths up to 0.12 m, each joint's mode chosen among the strongest by the robot's \
         bones), and the shipped forest (`models/dual_wam/dual_wam.forest`, trained on 5400 \
         images as models/README.md says), which the pipeline runs.\n\n\
         | forest | inference | mean part F1 | mAP@0.05 |\n|---|---|---|---|\n\
         | study ({} images) | the paper's | {} | {} |\n\
         | study ({} images) | this project's | {} | {} |\n\
         | shipped | this project's | {} | {} |\n",
        plan.study_frames,
        num(study.mean_f1(), 3),
        num(study.map05(), 3),
        plan.study_frames,
        num(ours.mean_f1(), 3),
        num(ours.map05(), 3),
        num(shipped.mean_f1(), 3),
        num(shipped.map05(), 3)
    );
    let mut seq_json = Vec::new();
    if !e.sequences.is_empty() {
        let _ = writeln!(
            md,
            "### The pose correction: does the corrected arm beat its encoders?\n\n\
             Held-out 30 Hz sequences of {} frames (encoder bias sigma 3 deg), classified at the \
             pipeline's stride 2 by the shipped forest and scored by `armpose eval --sequence`: \
             the median error over the frames of the 14 arm joints' angles and of the wrists' \
             positions, for the encoders, the joint-estimate correction (votes, the paper's \
             step), the per-frame fit to the depth pixels (dense) and the dense fit with the \
             encoders' bias learned over the sequence (tracked, after 3 s).\n\n\
             | sequence | arm angles, deg: encoders / votes / dense / tracked | wrist position, cm: encoders / votes / dense / tracked |\n|---|---|---|",
            plan.sequence_frames
        );
        for (k, path) in e.sequences.iter().enumerate() {
            let r = Report::open(path)?;
            let cells = |key: &str, scale: f64, d: usize| {
                ["encoders", "votes", "dense", "tracked"]
                    .iter()
                    .map(|m| {
                        num(
                            r.at(&format!("/pose_correction/{key}/{m}"))
                                .map(|v| v * scale),
                            d,
                        )
                    })
                    .collect::<Vec<_>>()
                    .join(" / ")
            };
            let _ = writeln!(
                md,
                "| {k} | {} | {} |",
                cells("arm_angles_deg", 1.0, 2),
                cells("wrist_position_m", 100.0, 1)
            );
            seq_json.push(json!({"report": path.display().to_string(), "pose_correction": r.v["pose_correction"]}));
        }
        md.push('\n');
    }
    let _ = writeln!(
        md,
        "### Speed\n\nThe shipped forest on the test frames (`armpose eval`, {} threads, every \
         pixel, clean-up included): classification {} ms, votes {} ms, mean-shift {} ms per \
         frame (medians; benches/README.md has the kernels' benchmark). The paper called its \
         implementation not real time; the sensor gives a frame every 33 ms.\n",
        num(shipped.at("/timings_ms/threads"), 0),
        num(shipped.at("/timings_ms/classify_median"), 1),
        num(shipped.at("/timings_ms/votes_median"), 1),
        num(shipped.at("/timings_ms/meanshift_median"), 1)
    );
    let demo = match &e.demo {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("reading {}", path.display()))?;
            let d: Value = serde_json::from_str(&text)
                .with_context(|| format!("{} is not a demo report", path.display()))?;
            let f = |p: &str, dec: usize| num(d.pointer(p).and_then(Value::as_f64), dec);
            let _ = writeln!(
                md,
                "The four processes of the default service set (capture, classify at stride 2 \
                 with its 25 ms budget, vote, kinematics; iceoryx2 between them), replaying a \
                 held-out sequence at the sensor's 30 Hz for {} s (`armpose demo --config \
                 pipeline_30hz.toml`): {} poses/s, capture to pose {} ms at the median and {} ms \
                 at p99, {} / {} / {} frames skipped by classify / vote / kinematics.\n",
                plan.demo_seconds,
                f("/fps", 1),
                f("/latency_ms/p50", 1),
                f("/latency_ms/p99", 1),
                f("/skipped/classify", 0),
                f("/skipped/vote", 0),
                f("/skipped/kinematics", 0)
            );
            d
        }
        None => Value::Null,
    };
    page.numbers.insert(
        "beyond".into(),
        json!({
            "inference": {"study_paper": [study.mean_f1(), study.map05()], "study_ours": [ours.mean_f1(), ours.map05()], "shipped": [shipped.mean_f1(), shipped.map05()]},
            "sequences": seq_json,
            "timings_ms": shipped.v["timings_ms"],
            "demo": demo,
        }),
    );
    Ok(md)
}

/// The commit checked out in the current folder, if git tells it.
fn git_commit() -> Option<String> {
    let out = std::process::Command::new("git")
        .args(["rev-parse", "--short", "HEAD"])
        .stderr(std::process::Stdio::null())
        .output()
        .ok()?;
    let s = String::from_utf8(out.stdout).ok()?.trim().to_string();
    (out.status.success() && !s.is_empty()).then_some(s)
}

mod rules;
#[cfg(test)]
mod tests;
