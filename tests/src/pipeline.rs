//! Helpers for the tests of the service set (`tests/pipeline_*.rs`): a namespace per test whose
//! processes die with it, the set's processes started and read, the test dataset and configs.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;

use crate::{Proc, armpose, assert_success, bin};

// ---------------------------------------------------------------------------------------------
// Processes

/// A test's namespace. Dropping it kills (SIGKILL, by pid) whatever process still runs with
/// `--namespace <it>`: the stages a launcher started, should the launcher itself have failed.
pub struct Namespace(String);

impl Namespace {
    /// The namespace `t<pid>_<test>`, of this test process alone.
    pub fn new(test: &str) -> Namespace {
        Namespace(format!("t{}_{test}", std::process::id()))
    }

    pub fn as_str(&self) -> &str {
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
pub fn cmdline(pid: i32) -> Vec<String> {
    std::fs::read(format!("/proc/{pid}/cmdline"))
        .map(|b| {
            b.split(|&c| c == 0)
                .filter(|a| !a.is_empty())
                .map(|a| String::from_utf8_lossy(a).into_owned())
                .collect()
        })
        .unwrap_or_default()
}

/// Live processes whose command line has `--namespace <ns>`.
pub fn namespace_pids(ns: &str) -> Vec<i32> {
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
pub fn proc_state(pid: i32) -> Option<char> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // pid (comm) S ...: the command may hold spaces and parentheses.
    stat[stat.rfind(')')? + 1..].trim_start().chars().next()
}

/// Whether a process runs (neither gone nor a zombie).
pub fn alive(pid: i32) -> bool {
    proc_state(pid).is_some_and(|s| s != 'Z' && s != 'X')
}

/// The pids the launcher logged for a stage ("started <stage> (pid N)"), in order.
pub fn started_pids(lines: &[String], stage: &str) -> Vec<i32> {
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
pub fn pose_seqs(lines: &[String]) -> Vec<u64> {
    lines
        .iter()
        .filter_map(|l| l.strip_prefix("pose seq ")?.split(' ').next()?.parse().ok())
        .collect()
}

/// `armpose echo TOPIC` in `ns` until stopped; returns once it listens.
pub fn echo(ns: &str, topic: &str, extra: &[&str]) -> Proc {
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
pub fn stage(ns: &str, name: &str, extra: &[&str]) -> Proc {
    let mut args = vec!["--namespace", ns, "--status-every", "1"];
    args.extend_from_slice(extra);
    Proc::start(name, &bin(&format!("armpose-{name}")), &args)
}

/// The capture stage started by hand in `ns`, replaying the default robot's test dataset.
pub fn replay_capture(ns: &str, extra: &[&str]) -> Proc {
    let mut args = vec!["--source", "replay", "--data", dataset().to_str().unwrap()];
    args.extend_from_slice(extra);
    stage(ns, "capture", &args)
}

/// Every process still runs, and each ends cleanly on SIGTERM.
pub fn still_running_then_stopped_cleanly(mut procs: Vec<Proc>) {
    for p in &mut procs {
        assert!(p.running(), "{} ended\n{}", p.what(), p.tail());
    }
    for mut p in procs {
        let s = p.stop(Duration::from_secs(10));
        assert!(s.success(), "{} ended with {s}\n{}", p.what(), p.tail());
    }
}

// ---------------------------------------------------------------------------------------------
// Files

static SCRATCH: OnceLock<PathBuf> = OnceLock::new();

extern "C" fn remove_scratch() {
    if let Some(d) = SCRATCH.get() {
        let _ = std::fs::remove_dir_all(d);
    }
}

/// A directory of this test process, removed when it exits.
fn scratch() -> &'static Path {
    SCRATCH.get_or_init(|| {
        let nanos = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.subsec_nanos());
        let d = std::env::temp_dir().join(format!(
            "armpose-pipeline-{}-{nanos:09}",
            std::process::id()
        ));
        std::fs::create_dir(&d)
            .unwrap_or_else(|e| panic!("creating the scratch directory {}: {e}", d.display()));
        // SAFETY: registers a plain function that only removes a directory.
        unsafe { nix::libc::atexit(remove_scratch) };
        d
    })
}

/// The 100-frame synthetic dataset of the default robot (10 frames/s), made once per test binary
/// in a temporary directory removed when the test process exits. Seed 2: its encoders are off by
/// a typical amount (the median joint position error is ~12 cm); with some seeds (e.g. 11, ~5 cm)
/// the encoders are already about as good as the correction gets.
pub fn dataset() -> &'static Path {
    static DS: OnceLock<PathBuf> = OnceLock::new();
    DS.get_or_init(|| {
        let ds = scratch().join("ds");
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
pub fn q(p: &Path) -> String {
    let s = p.to_str().expect("a UTF-8 path");
    format!("\"{}\"", s.replace('\\', "\\\\").replace('"', "\\\""))
}

/// Writes a pipeline config `name` in `dir` for namespace `ns`; `body` holds [source] and stages.
pub fn write_config(dir: &Path, name: &str, ns: &str, body: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(
        &p,
        format!("namespace = \"{ns}\"\nstatus_every = 1.0\n\n{body}"),
    )
    .unwrap();
    p
}

/// Writes `text` to `path` as an executable file.
pub fn write_executable(path: &Path, text: &str) {
    use std::os::unix::fs::PermissionsExt;
    std::fs::write(path, text).unwrap();
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o755)).unwrap();
}

/// Copies the directory `from`, and all below it, to `to`.
pub fn copy_dir(from: &Path, to: &Path) {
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

/// Workaround for the lost first frame (see `lockstep_delivers_frame_0_without_a_start_delay`):
/// the launcher's own capture (`armpose stage capture`), started 3 s after the other stages, once
/// they have subscribed. Written into `dir`; its path, for a config's `[stages.capture] exec`.
pub fn delayed_capture(dir: &Path) -> PathBuf {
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

/// A two-link arm: a robot other than the default one.
pub const OTHER_ROBOT: &str = r#"<?xml version="1.0"?>
<robot name="simple_arm">
  <link name="base"><visual><origin xyz="0 0 0.05"/><geometry><box size="0.3 0.3 0.1"/></geometry></visual></link>
  <link name="upper"><visual><origin xyz="0 0 0.2"/><geometry><cylinder radius="0.06" length="0.4"/></geometry></visual></link>
  <joint name="shoulder" type="revolute"><parent link="base"/><child link="upper"/>
    <origin xyz="0 0 0.1"/><axis xyz="0 1 0"/><limit lower="-1.0" upper="1.0" effort="1" velocity="1"/></joint>
</robot>"#;

/// Writes the other robot's URDF (`simple_arm.urdf`) and a 4-frame dataset of it (`simple/`,
/// 160 x 120) into `dir`.
pub fn other_robot_dataset(dir: &Path) {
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
