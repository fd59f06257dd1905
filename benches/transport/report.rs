//! What the reports come to: a [`Row`] of latency figures per job and an [`IdleRow`] of CPU use
//! per idle test (both as in transport.json), their tables on stdout, the frame-size verdicts
//! and the p50/p99 plots.

use std::path::Path;

use anyhow::anyhow;
use hdrhistogram::Histogram;
use serde::Serialize;
use serde_json::json;

use crate::sender::Job;
use crate::wire::{
    CASES, FRAME_BYTES, IDLE_CPU_LIMIT_PCT, Mode, ReceiverReport, Transport, histogram_of,
};

/// Latency statistics of one job, in microseconds.
#[derive(Debug, Clone, Serialize)]
pub struct Row {
    bytes: usize,
    size: &'static str,
    transport: &'static str,
    mode: &'static str,
    p50_us: f64,
    p99_us: f64,
    max_us: f64,
    mean_us: f64,
    n: usize,
    lost: u64,
    period_us: f64,
    /// spin+block only: share of messages caught by the spin, and of those that came before
    /// it (waking the timed sleep), %; the rest came after it.
    #[serde(skip_serializing_if = "Option::is_none")]
    spin_hit_pct: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    early_pct: Option<f64>,
    /// spin+block only: |send time - predicted send time|, median and p99, us.
    #[serde(skip_serializing_if = "Option::is_none")]
    pred_err_p50_us: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pred_err_p99_us: Option<f64>,
    /// spin+block only: how late its timed sleeps ended, median and p99, us.
    #[serde(skip_serializing_if = "Option::is_none")]
    timer_late_p50_us: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    timer_late_p99_us: Option<f64>,
    /// Scheduled send -> send timestamp (sender wake-up, loan, writing the frame), us.
    sender_lag_p50_us: f64,
    sender_lag_p99_us: f64,
    /// Sender pinned to CPU 0 and receiver to CPU 1.
    pinned: bool,
    /// Idle CPUs held awake (PM QoS wake-up latency 0 us) during the run.
    cpus_awake: bool,
    /// Both sides under real-time scheduling (SCHED_FIFO 10).
    realtime: bool,
    #[serde(skip)]
    key: (Transport, Mode),
}

/// A histogram of the latencies (ns) of the measured messages (sequence numbers from..to).
fn measured(report: &ReceiverReport, from: u64, to: u64) -> Histogram<u64> {
    histogram_of(
        report
            .samples
            .iter()
            .filter(|(seq, _)| (from..to).contains(seq))
            .map(|&(_, lat)| lat),
    )
}

/// ns as us.
fn us(ns: u64) -> f64 {
    ns as f64 / 1000.0
}

/// The latency figures of a job from its receiver's report (`size`: the payload's label).
pub fn row(job: &Job, size: &'static str, report: &ReceiverReport) -> Row {
    let lat = measured(report, job.warmup, job.warmup + job.count);
    let hybrid = job.mode == Mode::Hybrid;
    let share = |hits: u64| 100.0 * hits as f64 / report.samples.len().max(1) as f64;
    Row {
        bytes: job.bytes,
        size,
        transport: job.transport.label(),
        mode: job.mode.label(),
        p50_us: us(lat.value_at_quantile(0.5)),
        p99_us: us(lat.value_at_quantile(0.99)),
        max_us: us(lat.max()),
        mean_us: lat.mean() / 1000.0,
        n: lat.len() as usize,
        lost: report.lost,
        period_us: us(job.period_ns),
        spin_hit_pct: hybrid.then(|| share(report.spin_hits)),
        early_pct: hybrid.then(|| share(report.sleep_hits)),
        pred_err_p50_us: hybrid.then(|| us(report.pred_err_p50_ns)),
        pred_err_p99_us: hybrid.then(|| us(report.pred_err_p99_ns)),
        timer_late_p50_us: hybrid.then(|| us(report.overshoot_p50_ns)),
        timer_late_p99_us: hybrid.then(|| us(report.overshoot_p99_ns)),
        sender_lag_p50_us: us(report.sender_lag_p50_ns),
        sender_lag_p99_us: us(report.sender_lag_p99_ns),
        pinned: job.pinned,
        cpus_awake: job.awake,
        realtime: job.realtime,
        key: (job.transport, job.mode),
    }
}

/// The header of the latency table ([`Row::print`]).
pub fn print_header() {
    println!(
        "{:>8} {:>12} {:>14} {:>9} {:>9} {:>9} {:>6} {:>5}",
        "size", "transport", "receiver", "p50 us", "p99 us", "max us", "n", "lost"
    );
}

impl Row {
    /// Prints the row as a line of the latency table, spin+block's details after it.
    pub fn print(&self) {
        let r = self;
        let notes = match r.spin_hit_pct {
            Some(p) => format!(
                "  ({p:.1} % caught spinning, {:.1} % before the spin; prediction error p50/p99 {:.0}/{:.0} us; timed \
                 sleep late by p50/p99 {:.0}/{:.0} us; sender late p50/p99 {:.0}/{:.0} us)",
                r.early_pct.unwrap_or(0.0),
                r.pred_err_p50_us.unwrap_or(0.0),
                r.pred_err_p99_us.unwrap_or(0.0),
                r.timer_late_p50_us.unwrap_or(0.0),
                r.timer_late_p99_us.unwrap_or(0.0),
                r.sender_lag_p50_us,
                r.sender_lag_p99_us,
            ),
            None => String::new(),
        };
        println!(
            "{:>8} {:>12} {:>14} {:>9.1} {:>9.1} {:>9.1} {:>6} {:>5}{notes}",
            r.size, r.transport, r.mode, r.p50_us, r.p99_us, r.max_us, r.n, r.lost
        );
    }
}

/// CPU use of a receiver idle and at 30 Hz.
#[derive(Debug, Clone, Serialize)]
pub struct IdleRow {
    transport: &'static str,
    mode: &'static str,
    idle_s: f64,
    idle_cpu_pct: f64,
    active_s: f64,
    active_msgs: u64,
    active_cpu_pct: f64,
    /// Hop latency of the 30 Hz messages (614 KB).
    p50_us_30hz: f64,
    p99_us_30hz: f64,
    max_us_30hz: f64,
    /// Idle CPUs held awake (PM QoS wake-up latency 0 us) during the run.
    cpus_awake: bool,
    #[serde(skip)]
    key: (Transport, Mode),
}

/// The CPU use and 30 Hz latencies of an idle-test job (message 0 after the idle period, then
/// `job.count` messages) from its receiver's report.
pub fn idle_row(job: &Job, report: &ReceiverReport) -> IdleRow {
    let lat = measured(report, 1, 1 + job.count);
    let pct = |cpu: u64, wall: u64| 100.0 * cpu as f64 / wall.max(1) as f64;
    IdleRow {
        transport: job.transport.label(),
        mode: job.mode.label(),
        idle_s: report.idle_wall_ns as f64 / 1e9,
        idle_cpu_pct: pct(report.idle_cpu_ns, report.idle_wall_ns),
        active_s: report.active_wall_ns as f64 / 1e9,
        active_msgs: job.count,
        active_cpu_pct: pct(report.active_cpu_ns, report.active_wall_ns),
        p50_us_30hz: us(lat.value_at_quantile(0.5)),
        p99_us_30hz: us(lat.value_at_quantile(0.99)),
        max_us_30hz: us(lat.max()),
        cpus_awake: job.awake,
        key: (job.transport, job.mode),
    }
}

/// The title and header of the idle-CPU table ([`IdleRow::print`]).
pub fn print_idle_header(idle_s: f64, active_s: f64) {
    println!(
        "\nreceiver CPU (getrusage, user+sys, % of one core): idle {idle_s} s, then 30 Hz \
         for {active_s} s (614 KB frames)"
    );
    println!(
        "{:>12} {:>14} {:>9} {:>10} {:>12} {:>12}",
        "transport", "receiver", "idle %", "30 Hz %", "30Hz p50 us", "30Hz p99 us"
    );
}

impl IdleRow {
    /// Prints the row as a line of the idle-CPU table.
    pub fn print(&self) {
        let r = self;
        println!(
            "{:>12} {:>14} {:>9.2} {:>10.2} {:>12.1} {:>12.1}{}",
            r.transport,
            r.mode,
            r.idle_cpu_pct,
            r.active_cpu_pct,
            r.p50_us_30hz,
            r.p99_us_30hz,
            if r.cpus_awake {
                "  (CPUs held awake)"
            } else {
                ""
            }
        );
    }
}

/// The frame-size verdicts (printed, and returned for transport.json): iceoryx2 against the
/// socket with polling receivers, and the best wake-up strategy that does not burn a core in
/// each set-up (unpinned, pinned, CPUs held awake, and that under real-time scheduling).
pub fn verdicts(rows: &[Row], idle_rows: &[IdleRow]) -> serde_json::Map<String, serde_json::Value> {
    let find = |t: Transport, m: Mode, pinned: bool, awake: bool, realtime: bool| {
        rows.iter().find(|r| {
            r.bytes == FRAME_BYTES
                && r.key == (t, m)
                && r.pinned == pinned
                && r.cpus_awake == awake
                && r.realtime == realtime
        })
    };
    let mut verdict = serde_json::Map::new();
    if let (Some(iox), Some(uds)) = (
        find(Transport::Iox, Mode::Poll, false, false, false),
        find(Transport::Uds, Mode::Poll, false, false, false),
    ) {
        let r50 = uds.p50_us / iox.p50_us.max(1e-3);
        let r99 = uds.p99_us / iox.p99_us.max(1e-3);
        println!(
            "\n614 KB frame, polling receiver: iceoryx2 p50 {:.1} us / p99 {:.1} us, UDS p50 {:.1} \
             us / p99 {:.1} us: UDS/iceoryx2 = {r50:.0}x at p50, {r99:.0}x at p99",
            iox.p50_us, iox.p99_us, uds.p50_us, uds.p99_us
        );
        let ok_p99 = iox.p99_us <= 10.0;
        let ok_ratio = r50 >= 20.0 && r99 >= 20.0;
        println!(
            "  bar iceoryx2 p99 <= 10 us: {}; bar >= 20x at p50 and p99: {}",
            pass(ok_p99),
            pass(ok_ratio)
        );
        verdict.insert(
            "poll_614k".into(),
            json!({"iceoryx2_p50_us": iox.p50_us, "iceoryx2_p99_us": iox.p99_us,
                   "uds_p50_us": uds.p50_us, "uds_p99_us": uds.p99_us,
                   "ratio_p50": r50, "ratio_p99": r99,
                   "bar_iceoryx2_p99_le_10us": ok_p99, "bar_ratio_ge_20x": ok_ratio}),
        );
    }
    // The best wake-up strategy that does not burn a core (idle < 2 % of a core), unpinned,
    // pinned, unpinned with the idle CPUs held awake, and that under real-time scheduling.
    let sleeping = [Mode::Listener, Mode::WaitSet, Mode::Hybrid];
    for (pinned, awake, realtime) in [
        (false, false, false),
        (true, false, false),
        (false, true, false),
        (false, true, true),
    ] {
        let mut best: Option<(&Row, Option<&IdleRow>)> = None;
        for mode in sleeping {
            let Some(r) = find(Transport::Iox, mode, pinned, awake, realtime) else {
                continue;
            };
            let idle = idle_rows
                .iter()
                .find(|i| i.key == (Transport::Iox, mode) && i.cpus_awake == awake);
            if idle.is_some_and(|i| i.idle_cpu_pct >= IDLE_CPU_LIMIT_PCT) {
                continue;
            }
            if best.is_none_or(|(b, _)| r.p99_us < b.p99_us) {
                best = Some((r, idle));
            }
        }
        let Some((b, idle)) = best else {
            continue;
        };
        let where_ = match (pinned, awake, realtime) {
            (true, _, _) => "pinned",
            (false, true, true) => "cpus_awake_realtime",
            (false, true, false) => "cpus_awake",
            (false, false, _) => "unpinned",
        };
        let ok = b.p99_us <= 50.0;
        let idle_txt = idle
            .map(|i| {
                format!(
                    "idle {:.2} % / 30 Hz {:.2} % of a core",
                    i.idle_cpu_pct, i.active_cpu_pct
                )
            })
            .unwrap_or_else(|| "idle CPU not measured".into());
        println!(
            "614 KB frame with wake-up, {where_}: best strategy that does not burn a core: {} \
             (p50 {:.1} us, p99 {:.1} us; {idle_txt}); bar p99 <= 50 us: {}",
            b.mode,
            b.p50_us,
            b.p99_us,
            pass(ok)
        );
        verdict.insert(
            format!("wakeup_614k_{where_}"),
            json!({"best_mode": b.mode, "p50_us": b.p50_us, "p99_us": b.p99_us,
                   "idle_cpu_pct": idle.map(|i| i.idle_cpu_pct),
                   "active_30hz_cpu_pct": idle.map(|i| i.active_cpu_pct),
                   "bar_p99_le_50us": ok}),
        );
    }
    verdict
}

/// Writes transport_p50.png and transport_p99.png into `dir`: latency against payload size per
/// case, unpinned with the CPUs free to sleep.
pub fn plots(dir: &Path, rows: &[Row]) -> anyhow::Result<()> {
    for (pct, name) in [(50, "transport_p50.png"), (99, "transport_p99.png")] {
        let series: Vec<(String, Vec<(f64, f64)>)> = CASES
            .iter()
            .map(|&(t, m)| {
                let pts = rows
                    .iter()
                    .filter(|r| r.key == (t, m) && !r.pinned && !r.cpus_awake)
                    .map(|r| {
                        let y = if pct == 50 { r.p50_us } else { r.p99_us };
                        ((r.bytes as f64 / 1024.0).log2(), y.max(0.01).log10())
                    })
                    .collect();
                (format!("{} {}", t.label(), m.label()), pts)
            })
            .collect();
        armpose_metrics::plots::line_chart(
            dir.join(name),
            &format!("One hop between two processes, p{pct}"),
            "log2(payload / KiB)   (2 = 4 KB, 9.2 = 614 KB frame, 11.2 = 2.4 MB)",
            &format!("log10(p{pct} latency / us)"),
            &series,
        )
        .map_err(|e| anyhow!("writing {name}: {e}"))?;
    }
    Ok(())
}

fn pass(ok: bool) -> &'static str {
    if ok { "PASS" } else { "FAIL" }
}
