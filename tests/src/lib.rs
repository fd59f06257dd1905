//! Helpers for the end-to-end tests: find (and build once) the real armpose binaries, and run them.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

pub mod pipeline;
mod proc;
pub use proc::Proc;

/// The repository root.
pub fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ has a parent")
        .to_path_buf()
}

/// The third-party robots shared beside the repository (read-only).
pub fn shared_robots() -> PathBuf {
    let p = repo_root().join("../shared/robots");
    assert!(p.is_dir(), "third-party robots expected at {}", p.display());
    p
}

/// The directory holding the binaries of the profile these tests were built with. The service
/// binaries are built there on first use (`cargo build --workspace --bins`, same profile), so that
/// `cargo test` alone runs the end-to-end tests against up-to-date binaries.
pub fn bin_dir() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let exe = std::env::current_exe().expect("test executable path");
        // target/<profile>/deps/<test> -> target/<profile>
        let profile_dir = exe
            .parent()
            .and_then(Path::parent)
            .expect("target/<profile>/deps")
            .to_path_buf();
        let release = profile_dir.file_name().is_some_and(|n| n == "release");
        let mut cmd = Command::new(env!("CARGO"));
        cmd.current_dir(repo_root())
            .args(["build", "--workspace", "--bins", "--quiet"]);
        if release {
            cmd.arg("--release");
        }
        let status = cmd
            .status()
            .expect("running cargo build for the service binaries");
        assert!(
            status.success(),
            "cargo build of the service binaries failed"
        );
        profile_dir
    })
}

/// The path of a workspace binary.
pub fn bin(name: &str) -> PathBuf {
    let p = bin_dir().join(name);
    assert!(p.is_file(), "binary {} not found", p.display());
    p
}

/// Runs `armpose` with arguments and returns its output.
pub fn armpose(args: &[&str]) -> Output {
    Command::new(bin("armpose"))
        .args(args)
        .output()
        .expect("running armpose")
}

/// Panics with the command's output unless it succeeded.
pub fn assert_success(out: &Output, what: &str) {
    assert!(
        out.status.success(),
        "{what} failed ({}):\nstdout:\n{}\nstderr:\n{}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Every file below `dir`, relative, sorted.
pub fn files_below(dir: &Path) -> Vec<PathBuf> {
    fn walk(base: &Path, d: &Path, out: &mut Vec<PathBuf>) {
        for e in std::fs::read_dir(d).expect("readable directory") {
            let p = e.expect("entry").path();
            if p.is_dir() {
                walk(base, &p, out);
            } else {
                out.push(p.strip_prefix(base).expect("below base").to_path_buf());
            }
        }
    }
    let mut out = Vec::new();
    walk(dir, dir, &mut out);
    out.sort();
    out
}

/// Whether `python3` with the third-party ROS 2 tools (`mcap`, `mcap-ros2-support`, `rosbags`,
/// `websocket-client`) is there for `tests/python/`. Without them a test is skipped with
/// a message, except in CI (`CI=true`), where `.ci/run` installs them and their absence fails.
pub fn python_ros2_tools() -> bool {
    let ok = Command::new("python3")
        .args([
            "-c",
            "import mcap, mcap_ros2.decoder, mcap_ros2.writer, rosbags.highlevel, websocket",
        ])
        .output()
        .map(|o| o.status.success())
        .unwrap_or(false);
    if !ok {
        assert!(
            std::env::var("CI").as_deref() != Ok("true"),
            "python3 with mcap, mcap-ros2-support, rosbags and websocket-client is missing in CI \
             (.ci/run installs them)"
        );
        eprintln!(
            "skipped: pip install mcap mcap-ros2-support rosbags websocket-client for this test"
        );
    }
    ok
}

/// Runs `tests/python/ros2_recordings.py` with arguments (see [`python_script`]).
pub fn ros2_recordings(args: &[&str]) -> String {
    python_script("ros2_recordings.py", args)
}

/// Runs the Python script `tests/python/NAME` with arguments; panics with its output unless it
/// succeeded, and returns its standard output.
pub fn python_script(name: &str, args: &[&str]) -> String {
    let out = Command::new("python3")
        .arg(repo_root().join("tests/python").join(name))
        .args(args)
        .output()
        .expect("running python3");
    assert_success(&out, &format!("{name} {}", args.join(" ")));
    String::from_utf8_lossy(&out.stdout).into_owned()
}
