//! Frames a stage leaves out for a reason it logs (another robot's message, a wrong size): the
//! first at once, then one line every few seconds with how many there were, so that a source
//! that keeps sending them is seen without flooding the log.

use std::time::{Duration, Instant};

/// How often a repeated skip is logged again.
const EVERY: Duration = Duration::from_secs(5);

/// The log of one kind of skipped frame.
#[derive(Debug, Default)]
pub struct SkipLog {
    last: Option<Instant>,
    unlogged: u64,
    total: u64,
}

impl SkipLog {
    /// Counts a skipped frame and logs `why` as an error when it is due.
    pub fn skip(&mut self, why: impl std::fmt::Display) {
        if let Some(more) = self.due() {
            if more > 0 {
                tracing::error!("{why}; skipped ({more} more like it since the last line)");
            } else {
                tracing::error!("{why}; skipped");
            }
        }
    }

    /// Counts a frame that went on in a lesser way (no encoder reading, a failed correction) and
    /// logs `what` as a warning when it is due.
    pub fn degraded(&mut self, what: impl std::fmt::Display) {
        if let Some(more) = self.due() {
            if more > 0 {
                tracing::warn!("{what} ({more} more like it since the last line)");
            } else {
                tracing::warn!("{what}");
            }
        }
    }

    /// Counts one; `Some(n)` when a line is due, `n` the ones held back since the last.
    fn due(&mut self) -> Option<u64> {
        self.total += 1;
        if self.last.is_some_and(|t| t.elapsed() < EVERY) {
            self.unlogged += 1;
            return None;
        }
        let held = std::mem::take(&mut self.unlogged);
        self.last = Some(Instant::now());
        Some(held)
    }

    /// Frames skipped so far.
    pub fn total(&self) -> u64 {
        self.total
    }
}

#[cfg(test)]
mod tests {
    use super::SkipLog;

    #[test]
    fn counts_every_skip_and_holds_back_repeats() {
        let mut log = SkipLog::default();
        for i in 0..5 {
            log.skip(format!("frame {i}: of another robot"));
        }
        assert_eq!(log.total(), 5);
        // The first was logged; the four after it within the interval wait for the next line.
        assert_eq!(log.unlogged, 4);
    }

    #[test]
    fn a_degraded_frame_is_counted_and_held_back_like_a_skip() {
        let mut log = SkipLog::default();
        log.degraded("frame 1: no encoder reading");
        log.skip("frame 2: of another robot");
        log.degraded("frame 3: no encoder reading");
        assert_eq!(log.total(), 3);
        assert_eq!(log.unlogged, 2);
    }
}
