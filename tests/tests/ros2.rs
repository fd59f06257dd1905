//! ROS 2 recordings in and out, checked with third-party tools: what `armpose export` writes is
//! read by two independent readers (`mcap-ros2-support` and `rosbags`), and recordings that
//! `mcap-ros2-support`'s writer made the way drivers record (or without what is needed) are
//! replayed or refused with an error that names what is wrong.

use std::path::Path;

use armpose_dataset::Dataset;
use armpose_e2e::{armpose, assert_success, bin, python_ros2_tools, ros2_recordings};

/// A small synthetic dataset of the default robot in `dir`.
fn dataset(dir: &Path, frames: u32) -> Dataset {
    let out = armpose(&[
        "synth",
        "--frames",
        &frames.to_string(),
        "--fps",
        "10",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert_success(&out, "armpose synth");
    Dataset::open(dir).unwrap()
}

fn export(data: &Path, out: &Path) {
    let run = armpose(&[
        "export",
        "--data",
        data.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_success(&run, "armpose export");
}

#[test]
fn an_exported_dataset_is_read_whole_by_two_independent_readers() {
    let dir = tempfile::tempdir().unwrap();
    let ds = dataset(&dir.path().join("ds"), 5);
    let file = dir.path().join("ds.mcap");
    export(&dir.path().join("ds"), &file);
    if !python_ros2_tools() {
        return;
    }
    let summary: serde_json::Value =
        serde_json::from_str(&ros2_recordings(&["read", file.to_str().unwrap()])).unwrap();
    assert_eq!(summary["profile"], "ros2");
    let want = [
        ("/armpose/depth/image", 5, "sensor_msgs/msg/Image"),
        (
            "/armpose/depth/camera_info",
            5,
            "sensor_msgs/msg/CameraInfo",
        ),
        ("/joint_states", 5, "sensor_msgs/msg/JointState"),
        ("/armpose/truth", 5, "std_msgs/msg/String"),
        ("/robot_description", 1, "std_msgs/msg/String"),
    ];
    for (topic, n, ty) in want {
        for reader in ["mcap_ros2", "rosbags"] {
            assert_eq!(summary[reader][topic], n, "{reader} {topic}: {summary}");
        }
        assert_eq!(summary["types"][topic], ty, "{topic}");
        assert_eq!(
            summary["encodings"][topic],
            serde_json::json!(["ros2msg", "cdr"])
        );
    }
    // Frame 0, as the dataset holds it.
    let f0 = ds.frame(0).unwrap();
    let img = &summary["first_image"]["/armpose/depth/image"];
    let sum: u64 = f0.depth_mm.iter().map(|&d| d as u64).sum();
    assert_eq!(img["sum"], sum, "{img}");
    assert_eq!(img["encoding"], "16UC1");
    assert_eq!(img["size"], serde_json::json!([640, 480]));
    assert_eq!(img["frame_id"], "camera_optical");
    let epoch = 1_700_000_000_000_000_000u64;
    let t0 = epoch + (f0.record.timestamp_s * 1e9).round() as u64;
    assert_eq!(img["stamp_ns"], t0);
    let js = &summary["first_joint_state"]["/joint_states"];
    let names: Vec<&str> = f0.record.encoders.keys().map(String::as_str).collect();
    assert_eq!(js["names"], serde_json::json!(names));
    assert_eq!(js["stamp_ns"], t0, "the encoders carry their frame's stamp");
    let k = &summary["camera_info"]["k"];
    assert_eq!(k[0], 580.0);
    assert_eq!(k[2], 320.0);
    let urdf = summary["robot_description_starts"].as_str().unwrap();
    assert!(
        urdf.starts_with("<?xml") || urdf.starts_with("<robot"),
        "{urdf}"
    );
}

/// `armpose stage capture --source mcap` on `file` for one frame: its exit code and standard
/// error.
fn capture_on(file: &Path) -> (Option<i32>, String) {
    capture_with(file, &["--frames", "1"])
}

/// `armpose stage capture --source mcap` on `file` with more options.
fn capture_with(file: &Path, options: &[&str]) -> (Option<i32>, String) {
    let ns = format!("ros2_{}", std::process::id());
    let mut args = vec![
        "stage",
        "capture",
        "--namespace",
        &ns,
        "--source",
        "mcap",
        "--data",
        file.to_str().unwrap(),
    ];
    args.extend_from_slice(options);
    let out = std::process::Command::new(bin("armpose"))
        .args(args)
        .output()
        .unwrap();
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn a_recording_that_lacks_what_a_frame_needs_is_refused_naming_it() {
    if !python_ros2_tools() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    dataset(&dir.path().join("ds"), 2);
    let file = dir.path().join("ds.mcap");
    export(&dir.path().join("ds"), &file);
    let variant = |name: &str, options: &[&str]| {
        let out = dir.path().join(name);
        let mut args = vec!["rewrite", file.to_str().unwrap(), out.to_str().unwrap()];
        args.extend_from_slice(options);
        ros2_recordings(&args);
        out
    };
    // A recording as a driver writes it replays (one frame published, exit 0), and loops at a
    // given rate ...
    let good = variant("good.mcap", &["--joint-rate", "500"]);
    let (code, err) = capture_on(&good);
    assert_eq!(code, Some(0), "{err}");
    let (code, err) = capture_with(&good, &["--loop", "--frames", "5", "--rate", "20"]);
    assert_eq!(code, Some(0), "{err}");
    assert!(err.contains("source ended after 5 frames"), "{err}");
    // ... one without the camera info, with colour on the depth topic, or whose joint states
    // name a joint the robot does not have (and lack the one it has) is a configuration error.
    for (name, options, needles) in [
        (
            "no-info.mcap",
            &["--drop", "camera_info"][..],
            &[
                "no camera info",
                "/camera/depth/image_rect_raw (sensor_msgs/msg/Image",
                "/arm/joint_states (sensor_msgs/msg/JointState",
            ][..],
        ),
        (
            "rgb.mcap",
            &["--depth-encoding", "rgb8"][..],
            &["/camera/depth/image_rect_raw", "\"rgb8\"", "16UC1"][..],
        ),
        (
            "renamed.mcap",
            &["--rename-joint", "left_j1=left_shoulder_yaw"][..],
            &["/arm/joint_states", "lack", "left_j1", "left_shoulder_yaw"][..],
        ),
    ] {
        let (code, err) = capture_on(&variant(name, options));
        assert_eq!(code, Some(2), "{name}: {err}");
        for n in needles {
            assert!(err.contains(n), "{name}: no {n:?} in\n{err}");
        }
    }
}

#[test]
fn synth_renders_for_the_camera_of_a_recording() {
    let dir = tempfile::tempdir().unwrap();
    dataset(&dir.path().join("ds"), 1);
    let file = dir.path().join("ds.mcap");
    export(&dir.path().join("ds"), &file);
    let out = dir.path().join("for-camera");
    let run = armpose(&[
        "synth",
        "--frames",
        "1",
        "--intrinsics-from",
        file.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_success(&run, "armpose synth --intrinsics-from");
    assert_eq!(
        Dataset::open(&out).unwrap().manifest().camera,
        armpose_robot::Intrinsics::xtion()
    );
    let run = armpose(&[
        "synth",
        "--frames",
        "1",
        "--intrinsics-from",
        dir.path().join("ds").to_str().unwrap(),
        "--out",
        dir.path().join("no").to_str().unwrap(),
    ]);
    assert!(!run.status.success());
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(err.contains("no .mcap file"), "{err}");
}

#[test]
fn an_external_cameras_pose_comes_from_the_recordings_transforms() {
    let dir = tempfile::tempdir().unwrap();
    let ds = dir.path().join("ds");
    let out = armpose(&[
        "synth",
        "--frames",
        "2",
        "--camera",
        "look-at:1.8,0.2,1.2:0,0,0.6",
        "--out",
        ds.to_str().unwrap(),
    ]);
    assert_success(&out, "armpose synth with an external camera");
    assert!(
        Dataset::open(&ds).unwrap().records()[0]
            .camera_pose
            .is_some()
    );
    let file = dir.path().join("ds.mcap");
    export(&ds, &file);
    // The images are in the external camera's frame, which only /tf places: the replay finds it.
    let (code, err) = capture_on(&file);
    assert_eq!(code, Some(0), "{err}");
    if !python_ros2_tools() {
        return;
    }
    let s: serde_json::Value =
        serde_json::from_str(&ros2_recordings(&["read", file.to_str().unwrap()])).unwrap();
    assert_eq!(
        s["first_image"]["/armpose/depth/image"]["frame_id"],
        "armpose_camera"
    );
    assert_eq!(s["first_tf"]["/tf"], serde_json::json!(["armpose_camera"]));
    assert_eq!(s["rosbags"]["/tf"], 2);
    // Written again without its transforms (the rewrite keeps only images and joint states), the
    // camera is nowhere: a clear error naming its frame.
    let bare = dir.path().join("bare.mcap");
    ros2_recordings(&["rewrite", file.to_str().unwrap(), bare.to_str().unwrap()]);
    let (code, err) = capture_on(&bare);
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("\"armpose_camera\", which is not on robot") && err.contains("/tf_static"),
        "{err}"
    );
}

#[test]
fn a_recording_cut_short_replays_the_images_before_the_cut() {
    let dir = tempfile::tempdir().unwrap();
    dataset(&dir.path().join("ds"), 4);
    let file = dir.path().join("ds.mcap");
    export(&dir.path().join("ds"), &file);
    // As if its recorder had been killed: no summary, the last chunk cut in the middle.
    let bytes = std::fs::read(&file).unwrap();
    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 4 / 5]).unwrap();
    let (code, err) = capture_with(&cut, &["--rate", "20"]);
    assert_eq!(code, Some(0), "{err}");
    assert!(
        err.contains("cut.mcap") && err.contains("depth images before it"),
        "{err}"
    );
    let played = err
        .split("source ended after ")
        .nth(1)
        .and_then(|r| r.split_whitespace().next())
        .and_then(|n| n.parse::<u32>().ok())
        .unwrap_or_else(|| panic!("no end line in\n{err}"));
    assert!(
        (1..4).contains(&played),
        "{played} of 4 frames played\n{err}"
    );
}
