//! A consumer of the pose topic that measures the pipeline from the traces in the messages:
//! frames per second, capture-to-pose latency, time per stage and per hop, skipped frames.

use std::time::{Duration, Instant};

use armpose_messages::{Pose, StageId};
use hdrhistogram::Histogram;

/// Latency figures of the poses seen so far.
pub struct PoseStats {
    pub frames: u64,
    /// Capture to the pose's arrival here, microseconds.
    pub latency_us: Histogram<u64>,
    /// Per stage: receive to publish, microseconds.
    pub stage_us: [Histogram<u64>; 4],
    /// Per hop (capture->classify, classify->vote, vote->kinematics, kinematics->this consumer).
    pub hop_us: [Histogram<u64>; 4],
    /// The newest pose's per-stage skip counts.
    pub skipped: [u32; 4],
    /// Poses per status (`PoseStatus` order; unknown values last).
    pub by_status: [u64; 5],
    pub first_seq: Option<u64>,
    pub last_seq: Option<u64>,
    first_ns: u64,
    last_ns: u64,
}

/// Names of the four hops, in order.
pub const HOPS: [&str; 4] = [
    "capture->classify",
    "classify->vote",
    "vote->kinematics",
    "kinematics->consumer",
];

fn hist() -> Histogram<u64> {
    Histogram::new_with_bounds(1, 3_600_000_000, 3).expect("histogram bounds")
}

impl Default for PoseStats {
    fn default() -> Self {
        PoseStats {
            frames: 0,
            latency_us: hist(),
            stage_us: std::array::from_fn(|_| hist()),
            hop_us: std::array::from_fn(|_| hist()),
            skipped: [0; 4],
            by_status: [0; 5],
            first_seq: None,
            last_seq: None,
            first_ns: 0,
            last_ns: 0,
        }
    }
}

impl PoseStats {
    /// Counts a pose that arrived at `received_ns`.
    pub fn add(&mut self, p: &Pose, received_ns: u64) {
        let t = &p.meta.trace;
        self.frames += 1;
        if self.first_seq.is_none() {
            self.first_seq = Some(p.meta.seq);
            self.first_ns = received_ns;
        }
        self.last_seq = Some(p.meta.seq);
        self.last_ns = received_ns;
        let us = |ns: u64| (ns / 1000).max(1);
        let start = p.meta.published_at_source_ns();
        if received_ns > start && start > 0 {
            let _ = self.latency_us.record(us(received_ns - start));
        }
        for s in StageId::ALL {
            if let Some(ns) = t.stage_ns(s) {
                let _ = self.stage_us[s as usize].record(us(ns));
            }
            if let Some(ns) = t.hop_ns(s) {
                let _ = self.hop_us[s as usize].record(us(ns));
            }
        }
        let kp = t.published_ns[StageId::Kinematics as usize];
        if kp > 0 && received_ns >= kp {
            let _ = self.hop_us[3].record(us(received_ns - kp));
        }
        self.skipped = p.meta.skipped;
        self.by_status[(p.status as usize).min(4)] += 1;
    }

    /// "converged 97%, estimates_only 3%": how the poses so far were made.
    pub fn statuses(&self) -> String {
        let total = self.by_status.iter().sum::<u64>().max(1) as f64;
        self.by_status
            .iter()
            .enumerate()
            .filter(|(_, n)| **n > 0)
            .map(|(i, n)| {
                let name = armpose_messages::PoseStatus::from_u32(i as u32)
                    .map_or("unknown", |s| s.as_str());
                format!("{name} {:.0}%", 100.0 * *n as f64 / total)
            })
            .collect::<Vec<_>>()
            .join(", ")
    }

    /// Poses per second between the first and the last.
    pub fn fps(&self) -> f64 {
        if self.frames < 2 || self.last_ns <= self.first_ns {
            return 0.0;
        }
        (self.frames - 1) as f64 / ((self.last_ns - self.first_ns) as f64 * 1e-9)
    }

    /// A one-line status.
    pub fn line(&self) -> String {
        if self.frames == 0 {
            return "no pose yet".into();
        }
        let ms = |h: &Histogram<u64>, q: f64| h.value_at_quantile(q) as f64 / 1000.0;
        let stages: Vec<String> = StageId::ALL
            .iter()
            .map(|&s| format!("{} {:.1}", s.name(), ms(&self.stage_us[s as usize], 0.5)))
            .collect();
        format!(
            "{} poses, {:.1} fps ({}) | capture->pose p50 {:.1} ms p99 {:.1} ms | per stage p50 ms: {} | skipped c/v/k {}/{}/{}",
            self.frames,
            self.fps(),
            self.statuses(),
            ms(&self.latency_us, 0.5),
            ms(&self.latency_us, 0.99),
            stages.join(", "),
            self.skipped[1],
            self.skipped[2],
            self.skipped[3]
        )
    }
}

/// Notices when messages stop coming: no message for more than a threshold is a stall.
pub struct StallWatch {
    threshold: Duration,
    /// The last message, or the start while none came.
    last: Instant,
    seen: bool,
    stalled: bool,
}

impl StallWatch {
    /// A watch that calls a gap longer than `threshold` a stall.
    pub fn new(threshold: Duration) -> StallWatch {
        StallWatch {
            threshold,
            last: Instant::now(),
            seen: false,
            stalled: false,
        }
    }

    /// Notes a message; returns the gap it ended when that was a stall.
    pub fn arrived(&mut self) -> Option<Duration> {
        let gap = self.last.elapsed();
        self.last = Instant::now();
        self.seen = true;
        std::mem::replace(&mut self.stalled, false).then_some(gap)
    }

    /// The time without a message, when it is longer than the threshold (after a first
    /// message: before one, the set may still be starting).
    pub fn stalled_for(&self) -> Option<Duration> {
        let gap = self.last.elapsed();
        (self.seen && gap > self.threshold).then_some(gap)
    }

    /// Like [`StallWatch::stalled_for`], but only the first time for each stall.
    pub fn stall_began(&mut self) -> Option<Duration> {
        let gap = self.stalled_for()?;
        (!std::mem::replace(&mut self.stalled, true)).then_some(gap)
    }
}

/// Whether process `pid` is stopped (SIGSTOP, a debugger): its state in /proc is `T` or `t`.
pub fn is_stopped(pid: u32) -> bool {
    let Ok(stat) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else {
        return false;
    };
    // "pid (comm) S ...": the command may hold spaces and parentheses.
    stat.rfind(')')
        .and_then(|i| stat[i + 1..].trim_start().chars().next())
        .is_some_and(|s| s == 'T' || s == 't')
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_gap_after_a_message_is_a_stall_reported_once_and_ended_by_the_next() {
        let mut w = StallWatch::new(Duration::from_millis(30));
        std::thread::sleep(Duration::from_millis(40));
        // Before the first message the set may still be starting.
        assert_eq!(w.stalled_for(), None);
        assert_eq!(w.arrived(), None);
        assert_eq!(w.stall_began(), None);
        std::thread::sleep(Duration::from_millis(40));
        let gap = w.stall_began().expect("a stall");
        assert!(gap >= Duration::from_millis(40), "{gap:?}");
        assert_eq!(w.stall_began(), None, "reported twice");
        assert!(w.stalled_for().is_some());
        let ended = w.arrived().expect("the stall's end");
        assert!(ended >= gap);
        assert_eq!(w.stalled_for(), None);
    }

    #[test]
    fn a_stopped_process_is_told_from_a_running_one() {
        use nix::sys::signal::{Signal, kill};
        use nix::unistd::Pid;
        let mut child = std::process::Command::new("sleep")
            .arg("30")
            .spawn()
            .unwrap();
        let pid = child.id();
        assert!(!is_stopped(pid));
        kill(Pid::from_raw(pid as i32), Signal::SIGSTOP).unwrap();
        let deadline = Instant::now() + Duration::from_secs(5);
        while !is_stopped(pid) && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(10));
        }
        assert!(is_stopped(pid));
        let _ = child.kill();
        let _ = child.wait();
        assert!(!is_stopped(pid));
    }
}
