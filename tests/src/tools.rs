//! The third-party tools some tests check against (Python packages), and what a test does when
//! one is missing: outside CI it says so in one line and is skipped; in CI (`CI=true`), where
//! `.ci/run` installs every one of them, a missing tool fails the test with one line naming it.

use std::process::Command;

/// A Python tool: what a test imports and what installs it.
struct PythonTool {
    /// What the tests need, for the message.
    what: &'static str,
    /// The modules `python3 -c "import ..."` must find.
    modules: &'static str,
    /// The pip command that installs them (pinned as `.ci/run` pins them).
    pip: &'static str,
}

/// The iceoryx2 Python package, a third-party client of the pipeline's shared memory.
const ICEORYX2: PythonTool = PythonTool {
    what: "python3 with iceoryx2",
    modules: "iceoryx2",
    pip: "pip install iceoryx2==0.10.0",
};

/// The third-party ROS 2 readers, writer and Foxglove client (tests/python/).
const ROS2_TOOLS: PythonTool = PythonTool {
    what: "python3 with mcap, mcap-ros2-support, rosbags and websocket-client",
    modules: "mcap, mcap_ros2.decoder, mcap_ros2.writer, rosbags.highlevel, websocket",
    pip: "pip install mcap==1.6.0 mcap-ros2-support==0.6.0 rosbags==0.11.9 websocket-client==1.9.2",
};

/// The Cyclone DDS Python package, an independent DDS implementation: the ROS 2 side of the live
/// tests (tests/python/dds_peer.py).
const CYCLONEDDS: PythonTool = PythonTool {
    what: "python3 with cyclonedds",
    modules: "cyclonedds, mcap_ros2.decoder",
    pip: "pip install cyclonedds==11.0.1 mcap-ros2-support==0.6.0",
};

/// Whether the run is CI's (`CI=true`), where every tool must be there.
pub fn in_ci() -> bool {
    std::env::var("CI").as_deref() == Ok("true")
}

/// Whether `tool` imports; if not, panics in CI and otherwise prints why the test is skipped.
fn available(tool: &PythonTool) -> bool {
    let why = match Command::new("python3")
        .args(["-c", &format!("import {}", tool.modules)])
        .output()
    {
        Ok(o) if o.status.success() => return true,
        Ok(o) => String::from_utf8_lossy(&o.stderr)
            .lines()
            .last()
            .unwrap_or("the import failed")
            .to_string(),
        Err(e) => format!("python3: {e}"),
    };
    assert!(
        !in_ci(),
        "{} is missing in CI ({why}); .ci/run installs it: {}",
        tool.what,
        tool.pip
    );
    eprintln!(
        "skipped: {} is not available ({why}); {}",
        tool.what, tool.pip
    );
    false
}

/// Whether `python3` with the `iceoryx2` package is there (see the module doc for a missing one).
pub fn python_iceoryx2() -> bool {
    available(&ICEORYX2)
}

/// Whether `python3` with the third-party ROS 2 tools (`mcap`, `mcap-ros2-support`, `rosbags`,
/// `websocket-client`) is there for `tests/python/` (see the module doc for a missing one).
pub fn python_ros2_tools() -> bool {
    available(&ROS2_TOOLS)
}

/// Whether `python3` with `cyclonedds` (and the MCAP reader the peer plays recordings with) is
/// there (see the module doc for a missing one).
pub fn python_cyclonedds() -> bool {
    available(&CYCLONEDDS)
}
