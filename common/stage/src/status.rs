//! A stage's own figures (frames done, time per frame, skipped, allocations per frame) and its
//! periodic status line in the log.

use std::time::{Duration, Instant};

use crate::alloc::AllocMeter;

/// Counts a stage's work and logs a status line every so often.
#[derive(Debug)]
pub struct StageStatus {
    verb: &'static str,
    every: Option<Duration>,
    last: Instant,
    done: u64,
    busy: Duration,
    allocs: AllocMeter,
}

impl StageStatus {
    /// Status lines "`verb` N frames ..." every `every_s` seconds (0: none).
    pub fn new(verb: &'static str, every_s: f64) -> StageStatus {
        StageStatus {
            verb,
            every: (every_s > 0.0).then(|| Duration::from_secs_f64(every_s.max(0.1))),
            last: Instant::now(),
            done: 0,
            busy: Duration::ZERO,
            allocs: AllocMeter::default(),
        }
    }

    /// Counts a frame whose work started at `started`.
    pub fn frame_done(&mut self, started: Instant) {
        self.done += 1;
        self.busy += started.elapsed();
        self.allocs.frame_done(self.done);
    }

    /// Logs the status line when it is due; `(received, skipped)` are the input's counts.
    pub fn maybe_log(&mut self, (received, skipped): (u64, u64)) {
        let Some(every) = self.every else { return };
        if self.last.elapsed() < every {
            return;
        }
        tracing::info!(
            "{} {} frames ({:.2} ms each), received {received}, skipped {skipped}, allocations per frame {}",
            self.verb,
            self.done,
            self.busy.as_secs_f64() * 1e3 / self.done.max(1) as f64,
            self.allocs
                .per_frame(self.done)
                .map_or("(warming up)".to_string(), |a| format!("{a:.1}"))
        );
        self.last = Instant::now();
    }
}
