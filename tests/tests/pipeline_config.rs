//! What a set's config and the command lines may ask: a stage replaced through the config runs
//! in its place; a forest of another robot, and options that do not go together, are refused
//! with a message naming them before anything runs.
//!
//! The set runs as real processes (`armpose up` / `armpose demo`, or the stage binaries started
//! by hand) over real iceoryx2 shared memory. Every test works in a namespace of its own, so that
//! tests running at once never share a topic, and ends every process it started, also when an
//! assertion fails (see `armpose_e2e::pipeline`).

use std::time::Duration;

use armpose_e2e::pipeline::{
    Namespace, cmdline, dataset, echo, namespace_pids, other_robot_dataset, pose_seqs, q, stage,
    started_pids, write_config,
};
use armpose_e2e::{Proc, armpose, assert_success, bin};

#[test]
fn a_stage_replaced_through_the_config_runs_in_its_place() {
    let ns = Namespace::new("exec");
    let dir = tempfile::tempdir().unwrap();
    // The alternative vote stage of services/examples, named relative to the config file (through
    // a link to the binaries' directory).
    let centroid = bin("armpose-vote-centroid");
    std::os::unix::fs::symlink(centroid.parent().unwrap(), dir.path().join("bin")).unwrap();
    let cfg = write_config(
        dir.path(),
        "exec.toml",
        ns.as_str(),
        &format!(
            "[source]\nkind = \"replay\"\ndata = {}\nrate_hz = 10.0\nloop = true\n\n\
             [stages.classify]\nthreads = 2\n\n\
             [stages.vote]\nexec = \"bin/armpose-vote-centroid\"   # relative to this file\n\
             args = [\"--voxel\", \"0.08\"]\n",
            q(dataset())
        ),
    );
    let mut poses = echo(ns.as_str(), "pose", &["--seconds", "240"]);
    let mut up = Proc::armpose("armpose up", &["up", "--config", cfg.to_str().unwrap()]);
    let ok = poses.wait_for(Duration::from_secs(60), |p| pose_seqs(&p.out()).len() >= 10);
    let context = format!("{}{}", up.tail(), poses.tail());
    assert!(ok, "fewer than 10 poses within 60 s\n{context}");
    // The poses carry the replacement's joint estimates: most corrections use many of them.
    let used: Vec<u32> = poses
        .out()
        .iter()
        .filter_map(|l| l.split(" used ").nth(1)?.split(' ').next()?.parse().ok())
        .collect();
    assert!(
        used.iter().filter(|&&u| u >= 10).count() * 2 >= used.len(),
        "joint estimates used per pose: {used:?}\n{context}"
    );
    let vote = started_pids(&up.err(), "vote");
    assert_eq!(vote.len(), 1, "{context}");
    let argv = cmdline(vote[0]);
    assert_eq!(
        argv[0],
        dir.path()
            .join("bin/armpose-vote-centroid")
            .to_str()
            .unwrap(),
        "{argv:?}"
    );
    assert!(
        argv.ends_with(&["--voxel".to_string(), "0.08".to_string()]),
        "the extra args come last: {argv:?}"
    );
    assert!(
        argv.windows(2)
            .any(|w| w[0] == "--namespace" && w[1] == ns.as_str()),
        "{argv:?}"
    );
    assert_eq!(
        std::fs::read_link(format!("/proc/{}/exe", vote[0])).unwrap(),
        centroid.canonicalize().unwrap()
    );
    // The project's own vote stage does not run in this namespace.
    for pid in namespace_pids(ns.as_str()) {
        let argv = cmdline(pid);
        assert!(
            !argv.windows(2).any(|w| w == ["stage", "vote"]) && !argv[0].ends_with("armpose-vote"),
            "{argv:?}\n{context}"
        );
    }
    assert!(up.running(), "{context}");
    let status = up.stop(Duration::from_secs(30));
    assert!(status.success(), "armpose up: {status}\n{}", up.tail());
}

/// `up` checks the robot and the forest before it starts any stage: a forest of another robot
/// is a configuration error (exit 2) naming the forest and both robots, and nothing starts.
#[test]
fn a_forest_of_another_robot_is_refused_before_any_stage_starts() {
    let ns = Namespace::new("forest");
    let dir = tempfile::tempdir().unwrap();
    let p = |name: &str| dir.path().join(name).to_str().unwrap().to_string();
    other_robot_dataset(dir.path());
    assert_success(
        &armpose(&[
            "train",
            "--data",
            &p("simple"),
            "--robot",
            &p("simple_arm.urdf"),
            "--out",
            &p("simple.forest"),
            "--trees",
            "1",
            "--max-depth",
            "4",
            "--fg-pixels",
            "100",
            "--bg-pixels",
            "100",
        ]),
        "train of the other robot's forest",
    );
    let cfg = write_config(
        dir.path(),
        "forest.toml",
        ns.as_str(),
        &format!(
            "forest = \"simple.forest\"\n\n\
             [source]\nkind = \"replay\"\ndata = {}\nrate_hz = 10.0\nloop = true\n",
            q(dataset())
        ),
    );
    let mut up = Proc::armpose("armpose up", &["up", "--config", cfg.to_str().unwrap()]);
    let status = up.wait_exit(Duration::from_secs(30));
    let err = up.err();
    let context = up.tail();
    assert_eq!(status.and_then(|s| s.code()), Some(2), "{context}");
    assert!(
        err.iter().any(|l| l.contains(&p("simple.forest"))
            && l.contains("simple_arm")
            && l.contains("dual_wam")),
        "the forest problem is not named\n{context}"
    );
    for s in ["capture", "classify", "vote", "kinematics"] {
        assert!(started_pids(&err, s).is_empty(), "{s} started\n{context}");
    }
}

/// `echo --json` prints whole poses; for another topic it says so instead of listening.
#[test]
fn echo_json_on_a_topic_other_than_pose_is_a_clear_error() {
    let run = armpose(&[
        "echo",
        "depth",
        "--json",
        "--namespace",
        "t_echo_json",
        "--seconds",
        "2",
    ]);
    assert!(!run.status.success(), "echo depth --json succeeded");
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(
        err.contains("--json prints the pose topic") && err.contains("depth"),
        "{err}"
    );
}

/// A classify stage given a vote length that is no length stops with a configuration error (exit
/// 2, which the launcher does not restart) naming the option.
#[test]
fn classify_refuses_a_vote_length_that_is_no_length() {
    let ns = Namespace::new("badlength");
    let mut c = stage(ns.as_str(), "classify", &["--max-vote-offset=0"]);
    let status = c.wait_exit(Duration::from_secs(60));
    assert_eq!(status.and_then(|s| s.code()), Some(2), "{}", c.tail());
    assert!(c.err_has("--max-vote-offset"), "{}", c.tail());
}

#[test]
fn a_stage_refuses_a_real_time_priority_out_of_range() {
    let ns = Namespace::new("badprio");
    let mut v = stage(ns.as_str(), "vote", &["--rt-priority", "0"]);
    let status = v.wait_exit(Duration::from_secs(60));
    assert_eq!(status.and_then(|s| s.code()), Some(2), "{}", v.tail());
    assert!(
        v.err_has("--rt-priority") && v.err_has("outside 1..="),
        "{}",
        v.tail()
    );
}

#[test]
fn classify_refuses_stride_limits_that_do_not_go_together() {
    let ns = Namespace::new("badstride");
    for (args, named) in [
        (
            &["--stride", "2", "--max-stride", "1", "--budget-ms", "25"][..],
            "--max-stride 1 is finer",
        ),
        (&["--max-stride", "3"][..], "needs --budget-ms"),
        (&["--budget-ms", "25"][..], "needs a --max-stride"),
        (
            &["--max-stride", "3", "--budget-ms=-1"][..],
            "invalid value '-1' for '--budget-ms",
        ),
    ] {
        let mut c = stage(ns.as_str(), "classify", args);
        let status = c.wait_exit(Duration::from_secs(60));
        assert_eq!(
            status.and_then(|s| s.code()),
            Some(2),
            "{args:?}\n{}",
            c.tail()
        );
        assert!(c.err_has(named), "{args:?}: no '{named}'\n{}", c.tail());
    }
}
