//! Helpers of the tests on a live ROS 2 graph (`tests/ros2_*.rs`): the Cyclone DDS peer and the
//! 30 Hz sequence it plays.

use std::path::{Path, PathBuf};

use crate::{armpose, assert_success, repo_root};

/// The rate of the sequences: a depth camera's 30 Hz.
pub const FPS: &str = "30";

/// The Cyclone DDS peer (tests/python/dds_peer.py).
pub fn peer() -> PathBuf {
    repo_root().join("tests/python/dds_peer.py")
}

/// A held-out 30 Hz sequence of `frames` frames of the default robot with biased encoders, as a
/// dataset (`dir/seq`) and as the ROS 2 recording `armpose export` makes of it (`dir/seq.mcap`).
pub fn sequence(dir: &Path, frames: usize) -> (PathBuf, PathBuf) {
    let path = |p: &Path| p.to_str().expect("a UTF-8 path").to_string();
    let ds = dir.join("seq");
    let frames = frames.to_string();
    let out = armpose(&[
        "synth",
        "--frames",
        &frames,
        "--fps",
        FPS,
        "--seed",
        "101",
        "--encoder-bias-deg",
        "3",
        "--out",
        &path(&ds),
    ]);
    assert_success(&out, "armpose synth");
    let mcap = dir.join("seq.mcap");
    assert_success(
        &armpose(&["export", "--data", &path(&ds), "--out", &path(&mcap)]),
        "armpose export",
    );
    (ds, mcap)
}
