//! The service set end to end: `armpose up` / `armpose demo` and the four stage binaries as real
//! processes over real iceoryx2 shared memory, on a real replayed dataset.
//!
//! Every test works in a namespace of its own (`t<pid>_<name>`), so that tests running at once never
//! share a topic, and ends every process it started (a guard per process, and one per namespace
//! that kills whatever still runs in it), also when an assertion fails.

use std::collections::BTreeSet;

use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

use armpose_e2e::{Proc, armpose, assert_success, bin};
use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;

// ---------------------------------------------------------------------------------------------
// Processes

/// A test's namespace. Dropping it kills (SIGKILL, by pid) whatever process still runs with
/// `--namespace <it>`: the stages a launcher started, should the launcher itself have failed.
struct Namespace(String);

impl Namespace {
    fn new(test: &str) -> Namespace {
        Namespace(format!("t{}_{test}", std::process::id()))
    }

    fn as_str(&self) -> &str {
        &self.0
    }
}

impl Drop for Namespace {
    fn drop(&mut self) {
        for pid in namespace_pids(&self.0) {
            let _ = kill(Pid::from_raw(pid), Signal::SIGKILL);
        }
    }
}

/// The command line of a process (empty for a zombie or a process that is gone).
fn cmdline(pid: i32) -> Vec<String> {
    std::fs::read(format!("/proc/{pid}/cmdline"))
        .map(|b| {
            b.split(|&c| c == 0)
                .filter(|a| !a.is_empty())
                .map(|a| String::from_utf8_lossy(a).into_owned())
                .collect()
        })
        .unwrap_or_default()
}

/// The scheduling policy and real-time priority of a process (/proc/PID/stat fields 41 and 40;
/// policy 1 is SCHED_FIFO).
fn scheduling(pid: i32) -> Option<(u32, u32)> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // Fields after the command name, which may hold spaces: field 3 is the first.
    let rest: Vec<&str> = stat[stat.rfind(')')? + 2..].split(' ').collect();
    Some((rest.get(38)?.parse().ok()?, rest.get(37)?.parse().ok()?))
}

/// Live processes whose command line has `--namespace <ns>`.
fn namespace_pids(ns: &str) -> Vec<i32> {
    let mut out = Vec::new();
    for e in std::fs::read_dir("/proc").unwrap().flatten() {
        let Some(pid) = e.file_name().to_str().and_then(|s| s.parse::<i32>().ok()) else {
            continue;
        };
        if cmdline(pid)
            .windows(2)
            .any(|w| w[0] == "--namespace" && w[1] == ns)
        {
            out.push(pid);
        }
    }
    out
}

/// The state letter of a process (`R`, `S`, `T`, `Z`, ...), `None` when it is gone.
fn proc_state(pid: i32) -> Option<char> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // pid (comm) S ...: the command may hold spaces and parentheses.
    stat[stat.rfind(')')? + 1..].trim_start().chars().next()
}

fn alive(pid: i32) -> bool {
    proc_state(pid).is_some_and(|s| s != 'Z' && s != 'X')
}

/// The pids the launcher logged for a stage ("started <stage> (pid N)"), in order.
fn started_pids(lines: &[String], stage: &str) -> Vec<i32> {
    let key = format!("started {stage} (pid ");
    lines
        .iter()
        .filter_map(|l| {
            let rest = &l[l.find(&key)? + key.len()..];
            rest[..rest.find(')')?].parse().ok()
        })
        .collect()
}

/// The sequence numbers of `armpose echo pose` lines ("pose seq N ...").
fn pose_seqs(lines: &[String]) -> Vec<u64> {
    lines
        .iter()
        .filter_map(|l| l.strip_prefix("pose seq ")?.split(' ').next()?.parse().ok())
        .collect()
}

/// `armpose echo TOPIC` in `ns` until stopped; returns once it listens.
fn echo(ns: &str, topic: &str, extra: &[&str]) -> Proc {
    let mut args = vec!["echo", topic, "--namespace", ns];
    args.extend_from_slice(extra);
    let mut p = Proc::armpose(&format!("echo {topic}"), &args);
    assert!(
        p.wait_for(Duration::from_secs(20), |p| p.err_has("listening on")),
        "echo did not start\n{}",
        p.tail()
    );
    // "listening on" comes just before the subscriber is made.
    std::thread::sleep(Duration::from_millis(300));
    p
}

/// A stage binary started by hand in `ns` (status lines every second).
fn stage(ns: &str, name: &str, extra: &[&str]) -> Proc {
    let mut args = vec!["--namespace", ns, "--status-every", "1"];
    args.extend_from_slice(extra);
    Proc::start(name, &bin(&format!("armpose-{name}")), &args)
}

/// The capture stage started by hand in `ns`, replaying the default robot's test dataset.
fn replay_capture(ns: &str, extra: &[&str]) -> Proc {
    let mut args = vec!["--source", "replay", "--data", dataset().to_str().unwrap()];
    args.extend_from_slice(extra);
    stage(ns, "capture", &args)
}

// ---------------------------------------------------------------------------------------------
// Files

static SCRATCH: OnceLock<PathBuf> = OnceLock::new();

extern "C" fn remove_scratch() {
    if let Some(d) = SCRATCH.get() {
        let _ = std::fs::remove_dir_all(d);
    }
}

/// The 100-frame synthetic dataset of the default robot (10 frames/s), made once for all tests of
/// this file in a temporary directory removed when the test process exits. Seed 2: its encoders
/// are off by a typical amount (the median joint position error is ~12 cm); with some seeds
/// (e.g. 11, ~5 cm) the encoders are already about as good as the correction gets.
fn dataset() -> &'static Path {
    static DS: OnceLock<PathBuf> = OnceLock::new();
    DS.get_or_init(|| {
        let dir = SCRATCH.get_or_init(|| {
            let d = tempfile::Builder::new()
                .prefix("armpose-pipeline-")
                .tempdir()
                .unwrap()
                .keep();
            // SAFETY: registers a plain function that only removes a directory.
            unsafe { nix::libc::atexit(remove_scratch) };
            d
        });
        let ds = dir.join("ds");
        let t0 = Instant::now();
        let run = armpose(&[
            "synth",
            "--frames",
            "100",
            "--fps",
            "10",
            "--seed",
            "2",
            "--out",
            ds.to_str().unwrap(),
        ]);
        assert_success(&run, "armpose synth (the pipeline tests' dataset)");
        eprintln!(
            "pipeline tests: 100-frame dataset made in {:.1} s",
            t0.elapsed().as_secs_f64()
        );
        ds
    })
}

/// A path as a TOML string.
fn q(p: &Path) -> String {
    let s = p.to_str().expect("a UTF-8 path");
    format!("\"{}\"", s.replace('\\', "\\\\").replace('"', "\\\""))
}

/// Writes a pipeline config `name` in `dir` for namespace `ns`; `body` holds [source] and stages.
fn write_config(dir: &Path, name: &str, ns: &str, body: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(
        &p,
        format!("namespace = \"{ns}\"\nstatus_every = 1.0\n\n{body}"),
    )
    .unwrap();
    p
}

fn write_executable(path: &Path, text: &str) {
    use std::os::unix::fs::PermissionsExt;
    std::fs::write(path, text).unwrap();
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o755)).unwrap();
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let target = to.join(e.file_name());
        if e.file_type().unwrap().is_dir() {
            copy_dir(&e.path(), &target);
        } else {
            std::fs::copy(e.path(), &target).unwrap();
        }
    }
}

/// What iceoryx2 keeps on disk and in shared memory for processes `pids` or namespace `ns`.
/// iceoryx2 names its files by numeric ids whose bits 64..96 hold the creating process's id
/// (nodes, ports, data segments, dynamic service configs, event connections), the node details
/// name the process, and a service's static config names the service (`<ns>/<topic>`).
fn iceoryx2_resources(pids: &BTreeSet<i32>, ns: &str) -> Vec<String> {
    fn walk(d: &Path, out: &mut Vec<PathBuf>) {
        let Ok(rd) = std::fs::read_dir(d) else {
            return;
        };
        for e in rd.flatten() {
            let p = e.path();
            out.push(p.clone());
            if p.is_dir() {
                walk(&p, out);
            }
        }
    }
    let mut files = Vec::new();
    walk(Path::new("/dev/shm"), &mut files);
    walk(Path::new("/tmp/iceoryx2"), &mut files);
    let service_name = format!("service_name = \"{ns}/");
    let mut found = Vec::new();
    for f in files {
        let name = f.file_name().unwrap().to_string_lossy().into_owned();
        if !(name.starts_with("iox2_") || name.chars().all(|c| c.is_ascii_digit())) {
            continue;
        }
        let ids = name
            .split(|c: char| !c.is_ascii_digit())
            .filter_map(|s| s.parse::<u128>().ok())
            .filter(|&v| v >> 64 != 0);
        if let Some(pid) = ids
            .map(|v| ((v >> 64) & 0xffff_ffff) as i32)
            .find(|p| pids.contains(p))
        {
            found.push(format!("{} (id of pid {pid})", f.display()));
            continue;
        }
        if name.ends_with(".details") || name.ends_with(".service") {
            let text = std::fs::read_to_string(&f).unwrap_or_default();
            let owner = text.lines().find_map(|l| {
                l.strip_prefix("process = ")
                    .and_then(|v| v.trim().parse::<i32>().ok())
            });
            if owner.is_some_and(|p| pids.contains(&p)) || text.contains(&service_name) {
                found.push(format!(
                    "{} (names {ns} or one of its processes)",
                    f.display()
                ));
            }
        }
    }
    found
}

// ---------------------------------------------------------------------------------------------
// 1. Lockstep

/// Workaround for the lost first frame (see `lockstep_delivers_frame_0_without_a_start_delay`):
/// the launcher's own capture (`armpose stage capture`), started 3 s after the other stages, once
/// they have subscribed.
fn delayed_capture(dir: &Path) -> PathBuf {
    let script = dir.join("capture-after-3s");
    write_executable(
        &script,
        &format!(
            "#!/bin/sh\nsleep 3\nexec {} stage capture \"$@\"\n",
            q(&bin("armpose"))
        ),
    );
    script
}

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
        "lockstep: 100 frames in {:.1} s; median joint position error encoders {:.1} cm, corrected {:.1} cm",
        t0.elapsed().as_secs_f64(),
        enc * 100.0,
        cor * 100.0
    );
    assert!(
        cor < enc,
        "the corrected pose ({cor} m) is not closer to the truth than the encoders ({enc} m)\n{context}"
    );
    // The arm itself, not only the camera: its angles beat the encoders', and most poses come
    // from the dense fit to the depth pixels.
    let arm = &report["errors"]["arm_angles_rad"];
    let (enc_arm, cor_arm) = (
        arm["encoders"].as_f64().expect("encoder arm angles"),
        arm["corrected"].as_f64().expect("corrected arm angles"),
    );
    eprintln!(
        "lockstep: median arm angle error encoders {:.2} deg, corrected {:.2} deg",
        enc_arm.to_degrees(),
        cor_arm.to_degrees()
    );
    assert!(
        cor_arm < enc_arm,
        "the corrected arm angles ({cor_arm} rad) do not beat the encoders' ({enc_arm} rad)\n{context}"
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
    assert!(
        m["dense"].as_f64() < m["encoders"].as_f64(),
        "the demo's dense fit does not beat the encoders: {m}"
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

/// While a stage is stopped (SIGSTOP), the launcher and `armpose echo` say that poses stopped,
/// the launcher naming the stopped stage; both say when poses come again after SIGCONT.
#[test]
fn a_stopped_stage_is_reported_as_a_stall_and_its_end_too() {
    let ns = Namespace::new("stall");
    let dir = tempfile::tempdir().unwrap();
    let cfg = write_config(
        dir.path(),
        "stall.toml",
        ns.as_str(),
        &format!(
            "[source]\nkind = \"replay\"\ndata = {}\nrate_hz = 10.0\nloop = true\n",
            q(dataset())
        ),
    );
    let mut poses = echo(ns.as_str(), "pose", &["--seconds", "240"]);
    let mut up = Proc::armpose("armpose up", &["up", "--config", cfg.to_str().unwrap()]);
    let ctx = |up: &Proc, poses: &Proc| format!("{}{}", up.tail(), poses.tail());
    assert!(
        poses.wait_for(Duration::from_secs(60), |p| pose_seqs(&p.out()).len() >= 5),
        "no poses\n{}",
        ctx(&up, &poses)
    );
    let classify = started_pids(&up.err(), "classify")[0];
    kill(Pid::from_raw(classify), Signal::SIGSTOP).unwrap();
    let stalled = up.wait_for(Duration::from_secs(20), |u| {
        u.err().iter().any(|l| {
            l.contains("stalled: no pose for") && l.contains(&format!("classify (pid {classify})"))
        })
    });
    // The status line (every second here) says it too, in front of the figures since start.
    let status = up.wait_for(Duration::from_secs(20), |u| {
        u.err()
            .iter()
            .any(|l| l.contains("s] stalled: no pose for") && l.contains("fps"))
    });
    let echoed = poses.wait_for(Duration::from_secs(20), |p| {
        p.err_has("stalled: no message on")
    });
    kill(Pid::from_raw(classify), Signal::SIGCONT).unwrap();
    assert!(stalled, "no stall reported\n{}", ctx(&up, &poses));
    assert!(
        status,
        "the status line does not say it\n{}",
        ctx(&up, &poses)
    );
    assert!(echoed, "echo did not say it\n{}", ctx(&up, &poses));
    assert!(
        up.wait_for(Duration::from_secs(20), |u| u.err_has("poses again after")),
        "{}",
        ctx(&up, &poses)
    );
    assert!(
        poses.wait_for(Duration::from_secs(20), |p| p.err_has("again after")),
        "{}",
        ctx(&up, &poses)
    );
    still_running_then_stopped_cleanly(vec![up, poses]);
}

// ---------------------------------------------------------------------------------------------
// 2. A stage killed with SIGKILL

#[test]
fn a_classify_killed_with_sigkill_is_restarted_and_nothing_of_it_stays_behind() {
    let ns = Namespace::new("sigkill");
    let dir = tempfile::tempdir().unwrap();
    // The set runs under real-time scheduling, and so must the restarted stage.
    let cfg = write_config(
        dir.path(),
        "loop.toml",
        ns.as_str(),
        &format!(
            "realtime_priority = 5\n\n[source]\nkind = \"replay\"\ndata = {}\nrate_hz = 10.0\nloop = true\n\n\
             [stages.classify]\nthreads = 2\n",
            q(dataset())
        ),
    );
    let mut poses = echo(ns.as_str(), "pose", &["--seconds", "240"]);
    let mut up = Proc::armpose("armpose up", &["up", "--config", cfg.to_str().unwrap()]);
    let ctx = |up: &Proc, poses: &Proc| format!("{}{}", up.tail(), poses.tail());
    let max_seq = |p: &Proc| pose_seqs(&p.out()).into_iter().max();

    assert!(
        poses.wait_for(Duration::from_secs(60), |p| pose_seqs(&p.out()).len() >= 5),
        "no poses\n{}",
        ctx(&up, &poses)
    );
    let classify = started_pids(&up.err(), "classify");
    assert_eq!(classify.len(), 1, "{}", ctx(&up, &poses));
    let old = classify[0];
    let argv = cmdline(old);
    assert!(
        argv.windows(2).any(|w| w == ["stage", "classify"])
            || argv[0].ends_with("armpose-classify"),
        "pid {old} is not classify: {argv:?}"
    );
    let mut ours: BTreeSet<i32> = [up.pid(), poses.pid()].into_iter().collect();
    ours.extend(
        ["capture", "classify", "vote", "kinematics"]
            .iter()
            .flat_map(|s| started_pids(&up.err(), s)),
    );
    // The check below sees the live pipeline's resources, the killed stage's among them.
    let live = iceoryx2_resources(&ours, ns.as_str());
    assert!(
        live.iter().any(|r| r.contains(&format!("pid {old})"))),
        "no iceoryx2 resource of classify (pid {old}) found while it runs: {live:#?}"
    );

    let old_sched = scheduling(old);
    kill(Pid::from_raw(old), Signal::SIGKILL).unwrap();
    let killed_at = Instant::now();
    let seq_at_kill = max_seq(&poses).unwrap();
    assert!(
        up.wait_for(Duration::from_secs(60), |u| started_pids(
            &u.err(),
            "classify"
        )
        .len()
            == 2),
        "classify not restarted\n{}",
        ctx(&up, &poses)
    );
    let new = started_pids(&up.err(), "classify")[1];
    assert_ne!(new, old);
    // Real time where the machine permits it (root, CAP_SYS_NICE), else a warning that says so.
    // (Asked in a thread of its own: scheduling is per thread, so the test keeps its own.)
    let permitted = std::thread::spawn(|| armpose_stage::set_realtime_priority(1).is_ok())
        .join()
        .unwrap();
    if permitted {
        assert_eq!(
            scheduling(new),
            Some((1, 5)),
            "restarted classify (pid {new})"
        );
        assert_eq!(
            old_sched,
            Some((1, 5)),
            "classify (pid {old}) before the kill"
        );
    } else {
        assert!(up.err_has("is not permitted"), "{}", ctx(&up, &poses));
        assert_eq!(scheduling(new).map(|s| s.0), Some(0));
    }
    let seq_at_restart = max_seq(&poses).unwrap();
    assert!(
        poses.wait_for(Duration::from_secs(60), |p| max_seq(p)
            .is_some_and(|s| s >= seq_at_restart + 10)),
        "no new poses after the restart of classify (last seq {seq_at_restart})\n{}",
        ctx(&up, &poses)
    );
    eprintln!(
        "sigkill: poses up to seq {seq_at_kill} before the kill, restarted classify (pid {new}) \
         and poses again up to seq {} within {:.1} s",
        max_seq(&poses).unwrap(),
        killed_at.elapsed().as_secs_f64()
    );
    assert!(
        up.err_has("classify ended (killed by signal 9)"),
        "{}",
        ctx(&up, &poses)
    );
    ours.insert(new);

    let status = up.stop(Duration::from_secs(30));
    poses.stop(Duration::from_secs(5));
    assert!(
        status.success(),
        "armpose up: {status}\n{}",
        ctx(&up, &poses)
    );
    let left = namespace_pids(ns.as_str());
    assert!(
        left.is_empty(),
        "processes of {} still running: {:?}",
        ns.as_str(),
        left.iter().map(|&p| cmdline(p)).collect::<Vec<_>>()
    );
    for &pid in &ours {
        assert!(!alive(pid), "pid {pid} ({:?}) still alive", cmdline(pid));
    }
    let stale = iceoryx2_resources(&ours, ns.as_str());
    assert!(
        stale.is_empty(),
        "iceoryx2 resources of {} or its processes {ours:?} left: {stale:#?}",
        ns.as_str()
    );

    // Every topic of the namespace opens again.
    let mut echos: Vec<Proc> = [
        "depth", "encoders", "labels", "votes", "joints", "pose", "truth",
    ]
    .iter()
    .map(|t| {
        Proc::armpose(
            &format!("echo {t}"),
            &["echo", t, "--namespace", ns.as_str(), "--seconds", "1"],
        )
    })
    .collect();
    for e in &mut echos {
        let s = e.wait_exit(Duration::from_secs(30));
        assert!(
            s.is_some_and(|s| s.success()) && e.err_has(&format!("listening on {}/", ns.as_str())),
            "{}",
            e.tail()
        );
    }
}

// ---------------------------------------------------------------------------------------------
// 3. Stages started by hand

#[test]
fn stages_started_by_hand_in_any_order_deliver_poses() {
    let ns = Namespace::new("order");
    let ns = ns.as_str();
    let mut poses = echo(ns, "pose", &["--seconds", "240"]);
    // Upstream first: the worst order for a source that never waits.
    let mut capture = replay_capture(ns, &["--rate", "10", "--loop"]);
    std::thread::sleep(Duration::from_millis(700));
    let mut vote = stage(ns, "vote", &[]);
    std::thread::sleep(Duration::from_millis(700));
    let mut kinematics = stage(ns, "kinematics", &[]);
    std::thread::sleep(Duration::from_millis(1500));
    let mut classify = stage(ns, "classify", &["--threads", "2"]);
    let ok = poses.wait_for(Duration::from_secs(60), |p| pose_seqs(&p.out()).len() >= 10);
    let context = || {
        [&poses, &capture, &classify, &vote, &kinematics]
            .iter()
            .map(|p| p.tail())
            .collect::<String>()
    };
    assert!(ok, "fewer than 10 poses within 60 s\n{}", context());
    let seqs = pose_seqs(&poses.out());
    assert!(
        seqs.windows(2).all(|w| w[0] < w[1]),
        "poses out of order: {seqs:?}"
    );
    for p in [&mut capture, &mut classify, &mut vote, &mut kinematics] {
        assert!(p.running(), "{} ended\n{}", p.what(), p.tail());
    }
    for mut p in [capture, classify, vote, kinematics] {
        let s = p.stop(Duration::from_secs(10));
        assert!(
            s.success(),
            "{} ended with {s} on SIGTERM\n{}",
            p.what(),
            p.tail()
        );
    }
}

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

// ---------------------------------------------------------------------------------------------
// 4. A stage replaced through the config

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

// ---------------------------------------------------------------------------------------------
// 5. Bad input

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

/// A two-link arm: a robot other than the default one.
const OTHER_ROBOT: &str = r#"<?xml version="1.0"?>
<robot name="simple_arm">
  <link name="base"><visual><origin xyz="0 0 0.05"/><geometry><box size="0.3 0.3 0.1"/></geometry></visual></link>
  <link name="upper"><visual><origin xyz="0 0 0.2"/><geometry><cylinder radius="0.06" length="0.4"/></geometry></visual></link>
  <joint name="shoulder" type="revolute"><parent link="base"/><child link="upper"/>
    <origin xyz="0 0 0.1"/><axis xyz="0 1 0"/><limit lower="-1.0" upper="1.0" effort="1" velocity="1"/></joint>
</robot>"#;

/// Writes the other robot's URDF (`simple_arm.urdf`) and a 4-frame dataset of it (`simple/`,
/// 160 x 120) into `dir`.
fn other_robot_dataset(dir: &Path) {
    let p = |name: &str| dir.join(name).to_str().unwrap().to_string();
    std::fs::write(p("simple_arm.urdf"), OTHER_ROBOT).unwrap();
    assert_success(
        &armpose(&[
            "synth",
            "--robot",
            &p("simple_arm.urdf"),
            "--frames",
            "4",
            "--size",
            "160",
            "120",
            "--camera",
            "look-at:1.4,0.3,0.8:0,0,0.45",
            "--out",
            &p("simple"),
        ]),
        "synth of the other robot",
    );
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

/// A stage that keeps failing at once is restarted with backoff, then given up after five
/// failures: the launcher says so with the stage's last lines, stops the other stages and exits
/// with 1.
#[test]
fn a_stage_that_keeps_failing_is_given_up_and_stops_the_set() {
    let ns = Namespace::new("giveup");
    let dir = tempfile::tempdir().unwrap();
    write_executable(
        &dir.path().join("abort.sh"),
        "#!/bin/sh\necho \"vote: the camera fell off the table\" >&2\nkill -ABRT $$\n",
    );
    let cfg = write_config(
        dir.path(),
        "giveup.toml",
        ns.as_str(),
        "[source]\nkind = \"synthetic\"\n\n[stages.vote]\nexec = \"abort.sh\"\n",
    );
    let mut up = Proc::armpose("armpose up", &["up", "--config", cfg.to_str().unwrap()]);
    let status = up.wait_exit(Duration::from_secs(60));
    let err = up.err();
    let context = up.tail();
    assert_eq!(status.and_then(|s| s.code()), Some(1), "{context}");
    assert_eq!(started_pids(&err, "vote").len(), 5, "{context}");
    let at = err
        .iter()
        .position(|l| l.contains("vote ended") && l.contains("given up"))
        .unwrap_or_else(|| panic!("no give-up reported\n{context}"));
    assert!(
        err[at + 1..]
            .iter()
            .take(6)
            .any(|l| l.trim() == "vote: the camera fell off the table"),
        "the stage's last lines are not shown\n{context}"
    );
    assert!(up.err_has("given up"), "{context}");
    for s in ["capture", "classify", "kinematics"] {
        let pids = started_pids(&err, s);
        assert_eq!(pids.len(), 1, "{s}\n{context}");
        assert!(
            !alive(pids[0]),
            "{s} (pid {}) still runs\n{context}",
            pids[0]
        );
    }
}

/// A stage that exits with a configuration error at run time stops the whole set: `up` ends
/// within 5 s of it with exit code 2, and no stage is left running.
#[test]
fn a_stage_configuration_error_stops_the_set_with_exit_2() {
    let ns = Namespace::new("cfgstop");
    let dir = tempfile::tempdir().unwrap();
    let cfg = write_config(
        dir.path(),
        "cfgstop.toml",
        ns.as_str(),
        "[source]\nkind = \"synthetic\"\n\n[stages.classify]\nargs = [\"--max-vote-offset=0\"]\n",
    );
    let mut up = Proc::armpose("armpose up", &["up", "--config", cfg.to_str().unwrap()]);
    assert!(
        up.wait_for(Duration::from_secs(60), |u| u
            .err_has("classify stopped with a configuration error")),
        "{}",
        up.tail()
    );
    let status = up.wait_exit(Duration::from_secs(5));
    let err = up.err();
    let context = up.tail();
    assert_eq!(status.and_then(|s| s.code()), Some(2), "{context}");
    assert!(
        err.iter().any(|l| l.contains("--max-vote-offset")),
        "{context}"
    );
    assert_eq!(started_pids(&err, "classify").len(), 1, "{context}");
    for s in ["capture", "vote", "kinematics"] {
        for pid in started_pids(&err, s) {
            assert!(!alive(pid), "{s} (pid {pid}) still runs\n{context}");
        }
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

/// The strides of `armpose echo labels` lines ("labels seq N WxH stride S ...").
/// Every process still runs, and each ends cleanly on SIGTERM.
fn still_running_then_stopped_cleanly(mut procs: Vec<Proc>) {
    for p in &mut procs {
        assert!(p.running(), "{} ended\n{}", p.what(), p.tail());
    }
    for mut p in procs {
        let s = p.stop(Duration::from_secs(10));
        assert!(s.success(), "{} ended with {s}\n{}", p.what(), p.tail());
    }
}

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

#[test]
fn a_namespace_has_one_launcher_and_its_stages_die_with_it_even_on_sigkill() {
    let ns = Namespace::new("owner");
    let dir = tempfile::tempdir().unwrap();
    let cfg = write_config(
        dir.path(),
        "loop.toml",
        ns.as_str(),
        &format!(
            "[source]\nkind = \"replay\"\ndata = {}\nrate_hz = 10.0\nloop = true\n",
            q(dataset())
        ),
    );
    let cfg = cfg.to_str().unwrap();
    let mut up = Proc::armpose("armpose up", &["up", "--config", cfg]);
    let all_started = |u: &Proc| {
        ["capture", "classify", "vote", "kinematics"]
            .iter()
            .all(|s| !started_pids(&u.err(), s).is_empty())
    };
    assert!(
        up.wait_for(Duration::from_secs(60), all_started),
        "the set did not start\n{}",
        up.tail()
    );
    let stages: Vec<i32> = ["capture", "classify", "vote", "kinematics"]
        .iter()
        .flat_map(|s| started_pids(&up.err(), s))
        .collect();
    // A second launcher in the namespace is refused at once, naming it and the owner.
    let second = armpose(&["up", "--config", cfg, "--seconds", "5"]);
    let err = String::from_utf8_lossy(&second.stderr);
    assert_eq!(second.status.code(), Some(2), "{err}");
    assert!(
        err.contains(ns.as_str()) && err.contains(&up.pid().to_string()),
        "{err}"
    );
    assert!(
        stages.iter().all(|&p| alive(p)),
        "the refused launcher touched the set"
    );
    // The owner killed with SIGKILL: its stages go with it.
    up.signal(Signal::SIGKILL);
    let gone = Instant::now();
    while stages.iter().any(|&p| alive(p)) && gone.elapsed() < Duration::from_secs(10) {
        std::thread::sleep(Duration::from_millis(50));
    }
    let orphans: Vec<i32> = stages.iter().copied().filter(|&p| alive(p)).collect();
    assert!(
        orphans.is_empty(),
        "stages outlived their launcher: {orphans:?}"
    );
    assert!(namespace_pids(ns.as_str()).is_empty());
    // And the namespace is free again.
    let third = armpose(&["up", "--config", cfg, "--seconds", "3"]);
    let err = String::from_utf8_lossy(&third.stderr);
    assert!(third.status.success(), "{err}");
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
