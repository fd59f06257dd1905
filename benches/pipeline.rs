//! The end-to-end latency harness: starts the real service set (launcher, real processes, the
//! committed default config's threads and stride) on a replay source, decoded ahead of time,
//! (1) at 30 Hz for 60 s, (2) in lockstep as fast as it goes, (3) at 30 Hz for 20 s with
//! ordinary scheduling instead of the config's real-time priority, for comparison, (4) kills
//! a stage with SIGKILL and times the next pose that passed through its successor, and (5) at
//! 30 Hz for 20 s with classify's stride fixed (no `--max-stride`), for comparison with the
//! config's stride that grows under load. Reads the traces in the messages
//! (through `armpose demo --json`) and writes benches/results/pipeline.json plus plots.
//!
//! `cargo run --release -p armpose-benches --bin pipeline [-- --seconds 60 --quick]`

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use armpose_messages::{Pose, StageId, now_ns, topics};
use armpose_stage::{Ports, Shutdown};
use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let quick = args.iter().any(|a| a == "--quick");
    let seconds: f64 = args
        .windows(2)
        .find(|w| w[0] == "--seconds")
        .map(|w| w[1].parse())
        .transpose()?
        .unwrap_or(if quick { 10.0 } else { 60.0 });
    let root = Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf();
    let bin = std::env::current_exe()?.parent().unwrap().join("armpose");
    if !bin.is_file() {
        bail!(
            "{} not found: build with `cargo build --release --workspace`",
            bin.display()
        );
    }
    let work = std::env::temp_dir().join("armpose-pipeline-bench");
    std::fs::create_dir_all(&work)?;
    let data = work.join("replay300");
    if !data.join("manifest.json").is_file() {
        eprintln!(
            "making the replay dataset (300 frames, 30 Hz) in {}",
            data.display()
        );
        let st = Command::new(&bin)
            .args([
                "synth",
                "--frames",
                "300",
                "--fps",
                "30",
                "--seed",
                "5",
                "--overwrite",
                "--out",
            ])
            .arg(&data)
            .status()?;
        if !st.success() {
            bail!("armpose synth failed");
        }
    }
    let started = Instant::now();
    let machine = machine();
    let ns = format!("bench{}", std::process::id());

    let phase = |tag: &str, set_up: SetUp, secs: f64| -> anyhow::Result<_> {
        let cfg = write_config(
            &work,
            &format!("{ns}{tag}"),
            &data,
            set_up,
            &format!("cfg_{tag}.toml"),
        )?;
        let report = run_demo(&bin, &cfg, secs, &work.join(format!("r_{tag}.json")))?;
        Ok((cfg, report))
    };
    let short = if quick { 10.0 } else { 20.0 };
    // (1) 30 Hz for `seconds`.
    let (cfg30, r30) = phase("30hz", SetUp::DEFAULT, seconds)?;
    // (2) lockstep, as fast as it goes.
    let lockstep = SetUp {
        lockstep: true,
        ..SetUp::DEFAULT
    };
    let (_, rlock) = phase("lock", lockstep, if quick { 10.0 } else { 30.0 })?;
    // (3) the same at 30 Hz, without real-time scheduling.
    let (_, rord) = phase(
        "ord",
        SetUp {
            realtime: false,
            ..SetUp::DEFAULT
        },
        short,
    )?;
    // (4) kill -9 of each stage in turn: time to the next pose through its successor.
    let restarts = restart_times(
        &bin,
        &cfg30,
        &format!("{ns}30hz"),
        if quick { 1 } else { 3 },
    )?;
    // (5) the same at 30 Hz, classify's stride fixed at the config's finest.
    let fixed = SetUp {
        adaptive_stride: false,
        ..SetUp::DEFAULT
    };
    let (_, rfixed) = phase("fixed", fixed, short)?;

    let report = serde_json::json!({
        "machine": machine,
        "command": "cargo run --release -p armpose-benches --bin pipeline",
        "seconds": seconds,
        "wall_s": started.elapsed().as_secs_f64(),
        "at_30hz": r30,
        "lockstep": rlock,
        "at_30hz_ordinary_scheduling": rord,
        "kill9_to_next_pose_ms": restarts,
        "at_30hz_fixed_stride": rfixed,
    });
    let out = root.join("benches/results");
    std::fs::create_dir_all(&out)?;
    std::fs::write(
        out.join("pipeline.json"),
        serde_json::to_string_pretty(&report)?,
    )?;
    plots(&out, &r30, &rlock)?;
    print_summary(&report);
    Ok(())
}

/// The machine, as pipeline.json describes it: CPU model and cores.
fn machine() -> serde_json::Value {
    serde_json::json!({
        "cpu": armpose_benches::machine::cpu_model(),
        "cores": armpose_benches::machine::nproc(),
    })
}

/// How a bench phase runs the committed default config.
#[derive(Clone, Copy)]
struct SetUp {
    /// Frame n+1 only after the pose of frame n (else 30 Hz).
    lockstep: bool,
    /// The config's real-time scheduling (else ordinary).
    realtime: bool,
    /// Classify's stride that grows under load (else fixed at its finest).
    adaptive_stride: bool,
}

impl SetUp {
    /// The committed config as it is, at 30 Hz.
    const DEFAULT: SetUp = SetUp {
        lockstep: false,
        realtime: true,
        adaptive_stride: true,
    };
}

/// A config of the committed default's stages (threads, stride) on a replay source, set up as
/// `set_up` says.
fn write_config(
    work: &Path,
    ns: &str,
    data: &Path,
    set_up: SetUp,
    name: &str,
) -> anyhow::Result<PathBuf> {
    let SetUp {
        lockstep,
        realtime,
        adaptive_stride,
    } = set_up;
    let mut cfg: toml::Table = toml::from_str(include_str!("../models/pipeline.toml"))?;
    cfg.insert("namespace".into(), ns.into());
    if !realtime {
        cfg.remove("realtime_priority");
    }
    if !adaptive_stride {
        let args = cfg
            .get_mut("stages")
            .and_then(|s| s.get_mut(StageId::Classify.name()))
            .and_then(|c| c.get_mut("args"))
            .and_then(|a| a.as_array_mut())
            .context("the default config has no classify args")?;
        let mut kept = Vec::new();
        let mut it = std::mem::take(args).into_iter();
        while let Some(a) = it.next() {
            if matches!(a.as_str(), Some("--max-stride" | "--budget-ms")) {
                it.next();
            } else {
                kept.push(a);
            }
        }
        *args = kept;
    }
    let mut src = toml::Table::new();
    src.insert("kind".into(), "replay".into());
    src.insert("data".into(), data.display().to_string().into());
    src.insert("loop".into(), true.into());
    if lockstep {
        src.insert("lockstep".into(), true.into());
    } else {
        src.insert("rate_hz".into(), 30.0.into());
    }
    cfg.insert("source".into(), src.into());
    let path = work.join(name);
    std::fs::write(&path, toml::to_string(&cfg)?)?;
    Ok(path)
}

/// Runs `armpose demo` on `cfg` and returns its JSON report, with the classify stage's changes of
/// stride (its log lines "stride a -> b: ...") added as `classify_stride_changes`.
fn run_demo(
    bin: &Path,
    cfg: &Path,
    seconds: f64,
    json: &Path,
) -> anyhow::Result<serde_json::Value> {
    eprintln!("running {} for {seconds} s", cfg.display());
    let mut child = Command::new(bin)
        .args(["demo", "--seconds", &seconds.to_string(), "--config"])
        .arg(cfg)
        .arg("--json")
        .arg(json)
        .stdout(Stdio::inherit())
        .stderr(Stdio::piped())
        // The stages log at warn level in the demo; the stride's changes back to finer are info.
        .env("RUST_LOG", "warn,armpose_classify=info")
        .spawn()?;
    let mut changes = Vec::new();
    for line in BufReader::new(child.stderr.take().context("demo's stderr")?).lines() {
        let line = line?;
        eprintln!("{line}");
        if let Some(i) = line.find("stride ").filter(|_| line.contains(" -> ")) {
            changes.push(serde_json::Value::from(&line[i..]));
        }
    }
    let st = child.wait()?;
    if !st.success() {
        bail!("armpose demo with {} failed", cfg.display());
    }
    let mut report: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(json)?)?;
    report["classify_stride_changes"] = changes.into();
    Ok(report)
}

/// Starts the set, kills each stage (classify, vote, kinematics) `rounds` times with SIGKILL and
/// measures the time from the kill to the first pose that its successor processed.
fn restart_times(
    bin: &Path,
    cfg: &Path,
    ns: &str,
    rounds: usize,
) -> anyhow::Result<serde_json::Value> {
    let mut child = Command::new(bin)
        .args(["up", "--config"])
        .arg(cfg)
        .env("RUST_LOG", "info")
        .stderr(Stdio::piped())
        .stdout(Stdio::null())
        .spawn()?;
    let (tx, rx) = mpsc::channel::<(String, u32)>();
    let stderr = child.stderr.take().context("launcher stderr")?;
    std::thread::spawn(move || {
        for line in BufReader::new(stderr).lines().map_while(Result::ok) {
            if let Some(i) = line.find("started ") {
                let rest = &line[i + 8..];
                let mut it = rest.split(" (pid ");
                if let (Some(stage), Some(pid)) = (it.next(), it.next())
                    && let Ok(pid) = pid.trim_end_matches(')').parse()
                {
                    let _ = tx.send((stage.to_string(), pid));
                }
            }
        }
    });
    let result = (|| -> anyhow::Result<serde_json::Value> {
        let shutdown = Shutdown::install()?;
        let ports = Ports::new("armpose-bench", ns)?;
        let pose = ports.input::<Pose>(topics::POSE, |p| p.meta.seq_key())?;
        let mut pids = std::collections::HashMap::new();
        let mut out = serde_json::Map::new();
        // Wait for the first poses.
        wait_pose(&ports, &shutdown, &pose, Duration::from_secs(60), |_| true)?;
        for (stage, slot) in
            [StageId::Classify, StageId::Vote, StageId::Kinematics].map(|s| (s.name(), s))
        {
            let mut times = Vec::new();
            for _ in 0..rounds {
                while let Ok((s, p)) = rx.try_recv() {
                    pids.insert(s, p);
                }
                let pid = *pids.get(stage).context("no pid for the stage")?;
                // A stage that ran 5 s or more restarts after the shortest backoff.
                std::thread::sleep(Duration::from_secs(6));
                let t_kill = now_ns();
                kill(Pid::from_raw(pid as i32), Signal::SIGKILL)?;
                let got = wait_pose(&ports, &shutdown, &pose, Duration::from_secs(30), |p| {
                    p.meta.trace.received_ns[slot as usize] > t_kill
                })?;
                times.push((got - t_kill) as f64 / 1e6);
                std::thread::sleep(Duration::from_millis(500));
                while let Ok((s, p)) = rx.try_recv() {
                    pids.insert(s, p);
                }
            }
            out.insert(stage.into(), serde_json::json!(times));
        }
        Ok(out.into())
    })();
    let _ = kill(Pid::from_raw(child.id() as i32), Signal::SIGTERM);
    let _ = child.wait();
    result
}

/// Waits for a pose that `accept`s; returns its arrival time.
fn wait_pose(
    ports: &Ports,
    shutdown: &Shutdown,
    pose: &armpose_stage::Input<Pose>,
    timeout: Duration,
    accept: impl Fn(&Pose) -> bool,
) -> anyhow::Result<u64> {
    let start = Instant::now();
    let mut got = None;
    ports.run(
        shutdown,
        &[pose.listener()],
        Duration::from_millis(20),
        |_| {
            pose.drain(|p| {
                if got.is_none() && accept(p) {
                    got = Some(now_ns());
                }
            })?;
            Ok(got.is_none() && start.elapsed() < timeout)
        },
    )?;
    got.context("no pose arrived in time")
}

fn plots(out: &Path, r30: &serde_json::Value, rlock: &serde_json::Value) -> anyhow::Result<()> {
    let cdf = |r: &serde_json::Value| -> Vec<(f64, f64)> {
        r["latency_cdf"]
            .as_array()
            .map(|a| {
                a.iter()
                    .filter_map(|p| Some((p["ms"].as_f64()?, p["quantile"].as_f64()?)))
                    .collect()
            })
            .unwrap_or_default()
    };
    armpose_metrics::plots::line_chart(
        out.join("pipeline_latency_cdf.png"),
        "Capture-to-pose latency (CDF)",
        "latency (ms)",
        "fraction of frames",
        &[("30 Hz".into(), cdf(r30)), ("lockstep".into(), cdf(rlock))],
    )?;
    let names: Vec<String> = StageId::ALL
        .iter()
        .map(|s| s.name().to_string())
        .chain(
            [
                "capture->classify",
                "classify->vote",
                "vote->kinematics",
                "kinematics->consumer",
            ]
            .iter()
            .map(|h| format!("hop {h}")),
        )
        .collect();
    let values: Vec<Option<f64>> = names
        .iter()
        .map(|n| r30["stages"][n]["p50_ms"].as_f64())
        .collect();
    let top = values.iter().flatten().cloned().fold(1.0, f64::max) * 1.1;
    armpose_metrics::plots::bar_chart(
        out.join("pipeline_stages.png"),
        "Per-stage and per-hop p50 at 30 Hz (ms)",
        "ms",
        &names,
        &values,
        (0.0, top),
    )?;
    Ok(())
}

fn print_summary(r: &serde_json::Value) {
    for (name, k) in [
        ("30 Hz", "at_30hz"),
        ("lockstep", "lockstep"),
        ("30 Hz, ordinary scheduling", "at_30hz_ordinary_scheduling"),
        ("30 Hz, classify's stride fixed", "at_30hz_fixed_stride"),
    ] {
        let x = &r[k];
        println!(
            "{name}: {} poses, {:.1} fps, latency p50 {:.1} ms p99 {:.1} ms max {:.1} ms, hops p50 sum {:.3} ms, skipped {}",
            x["poses"],
            x["fps"].as_f64().unwrap_or(0.0),
            x["latency_ms"]["p50"].as_f64().unwrap_or(0.0),
            x["latency_ms"]["p99"].as_f64().unwrap_or(0.0),
            x["latency_ms"]["max"].as_f64().unwrap_or(0.0),
            x["hops_p50_sum_ms"].as_f64().unwrap_or(0.0),
            x["skipped"]
        );
    }
    println!("kill -9 to next pose (ms): {}", r["kill9_to_next_pose_ms"]);
}
