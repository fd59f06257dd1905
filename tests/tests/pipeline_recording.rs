//! Recordings in and out of the service set: `armpose record` as a dataset and as MCAP, a
//! dataset exported as MCAP replaying to the same poses, `armpose view` to a Foxglove client, and
//! a recorder in the lockstep.
//!
//! The set runs as real processes (`armpose up` / `armpose demo`, or the stage binaries started
//! by hand) over real iceoryx2 shared memory. Every test works in a namespace of its own, so that
//! tests running at once never share a topic, and ends every process it started, also when an
//! assertion fails (see `armpose_e2e::pipeline`).

use std::path::{Path, PathBuf};
use std::time::Duration;

use armpose_e2e::pipeline::{
    Namespace, dataset, delayed_capture, echo, q, replay_capture, write_config,
};
use armpose_e2e::{Proc, armpose, assert_success};
use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;

/// `armpose record` turns what a pipeline's capture publishes into a dataset the replay reads:
/// each recorded frame is a source frame, bit for bit, in order, with its truth and timing.
#[test]
fn record_writes_what_capture_publishes_as_a_dataset() {
    use armpose_dataset::Dataset;
    let ns = Namespace::new("record");
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("recorded");
    let mut rec = Proc::armpose(
        "armpose record",
        &[
            "record",
            "--namespace",
            ns.as_str(),
            "--out",
            out.to_str().unwrap(),
            "--frames",
            "20",
            "--seconds",
            "120",
        ],
    );
    assert!(
        rec.wait_for(Duration::from_secs(20), |p| p.err_has("recording")),
        "record did not start\n{}",
        rec.tail()
    );
    std::thread::sleep(Duration::from_millis(300));
    let mut cap = replay_capture(ns.as_str(), &[]);
    let status = rec.wait_exit(Duration::from_secs(120));
    cap.stop(Duration::from_secs(5));
    let context = format!("{}{}", rec.tail(), cap.tail());
    assert!(
        status.is_some_and(|s| s.success()),
        "record: {status:?}\n{context}"
    );
    assert!(rec.err_has("recorded 20 frames"), "{context}");

    let src = Dataset::open(dataset()).unwrap();
    let got = Dataset::open(&out).unwrap_or_else(|e| panic!("{e}\n{context}"));
    assert_eq!(got.len(), 20, "{context}");
    let sources: Vec<_> = (0..src.len()).map(|i| src.frame(i).unwrap()).collect();
    let mut previous: Option<(usize, f64)> = None;
    for i in 0..got.len() {
        let f = got.frame(i).unwrap();
        let k = sources
            .iter()
            .position(|s| s.depth_mm == f.depth_mm)
            .unwrap_or_else(|| panic!("recorded frame {i} is no source frame\n{context}"));
        let truth = f.record.truth.as_ref().expect("recorded with truth");
        let src_truth = sources[k].record.truth.as_ref().unwrap();
        for (name, p) in &src_truth.joint_positions {
            let q = truth.joint_positions[name];
            let d = (0..3).map(|a| (p[a] - q[a]).powi(2)).sum::<f64>().sqrt();
            assert!(d < 1e-4, "frame {i} (source {k}): {name} moved {d} m");
        }
        if let Some((pk, pt)) = previous {
            assert_eq!(k, pk + 1, "recorded frame {i} is source {k} after {pk}");
            let dt = f.record.timestamp_s - pt;
            let src_dt = sources[k].record.timestamp_s - sources[pk].record.timestamp_s;
            assert!(
                (dt - src_dt).abs() < 0.03,
                "frame {i}: {dt} s after the last, source {src_dt} s"
            );
        }
        previous = Some((k, f.record.timestamp_s));
    }
}

/// `armpose ARGS` started as `name`, once its standard error says `ready`.
fn armpose_ready(name: &str, args: &[&str], ready: &str) -> Proc {
    let mut p = Proc::armpose(name, args);
    assert!(
        p.wait_for(Duration::from_secs(30), |p| p.err_has(ready)),
        "{name} did not start\n{}",
        p.tail()
    );
    p
}

/// A config of the set in `ns` replaying the test dataset at 5 Hz in a loop.
fn looping_replay_config(dir: &Path, ns: &str) -> PathBuf {
    write_config(
        dir,
        "replay.toml",
        ns,
        &format!(
            "[source]\nkind = \"replay\"\ndata = {}\nrate_hz = 5.0\nloop = true\n",
            q(dataset())
        ),
    )
}

/// The poses of a lockstep replay of `FRAMES` frames of `source` (a `[source]` table's body) by
/// the set in its own namespace `name`, by sequence number.
fn lockstep_poses(
    dir: &Path,
    name: &str,
    source: &str,
    frames: u64,
) -> std::collections::BTreeMap<u64, serde_json::Value> {
    let ns = Namespace::new(name);
    let cfg = write_config(
        dir,
        &format!("{name}.toml"),
        ns.as_str(),
        &format!(
            "[source]\n{source}\nlockstep = true\nframes = {frames}\n\n\
             [stages.capture]\nexec = {}\n\n[stages.classify]\nthreads = 2\n",
            q(&delayed_capture(dir))
        ),
    );
    let mut poses = echo(ns.as_str(), "pose", &["--json", "--seconds", "240"]);
    let mut up = Proc::armpose("armpose up", &["up", "--config", cfg.to_str().unwrap()]);
    let seq_of = |l: &str| -> Option<u64> {
        serde_json::from_str::<serde_json::Value>(l).ok()?["seq"].as_u64()
    };
    let done = poses.wait_for(Duration::from_secs(200), |p| {
        p.out().iter().any(|l| seq_of(l) == Some(frames - 1))
    });
    up.stop(Duration::from_secs(15));
    poses.stop(Duration::from_secs(5));
    assert!(
        done,
        "{name}: no pose of frame {}\n{}{}",
        frames - 1,
        poses.tail(),
        up.tail()
    );
    poses
        .out()
        .iter()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .map(|v| (v["seq"].as_u64().unwrap(), v))
        .collect()
}

/// The test dataset exported as a ROS 2 recording, and that recording written again by a
/// third-party writer the way drivers record (depth as 32FC1 metres with NaN for no return, joint
/// states at 500 Hz in another order than the URDF's, other topic names), replay through the set
/// in lockstep to the poses of the folder, frame by frame.
#[test]
fn a_dataset_exported_as_mcap_and_recorded_as_drivers_do_replays_to_the_same_poses() {
    const FRAMES: u64 = 12;
    let dir = tempfile::tempdir().unwrap();
    let exported = dir.path().join("export.mcap");
    let run = armpose(&[
        "export",
        "--data",
        dataset().to_str().unwrap(),
        "--out",
        exported.to_str().unwrap(),
    ]);
    assert_success(&run, "armpose export");
    let folder = lockstep_poses(
        dir.path(),
        "rt_folder",
        &format!("kind = \"replay\"\ndata = {}", q(dataset())),
        FRAMES,
    );
    // `echo pose` names the angles, from the robot topic.
    let robot = armpose_models::default_robot().unwrap();
    for p in folder.values() {
        assert_eq!(
            p["joint_names"],
            serde_json::json!(robot.actuated_names()),
            "{p}"
        );
    }
    let mut variants = vec![("export", exported.clone())];
    if armpose_e2e::python_ros2_tools() {
        let driver = dir.path().join("driver.mcap");
        armpose_e2e::ros2_recordings(&[
            "rewrite",
            exported.to_str().unwrap(),
            driver.to_str().unwrap(),
            "--float-depth",
            "--joint-rate",
            "500",
            "--shuffle-joints",
        ]);
        variants.push(("driver", driver));
    }
    for (name, file) in variants {
        let replayed = lockstep_poses(
            dir.path(),
            &format!("rt_{name}"),
            &format!("kind = \"mcap\"\ndata = {}", q(&file)),
            FRAMES,
        );
        for seq in 0..FRAMES {
            let (a, b) = (&folder[&seq], &replayed[&seq]);
            for key in ["corrected", "encoders"] {
                let (x, y) = (a[key].as_array().unwrap(), b[key].as_array().unwrap());
                assert_eq!(x.len(), y.len(), "{name} frame {seq}: {key}");
                for (u, v) in x.iter().zip(y) {
                    let (u, v) = (u.as_f64().unwrap(), v.as_f64().unwrap());
                    assert!(
                        (u - v).abs() <= 1e-9,
                        "{name} frame {seq}: {key} {u} vs the folder's {v}\n{a}\n{b}"
                    );
                }
            }
            assert_eq!(a["status"], b["status"], "{name} frame {seq}");
        }
    }
}

/// `armpose record --format mcap` writes what the set makes of each frame as a ROS 2 recording
/// that two independent readers decode whole: depth and camera info, labels in two views, the
/// joint estimates as spheres, the corrected pose and the encoders, `/tf` and the URDF.
#[test]
fn the_sets_output_recorded_as_mcap_is_read_whole_by_two_independent_readers() {
    let ns = Namespace::new("record_mcap");
    let dir = tempfile::tempdir().unwrap();
    let cfg = looping_replay_config(dir.path(), ns.as_str());
    let file = dir.path().join("out.mcap");
    let mut up = Proc::armpose("armpose up", &["up", "--config", cfg.to_str().unwrap()]);
    let rec = armpose(&[
        "record",
        "--format",
        "mcap",
        "--namespace",
        ns.as_str(),
        "--out",
        file.to_str().unwrap(),
        "--frames",
        "5",
        "--seconds",
        "180",
    ]);
    up.stop(Duration::from_secs(15));
    assert_success(&rec, "armpose record --format mcap");
    let said = String::from_utf8_lossy(&rec.stderr);
    assert!(said.contains("recorded 5 frames"), "{said}\n{}", up.tail());
    if !armpose_e2e::python_ros2_tools() {
        return;
    }
    let s: serde_json::Value = serde_json::from_str(&armpose_e2e::ros2_recordings(&[
        "read",
        file.to_str().unwrap(),
    ]))
    .unwrap();
    for topic in [
        "/armpose/depth/image",
        "/armpose/depth/camera_info",
        "/armpose/labels",
        "/armpose/labels/colour",
        "/armpose/joints",
        "/armpose/joint_states",
        "/joint_states",
        "/tf",
    ] {
        for reader in ["mcap_ros2", "rosbags"] {
            assert_eq!(s[reader][topic], 5, "{reader} {topic}: {s}");
        }
    }
    assert_eq!(s["mcap_ros2"]["/robot_description"], 1);
    let robot = armpose_models::default_robot().unwrap();
    let markers = &s["first_markers"]["/armpose/joints"];
    assert!(markers["count"].as_u64().unwrap() > 1, "{markers}");
    assert_eq!(
        markers["types"],
        serde_json::json!([2]),
        "spheres: {markers}"
    );
    let names: Vec<&str> = robot
        .actuated
        .iter()
        .map(|&j| robot.joints[j].name.as_str())
        .collect();
    assert_eq!(
        s["first_joint_state"]["/armpose/joint_states"]["names"],
        serde_json::json!(names)
    );
    let children = s["first_tf"]["/tf"].as_array().unwrap();
    assert!(
        children.iter().any(|c| c == "camera_optical"),
        "the camera is on the tree: {children:?}"
    );
    let labels = &s["first_image"]["/armpose/labels/colour"];
    assert_eq!(labels["encoding"], "rgb8");
    let depth = &s["first_image"]["/armpose/depth/image"];
    assert_eq!(depth["size"], serde_json::json!([640, 480]));
}

/// `armpose view` serves the set's frames to Foxglove: a WebSocket client subscribes to the
/// corrected pose and decodes it, with the robot's joint names.
#[test]
fn a_foxglove_client_of_the_view_decodes_the_corrected_pose() {
    if !armpose_e2e::python_ros2_tools() {
        return;
    }
    let ns = Namespace::new("view");
    let dir = tempfile::tempdir().unwrap();
    let cfg = looping_replay_config(dir.path(), ns.as_str());
    let mut up = Proc::armpose("armpose up", &["up", "--config", cfg.to_str().unwrap()]);
    let mut view = armpose_ready(
        "armpose view",
        &[
            "view",
            "--namespace",
            ns.as_str(),
            "--port",
            "0",
            "--seconds",
            "200",
        ],
        "ws://127.0.0.1:",
    );
    let port: String = view
        .err()
        .iter()
        .find_map(|l| l.split("ws://127.0.0.1:").nth(1))
        .and_then(|r| r.split_whitespace().next())
        .expect("a port")
        .to_string();
    let got = armpose_e2e::python_script("foxglove_client.py", &[&port, "150"]);
    view.stop(Duration::from_secs(10));
    up.stop(Duration::from_secs(15));
    let v: serde_json::Value = serde_json::from_str(&got).unwrap();
    let robot = armpose_models::default_robot().unwrap();
    let names: Vec<&str> = robot
        .actuated
        .iter()
        .map(|&j| robot.joints[j].name.as_str())
        .collect();
    assert_eq!(v["names"], serde_json::json!(names), "{v}");
    assert_eq!(v["positions"].as_array().unwrap().len(), names.len());
    assert_eq!(v["encoding"], "cdr");
    assert_eq!(v["schema_encoding"], "ros2msg");
    assert_eq!(
        v["stamp_ns"], v["log_time_ns"],
        "logged at the frame's sensor time"
    );
    for t in [
        "/armpose/depth/image",
        "/armpose/joints",
        "/tf",
        "/robot_description",
    ] {
        assert!(
            v["topics"].as_array().unwrap().iter().any(|x| x == t),
            "{t} not advertised: {v}"
        );
    }
}

/// With `lockstep_recorder`, a lockstep source waits for the recorder too: a recorder stopped for
/// two seconds in the middle (SIGSTOP) still writes every frame, none lost.
#[test]
fn a_recorder_in_the_lockstep_loses_no_frame_however_slowly_it_writes() {
    const FRAMES: u64 = 10;
    let ns = Namespace::new("record_lockstep");
    let dir = tempfile::tempdir().unwrap();
    let cfg = write_config(
        dir.path(),
        "lockstep.toml",
        ns.as_str(),
        &format!(
            "[source]\nkind = \"replay\"\ndata = {}\nlockstep = true\nlockstep_recorder = true\n\
             frames = {FRAMES}\n\n[stages.capture]\nexec = {}\n",
            q(dataset()),
            q(&delayed_capture(dir.path()))
        ),
    );
    let file = dir.path().join("lockstep.mcap");
    let mut rec = armpose_ready(
        "armpose record",
        &[
            "record",
            "--format",
            "mcap",
            "--namespace",
            ns.as_str(),
            "--out",
            file.to_str().unwrap(),
            "--frames",
            &FRAMES.to_string(),
            "--seconds",
            "200",
        ],
        "recording",
    );
    let mut up = Proc::armpose("armpose up", &["up", "--config", cfg.to_str().unwrap()]);
    // Once a few frames are through, the recorder stops for two seconds.
    let mut poses = echo(ns.as_str(), "pose", &["--seconds", "200"]);
    assert!(
        poses.wait_for(Duration::from_secs(120), |p| p.out().len() >= 3),
        "no poses\n{}{}",
        poses.tail(),
        up.tail()
    );
    kill(Pid::from_raw(rec.pid()), Signal::SIGSTOP).unwrap();
    std::thread::sleep(Duration::from_secs(2));
    kill(Pid::from_raw(rec.pid()), Signal::SIGCONT).unwrap();
    let finished = rec.wait_for(Duration::from_secs(120), |p| p.err_has("recorded "));
    up.stop(Duration::from_secs(15));
    poses.stop(Duration::from_secs(5));
    let context = format!("{}{}", rec.tail(), up.tail());
    assert!(finished, "the recorder did not finish\n{context}");
    assert!(
        rec.err_has(&format!("recorded {FRAMES} frames")),
        "frames were lost\n{context}"
    );
    assert!(
        !up.err_has("recorder's acknowledgement"),
        "the source did not wait for the recorder\n{context}"
    );
}
