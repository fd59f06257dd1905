//! Transport comparison: one hop of a depth frame between two processes, through iceoryx2 shared
//! memory against the copying baseline a user would otherwise write (a Unix domain stream socket
//! carrying length-prefixed, bincode-serialized frames), for payloads from 4 KB to 2.4 MB
//! (614400 B is one 640 x 480 u16 depth frame; 2.4 MB is four of them).
//!
//! The binary spawns itself (`--role receiver`) as the receiving process, once per payload size
//! and receiver mode, so that sender and receiver are two real processes.
//!
//! What one hop measures (CLOCK_MONOTONIC, which is system-wide on Linux, read in both processes):
//! - iceoryx2: from just before `send()` (the sender has loaned the sample and written the whole
//!   frame into it: a real source writes its frame there, so that write is the sender's cost,
//!   not the hop's) until the receiver holds the sample and has read one u16 in every 4 KB page
//!   of it (so that the receiver could read the whole frame and any page fault is paid; after
//!   the warm-up the sample pool's pages are mapped and none is left). Then the sender calls
//!   `notify()` on the event service of the same name to wake a sleeping receiver.
//! - Unix socket: from just before serialization (the frame sits in the sender's `Vec<u16>`)
//!   until the receiver has read the length prefix and all the bytes and decoded them into its
//!   own `Frame { seq, t_ns, data: Vec<u16> }` (bincode 2, `config::standard()`).
//!
//! Receiver modes: `poll` spins on `subscriber.receive()` / on a nonblocking socket (the cost of
//! moving the data); the sleeping modes pay the wake-up: `listener` (`Listener::blocking_wait`),
//! `waitset` (a `WaitSet` with the listener attached), `spin+block` (sleeps in `ppoll` on the
//! listener's file descriptor until `--spin-lead-us` before the frame expected from the recent
//! send times and their mean interval, so that an early frame still wakes it, spins
//! on `receive()` until `--spin-after-us` past the expected time, then blocks on the listener),
//! and for the socket a blocking read.
//!
//! The sender is paced, not back-to-back, so that sleeping receivers really sleep between
//! messages: it writes the frame, then sends it on a steady clock (sleeping, then spinning the
//! last millisecond), as a camera delivers frames at its frame rate. Every size and mode runs
//! unpinned (the scheduler places both processes, as services run by default); the frame size
//! runs again with the sender pinned to CPU 0 and the receiver to CPU 1. Finally each receiver's
//! CPU use (getrusage RUSAGE_SELF in the receiver, user + system) is measured idle (no messages)
//! and while receiving 614 KB frames at 30 Hz. Where the machine allows it, the sleeping
//! receivers run once more with the idle CPUs held awake (PM QoS), and once more with that and
//! both sides under real-time scheduling (SCHED_FIFO 10): the default service set's set-up.
//!
//! Usage: `cargo run --release -p armpose-benches --bin transport [-- --quick]`; writes
//! `benches/results/transport.json`, `transport_p50.png` and `transport_p99.png` (not with
//! `--quick` unless `--out-dir` is given).

mod receiver;
mod report;
mod sender;
mod wire;

use std::hint::black_box;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, anyhow, bail};
use armpose_benches::machine;
use armpose_stage::WakeupHold;
use clap::Parser;
use iceoryx2::prelude::*;
use serde_json::json;

use crate::report::{idle_row, print_header, print_idle_header, row};
use crate::sender::{Job, Runner};
use crate::wire::{
    AWAKE_CASES, BUFFER, CASES, FRAME_BYTES, IDLE_CASES, Mode, PINNED_CASES, REALTIME_PRIORITY,
    ReceiverSpec, SIZES, Transport,
};

#[derive(Parser, Debug)]
#[command(about = "One hop of a depth frame: iceoryx2 against a Unix socket with bincode")]
struct Args {
    /// Short smoke run: few messages, short idle tests, no files written unless --out-dir.
    #[arg(long)]
    quick: bool,
    /// Where to write transport.json and the plots [default: benches/results].
    #[arg(long)]
    out_dir: Option<PathBuf>,
    /// Messages measured per size and mode, after the warm-up [default: 2000, 200 with --quick;
    /// half of it for 2.4 MB].
    #[arg(long)]
    count: Option<u64>,
    /// Only these payload sizes in bytes (comma separated, even numbers).
    #[arg(long, value_delimiter = ',')]
    sizes: Option<Vec<usize>>,
    /// spin+block: how long before the expected frame the receiver stops sleeping and spins.
    #[arg(long, default_value_t = 300)]
    spin_lead_us: u64,
    /// spin+block: how long after the expected frame it keeps spinning before it blocks.
    #[arg(long, default_value_t = 150)]
    spin_after_us: u64,
    /// Skip the idle-CPU measurement.
    #[arg(long)]
    skip_idle: bool,
    /// Skip the second set of 614 KB runs with the sender pinned to CPU 0 and the receiver to
    /// CPU 1.
    #[arg(long)]
    skip_pinned: bool,
    /// Skip the 614 KB runs with the idle CPUs held awake (PM QoS through /dev/cpu_dma_latency,
    /// as the launcher's `cpu_wakeup_latency_us = 0`; needs write access to it).
    #[arg(long)]
    skip_awake: bool,
    /// Skip the 614 KB runs with the CPUs held awake and both sides under real-time scheduling
    /// (SCHED_FIFO, as the launcher's `realtime_priority`; needs root or CAP_SYS_NICE).
    #[arg(long)]
    skip_realtime: bool,
    /// Internal: `receiver` runs this process as the receiving side.
    #[arg(long, hide = true)]
    role: Option<String>,
    /// Internal: the receiver's job, as JSON.
    #[arg(long, hide = true)]
    spec: Option<String>,
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    match args.role.as_deref() {
        Some("receiver") => {
            let spec: ReceiverSpec = serde_json::from_str(
                args.spec
                    .as_deref()
                    .ok_or_else(|| anyhow!("--role receiver needs --spec"))?,
            )
            .context("parsing --spec")?;
            receiver::receiver_main(&spec)
        }
        Some(other) => bail!("unknown role {other:?}"),
        None => sender_main(&args),
    }
}

/// The sending process: runs every job of the plan, prints the tables and verdicts, writes
/// transport.json and the plots.
fn sender_main(args: &Args) -> anyhow::Result<()> {
    let wall = Instant::now();
    set_log_level_from_env_or(LogLevel::Error);
    armpose_stage::cleanup_dead_nodes();
    let nproc = machine::nproc();
    let cpu_model = machine::cpu_model();
    let load_start = machine::loadavg();
    println!("transport benchmark: {cpu_model}, {nproc} cores, load average {load_start}");
    if let Some(l1) = load_start
        .split_whitespace()
        .next()
        .and_then(|s| s.parse::<f64>().ok())
        && l1 > 0.5 * nproc as f64
    {
        println!("  warning: the machine is busy (1-min load {l1}); latencies will suffer");
    }

    let quick = args.quick;
    let count = args.count.unwrap_or(if quick { 200 } else { 2000 });
    let warmup = if quick { 20 } else { 100 };
    let sizes: Vec<(usize, &'static str)> = match &args.sizes {
        None => SIZES.to_vec(),
        Some(list) => list
            .iter()
            .map(|&b| {
                let label = SIZES
                    .iter()
                    .find(|(s, _)| *s == b)
                    .map_or("custom", |(_, l)| l);
                (b, label)
            })
            .collect(),
    };
    if let Some((b, _)) = sizes.iter().find(|(b, _)| *b < 2 || b % 2 != 0) {
        bail!("payload size {b} is not an even number of bytes");
    }
    let mut runner = Runner::new(args.spin_lead_us * 1000, args.spin_after_us * 1000, nproc)?;

    // Pacing: the polling receivers get 1 kHz, the sleeping ones 500 Hz (they sleep ~2 ms
    // between frames); large socket frames get more room so that none queues behind the last.
    let period_for = |bytes: usize, transport: Transport, mode: Mode| -> u64 {
        let base: u64 = if mode.sleeps() { 2_000_000 } else { 1_000_000 };
        match transport {
            Transport::Iox => base,
            // A socket hop of a large frame takes about a millisecond per MB here: leave room
            // for about three of them between frames.
            Transport::Uds => base.max(bytes as u64 * 3),
        }
    };

    print_header();
    // Every size and case unpinned (where the scheduler puts them, as a service runs by
    // default), then the frame size once more with the sender on CPU 0, the receiver on CPU 1.
    // Then, where the machine allows it, the sleeping receivers once more with the idle CPUs
    // held awake (PM QoS), unpinned, as the launcher runs the stages.
    let awake_ok = !args.skip_awake && sizes.iter().any(|(b, _)| *b == FRAME_BYTES) && {
        match WakeupHold::request(0) {
            Ok(_) => true,
            Err(e) => {
                println!("  not measured with the CPUs held awake: {e}");
                false
            }
        }
    };
    // Then, where permitted too, those once more with both sides under real-time scheduling.
    let realtime_ok = awake_ok && !args.skip_realtime && {
        let probe = std::thread::spawn(|| armpose_stage::set_realtime_priority(REALTIME_PRIORITY));
        match probe
            .join()
            .map_err(|_| anyhow!("the real-time probe panicked"))?
        {
            Ok(()) => true,
            Err(e) => {
                println!("  not measured under real-time scheduling: {e}");
                false
            }
        }
    };
    // (bytes, size, transport, mode, pinned, CPUs awake, real time)
    let mut plan: Vec<(usize, &'static str, Transport, Mode, bool, bool, bool)> = Vec::new();
    for &(bytes, size) in &sizes {
        for &(transport, mode) in &CASES {
            plan.push((bytes, size, transport, mode, false, false, false));
        }
    }
    if !args.skip_pinned && nproc >= 2 && sizes.iter().any(|(b, _)| *b == FRAME_BYTES) {
        for &(transport, mode) in &PINNED_CASES {
            plan.push((FRAME_BYTES, "614 KB", transport, mode, true, false, false));
        }
    }
    if awake_ok {
        for &(transport, mode) in &AWAKE_CASES {
            plan.push((FRAME_BYTES, "614 KB", transport, mode, false, true, false));
        }
    }
    if realtime_ok {
        for &(transport, mode) in &AWAKE_CASES {
            plan.push((FRAME_BYTES, "614 KB", transport, mode, false, true, true));
        }
    }
    let mut rows = Vec::new();
    for (i, &(bytes, size, transport, mode, pinned, awake, realtime)) in plan.iter().enumerate() {
        if pinned && (i == 0 || !plan[i - 1].4) {
            println!("  pinned: sender on CPU 0, receiver on CPU 1");
        }
        if awake && !realtime && (i == 0 || !plan[i - 1].5) {
            println!("  idle CPUs held awake (PM QoS, wake-up latency 0 us), unpinned");
        }
        if realtime && (i == 0 || !plan[i - 1].6) {
            println!(
                "  idle CPUs held awake and both sides under SCHED_FIFO {REALTIME_PRIORITY}, \
                 unpinned (the default service set's set-up)"
            );
        }
        let job = Job {
            bytes,
            transport,
            mode,
            warmup,
            count: if bytes > 2_000_000 { count / 2 } else { count },
            period_ns: period_for(bytes, transport, mode),
            idle_ns: None,
            pinned,
            awake,
            realtime,
        };
        let report = runner
            .run(&job)
            .with_context(|| format!("{size} {transport:?} {mode:?}"))?;
        black_box(report.checksum);
        let r = row(&job, size, &report);
        r.print();
        rows.push(r);
    }

    // Idle CPU of the receivers: no messages for a while, then 30 Hz of 614 KB frames.
    let mut idle_rows = Vec::new();
    if !args.skip_idle {
        let (idle_s, active_s) = if quick { (0.5, 0.5) } else { (3.0, 3.0) };
        print_idle_header(idle_s, active_s);
        let awake_idle = AWAKE_CASES
            .iter()
            .filter(|_| awake_ok)
            .map(|&(t, m)| (t, m, true));
        for (transport, mode, awake) in IDLE_CASES
            .iter()
            .map(|&(t, m)| (t, m, false))
            .chain(awake_idle)
        {
            let (idle, active) = if mode == Mode::Poll {
                (idle_s / 2.0, active_s / 2.0)
            } else {
                (idle_s, active_s)
            };
            let period_ns = 1_000_000_000 / 30;
            let active_msgs = ((active * 1e9) / period_ns as f64).round() as u64;
            let job = Job {
                bytes: FRAME_BYTES,
                transport,
                mode,
                warmup: 1,
                count: active_msgs,
                period_ns,
                idle_ns: Some((idle * 1e9) as u64),
                pinned: false,
                awake,
                realtime: false,
            };
            let report = runner
                .run(&job)
                .with_context(|| format!("idle test {transport:?} {mode:?}"))?;
            let r = idle_row(&job, &report);
            r.print();
            idle_rows.push(r);
        }
    }

    let verdict = report::verdicts(&rows, &idle_rows);

    let wall_s = wall.elapsed().as_secs_f64();
    let load_end = machine::loadavg();
    println!("wall time {wall_s:.1} s; load average at the end {load_end}");

    let out_dir = match (&args.out_dir, quick) {
        (Some(d), _) => Some(d.clone()),
        (None, false) => Some(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("results")),
        (None, true) => None,
    };
    if let Some(dir) = out_dir {
        std::fs::create_dir_all(&dir)?;
        let args_given: Vec<String> = std::env::args().skip(1).collect();
        let command = if args_given.is_empty() {
            "cargo run --release -p armpose-benches --bin transport".to_string()
        } else {
            format!(
                "cargo run --release -p armpose-benches --bin transport -- {}",
                args_given.join(" ")
            )
        };
        let doc = json!({
            "benchmark": "transport",
            "date_utc": machine::utc_now(),
            "command": command,
            "machine": {
                "cpu_model": cpu_model,
                "nproc": nproc,
                "kernel": machine::kernel(),
                "loadavg_start": load_start,
                "loadavg_end": load_end,
            },
            "settings": {
                "quick": quick,
                "warmup": warmup,
                "count": count,
                "count_note": "half the count for payloads above 2 MB",
                "subscriber_buffer": BUFFER,
                "spin_lead_us": args.spin_lead_us,
                "spin_after_us": args.spin_after_us,
                "bincode_config": "standard (varint integers)",
                "iceoryx2_latency": "before send() (frame already written into the loaned \
                    sample) -> receiver holds the sample and has read one u16 per 4 KB page",
                "uds_latency": "before bincode encoding -> receiver has read and decoded the \
                    whole frame into a Vec<u16>",
                "clock": "CLOCK_MONOTONIC in both processes",
                "pinning": "none, except the rows with pinned = true (sender CPU 0, receiver \
                    CPU 1)",
                "cpus_awake": "rows with cpus_awake = true ran while the sender held \
                    /dev/cpu_dma_latency at 0 us (idle CPUs poll instead of halting)",
                "realtime": "rows with realtime = true ran with sender and receiver under \
                    SCHED_FIFO 10, CPUs held awake too; their receivers' idle CPU is that of \
                    the same receiver with the CPUs held awake",
                "sender": "frame written first, then sent on a steady clock (sleep, then spin \
                    the last 1 ms, at most half the period)",
                "period_us": "1000 polling, 2000 sleeping receivers; UDS at least 3 ns per byte",
            },
            "results": rows,
            "idle_cpu": idle_rows,
            "verdict": verdict,
            "wall_s": wall_s,
        });
        let json_path = dir.join("transport.json");
        std::fs::write(&json_path, serde_json::to_string_pretty(&doc)? + "\n")?;
        report::plots(&dir, &rows)?;
        println!("wrote {}", json_path.display());
    }
    Ok(())
}
