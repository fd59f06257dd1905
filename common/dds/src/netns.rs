//! Tests that open DDS participants run in a private network namespace: only a loopback
//! interface, so that nothing they send leaves the machine and no other DDS traffic reaches them.
//!
//! A test calls [`in_private_network`] first and goes on only when it returns true:
//!
//! ```no_run
//! #[test]
//! fn talks_dds() {
//!     if !armpose_dds::netns::in_private_network("talks_dds") {
//!         return;
//!     }
//!     // ... participants ...
//! }
//! ```

use std::process::Command;

/// Set in the environment of a test run inside the namespace.
pub const INSIDE: &str = "ARMPOSE_PRIVATE_NETWORK";

/// What the namespace runs: the loopback interface up, then the test binary.
const SCRIPT: &str = r#"ip link set lo up && exec "$0" "$@""#;

/// Whether the run is CI's (`CI=true`), where a test must not be skipped.
fn in_ci() -> bool {
    std::env::var("CI").as_deref() == Ok("true")
}

/// Why no private network namespace can be made here, if none can (`unshare -n` needs root or
/// user namespaces; `ip` brings up its loopback interface).
fn unavailable() -> Option<String> {
    match Command::new("unshare")
        .args(["-n", "sh", "-c", "ip link set lo up"])
        .output()
    {
        Ok(o) if o.status.success() => None,
        Ok(o) => Some(format!(
            "`unshare -n sh -c 'ip link set lo up'` failed: {}",
            String::from_utf8_lossy(&o.stderr).trim()
        )),
        Err(e) => Some(format!("unshare: {e}")),
    }
}

/// True when already inside a private network namespace (the marker [`INSIDE`] is set): the
/// caller runs its test body. Otherwise runs test `test_name` of this test binary again inside
/// `unshare -n`, asserts that it passed, and returns false; the caller returns. Where no
/// namespace can be made, says `skipped: ...` and returns false, or panics in CI (`CI=true`).
pub fn in_private_network(test_name: &str) -> bool {
    if std::env::var_os(INSIDE).is_some() {
        return true;
    }
    if let Some(why) = unavailable() {
        assert!(
            !in_ci(),
            "{test_name}: no private network namespace in CI ({why}); it runs as root there"
        );
        eprintln!("skipped: {test_name} needs a private network namespace ({why})");
        return false;
    }
    // One namespace's test at a time per test binary: each runs whole processes (a service set,
    // its peers) that a parallel one would starve of the machine's cores.
    static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let exe = std::env::current_exe().expect("the test binary's path");
    let out = Command::new("unshare")
        .args(["-n", "sh", "-c", SCRIPT])
        .arg(&exe)
        .args([test_name, "--exact", "--nocapture", "--test-threads=1"])
        .env(INSIDE, "1")
        .output()
        .expect("running unshare");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    print!("{stdout}");
    eprint!("{stderr}");
    assert!(
        out.status.success(),
        "{test_name} failed inside its private network namespace ({})",
        out.status
    );
    assert!(
        stdout.contains("1 passed"),
        "{test_name} did not run inside its private network namespace: is it the test's full \
         name (module path included)?"
    );
    false
}
