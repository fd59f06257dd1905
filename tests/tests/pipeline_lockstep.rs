//! The service set in lockstep on a replayed dataset: every frame becomes a pose, frame 0
//! included; the corrected poses beat the encoders by a wide margin; and they are, frame by
//! frame, the poses `armpose eval --sequence` computes, without any stage reading the truth.
//!
//! The set runs as real processes (`armpose up` / `armpose demo`, or the stage binaries started
//! by hand) over real iceoryx2 shared memory. Every test works in a namespace of its own, so that
//! tests running at once never share a topic, and ends every process it started, also when an
//! assertion fails (see `armpose_e2e::pipeline`).

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use armpose_e2e::pipeline::{
    Namespace, copy_dir, dataset, delayed_capture, echo, pose_seqs, q, write_config,
};
use armpose_e2e::{Proc, armpose, assert_success};

#[test]
fn lockstep_replay_delivers_every_frame_and_the_correction_beats_the_encoders() {
    let ns = Namespace::new("lockstep");
    let dir = tempfile::tempdir().unwrap();
    let cfg = write_config(
        dir.path(),
        "lockstep.toml",
        ns.as_str(),
        &format!(
            "[source]\nkind = \"replay\"\ndata = {}\nlockstep = true\n\n\
             [stages.capture]\nexec = {}\n\n[stages.classify]\nthreads = 2\n",
            q(dataset()),
            q(&delayed_capture(dir.path()))
        ),
    );
    let t0 = Instant::now();
    let mut poses = echo(ns.as_str(), "pose", &["--count", "100", "--seconds", "240"]);
    let json = dir.path().join("demo.json");
    let mut demo = Proc::armpose(
        "armpose demo",
        &[
            "demo",
            "--config",
            cfg.to_str().unwrap(),
            "--seconds",
            "240",
            "--json",
            json.to_str().unwrap(),
        ],
    );
    // In lockstep the last frame's pose comes last.
    let done = poses.wait_for(Duration::from_secs(200), |p| {
        pose_seqs(&p.out()).contains(&99)
    });
    std::thread::sleep(Duration::from_millis(500));
    // SIGTERM ends the demo early; it still reports what it saw.
    let status = demo.stop(Duration::from_secs(30));
    poses.stop(Duration::from_secs(5));
    let seqs = pose_seqs(&poses.out());
    let context = format!("{}{}", poses.tail(), demo.tail());
    assert!(done, "no pose of frame 99 within 200 s\n{context}");
    let missing: Vec<u64> = (0..100).filter(|s| !seqs.contains(s)).collect();
    assert!(
        missing.is_empty(),
        "frames missing on the pose topic: {missing:?}\n{context}"
    );
    assert_eq!(seqs.len(), 100, "each frame once: {seqs:?}\n{context}");
    assert!(status.success(), "armpose demo: {status}\n{context}");

    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).expect("demo wrote its JSON"))
            .unwrap();
    assert!(
        report["poses"].as_u64().unwrap() >= 100,
        "{report:#}\n{context}"
    );
    let all = &report["errors"]["all_position_m"];
    let (enc, cor) = (
        all["encoders"].as_f64().expect("encoder error"),
        all["corrected"].as_f64().expect("corrected error"),
    );
    eprintln!(
        "lockstep: 100 frames in {:.1} s; median joint position error encoders {:.1} cm, corrected {:.1} cm ({:.3} of the encoders')",
        t0.elapsed().as_secs_f64(),
        enc * 100.0,
        cor * 100.0,
        cor / enc
    );
    // The set reaches about 0.04 of the encoders' position error on this dataset (0.5 cm against
    // 12 cm); the votes correction alone about 0.2. A pose that falls back toward the encoders
    // fails this.
    assert!(
        cor <= 0.25 * enc,
        "the corrected pose ({cor} m) is not within a quarter of the encoders' error ({enc} m): {:.3} of it\n{context}",
        cor / enc
    );
    // The arm itself, not only the camera: its angles beat the encoders' by far (about 0.15 of
    // their error here; the votes correction alone 0.8), and most poses come from the dense fit
    // to the depth pixels.
    let arm = &report["errors"]["arm_angles_rad"];
    let (enc_arm, cor_arm) = (
        arm["encoders"].as_f64().expect("encoder arm angles"),
        arm["corrected"].as_f64().expect("corrected arm angles"),
    );
    eprintln!(
        "lockstep: median arm angle error encoders {:.2} deg, corrected {:.2} deg ({:.3} of the encoders')",
        enc_arm.to_degrees(),
        cor_arm.to_degrees(),
        cor_arm / enc_arm
    );
    assert!(
        cor_arm <= 0.5 * enc_arm,
        "the corrected arm angles ({cor_arm} rad) are not within half the encoders' error ({enc_arm} rad): {:.3} of it\n{context}",
        cor_arm / enc_arm
    );
    let converged = poses
        .out()
        .iter()
        .filter(|l| l.starts_with("pose seq ") && l.contains(" status converged "))
        .count();
    assert!(
        converged >= 50,
        "{converged} of 100 poses from the dense fit\n{context}"
    );
    // The four columns: the votes correction and the dense fit run by the demo on the frames it
    // kept, beside the encoders and the set's tracked pose.
    let kept = report["method_frames"].as_u64().unwrap_or(0);
    assert!(kept >= 90, "the demo kept {kept} of 100 frames\n{report:#}");
    let m = &report["methods"]["arm_angles_rad"];
    for key in ["encoders", "votes", "dense", "tracked"] {
        assert!(m[key].as_f64().is_some(), "no {key} column: {m}");
    }
    // The demo's own dense fit, per frame without the tracking: about 0.42 of the encoders' arm
    // angle error here.
    let (enc_m, dense_m) = (
        m["encoders"].as_f64().unwrap(),
        m["dense"].as_f64().unwrap(),
    );
    eprintln!(
        "lockstep: the demo's dense fit, arm angles {:.3} of the encoders' error",
        dense_m / enc_m
    );
    assert!(
        dense_m <= 0.7 * enc_m,
        "the demo's dense fit is not within 0.7 of the encoders' arm angle error: {:.3} of it; {m}",
        dense_m / enc_m
    );
    assert!(
        demo.out()
            .iter()
            .any(|l| l.contains("(100 frames with truth;")),
        "every pose met its truth\n{context}"
    );
}

#[test]
fn lockstep_delivers_frame_0_without_a_start_delay() {
    let ns = Namespace::new("lockstep0");
    let dir = tempfile::tempdir().unwrap();
    let cfg = write_config(
        dir.path(),
        "lockstep.toml",
        ns.as_str(),
        &format!(
            "[source]\nkind = \"replay\"\ndata = {}\nlockstep = true\nframes = 5\n",
            q(dataset())
        ),
    );
    let mut poses = echo(ns.as_str(), "pose", &[]);
    let mut up = Proc::armpose("armpose up", &["up", "--config", cfg.to_str().unwrap()]);
    let done = poses.wait_for(Duration::from_secs(60), |p| {
        pose_seqs(&p.out()).contains(&4)
    });
    up.stop(Duration::from_secs(15));
    let seqs = pose_seqs(&poses.out());
    let context = format!("{}{}", poses.tail(), up.tail());
    assert!(done, "no pose of frame 4\n{context}");
    assert_eq!(seqs, vec![0, 1, 2, 3, 4], "{context}");
}

/// A copy of `from` whose ground truth is all wrong: joint angles, joint positions, the true
/// camera pose and every frame's label image (frame 0's for all). The depth and the encoders stay.
fn dataset_with_corrupted_truth(from: &Path, to: &Path) {
    copy_dir(from, to);
    let jsonl = to.join("frames.jsonl");
    let mut out = String::new();
    let mut first_labels: Option<PathBuf> = None;
    for line in std::fs::read_to_string(&jsonl).unwrap().lines() {
        let mut v: serde_json::Value = serde_json::from_str(line).unwrap();
        let t = &mut v["truth"];
        assert!(t.is_object(), "the test dataset has truth: {line}");
        for (_, a) in t["joint_angles"].as_object_mut().unwrap() {
            *a = (a.as_f64().unwrap() + 0.7).into();
        }
        for (_, p) in t["joint_positions"].as_object_mut().unwrap() {
            for c in p.as_array_mut().unwrap() {
                *c = (c.as_f64().unwrap() * 3.0 - 1.0).into();
            }
        }
        t["camera_pose"]["translation"] = serde_json::json!([5.0, -5.0, 9.0]);
        if let Some(l) = v["labels"].as_str() {
            let path = to.join(l);
            match &first_labels {
                None => first_labels = Some(path),
                Some(f) => {
                    std::fs::copy(f, &path).unwrap();
                }
            }
        }
        out.push_str(&v.to_string());
        out.push('\n');
    }
    assert!(first_labels.is_some(), "the test dataset has label images");
    std::fs::write(&jsonl, out).unwrap();
}

/// `armpose up` in lockstep gives, frame by frame, the poses that `armpose eval --sequence`
/// computes from the same dataset (the stages and the evaluation run one library), and the
/// stages never read the truth: the set replays a copy whose truth is corrupted. (Capture starts
/// once the other stages have subscribed, so that frame 0's depth reaches the kinematics stage.)
#[test]
fn lockstep_poses_are_eval_sequence_poses_and_no_stage_reads_the_truth() {
    const FRAMES: u64 = 40;
    let ns = Namespace::new("same_as_eval");
    let dir = tempfile::tempdir().unwrap();
    let corrupt = dir.path().join("corrupt");
    dataset_with_corrupted_truth(dataset(), &corrupt);
    let cfg = write_config(
        dir.path(),
        "lockstep.toml",
        ns.as_str(),
        &format!(
            "[source]\nkind = \"replay\"\ndata = {}\nlockstep = true\nframes = {FRAMES}\n\n\
             [stages.capture]\nexec = {}\n\n[stages.classify]\nthreads = 2\n",
            q(&corrupt),
            q(&delayed_capture(dir.path()))
        ),
    );
    let mut poses = echo(ns.as_str(), "pose", &["--json", "--seconds", "240"]);
    let mut up = Proc::armpose("armpose up", &["up", "--config", cfg.to_str().unwrap()]);
    let last = FRAMES - 1;
    let seq_of = |l: &str| -> Option<u64> {
        serde_json::from_str::<serde_json::Value>(l).ok()?["seq"].as_u64()
    };
    let done = poses.wait_for(Duration::from_secs(200), |p| {
        p.out().iter().any(|l| seq_of(l) == Some(last))
    });
    up.stop(Duration::from_secs(15));
    poses.stop(Duration::from_secs(5));
    let context = format!("{}{}", poses.tail(), up.tail());
    assert!(done, "no pose of frame {last}\n{context}");
    let live: std::collections::BTreeMap<u64, serde_json::Value> = poses
        .out()
        .iter()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .map(|v| (v["seq"].as_u64().unwrap(), v))
        .collect();

    // The evaluation, on the intact dataset, in one process.
    let out = dir.path().join("eval");
    let run = armpose(&[
        "eval",
        "--data",
        dataset().to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--sequence",
        "--frames",
        &FRAMES.to_string(),
        "--overlays",
        "0",
    ]);
    assert_success(&run, "armpose eval --sequence");
    let offline: Vec<serde_json::Value> = std::fs::read_to_string(out.join("poses.jsonl"))
        .expect("eval wrote poses.jsonl")
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(offline.len() as u64, FRAMES, "one line per frame");

    let status_of = |source: &str| match source {
        "dense" => "converged",
        "votes" => "estimates_only",
        _ => "encoders",
    };
    // Per frame: the largest joint difference and whether the status agrees; the first frame
    // that differs is the one to look at.
    let mut rows = Vec::new();
    for e in &offline {
        let seq = e["seq"].as_u64().unwrap();
        let p = live
            .get(&seq)
            .unwrap_or_else(|| panic!("no pose of frame {seq} on the pose topic\n{context}"));
        let (a, b) = (
            p["corrected"].as_array().unwrap(),
            e["tracked"].as_array().unwrap(),
        );
        assert_eq!(a.len(), b.len(), "frame {seq}: joint count");
        assert_eq!(p["encoders"], e["encoders"], "frame {seq}: the encoders");
        let d = a
            .iter()
            .zip(b)
            .map(|(x, y)| (x.as_f64().unwrap() - y.as_f64().unwrap()).abs())
            .fold(0.0f64, f64::max);
        let (live_status, eval_status) = (
            p["status"].as_str().unwrap().to_string(),
            status_of(e["tracked_source"].as_str().unwrap()),
        );
        rows.push((seq, d, live_status, eval_status, p.clone(), e.clone()));
    }
    let converged = rows.iter().filter(|r| r.2 == "converged").count();
    let worst = rows.iter().map(|r| r.1).fold(0.0f64, f64::max);
    eprintln!(
        "lockstep vs eval --sequence: {FRAMES} frames, {converged} converged, largest joint difference {worst:.3e} rad"
    );
    if let Some((seq, d, ls, es, p, e)) = rows.iter().find(|r| r.1 > 1e-9 || r.2 != r.3) {
        panic!(
            "the stage and eval first disagree at frame {seq}: {d:.3e} rad, status {ls} against {es}\n{p}\n{e}\n{context}"
        );
    }
    assert!(
        converged >= FRAMES as usize / 2,
        "{converged} of {FRAMES} frames converged"
    );
}
