//! `armpose paper` end to end with tiny settings: every figure on the page, its numbers those of
//! the evaluations' confusion matrices, and a re-run that reuses every step.

use std::path::Path;

use armpose_e2e::{armpose, assert_success};
use serde_json::Value;

/// Tiny sets and forests: the quick mode's figures in seconds.
const TINY: [&str; 24] = [
    "--train-frames",
    "24",
    "--val-frames",
    "6",
    "--test-frames",
    "8",
    "--study-frames",
    "12",
    "--sizes",
    "6,12,18,24",
    "--leaf-sizes",
    "5,10,15,25,50",
    "--trees",
    "2",
    "--max-depth",
    "10",
    "--sequences",
    "1",
    "--sequence-frames",
    "20",
    "--demo-seconds",
    "0",
    "--seed",
    "3",
];

/// Width and height of a PNG, read from its signature and IHDR chunk (not by the code under test).
fn png_size(path: &Path) -> (u32, u32) {
    let b = std::fs::read(path).unwrap_or_else(|e| panic!("reading {}: {e}", path.display()));
    assert!(b.len() > 33, "{} is too short for a PNG", path.display());
    assert_eq!(
        &b[..8],
        b"\x89PNG\r\n\x1a\n",
        "{} is not a PNG",
        path.display()
    );
    assert_eq!(&b[12..16], b"IHDR", "{}: no IHDR first", path.display());
    let be = |i: usize| u32::from_be_bytes([b[i], b[i + 1], b[i + 2], b[i + 3]]);
    (be(16), be(20))
}

/// Mean F1 over the robot's parts, computed here from a report's confusion matrix (rows truth,
/// columns predicted; class 0 the background).
fn mean_f1_of_confusion(report: &Value) -> f64 {
    let rows: Vec<Vec<f64>> = report["confusion"]["rows_truth_cols_predicted"]
        .as_array()
        .expect("confusion rows")
        .iter()
        .map(|r| {
            r.as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_f64().unwrap())
                .collect()
        })
        .collect();
    let n = rows.len();
    let mut f1s = Vec::new();
    for (c, row) in rows.iter().enumerate().skip(1) {
        let tp = row[c];
        let fn_: f64 = row.iter().sum::<f64>() - tp;
        let fp: f64 = (0..n).map(|r| rows[r][c]).sum::<f64>() - tp;
        if tp + fn_ > 0.0 {
            f1s.push(2.0 * tp / (2.0 * tp + fp + fn_));
        }
    }
    f1s.iter().sum::<f64>() / f1s.len() as f64
}

fn read_json(path: &Path) -> Value {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap()
}

#[test]
fn the_paper_page_has_every_figure_with_numbers_from_its_evaluations() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("paper");
    let out_s = out.to_str().unwrap();
    let mut args = vec!["paper", "--quick", "--out", out_s];
    args.extend(TINY);
    let run = armpose(&args);
    assert_success(&run, "armpose paper --quick (tiny)");

    let page = std::fs::read_to_string(out.join("index.md")).unwrap();
    for fig in [
        "Fig. 6",
        "Fig. 7",
        "Fig. 8",
        "Fig. 9",
        "Fig. 11",
        "Beyond the paper",
    ] {
        assert!(
            page.contains(&format!("## {fig}")),
            "no section {fig} in:\n{page}"
        );
    }
    // Every image the page links is there, a PNG of a chart's size.
    let images: Vec<&str> = page
        .split("](")
        .skip(1)
        .filter_map(|s| s.split(')').next())
        .filter(|s| s.ends_with(".png"))
        .collect();
    assert!(images.len() >= 6, "images linked: {images:?}");
    for img in &images {
        let (w, h) = png_size(&out.join(img));
        assert!(w >= 800 && h >= 500, "{img} is {w}x{h}");
    }
    // Each figure says what the paper found and whether ours agrees.
    assert_eq!(page.matches("**The paper:**").count(), 5);
    assert_eq!(page.matches("**Verdict: ").count(), 5);

    let numbers = read_json(&out.join("paper.json"));
    // Fig. 6: at least 5 leaf sizes; the chosen one has the best validation F1, recomputed here.
    let leaves: Vec<u64> = numbers["fig6"]["leaf_sizes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_u64().unwrap())
        .collect();
    assert_eq!(leaves, [5, 10, 15, 25, 50]);
    let f1s: Vec<f64> = leaves
        .iter()
        .map(|l| {
            let r = read_json(&out.join(format!(
                "evals/val_n12_leaf{l}_weighted_background/report.json"
            )));
            mean_f1_of_confusion(&r)
        })
        .collect();
    for (k, f) in f1s.iter().enumerate() {
        let on_page = numbers["fig6"]["mean_f1"][k].as_f64().unwrap();
        assert!(
            (on_page - f).abs() < 1e-9,
            "leaf {}: {on_page} vs {f}",
            leaves[k]
        );
    }
    let best = (0..f1s.len()).fold(0, |b, k| if f1s[k] > f1s[b] { k } else { b });
    let chosen = numbers["fig6"]["chosen"].as_u64().unwrap();
    assert_eq!(chosen, leaves[best], "F1 per leaf size {f1s:?}");

    // Figs. 7 and 9: the forests the page compares are the ones it names, and their mean F1 is
    // that of their confusion matrices.
    let test_report = |stem: &str| {
        read_json(&out.join(format!("evals/test_n12_leaf{chosen}_{stem}/report.json")))
    };
    let (weighted, unweighted, preseg) = (
        test_report("weighted_background"),
        test_report("unweighted_background"),
        test_report("weighted_presegmented"),
    );
    assert_eq!(weighted["with_background"], true);
    assert_eq!(preseg["with_background"], false);
    for (report, key) in [(&weighted, "weighted"), (&unweighted, "unweighted")] {
        let parts = numbers["fig7"][key].as_array().unwrap();
        let mean: f64 = parts.iter().filter_map(Value::as_f64).sum::<f64>()
            / parts.iter().filter(|v| v.is_f64()).count() as f64;
        assert!(
            (mean - mean_f1_of_confusion(report)).abs() < 1e-9,
            "Fig. 7 {key}: {mean} vs the confusion's"
        );
    }
    assert_eq!(numbers["fig7"]["parts"].as_array().unwrap().len(), 14);
    // Fig. 8: one row per size; Fig. 11: 30 joints and the mAP curve from 0.01 to 0.2 m.
    assert_eq!(numbers["fig8"]["sizes"].as_array().unwrap().len(), 4);
    assert_eq!(numbers["fig11"]["joints"].as_array().unwrap().len(), 30);
    let curve = numbers["fig11"]["map_curve_presegmented"]
        .as_array()
        .unwrap();
    assert_eq!(curve.first().unwrap()[0].as_f64(), Some(0.01));
    assert_eq!(curve.last().unwrap()[0].as_f64(), Some(0.2));
    assert_eq!(numbers["verdicts"].as_array().unwrap().len(), 5);
    // Beyond the paper: the sequence's correction errors, and the step table with every step.
    let seq = &numbers["beyond"]["sequences"][0]["pose_correction"]["arm_angles_deg"];
    assert!(seq["encoders"].as_f64().is_some() && seq["dense"].as_f64().is_some());
    let steps = numbers["steps"].as_array().unwrap();
    assert!(
        steps.iter().all(|s| s["reused"] == false),
        "a first run reuses nothing"
    );
    // 3 datasets; 5 grid forests + unweighted + pre-segmented + 3 more sizes; their evaluations;
    // ours, shipped; a sequence and its evaluation.
    assert_eq!(steps.len(), 3 + 10 + 5 + 3 + 3 + 2 + 2, "steps: {steps:?}");

    // A re-run reuses every step and writes the same figures.
    let before = std::fs::read(out.join("fig9_presegmented.png")).unwrap();
    let again = armpose(&args);
    assert_success(&again, "armpose paper again");
    let numbers2 = read_json(&out.join("paper.json"));
    let steps2 = numbers2["steps"].as_array().unwrap();
    assert_eq!(steps2.len(), steps.len());
    assert!(steps2.iter().all(|s| s["reused"] == true), "{steps2:?}");
    assert_eq!(numbers2["fig9"], numbers["fig9"]);
    assert_eq!(
        std::fs::read(out.join("fig9_presegmented.png")).unwrap(),
        before
    );
}

#[test]
fn a_paper_plan_that_cannot_make_its_figures_is_refused_before_any_step() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("paper");
    let run = armpose(&[
        "paper",
        "--quick",
        "--out",
        out.to_str().unwrap(),
        "--train-frames",
        "20",
        "--sizes",
        "10,40",
    ]);
    assert!(!run.status.success());
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(
        err.contains("40") && err.contains("--train-frames"),
        "{err}"
    );
    assert!(!out.join("datasets").exists(), "no step may have run");
}
