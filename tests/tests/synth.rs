//! `armpose synth` as a user runs it: real binary, real robots, real files.

use armpose_dataset::Dataset;
use armpose_e2e::{armpose, assert_success, files_below, panda_urdf};

fn open_and_check_every_frame(dir: &std::path::Path, frames: usize) -> Dataset {
    let ds = Dataset::open(dir).expect("the written dataset opens");
    assert_eq!(ds.len(), frames);
    let m = ds.manifest().clone();
    let mut robot_pixels = 0usize;
    for i in 0..ds.len() {
        let f = ds.frame(i).unwrap_or_else(|e| panic!("frame {i}: {e}"));
        let labels = f.labels.expect("synthetic frames have labels");
        assert_eq!(
            f.depth_mm.len(),
            (m.camera.width * m.camera.height) as usize
        );
        // No return <=> label 0; every label is a known value.
        for (&d, &l) in f.depth_mm.iter().zip(&labels) {
            assert_eq!(d == 0, l == 0);
            assert!((l as usize) < 3 + m.label_names.len());
        }
        robot_pixels += labels.iter().filter(|&&l| l >= 3).count();
        let truth = f.record.truth.expect("synthetic frames have truth");
        assert_eq!(truth.joint_positions.len(), m.joint_names.len());
        // Depth (mm) of valid pixels within the sensor's range.
        assert!(
            f.depth_mm
                .iter()
                .all(|&d| d == 0 || (500..=3000).contains(&d))
        );
    }
    assert!(
        robot_pixels > frames * 500,
        "the robot is barely visible: {robot_pixels} part pixels in {frames} frames"
    );
    ds
}

#[test]
fn default_robot_dataset_of_100_frames() {
    let out = tempfile::tempdir().unwrap();
    let dir = out.path().join("ds");
    let run = armpose(&[
        "synth",
        "--frames",
        "100",
        "--fps",
        "2",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert_success(&run, "armpose synth (default robot)");
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(
        stdout.contains("wrote 100 frames") && stdout.contains("frames/s"),
        "summary: {stdout}"
    );
    let ds = open_and_check_every_frame(&dir, 100);
    let robot = armpose_models::default_robot().unwrap();
    ds.check_robot(&robot.name, &robot.table_hash())
        .expect("the manifest names the default robot");
    assert_eq!(ds.manifest().label_names.len(), 14);
    assert_eq!(ds.manifest().joint_names.len(), 30);
    // The order of a pose's angles, for readers of the pipeline's topics.
    let actuated: Vec<String> = robot
        .actuated_names()
        .into_iter()
        .map(String::from)
        .collect();
    assert_eq!(ds.manifest().actuated_joints, actuated);
    // The head camera rides on the robot: its pose follows from the encoders, not stored per frame.
    assert!(ds.records().iter().all(|r| r.camera_pose.is_none()));
    // Encoders differ from the truth by the simulated bias.
    let r = &ds.records()[0];
    let truth = r.truth.as_ref().unwrap();
    let diff: f64 = r
        .encoders
        .iter()
        .map(|(k, v)| (v - truth.joint_angles[k]).abs())
        .sum::<f64>()
        / r.encoders.len() as f64;
    assert!(diff > 0.005 && diff < 0.2, "mean encoder error {diff} rad");
}

#[test]
fn panda_dataset_of_100_frames_from_its_own_urdf() {
    let urdf = panda_urdf();
    let out = tempfile::tempdir().unwrap();
    let dir = out.path().join("panda");
    let run = armpose(&[
        "synth",
        "--robot",
        urdf.to_str().unwrap(),
        "--frames",
        "100",
        "--fps",
        "2",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert_success(&run, "armpose synth (Panda)");
    let ds = open_and_check_every_frame(&dir, 100);
    assert_eq!(ds.manifest().robot.name, "panda");
    // An external camera: every frame records its pose.
    assert!(ds.records().iter().all(|r| r.camera_pose.is_some()));
}

#[test]
fn same_seed_same_bytes_whatever_the_thread_count() {
    let out = tempfile::tempdir().unwrap();
    let make = |name: &str, threads: &str, seed: &str| {
        let dir = out.path().join(name);
        let run = armpose(&[
            "--threads",
            threads,
            "synth",
            "--frames",
            "6",
            "--seed",
            seed,
            "--size",
            "320",
            "240",
            "--out",
            dir.to_str().unwrap(),
        ]);
        assert_success(&run, "armpose synth");
        dir
    };
    let (a, b, c) = (
        make("a", "1", "7"),
        make("b", "2", "7"),
        make("c", "2", "8"),
    );
    let files = files_below(&a);
    assert_eq!(files, files_below(&b));
    assert!(files.len() >= 14, "{files:?}");
    for f in &files {
        assert_eq!(
            std::fs::read(a.join(f)).unwrap(),
            std::fs::read(b.join(f)).unwrap(),
            "{} differs between 1 and 2 threads",
            f.display()
        );
    }
    assert_ne!(
        std::fs::read(a.join("depth/000003.png")).unwrap(),
        std::fs::read(c.join("depth/000003.png")).unwrap(),
        "another seed, other noise"
    );
}

#[test]
fn a_broken_urdf_is_a_clear_error_not_a_crash() {
    let dir = tempfile::tempdir().unwrap();
    let urdf = dir.path().join("broken.urdf");
    std::fs::write(
        &urdf,
        r#"<robot name="broken"><link name="a"><visual><geometry><mesh filename="package://nowhere/arm.stl"/></geometry></visual></link></robot>"#,
    )
    .unwrap();
    let run = armpose(&[
        "synth",
        "--robot",
        urdf.to_str().unwrap(),
        "--frames",
        "2",
        "--out",
        dir.path().join("out").to_str().unwrap(),
    ]);
    assert!(!run.status.success());
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(
        stderr.contains("broken.urdf")
            && stderr.contains("package://nowhere/arm.stl")
            && stderr.contains("'a'"),
        "{stderr}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
}

#[test]
fn an_existing_dataset_is_not_overwritten_without_asking() {
    let out = tempfile::tempdir().unwrap();
    let dir = out.path().join("ds");
    let args = [
        "synth",
        "--frames",
        "2",
        "--size",
        "160",
        "120",
        "--out",
        dir.to_str().unwrap(),
    ];
    assert_success(&armpose(&args), "first synth");
    let again = armpose(&args);
    assert!(
        !again.status.success(),
        "a second run must refuse to overwrite"
    );
    assert!(String::from_utf8_lossy(&again.stderr).contains("ds"));
    let mut forced = args.to_vec();
    forced.push("--overwrite");
    assert_success(&armpose(&forced), "synth --overwrite");
}
