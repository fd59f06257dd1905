//! The set on a live ROS 2 graph (DDS), against an independent DDS implementation: a Cyclone DDS
//! peer (tests/python/dds_peer.py) plays a camera driver and an arm driver from a recording, the
//! set runs with `--source ros2` and `[ros2] publish = true`, and the peer takes the corrected
//! pose back from `/armpose/joint_states`. Each test runs in a network namespace of its own
//! (loopback only, unicast only), so that nothing it sends leaves the machine.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;
use std::process::Command;
use std::time::Duration;

use armpose_e2e::live::{FPS, peer, sequence};
use armpose_e2e::netns::{CYCLONEDDS_URI, in_private_network};
use armpose_e2e::pipeline::{Namespace, write_config};
use armpose_e2e::{Proc, python_cyclonedds};

/// Images per run: 5 s of a camera.
const FRAMES: usize = 150;
/// The arm joints whose errors are pooled.
const ARM: [&str; 14] = [
    "left_j1", "left_j2", "left_j3", "left_j4", "left_j5", "left_j6", "left_j7", "right_j1",
    "right_j2", "right_j3", "right_j4", "right_j5", "right_j6", "right_j7",
];

fn s(p: &Path) -> &str {
    p.to_str().expect("a UTF-8 path")
}

/// Per frame of the dataset, by its image's stamp in the recording: the true and the encoders'
/// arm joint angles.
type Angles = BTreeMap<u64, (Vec<f64>, Vec<f64>)>;

fn truth_of(ds: &Path) -> Angles {
    let text = std::fs::read_to_string(ds.join("frames.jsonl")).unwrap();
    text.lines()
        .map(|l| {
            let v: serde_json::Value = serde_json::from_str(l).unwrap();
            let t = v["timestamp_s"].as_f64().unwrap();
            let stamp = 1_700_000_000_000_000_000u64 + (t * 1e9).round() as u64;
            let of = |m: &serde_json::Value| -> Vec<f64> {
                ARM.iter().map(|j| m[*j].as_f64().unwrap()).collect()
            };
            (stamp, (of(&v["truth"]["joint_angles"]), of(&v["encoders"])))
        })
        .collect()
}

/// The poses the peer took from `/armpose/joint_states`: per image stamp, the arm's angles in
/// [`ARM`]'s order; asserts each names the robot's joints.
fn poses_of(listened: &Path) -> BTreeMap<u64, Vec<f64>> {
    let text = std::fs::read_to_string(listened).unwrap_or_default();
    let mut out = BTreeMap::new();
    for l in text.lines() {
        let v: serde_json::Value = serde_json::from_str(l).unwrap();
        if v["topic"] != "/armpose/joint_states" {
            continue;
        }
        let names: Vec<&str> = v["names"]
            .as_array()
            .unwrap()
            .iter()
            .map(|n| n.as_str().unwrap())
            .collect();
        let pos = v["position"].as_array().unwrap();
        let by_name: BTreeMap<&str, f64> = names
            .iter()
            .zip(pos)
            .map(|(n, p)| (*n, p.as_f64().unwrap()))
            .collect();
        for j in ARM {
            assert!(
                by_name.contains_key(j),
                "a pose without joint {j}: {names:?}"
            );
        }
        out.insert(
            v["stamp_ns"].as_u64().unwrap(),
            ARM.iter().map(|j| by_name[j]).collect(),
        );
    }
    out
}

/// The median of every arm joint's angle error, degrees, over the frames `on`.
fn median_error_deg(angles: &BTreeMap<u64, Vec<f64>>, truth: &Angles, on: &BTreeSet<u64>) -> f64 {
    let mut e: Vec<f64> = on
        .iter()
        .flat_map(|t| {
            let (true_q, _) = &truth[t];
            angles[t]
                .iter()
                .zip(true_q)
                .map(|(a, b)| (a - b).abs().to_degrees())
                .collect::<Vec<_>>()
        })
        .collect();
    assert!(!e.is_empty(), "no frame to score");
    e.sort_by(f64::total_cmp);
    let n = e.len();
    if n % 2 == 1 {
        e[n / 2]
    } else {
        0.5 * (e[n / 2 - 1] + e[n / 2])
    }
}

/// One run of the set with `source` (a `[source]` table) and the bridge, while the peer listens
/// on `/armpose/joint_states` and, for a live source, `drive` plays the recording; the poses it
/// took and the set's log.
fn run_set(
    dir: &Path,
    name: &str,
    source: &str,
    drive: Option<&[&str]>,
) -> (BTreeMap<u64, Vec<f64>>, Vec<String>) {
    let (poses, log, _) = run_set_on(dir, name, source, drive, &["/armpose/joint_states"]);
    (poses, log)
}

/// [`run_set`], the peer listening on `topics`; also every message the peer took, as the JSON
/// lines it wrote.
fn run_set_on(
    dir: &Path,
    name: &str,
    source: &str,
    drive: Option<&[&str]>,
    topics: &[&str],
) -> (BTreeMap<u64, Vec<f64>>, Vec<String>, Vec<serde_json::Value>) {
    let ns = Namespace::new(name);
    let cfg = write_config(
        dir,
        &format!("{name}.toml"),
        ns.as_str(),
        &format!(
            "{source}\n[ros2]\ninterfaces = [\"127.0.0.1\"]\npublish = true\n\n\
             [stages.classify]\nargs = [\"--stride\", \"2\", \"--max-stride\", \"4\", \"--budget-ms\", \"25\"]\n"
        ),
    );
    let listened = dir.join(format!("{name}.jsonl"));
    let mut listener = Proc::spawn(
        "the peer's listener",
        Command::new("python3")
            .env("CYCLONEDDS_URI", CYCLONEDDS_URI)
            .arg(peer())
            .args(["listen", s(&listened), "--seconds", "120", "--idle", "6"])
            .args(topics.iter().flat_map(|t| ["--topic", t])),
    );
    let mut up = Proc::armpose("armpose up", &["up", "--config", s(&cfg)]);
    if let Some(args) = drive {
        let out = Command::new("python3")
            .env("CYCLONEDDS_URI", CYCLONEDDS_URI)
            .arg(peer())
            .arg("drive")
            .args(args)
            .output()
            .expect("running the driver peer");
        assert!(
            out.status.success(),
            "the driver peer failed: {}\n{}\nthe set: {}",
            out.status,
            String::from_utf8_lossy(&out.stderr),
            up.tail()
        );
    }
    let ended = listener.wait_exit(Duration::from_secs(150));
    let log = up.err();
    up.stop(Duration::from_secs(10));
    assert!(
        ended.is_some(),
        "the listener did not end: {}",
        listener.tail()
    );
    let messages = std::fs::read_to_string(&listened)
        .unwrap_or_default()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    (poses_of(&listened), log, messages)
}

/// What the bridge publishes on the graph.
const CHANNELS: [&str; 9] = [
    "/armpose/joint_states",
    "/armpose/encoder_joint_states",
    "/armpose/markers",
    "/armpose/labels/image",
    "/armpose/labels/colour",
    "/armpose/depth/image",
    "/armpose/depth/camera_info",
    "/tf",
    "/armpose/robot_description",
];

/// Every channel of the bridge reached the peer and decoded there as its ROS 2 type, each
/// frame's messages stamped with a posed image's stamp.
fn every_channel_decodes(messages: &[serde_json::Value], poses: &BTreeMap<u64, Vec<f64>>) {
    let on = |t: &str| -> Vec<&serde_json::Value> {
        messages.iter().filter(|m| m["topic"] == t).collect()
    };
    for t in CHANNELS {
        assert!(!on(t).is_empty(), "nothing arrived on {t}");
    }
    let posed: BTreeSet<u64> = poses.keys().copied().collect();
    for t in [
        "/armpose/encoder_joint_states",
        "/armpose/depth/image",
        "/armpose/labels/image",
    ] {
        let stamps: BTreeSet<u64> = on(t)
            .iter()
            .filter_map(|m| m["stamp_ns"].as_u64())
            .collect();
        assert!(stamps.is_subset(&posed), "{t}: stamps of no posed image");
    }
    let mono = on("/armpose/labels/image")[0];
    assert_eq!(mono["encoding"], "mono8", "{mono}");
    assert_eq!(on("/armpose/labels/colour")[0]["encoding"], "rgb8");
    let depth = on("/armpose/depth/image")[0];
    assert_eq!(depth["encoding"], "16UC1", "{depth}");
    assert_eq!(depth["bytes"], 640 * 480 * 2, "{depth}");
    let info = on("/armpose/depth/camera_info")[0];
    assert_eq!(info["size"], serde_json::json!([640, 480]), "{info}");
    assert!(
        on("/armpose/markers")
            .iter()
            .any(|m| m["types"].as_array().unwrap().contains(&2.into())),
        "no sphere among the joint estimates' markers"
    );
    let tf = on("/tf")[0];
    assert!(
        tf["frames"]
            .as_array()
            .unwrap()
            .iter()
            .all(|f| f.as_str().unwrap().starts_with("armpose/")),
        "the corrected robot's frames are not under armpose/: {tf}"
    );
    let description = on("/armpose/robot_description")[0]["starts"]
        .as_str()
        .unwrap()
        .to_string();
    assert!(
        description.starts_with("<?xml") || description.starts_with("<robot"),
        "{description}"
    );
}

#[test]
fn a_live_graph_gets_a_pose_for_every_image_and_as_good_as_its_recording() {
    if !in_private_network("a_live_graph_gets_a_pose_for_every_image_and_as_good_as_its_recording")
        || !python_cyclonedds()
    {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let (ds, mcap) = sequence(dir.path(), FRAMES);
    let truth = truth_of(&ds);
    let all: BTreeSet<u64> = truth.keys().copied().collect();
    let drive = |encoding: &'static str| {
        vec![
            s(&mcap).to_string(),
            "--rate".into(),
            FPS.into(),
            "--encoding".into(),
            encoding.into(),
            "--joint-factor".into(),
            "5".into(),
            "--shuffle".into(),
            "--settle".into(),
            "4".into(),
        ]
    };
    let mut runs = Vec::new();
    for (name, encoding) in [("live16", "16UC1"), ("live32", "32FC1")] {
        let args = drive(encoding);
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        // The first run takes every channel the bridge publishes.
        let topics: &[&str] = if name == "live16" {
            &CHANNELS
        } else {
            &CHANNELS[..1]
        };
        let (poses, log, messages) = run_set_on(
            dir.path(),
            name,
            "[source]\nkind = \"ros2\"\n",
            Some(&args),
            topics,
        );
        if name == "live16" {
            every_channel_decodes(&messages, &poses);
        }
        let posed: BTreeSet<u64> = poses.keys().copied().collect();
        let share = posed.intersection(&all).count() as f64 / all.len() as f64;
        eprintln!("{name}: {} of {} images posed", posed.len(), all.len());
        assert!(
            posed.is_subset(&all),
            "{name}: poses stamped with no image's stamp"
        );
        assert!(
            share >= 0.95,
            "{name}: only {:.0} % of the images got a pose\n{}",
            100.0 * share,
            log.join("\n")
        );
        runs.push((name, poses));
    }
    // The same recording replayed at the same rate through the same bridge.
    let replay = format!(
        "[source]\nkind = \"mcap\"\ndata = \"{}\"\nrate_hz = {FPS}\n",
        s(&mcap)
    );
    let (replayed, log) = run_set(dir.path(), "replay", &replay, None);
    assert!(
        replayed.len() * 2 >= all.len(),
        "the replay posed {} of {} images\n{}",
        replayed.len(),
        all.len(),
        log.join("\n")
    );
    let encoders: BTreeMap<u64, Vec<f64>> =
        truth.iter().map(|(t, (_, e))| (*t, e.clone())).collect();
    for (name, poses) in &runs {
        let both: BTreeSet<u64> = poses
            .keys()
            .filter(|t| replayed.contains_key(t))
            .copied()
            .collect();
        assert!(
            both.len() * 2 >= all.len(),
            "{name}: {} frames in common",
            both.len()
        );
        let live = median_error_deg(poses, &truth, &both);
        let rec = median_error_deg(&replayed, &truth, &both);
        let enc = median_error_deg(&encoders, &truth, &both);
        eprintln!(
            "{name}: arm median error live {live:.3} deg, replay {rec:.3}, encoders {enc:.3}"
        );
        assert!(
            (live - rec).abs() <= 0.2,
            "{name}: live {live:.3} deg against the recording's {rec:.3}"
        );
        assert!(
            live < 0.5 * enc && rec < 0.5 * enc,
            "{name}: live {live:.3} and replay {rec:.3} deg are not half the encoders' {enc:.3}"
        );
    }
}

/// Runs the driver peer with `args` to its end; its standard error.
fn drive_once(args: &[&str]) -> String {
    let out = Command::new("python3")
        .env("CYCLONEDDS_URI", CYCLONEDDS_URI)
        .arg(peer())
        .arg("drive")
        .args(args)
        .output()
        .expect("running the driver peer");
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "the driver peer failed: {err}");
    err
}

#[test]
fn drivers_that_are_late_stop_come_back_or_send_what_the_robot_cannot_use_never_stop_the_set() {
    let name =
        "drivers_that_are_late_stop_come_back_or_send_what_the_robot_cannot_use_never_stop_the_set";
    if !in_private_network(name) || !python_cyclonedds() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let (_ds, mcap) = sequence(dir.path(), 60);
    let ns = Namespace::new("drivers");
    let cfg = write_config(
        dir.path(),
        "drivers.toml",
        ns.as_str(),
        "[source]\nkind = \"ros2\"\n[ros2]\ninterfaces = [\"127.0.0.1\"]\npublish = true\n\n\
         [stages.classify]\nargs = [\"--stride\", \"2\"]\n",
    );
    let listened = dir.path().join("drivers.jsonl");
    let mut listener = Proc::spawn(
        "the peer's listener",
        Command::new("python3")
            .env("CYCLONEDDS_URI", CYCLONEDDS_URI)
            .arg(peer())
            .args(["listen", s(&listened), "--seconds", "150"]),
    );
    let mut up = Proc::armpose("armpose up", &["up", "--config", s(&cfg)]);
    // No driver yet: the set starts and says what it waits for.
    assert!(
        up.wait_for(Duration::from_secs(60), |p| p
            .err_has("waiting for a sensor_msgs/msg/Image topic")
            && p.err_has("on domain 0")),
        "the set did not say what it waits for:\n{}",
        up.tail()
    );
    let frames = |n: usize| n.to_string();
    let base = |n: usize, extra: &[&str]| -> Vec<String> {
        let mut a: Vec<String> = [
            s(&mcap),
            "--rate",
            FPS,
            "--frames",
            &frames(n),
            "--settle",
            "3",
        ]
        .iter()
        .map(|x| x.to_string())
        .collect();
        a.extend(extra.iter().map(|x| x.to_string()));
        a
    };
    let run = |args: Vec<String>| {
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        drive_once(&args)
    };
    // A driver, then gone: the set keeps running and says so.
    run(base(60, &[]));
    assert!(
        up.wait_for(Duration::from_secs(20), |p| p.err_has("has gone")),
        "the set did not say that the driver has gone:\n{}",
        up.tail()
    );
    assert!(up.running(), "the set ended when its driver did");
    // Back, with the same stamps again (a driver restart): the poses resume within a second of
    // its first image.
    let sent = dir.path().join("sent.jsonl");
    let back = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_nanos() as u64;
    run(base(60, &["--sent", s(&sent)]));
    let first_sent = std::fs::read_to_string(&sent)
        .unwrap()
        .lines()
        .next()
        .map(|l| {
            serde_json::from_str::<serde_json::Value>(l).unwrap()["sent_ns"]
                .as_u64()
                .unwrap()
        })
        .unwrap();
    // What the robot cannot use: an encoding no depth camera sends, joint states without a
    // joint the robot needs.
    run(base(20, &["--encoding-override", "rgb8"]));
    run(base(20, &["--drop-joint", "left_j3"]));
    std::thread::sleep(Duration::from_secs(2));
    let log = up.err();
    assert!(
        up.running(),
        "the set ended on bad input:\n{}",
        log.join("\n")
    );
    up.stop(Duration::from_secs(10));
    listener.signal(nix::sys::signal::Signal::SIGTERM);
    listener.wait_exit(Duration::from_secs(10));
    let joined = log.join("\n");
    for (what, needle) in [
        ("stamps that went back", "stamps went back"),
        ("the wrong encoding", "rgb8"),
        ("the joint the readings lack", "left_j3"),
    ] {
        assert!(joined.contains(needle), "no line on {what}:\n{joined}");
    }
    assert!(
        !joined.contains("restarting in"),
        "a stage was restarted:\n{joined}"
    );
    let resumed = std::fs::read_to_string(&listened)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
        .filter_map(|m| m["received_ns"].as_u64())
        .filter(|&t| t > back && t >= first_sent)
        .min()
        .expect("no pose after the driver came back");
    let after_ms = (resumed - first_sent) as f64 / 1e6;
    eprintln!("poses resumed {after_ms:.0} ms after the driver's first image");
    assert!(
        after_ms < 1000.0,
        "poses resumed {after_ms:.0} ms after the driver came back"
    );
}
