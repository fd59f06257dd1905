//! `armpose train` and `armpose eval` end to end on a simple robot made here: real binaries, real files.

use armpose_e2e::{armpose, assert_success};

/// A three-link arm with distinct shapes, standing on a base.
const SIMPLE_ROBOT: &str = r#"<?xml version="1.0"?>
<robot name="simple_arm">
  <link name="base"><visual><origin xyz="0 0 0.05"/><geometry><box size="0.3 0.3 0.1"/></geometry></visual></link>
  <link name="upper"><visual><origin xyz="0 0 0.2"/><geometry><cylinder radius="0.06" length="0.4"/></geometry></visual></link>
  <link name="fore"><visual><origin xyz="0 0 0.15"/><geometry><box size="0.07 0.07 0.3"/></geometry></visual></link>
  <link name="hand"><visual><origin xyz="0 0 0.06"/><geometry><sphere radius="0.07"/></geometry></visual></link>
  <joint name="shoulder" type="revolute"><parent link="base"/><child link="upper"/>
    <origin xyz="0 0 0.1"/><axis xyz="0 1 0"/><limit lower="-1.0" upper="1.0" effort="1" velocity="1"/></joint>
  <joint name="elbow" type="revolute"><parent link="upper"/><child link="fore"/>
    <origin xyz="0 0 0.4"/><axis xyz="0 1 0"/><limit lower="-1.5" upper="1.5" effort="1" velocity="1"/></joint>
  <joint name="wrist" type="revolute"><parent link="fore"/><child link="hand"/>
    <origin xyz="0 0 0.3"/><axis xyz="1 0 0"/><limit lower="-1.5" upper="1.5" effort="1" velocity="1"/></joint>
</robot>"#;

#[test]
fn a_forest_for_a_simple_robot_labels_its_parts_and_finds_its_joints() {
    let dir = tempfile::tempdir().unwrap();
    let urdf = dir.path().join("simple_arm.urdf");
    std::fs::write(&urdf, SIMPLE_ROBOT).unwrap();
    let p = |name: &str| dir.path().join(name).to_str().unwrap().to_string();
    let camera = "look-at:1.4,0.3,0.8:0,0,0.45";
    let synth = |out: &str, frames: &str, seed: &str| {
        let run = armpose(&[
            "synth",
            "--robot",
            urdf.to_str().unwrap(),
            "--frames",
            frames,
            "--seed",
            seed,
            "--fps",
            "1",
            "--size",
            "320",
            "240",
            "--camera",
            camera,
            "--background",
            "room",
            "--out",
            &p(out),
        ]);
        assert_success(&run, "armpose synth");
    };
    synth("train", "150", "3");
    synth("test", "20", "4");
    // `armpose train` on the training frames into `out`, probe window 40 px.
    let train_into = |out: &str, options: &[&str]| {
        let out = p(out);
        let head = [
            "train",
            "--data",
            &p("train"),
            "--robot",
            urdf.to_str().unwrap(),
            "--out",
            &out,
            "--window",
            "40",
        ];
        armpose(&[&head[..], options].concat())
    };
    let train = train_into(
        "simple.forest",
        &[
            "--trees",
            "3",
            "--max-depth",
            "18",
            "--fg-pixels",
            "1000",
            "--bg-pixels",
            "500",
        ],
    );
    assert_success(&train, "armpose train");
    assert!(String::from_utf8_lossy(&train.stdout).contains("trained 3 trees"));
    // `armpose eval` of a forest on the test frames into `out`; its report.
    let eval = |forest: &str, out: &str| -> serde_json::Value {
        let eval = armpose(&[
            "eval",
            "--data",
            &p("test"),
            "--robot",
            urdf.to_str().unwrap(),
            "--forest",
            &p(forest),
            "--out",
            &p(out),
        ]);
        assert_success(&eval, "armpose eval");
        serde_json::from_str(
            &std::fs::read_to_string(dir.path().join(out).join("report.json")).unwrap(),
        )
        .unwrap()
    };
    let report = eval("simple.forest", "eval");
    let f1 = report["mean_f1"].as_f64().expect("mean_f1");
    assert!(f1 >= 0.9, "foreground F1 {f1}");
    for j in report["joints"].as_array().unwrap() {
        let err = j["median_error_m"]
            .as_f64()
            .unwrap_or_else(|| panic!("no estimate for {}", j["name"]));
        assert!(err <= 0.05, "median error of {} is {err} m", j["name"]);
        // Each joint is in the image in some frames, never in more than where its part is seen.
        let (visible, in_view) = (j["visible_frames"].as_u64(), j["in_view_frames"].as_u64());
        assert!(visible.is_some() && in_view.is_some_and(|v| v >= 1), "{j}");
        assert!(in_view <= visible, "{j}");
        assert!(j["ap_in_view"].as_f64().is_some(), "{j}");
    }
    assert!(report["map_curve"].as_array().unwrap().len() == 20);
    assert_eq!(report["input_presegmented_by_truth"], false);
    // The paper's second model: no background class, trained and evaluated on pre-segmented depth.
    let noback = train_into(
        "noback.forest",
        &["--no-background", "--trees", "2", "--max-depth", "14"],
    );
    assert_success(&noback, "armpose train --no-background");
    let r = eval("noback.forest", "eval_noback");
    assert_eq!(r["with_background"], false);
    assert_eq!(r["input_presegmented_by_truth"], true);
    let f1 = r["mean_f1"].as_f64().expect("mean_f1");
    assert!(f1 >= 0.8, "pre-segmented part F1 {f1}");
    // The u8 histograms' bound: a share of the labels, small for a forest this clear-cut.
    let share = report["compaction"]["share"]
        .as_f64()
        .expect("compaction share");
    assert!((0.0..0.05).contains(&share), "compaction share {share}");
    // One row per frame and joint with a proposal, errors matching the report's medians' scale.
    let csv = std::fs::read_to_string(dir.path().join("eval/proposals.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(
        lines.next(),
        Some(
            "frame,joint,visible,confidence,error_m,x_m,y_m,z_m,true_x_m,true_y_m,true_z_m,support,votes,vote_weight"
        )
    );
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    let proposals: u64 = report["joints"]
        .as_array()
        .unwrap()
        .iter()
        .map(|j| j["proposals"].as_u64().unwrap())
        .sum();
    assert!(
        rows.len() as u64 >= proposals && proposals > 0,
        "{} rows",
        rows.len()
    );
    for r in &rows {
        let v: Vec<f64> = r[4..].iter().map(|x| x.parse().unwrap()).collect();
        let err = v[0];
        assert!(r.len() == 14 && (0.0..5.0).contains(&err), "{r:?}");
        // A mode holds at least one vote bin of at least one vote, and the joint's votes weigh
        // at least its confidence (the mode's weight, or less where the bones lowered it).
        let conf: f64 = r[3].parse().unwrap();
        assert!(
            v[7] >= 1.0 && v[8] >= v[7] && conf <= v[9] * (1.0 + 1e-4),
            "{r:?}"
        );
        // The error is the distance between the estimate and the truth written beside it.
        let d = ((v[1] - v[4]).powi(2) + (v[2] - v[5]).powi(2) + (v[3] - v[6]).powi(2)).sqrt();
        assert!((d - err).abs() < 2e-3, "{r:?}: distance {d}");
    }
    // The scoring options of eval and tune-votes: the test frames, the robot, the first forest.
    let data = p("test");
    let forest = p("simple.forest");
    let common = [
        "--data",
        data.as_str(),
        "--robot",
        urdf.to_str().unwrap(),
        "--forest",
        forest.as_str(),
    ];
    // Per-joint vote lengths chosen on held-out frames end up in the forest and in eval's use.
    let tuned_forest = p("tuned.forest");
    let tune = armpose(
        &[
            &["tune-votes"],
            &common[..],
            &[
                "--out",
                &tuned_forest,
                "--lengths",
                "0.05,0.1,0.2",
                "--position-sigmas",
                "0.01,0.04",
                "--source-min-gain",
                "0",
            ],
        ]
        .concat(),
    );
    assert_success(&tune, "armpose tune-votes");
    let tuned = eval("tuned.forest", "eval-tuned");
    // The correction's position scale is chosen among the candidates, stored, and used by eval;
    // the untuned forest's eval used the correction's default.
    let scale = &tuned["pose_correction"];
    assert_eq!(scale["position_sigma_from"], "the forest", "{scale}");
    let sigma = scale["position_sigma_m"].as_f64().unwrap();
    assert!(
        [0.01, 0.04].iter().any(|c| (c - sigma).abs() < 1e-6),
        "scale {sigma} is no candidate"
    );
    let out = String::from_utf8_lossy(&tune.stdout);
    assert!(out.contains(&format!("position scale: {sigma} m")), "{out}");
    assert_eq!(
        report["pose_correction"]["position_sigma_from"],
        "the default"
    );
    let lengths = tuned["vote_lengths_m"]
        .as_array()
        .expect("vote lengths used");
    assert_eq!(lengths.len(), report["joints"].as_array().unwrap().len());
    for l in lengths {
        let l = l.as_f64().unwrap();
        assert!(
            [0.05, 0.1, 0.2].iter().any(|c| (c - l).abs() < 1e-6),
            "length {l} is no candidate"
        );
    }
    // Each joint's vote sources are printed, and those chosen (parts of the robot) are the ones
    // eval used; the others vote from every part that may.
    let parts: Vec<&str> = report["parts"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["name"].as_str().unwrap())
        .collect();
    let table: Vec<&str> = out
        .lines()
        .skip_while(|l| !l.contains("votes from"))
        .skip(1)
        .take_while(|l| !l.contains("position scale"))
        .collect();
    let used = &tuned["vote_sources"];
    for j in report["joints"].as_array().unwrap() {
        let name = j["name"].as_str().unwrap();
        let row = table
            .iter()
            .find(|l| l.split_whitespace().next() == Some(name))
            .unwrap_or_else(|| panic!("{name} has no vote-sources row in\n{out}"));
        match used.get(name) {
            Some(sources) => {
                for s in sources.as_array().unwrap() {
                    let s = s.as_str().unwrap();
                    assert!(parts.contains(&s) && s != "background", "{name}: {s}");
                    assert!(row.contains(s), "{name}: eval used {s}, tune chose {row}");
                }
            }
            None => assert!(row.contains("every part it may"), "{row}"),
        }
    }
    // Lengths that are no lengths are refused, naming the option.
    let bad_eval = armpose(
        &[
            &["eval"],
            &common[..],
            &["--out", &p("bad"), "--max-vote-offset", "0"],
        ]
        .concat(),
    );
    let bad_tune = armpose(
        &[
            &["tune-votes"],
            &common[..],
            &["--out", &p("bad.forest"), "--lengths", "0.1,-1"],
        ]
        .concat(),
    );
    let bad_scale = armpose(
        &[
            &["tune-votes"],
            &common[..],
            &["--out", &p("bad.forest"), "--position-sigmas", "0.02,0"],
        ]
        .concat(),
    );
    let bad_gain = armpose(
        &[
            &["tune-votes"],
            &common[..],
            &["--out", &p("bad.forest"), "--source-min-gain=-0.1"],
        ]
        .concat(),
    );
    // A training set of the first frames only; none is refused.
    let train_on = |frames: &str, out: &str| {
        armpose(&[
            "train",
            "--data",
            data.as_str(),
            "--robot",
            urdf.to_str().unwrap(),
            "--frames",
            frames,
            "--trees",
            "1",
            "--max-depth",
            "4",
            "--out",
            &p(out),
        ])
    };
    let few = train_on("3", "few.forest");
    assert_success(&few, "armpose train --frames 3");
    let err = String::from_utf8_lossy(&few.stderr);
    assert!(err.contains("3 images (0 skipped)"), "{err}");
    let bad_train = train_on("0", "none.forest");
    assert!(!dir.path().join("none.forest").exists());
    for (out, option) in [
        (bad_eval, "--max-vote-offset"),
        (bad_tune, "--lengths"),
        (bad_scale, "--position-sigmas"),
        (bad_gain, "--source-min-gain"),
        (bad_train, "--frames"),
    ] {
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            !out.status.success() && err.contains(option),
            "{option}: {err}"
        );
    }
    assert!(!dir.path().join("bad.forest").exists());
    for f in [
        "part_f1.png",
        "joint_ap.png",
        "map_curve.png",
        "overlay_0000.png",
    ] {
        let bytes = std::fs::read(dir.path().join("eval").join(f))
            .unwrap_or_else(|_| panic!("{f} written"));
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{f} is a PNG");
    }
}

#[test]
fn eval_refuses_a_forest_of_another_robot() {
    let dir = tempfile::tempdir().unwrap();
    let urdf = dir.path().join("simple_arm.urdf");
    std::fs::write(&urdf, SIMPLE_ROBOT).unwrap();
    let p = |name: &str| dir.path().join(name).to_str().unwrap().to_string();
    assert_success(
        &armpose(&[
            "synth",
            "--robot",
            urdf.to_str().unwrap(),
            "--frames",
            "6",
            "--size",
            "160",
            "120",
            "--camera",
            "look-at:1.4,0.3,0.8:0,0,0.45",
            "--out",
            &p("a"),
        ]),
        "synth",
    );
    assert_success(
        &armpose(&[
            "train",
            "--data",
            &p("a"),
            "--robot",
            urdf.to_str().unwrap(),
            "--out",
            &p("a.forest"),
            "--trees",
            "1",
            "--max-depth",
            "4",
            "--fg-pixels",
            "100",
            "--bg-pixels",
            "100",
        ]),
        "train",
    );
    // A training that must be refused on the dataset "a": its stderr; no forest written.
    let refused = |out: &str, option: &[&str]| {
        let (data, path) = (p("a"), p(out));
        let mut cmd = vec![
            "train",
            "--data",
            &data,
            "--robot",
            urdf.to_str().unwrap(),
            "--out",
            &path,
        ];
        cmd.extend_from_slice(option);
        let run = armpose(&cmd);
        assert!(!run.status.success(), "armpose train {option:?} succeeded");
        assert!(!dir.path().join(out).exists(), "{out} written");
        String::from_utf8_lossy(&run.stderr).into_owned()
    };
    // Invalid pixels must not read nearer than the sensor's far range (3 m here).
    let stderr = refused("n.forest", &["--d-max-mm", "2000"]);
    assert!(
        stderr.contains("--d-max-mm 2000") && stderr.contains("far range"),
        "{stderr}"
    );
    // Bad training parameters are refused before the frames are read.
    let stderr = refused("d.forest", &["--max-depth", "65"]);
    assert!(stderr.contains("max_depth must be at most 64"), "{stderr}");
    assert!(
        !stderr.contains("sampled pixels"),
        "the frames were read before the refusal: {stderr}"
    );
    // A default-robot dataset evaluated with the simple robot's forest.
    assert_success(
        &armpose(&[
            "synth",
            "--frames",
            "2",
            "--size",
            "160",
            "120",
            "--out",
            &p("b"),
        ]),
        "synth default",
    );
    let eval = armpose(&[
        "eval",
        "--data",
        &p("b"),
        "--forest",
        &p("a.forest"),
        "--out",
        &p("eval"),
    ]);
    assert!(!eval.status.success());
    let stderr = String::from_utf8_lossy(&eval.stderr);
    assert!(
        stderr.contains("a.forest") && stderr.contains("simple_arm") && stderr.contains("dual_wam"),
        "{stderr}"
    );
    // A corrupt forest file names itself.
    std::fs::write(
        dir.path().join("bad.forest"),
        b"ARMPFRST\x01\x00\x00\x00\xff\xff",
    )
    .unwrap();
    let eval = armpose(&[
        "eval",
        "--data",
        &p("b"),
        "--forest",
        &p("bad.forest"),
        "--out",
        &p("eval2"),
    ]);
    assert!(!eval.status.success());
    assert!(String::from_utf8_lossy(&eval.stderr).contains("bad.forest"));
}
