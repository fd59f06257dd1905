//! The service set under load: a subscriber that stops reading does not hold capture back,
//! classify coarsens its stride while frames take longer than its budget, and frames larger than
//! VGA are classified and published whole.
//!
//! The set runs as real processes (`armpose up` / `armpose demo`, or the stage binaries started
//! by hand) over real iceoryx2 shared memory. Every test works in a namespace of its own, so that
//! tests running at once never share a topic, and ends every process it started, also when an
//! assertion fails (see `armpose_e2e::pipeline`).

use std::collections::BTreeSet;
use std::time::{Duration, Instant};

use armpose_e2e::pipeline::{
    Namespace, echo, pose_seqs, proc_state, replay_capture, stage,
    still_running_then_stopped_cleanly,
};
use armpose_e2e::{Proc, armpose, assert_success};
use nix::sys::signal::Signal;

#[test]
fn a_subscriber_that_stops_reading_does_not_hold_capture_back() {
    let ns = Namespace::new("stalled");
    let ns = ns.as_str();
    // A subscriber of the depth topic that never reads again.
    let stalled = echo(ns, "depth", &[]);
    stalled.signal(Signal::SIGSTOP);
    std::thread::sleep(Duration::from_millis(200));
    assert_eq!(proc_state(stalled.pid()), Some('T'));

    let mut kinematics = stage(ns, "kinematics", &[]);
    let mut vote = stage(ns, "vote", &[]);
    // Stride 2: classify keeps up with 10 frames/s even on a busy machine.
    let mut classify = stage(ns, "classify", &["--threads", "2", "--stride", "2"]);
    // Each stage logs its first status line from inside its wait loop: it has subscribed.
    for (p, line) in [
        (&mut kinematics, "corrected 0 frames"),
        (&mut vote, "estimated 0 frames"),
        (&mut classify, "classified 0 frames"),
    ] {
        assert!(
            p.wait_for(Duration::from_secs(30), |p| p.err_has(line)),
            "{} not ready\n{}",
            p.what(),
            p.tail()
        );
    }
    let mut poses = echo(ns, "pose", &["--seconds", "240"]);
    let t0 = Instant::now();
    let mut capture = replay_capture(ns, &["--rate", "10"]);
    let status = capture.wait_exit(Duration::from_secs(90));
    let took = t0.elapsed();
    let last = poses.wait_for(Duration::from_secs(20), |p| {
        pose_seqs(&p.out()).contains(&99)
    });
    let seqs: BTreeSet<u64> = pose_seqs(&poses.out()).into_iter().collect();
    let context = [&capture, &poses, &classify, &vote, &kinematics, &stalled]
        .iter()
        .map(|p| p.tail())
        .collect::<String>();
    assert!(
        status.is_some_and(|s| s.success()),
        "capture did not end cleanly within 90 s\n{context}"
    );
    assert!(
        capture.err_has("source ended after 100 frames"),
        "{context}"
    );
    // 100 frames at 10 Hz: 10 s, plus the start.
    assert!(
        took < Duration::from_secs(30),
        "capture took {took:?} for 100 frames at 10 Hz\n{context}"
    );
    assert!(last, "the last frame's pose did not arrive\n{context}");
    assert!(
        seqs.len() >= 90,
        "only {} of 100 frames reached the pose topic: {seqs:?}\n{context}",
        seqs.len()
    );
    eprintln!(
        "stalled subscriber: capture published 100 frames in {:.1} s, {} poses",
        took.as_secs_f64(),
        seqs.len()
    );
    // The stalled subscriber is still there, and still has not read.
    assert_eq!(proc_state(stalled.pid()), Some('T'), "{context}");
    assert!(stalled.out().len() <= 1, "{context}");
}

/// The strides of `armpose echo labels` lines ("labels seq N WxH stride S ...").
fn label_strides(lines: &[String]) -> Vec<u32> {
    lines
        .iter()
        .filter_map(|l| {
            let rest = l.strip_prefix("labels seq ")?;
            rest.split(" stride ")
                .nth(1)?
                .split(' ')
                .next()?
                .parse()
                .ok()
        })
        .collect()
}

#[test]
fn classify_coarsens_its_stride_while_frames_take_longer_than_the_budget() {
    let ns = Namespace::new("stride");
    let ns = ns.as_str();
    let mut labels = echo(ns, "labels", &["--seconds", "240"]);
    let capture = replay_capture(ns, &["--rate", "10", "--loop"]);
    // No frame fits in 10 us: the step grows one at a time to the coarsest and stays there.
    let classify = stage(
        ns,
        "classify",
        &["--stride", "1", "--max-stride", "3", "--budget-ms", "0.01"],
    );
    let ok = labels.wait_for(Duration::from_secs(90), |p| {
        label_strides(&p.out()).iter().filter(|&&s| s == 3).count() >= 5
    });
    let context = || {
        [&labels, &capture, &classify]
            .iter()
            .map(|p| p.tail())
            .collect::<String>()
    };
    assert!(
        ok,
        "no 5 label grids at stride 3 within 90 s\n{}",
        context()
    );
    let strides = label_strides(&labels.out());
    assert!(
        strides.windows(2).all(|w| w[1] == w[0] || w[1] == w[0] + 1),
        "the stride moved by more than one step, or back: {strides:?}"
    );
    assert_eq!(strides.first(), Some(&1), "{strides:?}");
    assert!(strides.contains(&2), "{strides:?}");
    assert!(
        classify.err_has("stride 1 -> 2") && classify.err_has("stride 2 -> 3"),
        "{}",
        classify.tail()
    );
    still_running_then_stopped_cleanly(vec![capture, classify]);
}

#[test]
fn frames_larger_than_vga_are_classified_and_their_labels_published_whole() {
    let ns = Namespace::new("bigframes");
    let ns = ns.as_str();
    let dir = tempfile::tempdir().unwrap();
    let big = dir.path().join("big");
    let made = armpose(&[
        "synth",
        "--frames",
        "3",
        "--fps",
        "5",
        "--size",
        "1280",
        "960",
        "--out",
        big.to_str().unwrap(),
    ]);
    assert_success(&made, "armpose synth --size 1280 960");
    // The shipped forest was trained for 640 x 480 and refuses these frames: a small forest for
    // this camera.
    let forest = dir.path().join("big.forest");
    let trained = armpose(&[
        "train",
        "--data",
        big.to_str().unwrap(),
        "--out",
        forest.to_str().unwrap(),
        "--trees",
        "1",
        "--max-depth",
        "8",
        "--fg-pixels",
        "300",
        "--bg-pixels",
        "300",
    ]);
    assert_success(&trained, "armpose train on the 1280 x 960 frames");
    let mut labels = echo(ns, "labels", &["--seconds", "240"]);
    let data = big.to_str().unwrap();
    let capture = stage(
        ns,
        "capture",
        &[
            "--source", "replay", "--data", data, "--rate", "2", "--loop",
        ],
    );
    // Every pixel: a 1280 x 960 grid is four times what the labels topic is first made for.
    let classify = stage(
        ns,
        "classify",
        &[
            "--stride",
            "1",
            "--threads",
            "2",
            "--forest",
            forest.to_str().unwrap(),
        ],
    );
    let whole = |p: &Proc| {
        p.out()
            .iter()
            .filter(|l| l.starts_with("labels seq ") && l.contains(" 1280x960 stride 1 "))
            .count()
    };
    let ok = labels.wait_for(Duration::from_secs(120), |p| whole(p) >= 3);
    let context = || {
        [&labels, &capture, &classify]
            .iter()
            .map(|p| p.tail())
            .collect::<String>()
    };
    assert!(
        ok,
        "no 3 whole 1280x960 label grids within 120 s\n{}",
        context()
    );
    still_running_then_stopped_cleanly(vec![capture, classify]);
}
