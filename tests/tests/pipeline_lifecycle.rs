//! The service set's processes start, stall, die and end: stages started by hand in any order,
//! a stopped stage reported as a stall, a killed stage restarted with nothing of it left behind,
//! a stage that keeps failing given up, a configuration error stopping the set, and one launcher
//! per namespace whose stages die with it.
//!
//! The set runs as real processes (`armpose up` / `armpose demo`, or the stage binaries started
//! by hand) over real iceoryx2 shared memory. Every test works in a namespace of its own, so that
//! tests running at once never share a topic, and ends every process it started, also when an
//! assertion fails (see `armpose_e2e::pipeline`).

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use armpose_e2e::pipeline::{
    Namespace, alive, cmdline, dataset, echo, namespace_pids, pose_seqs, q, replay_capture, stage,
    started_pids, still_running_then_stopped_cleanly, write_config, write_executable,
};
use armpose_e2e::{Proc, armpose};
use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;

/// The scheduling policy and real-time priority of a process (/proc/PID/stat fields 41 and 40;
/// policy 1 is SCHED_FIFO).
fn scheduling(pid: i32) -> Option<(u32, u32)> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // Fields after the command name, which may hold spaces: field 3 is the first.
    let rest: Vec<&str> = stat[stat.rfind(')')? + 2..].split(' ').collect();
    Some((rest.get(38)?.parse().ok()?, rest.get(37)?.parse().ok()?))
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
