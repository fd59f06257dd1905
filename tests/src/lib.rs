//! Helpers for the end-to-end tests: find (and build once) the real armpose binaries, and run them.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

pub mod live;
pub mod netns;
pub mod pipeline;
mod proc;
mod tools;
pub use proc::Proc;
pub use tools::{in_ci, python_cyclonedds, python_iceoryx2, python_ros2_tools};

/// The repository root.
pub fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ has a parent")
        .to_path_buf()
}

/// The third-party Franka Panda's URDF, vendored in models/franka_panda.
pub fn panda_urdf() -> PathBuf {
    let p = PathBuf::from(armpose_models::PANDA_URDF);
    assert!(p.is_file(), "the Panda's URDF expected at {}", p.display());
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
