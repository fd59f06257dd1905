//! Tests that open a network participant (DDS) run in a network namespace of their own, made
//! with `unshare -n`: it holds only loopback, so nothing they send (multicast included) can leave
//! the machine. The test binary runs the test again inside the namespace and passes its output on.

use std::process::Command;

use crate::tools::in_ci;

/// Set in the environment of a test run inside its namespace.
const INSIDE: &str = "ARMPOSE_TEST_NETNS";

/// Cyclone DDS (the Python peer) on loopback, unicast only: no multicast, peers at 127.0.0.1,
/// participant indices within the same-host ports RustDDS probes (0 to 11).
pub const CYCLONEDDS_URI: &str = "<CycloneDDS><Domain id=\"any\"><General><Interfaces>\
    <NetworkInterface address=\"127.0.0.1\"/></Interfaces><AllowMulticast>false</AllowMulticast>\
    <MaxMessageSize>65500B</MaxMessageSize></General><Internal><SocketReceiveBufferSize \
    min=\"default\" max=\"4MB\"/></Internal><Discovery><ParticipantIndex>auto</ParticipantIndex>\
    <MaxAutoParticipantIndex>11</MaxAutoParticipantIndex><Peers><Peer address=\"127.0.0.1\"/>\
    </Peers></Discovery></Domain></CycloneDDS>";

/// Whether the calling test goes on here: true inside its namespace; outside one, runs the test
/// `name` of this binary again inside a new namespace (loopback up), passes its output on,
/// asserts that it passed, and returns false. Where namespaces cannot be made (not root) the
/// test is skipped with a line saying so, except in CI (`CI=true`), where that fails.
pub fn in_private_network(name: &str) -> bool {
    if std::env::var_os(INSIDE).is_some() {
        return true;
    }
    let probe = Command::new("unshare").args(["-n", "true"]).output();
    if !probe.as_ref().is_ok_and(|o| o.status.success()) {
        let why = match &probe {
            Ok(o) => String::from_utf8_lossy(&o.stderr).trim().to_string(),
            Err(e) => format!("unshare: {e}"),
        };
        assert!(
            !in_ci(),
            "{name}: cannot make a network namespace in CI ({why}); the DDS tests need root"
        );
        eprintln!("skipped: {name} needs a network namespace of its own (unshare -n: {why})");
        return false;
    }
    let exe = std::env::current_exe().expect("the test binary's path");
    let out = Command::new("unshare")
        .args(["-n", "sh", "-c", "ip link set lo up && exec \"$@\"", "sh"])
        .arg(exe)
        .args(["--exact", name, "--nocapture", "--test-threads=1"])
        .env(INSIDE, "1")
        .env("CYCLONEDDS_URI", CYCLONEDDS_URI)
        .output()
        .expect("running unshare");
    print!("{}", String::from_utf8_lossy(&out.stdout));
    eprint!("{}", String::from_utf8_lossy(&out.stderr));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success() && stdout.contains("1 passed"),
        "{name} failed inside its network namespace ({})",
        out.status
    );
    false
}
