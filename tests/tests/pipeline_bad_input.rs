//! Bad input to the service set: a corrupt frame file, another robot's frames, depth frames that
//! are no camera's and an encoder reading that is not a number are each logged, naming what is
//! wrong, and skipped; the stages go on.
//!
//! The set runs as real processes (`armpose up` / `armpose demo`, or the stage binaries started
//! by hand) over real iceoryx2 shared memory. Every test works in a namespace of its own, so that
//! tests running at once never share a topic, and ends every process it started, also when an
//! assertion fails (see `armpose_e2e::pipeline`).

use std::time::Duration;

use armpose_e2e::Proc;
use armpose_e2e::pipeline::{
    Namespace, copy_dir, dataset, echo, other_robot_dataset, pose_seqs, q, replay_capture, stage,
    started_pids, still_running_then_stopped_cleanly, write_config,
};

#[test]
fn a_corrupt_frame_is_logged_with_its_file_and_the_others_go_on() {
    let ns = Namespace::new("corrupt");
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("bad");
    copy_dir(dataset(), &data);
    let corrupt = data.join("depth/000010.png");
    std::fs::write(
        &corrupt,
        b"this is not a PNG, just garbage bytes\x00\xff\x13",
    )
    .unwrap();
    let cfg = write_config(
        dir.path(),
        "corrupt.toml",
        ns.as_str(),
        &format!(
            "[source]\nkind = \"replay\"\ndata = {}\nlockstep = true\nframes = 40\n\n\
             [stages.classify]\nthreads = 2\n",
            q(&data)
        ),
    );
    let mut poses = echo(ns.as_str(), "pose", &["--seconds", "240"]);
    let mut up = Proc::armpose("armpose up", &["up", "--config", cfg.to_str().unwrap()]);
    // 40 frames published (the corrupt one skipped, the frames numbered as published), each once
    // the pose of the one before it is out (lockstep: however slowly a busy machine classifies,
    // no frame is dropped): seq 39 is the last.
    let done = poses.wait_for(Duration::from_secs(90), |p| {
        pose_seqs(&p.out()).contains(&39)
    });
    let finished = up.wait_for(Duration::from_secs(10), |u| u.err_has("capture finished"));
    let status = up.stop(Duration::from_secs(30));
    poses.stop(Duration::from_secs(5));
    let context = format!("{}{}", up.tail(), poses.tail());
    assert!(done, "no pose of the last frame (seq 39)\n{context}");
    let err = up.err();
    let line = err
        .iter()
        .find(|l| l.contains(corrupt.to_str().unwrap()))
        .unwrap_or_else(|| panic!("no log line names {}\n{context}", corrupt.display()));
    assert!(
        line.contains("ERROR") && line.contains("corrupt PNG"),
        "{line}"
    );
    assert_eq!(
        err.iter().filter(|l| l.contains("000010.png")).count(),
        1,
        "{context}"
    );
    let seqs = pose_seqs(&poses.out());
    assert_eq!(
        seqs,
        (0..40).collect::<Vec<u64>>(),
        "every frame published\n{context}"
    );
    // Capture went on: neither restarted nor failed.
    assert!(finished, "capture did not finish\n{context}");
    assert_eq!(started_pids(&err, "capture").len(), 1, "{context}");
    assert!(status.success(), "armpose up: {status}\n{context}");
}

/// A stray source publishing another robot's frames into the set's namespace: the stages log
/// it, naming both robots, skip those frames and go on, so the right source's frames still
/// become poses, with no stage restarted.
#[test]
fn another_robots_frames_are_skipped_and_the_stages_go_on() {
    let ns = Namespace::new("stray");
    let ns = ns.as_str();
    let dir = tempfile::tempdir().unwrap();
    other_robot_dataset(dir.path());
    let p = |name: &str| dir.path().join(name).to_str().unwrap().to_string();
    let mut poses = echo(ns, "pose", &["--seconds", "240"]);
    let mut classify = stage(ns, "classify", &["--threads", "2"]);
    let mut vote = stage(ns, "vote", &[]);
    let mut kinematics = stage(ns, "kinematics", &[]);
    std::thread::sleep(Duration::from_millis(1500));
    let mut stray = stage(
        ns,
        "capture",
        &[
            "--robot",
            &p("simple_arm.urdf"),
            "--source",
            "replay",
            "--data",
            &p("simple"),
            "--rate",
            "10",
            "--frames",
            "30",
            "--loop",
        ],
    );
    let context = |ps: &[&Proc]| ps.iter().map(|p| p.tail()).collect::<String>();
    let seen = classify.wait_for(Duration::from_secs(30), |c| c.err_has("another robot"));
    let stray_done = stray.wait_for(Duration::from_secs(30), |s| s.err_has("source ended"));
    assert!(
        seen && stray_done,
        "{}",
        context(&[&classify, &stray, &kinematics])
    );
    std::thread::sleep(Duration::from_millis(500));
    // Named: the frame, the robot this stage runs; one line, then repeats held back.
    let lines: Vec<String> = classify
        .err()
        .into_iter()
        .filter(|l| l.contains("another robot"))
        .collect();
    assert!(
        lines[0].contains("ERROR")
            && lines[0].contains("depth frame")
            && lines[0].contains("dual_wam"),
        "{lines:?}"
    );
    assert!(
        lines.len() < 10,
        "30 stray frames, {} lines: {lines:?}",
        lines.len()
    );
    // The stray encoder readings reach kinematics directly: skipped there too.
    assert!(
        kinematics.err_has("an encoder reading is of another robot"),
        "{}",
        kinematics.tail()
    );
    assert!(
        pose_seqs(&poses.out()).is_empty(),
        "a pose from another robot's frames"
    );
    // The right source now: its frames become poses through the same stage processes.
    let capture = replay_capture(ns, &["--rate", "10", "--frames", "20"]);
    let ok = poses.wait_for(Duration::from_secs(60), |p| {
        pose_seqs(&p.out()).contains(&19)
    });
    assert!(
        ok,
        "no pose of the right source's last frame\n{}",
        context(&[&poses, &capture, &classify, &vote, &kinematics])
    );
    for s in [&mut classify, &mut vote, &mut kinematics] {
        assert!(s.running(), "{} ended\n{}", s.what(), s.tail());
    }
    for mut s in [capture, stray, classify, vote, kinematics, poses] {
        s.stop(Duration::from_secs(10));
    }
}

/// Depth frames that are no camera's (one row of 307200 pixels, intrinsics that are not numbers,
/// a frame that its values do not fill) are skipped by classify with one line per kind of
/// problem, even when they come one after another; the stage goes on and labels the good frame
/// that follows.
#[test]
fn implausible_depth_frames_are_skipped_with_a_line_per_kind_of_problem() {
    use armpose_messages::{DepthHeader, FrameMeta, topics};
    let ns = Namespace::new("baddepth");
    let mut classify = stage(ns.as_str(), "classify", &[]);
    let mut labels = echo(ns.as_str(), "labels", &["--seconds", "120"]);
    let robot = armpose_models::default_robot().unwrap();
    let hash = armpose_stage::frames::robot_hash(&robot);
    let ports = armpose_stage::Ports::new("armpose-test-publisher", ns.as_str()).unwrap();
    let out = ports
        .slice_output::<u16, DepthHeader>(topics::DEPTH, 640 * 480)
        .unwrap();
    assert!(
        classify.wait_for(Duration::from_secs(60), |c| c.err_has("forest")),
        "classify did not start\n{}",
        classify.tail()
    );
    std::thread::sleep(Duration::from_millis(500));
    let header = |seq, width, height, fx: f64| DepthHeader {
        meta: FrameMeta::new(seq, armpose_messages::now_ns(), hash),
        width,
        height,
        fx,
        fy: 580.0,
        cx: 320.0,
        cy: 240.0,
    };
    let wall = vec![1500u16; 640 * 480];
    // The forest was trained for 640 x 480 at f = 580 px: frame 4 is a plausible camera, but
    // another lens.
    let frames = [
        (header(1, 307_200, 1, 580.0), 640 * 480),
        (header(2, 640, 480, f64::NAN), 640 * 480),
        (header(3, 640, 480, 580.0), 1000),
        (header(4, 640, 480, 525.0), 640 * 480),
        (header(5, 640, 480, 580.0), 640 * 480),
    ];
    for (h, n) in frames {
        out.send_copy(h, &wall[..n], |_| {}).unwrap();
        std::thread::sleep(Duration::from_millis(400));
    }
    let labelled = labels.wait_for(Duration::from_secs(30), |l| {
        l.out()
            .iter()
            .any(|x| x.starts_with("labels seq 5 640x480"))
    });
    let context = format!("{}{}", classify.tail(), labels.tail());
    assert!(labelled, "the good frame was not labelled\n{context}");
    let err = classify.err();
    for needle in [
        "frame 1: a 307200x1 frame is no camera image",
        "frame 2: implausible intrinsics fx NaN",
        "frame 3: 1000 depth values for a 640x480 frame",
        "frame 4: a frame of the camera 640x480 px, fx 525 fy 580 cx 320 cy 240, but the forest \
         was trained for 640x480 px, fx 580 fy 580 cx 320 cy 240",
    ] {
        assert!(
            err.iter()
                .any(|l| l.contains(needle) && l.contains("skipped")),
            "no line for {needle:?}\n{context}"
        );
    }
    assert!(
        !labels.out().iter().any(|l| ["1", "2", "3", "4"]
            .iter()
            .any(|s| l.starts_with(&format!("labels seq {s} ")))),
        "a bad frame was labelled\n{context}"
    );
    drop(out);
    still_running_then_stopped_cleanly(vec![classify, labels]);
}

/// An encoder reading with a value that is not a number is refused naming the joint, and never
/// reaches a pose: the kinematics stage corrects the frame from the last good reading or says it
/// has none.
#[test]
fn an_encoder_reading_that_is_not_a_number_is_refused_by_joint_name() {
    use armpose_messages::{EncoderReading, FrameMeta, JointEstimates, topics};
    let ns = Namespace::new("nanenc");
    let mut kinematics = stage(ns.as_str(), "kinematics", &["--mode", "votes"]);
    let mut poses = echo(ns.as_str(), "pose", &["--json", "--seconds", "120"]);
    let robot = armpose_models::default_robot().unwrap();
    let hash = armpose_stage::frames::robot_hash(&robot);
    let ports = armpose_stage::Ports::new("armpose-test-publisher", ns.as_str()).unwrap();
    let encoders = ports.output::<EncoderReading>(topics::ENCODERS).unwrap();
    let joints = ports.output::<JointEstimates>(topics::JOINTS).unwrap();
    assert!(
        kinematics.wait_for(Duration::from_secs(60), |k| k.err_has("correction")),
        "kinematics did not start\n{}",
        kinematics.tail()
    );
    std::thread::sleep(Duration::from_millis(500));
    let n = robot.actuated.len();
    let first = robot.joints[robot.actuated[0]].name.clone();
    for seq in 0..3u64 {
        let t = armpose_messages::now_ns();
        let mut reading = EncoderReading {
            version: armpose_messages::FORMAT_VERSION,
            n_joints: n as u32,
            seq,
            time_ns: t,
            robot_hash: hash,
            ..Default::default()
        };
        reading.angles[0] = f64::NAN;
        encoders.send(&reading).unwrap();
        std::thread::sleep(Duration::from_millis(50));
        let est = JointEstimates {
            meta: FrameMeta::new(seq, t, hash),
            n_joints: robot.parts.estimated.len() as u32,
            ..Default::default()
        };
        joints.send(&est).unwrap();
        std::thread::sleep(Duration::from_millis(300));
    }
    let got = poses.wait_for(Duration::from_secs(30), |p| {
        p.out().iter().filter(|l| l.starts_with('{')).count() >= 3
    });
    let context = format!("{}{}", kinematics.tail(), poses.tail());
    assert!(got, "no poses for the frames\n{context}");
    for line in poses.out().iter().filter(|l| l.starts_with('{')) {
        let v: serde_json::Value = serde_json::from_str(line).unwrap();
        // JSON has no NaN: a value that is not a number would be null here.
        for key in ["corrected", "encoders"] {
            let values = v[key].as_array().unwrap();
            assert!(
                values
                    .iter()
                    .all(|x| x.as_f64().is_some_and(f64::is_finite)),
                "{key} carries a value that is not a number: {line}\n{context}"
            );
        }
        assert_eq!(v["status"], "no_encoders", "{line}\n{context}");
    }
    assert!(
        kinematics
            .err()
            .iter()
            .any(|l| l.contains("encoder reading 0")
                && l.contains(&format!("joint '{first}' is NaN"))),
        "the joint is not named\n{context}"
    );
    drop((encoders, joints));
    still_running_then_stopped_cleanly(vec![kinematics, poses]);
}
