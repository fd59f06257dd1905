//! A consumer of the pose topic that measures the pipeline from the traces in the messages:
//! frames per second, capture-to-pose latency, time per stage and per hop, skipped frames.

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
            "{} poses, {:.1} fps | capture->pose p50 {:.1} ms p99 {:.1} ms | per stage p50 ms: {} | skipped c/v/k {}/{}/{}",
            self.frames,
            self.fps(),
            ms(&self.latency_us, 0.5),
            ms(&self.latency_us, 0.99),
            stages.join(", "),
            self.skipped[1],
            self.skipped[2],
            self.skipped[3]
        )
    }
}
