//! The grid step under load: coarser when classifying a frame takes longer than its budget (a
//! machine slower than the config was made for, or one busy with other work), finer again once
//! the finer step is predicted to fit. A stage that cannot finish a frame before the next one
//! arrives otherwise skips frames, and on a machine whose cores it shares with the later stages
//! it delays their work too.

/// How far the stride may move, and the time a frame may take.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StrideLimits {
    /// The finest step (the stage's `--stride`).
    pub min: u32,
    /// The coarsest step.
    pub max: u32,
    /// The time one frame may take (classify, votes and publishing), milliseconds.
    pub budget_ms: f64,
}

/// A change of stride and the time that caused it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StrideChange {
    pub from: u32,
    pub to: u32,
    /// The median time a frame took at `from`, milliseconds.
    pub median_ms: f64,
}

/// Frames not counted at start-up: the first frames through a new process run on cold caches and
/// fresh pages (on this project's slower VM the first five took a median of 66 ms against 37 ms
/// after).
const WARM_UP_FRAMES: usize = 5;
/// Frames over the budget, by their median, before the step grows: a lone stall of the machine
/// does not count.
const UP_FRAMES: usize = 5;
/// Frames whose median, scaled to the finer step, must fit before the step shrinks.
const DOWN_FRAMES: usize = 30;
/// The longest wait at a step before the finer one is tried again, frames (32 s at 30 Hz): each
/// try that the finer step failed (it went over the budget again before [`SETTLED_FRAMES`])
/// doubles the wait from [`DOWN_FRAMES`]. The scaling by pixels can underestimate the finer step
/// (on this project's slower VM, stride 3 took 26 ms where stride 4's 11 ms predicted 20), and
/// without the wait the step went back and forth every 35 frames.
const MAX_DOWN_WAIT: usize = 960;
/// Frames at a step after which a finer step that was tried counts as fitting, and the wait goes
/// back to [`DOWN_FRAMES`].
const SETTLED_FRAMES: usize = 300;
/// The share of the budget that the finer step's predicted time must fit in, so that the step
/// does not go back and forth.
const DOWN_MARGIN: f64 = 0.8;

/// Chooses the stride frame by frame from the time the frames took.
#[derive(Debug, Clone)]
pub struct StrideControl {
    limits: StrideLimits,
    stride: u32,
    /// The times of the latest frames at this stride (a ring), milliseconds.
    recent: [f64; DOWN_FRAMES],
    /// Frames recorded at this stride.
    n: usize,
    /// Start-up frames still to pass uncounted.
    warm_up: usize,
    /// Frames to spend at a step before the finer one is tried.
    down_wait: usize,
    /// Whether the last change was a try of a finer step, not yet settled.
    trying_finer: bool,
}

impl StrideControl {
    /// Starts at the finest step. `max` below `min` counts as `min` (a fixed stride).
    pub fn new(limits: StrideLimits) -> StrideControl {
        let min = limits.min.max(1);
        StrideControl {
            limits: StrideLimits {
                min,
                max: limits.max.max(min),
                ..limits
            },
            stride: min,
            recent: [0.0; DOWN_FRAMES],
            n: 0,
            warm_up: WARM_UP_FRAMES,
            down_wait: DOWN_FRAMES,
            trying_finer: false,
        }
    }

    /// The stride for the next frame.
    pub fn stride(&self) -> u32 {
        self.stride
    }

    /// Records the time the last frame took at the current stride; returns the change of
    /// stride for the next frame, if any.
    pub fn record(&mut self, ms: f64) -> Option<StrideChange> {
        if !ms.is_finite() || ms < 0.0 {
            return None;
        }
        if self.warm_up > 0 {
            self.warm_up -= 1;
            return None;
        }
        self.recent[self.n % DOWN_FRAMES] = ms;
        self.n += 1;
        if self.trying_finer && self.n >= SETTLED_FRAMES {
            self.trying_finer = false;
            self.down_wait = DOWN_FRAMES;
        }
        let s = self.stride;
        let up = self.median_of_last(UP_FRAMES);
        let (to, median_ms) =
            if self.n >= UP_FRAMES && s < self.limits.max && up > self.limits.budget_ms {
                if self.trying_finer {
                    self.down_wait = (2 * self.down_wait).min(MAX_DOWN_WAIT);
                }
                self.trying_finer = false;
                (s + 1, up)
            } else if self.n >= self.down_wait.max(DOWN_FRAMES) && s > self.limits.min {
                // The pixels are a 1 / stride^2 share of the frame. The rest of the work (the
                // padding, the votes, publishing) does not shrink, which would make this an
                // overestimate, but on a loaded machine the finer step can also take longer than
                // its pixels say (other stages' work lands in its frame): the growing wait covers
                // that case.
                let scale = (s as f64 / (s - 1) as f64).powi(2);
                let m = self.median_of_last(DOWN_FRAMES);
                if m * scale >= DOWN_MARGIN * self.limits.budget_ms {
                    return None;
                }
                self.trying_finer = true;
                (s - 1, m)
            } else {
                return None;
            };
        let change = StrideChange {
            from: s,
            to,
            median_ms,
        };
        self.stride = to;
        self.n = 0;
        Some(change)
    }

    /// The median of the last `k` times recorded (`k` at most the frames recorded).
    fn median_of_last(&self, k: usize) -> f64 {
        let k = k.min(self.n).min(DOWN_FRAMES);
        let mut v = [0.0f64; DOWN_FRAMES];
        for (i, slot) in v[..k].iter_mut().enumerate() {
            *slot = self.recent[(self.n - 1 - i) % DOWN_FRAMES];
        }
        armpose_metrics::stats::median(&mut v[..k]).unwrap_or(0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn control(min: u32, max: u32, budget_ms: f64) -> StrideControl {
        StrideControl::new(StrideLimits {
            min,
            max,
            budget_ms,
        })
    }

    /// Feeds frames whose time follows the stride (`at_1` ms at stride 1, scaled by the pixels)
    /// and returns the stride after each.
    fn run(c: &mut StrideControl, frames: usize, at_1: f64) -> Vec<u32> {
        (0..frames)
            .map(|_| {
                let s = c.stride() as f64;
                c.record(at_1 / (s * s));
                c.stride()
            })
            .collect()
    }

    #[test]
    fn a_frame_over_budget_coarsens_the_step_until_it_fits_and_no_further() {
        // Stride 2 takes 38 ms against 25 ms (this project's slower VM at 30 Hz).
        let mut c = control(2, 4, 25.0);
        let strides = run(&mut c, 200, 152.0);
        let first = WARM_UP_FRAMES + UP_FRAMES - 1;
        assert!(
            strides[..first].iter().all(|&s| s == 2),
            "the start-up frames, then five frames before the first change: {strides:?}"
        );
        assert_eq!(strides[first], 3);
        // 152 / 9 = 16.9 ms fits; back at 2 would be 38 ms: it stays at 3.
        assert!(strides[first + 1..].iter().all(|&s| s == 3), "{strides:?}");
    }

    #[test]
    fn the_step_never_leaves_its_limits() {
        let mut c = control(2, 4, 1.0);
        assert!(
            run(&mut c, 100, 1000.0)
                .iter()
                .all(|&s| (2..=4).contains(&s))
        );
        assert_eq!(c.stride(), 4, "far over budget: the coarsest step");
        let mut c = control(2, 4, 1e9);
        assert!(
            run(&mut c, 100, 1.0).iter().all(|&s| s == 2),
            "the finest step"
        );
        // A fixed stride (max = min, or below it) never moves.
        for max in [2, 1] {
            let mut c = control(2, max, 1.0);
            assert!(run(&mut c, 50, 1000.0).iter().all(|&s| s == 2));
        }
    }

    #[test]
    fn a_lone_stall_does_not_change_the_step() {
        let mut c = control(2, 4, 25.0);
        for i in 0..100 {
            let ms = if i % 10 == 0 { 175.0 } else { 11.0 };
            assert_eq!(c.record(ms), None, "frame {i}");
        }
    }

    #[test]
    fn the_step_comes_back_when_the_machine_is_free_again() {
        let mut c = control(1, 4, 25.0);
        // Busy: every pixel takes 60 ms (stride 2: 15 ms, fits).
        run(&mut c, 20, 60.0);
        assert_eq!(c.stride(), 2);
        // Free again: 16 ms at stride 1, 4 ms at stride 2; 4 x 4 = 16 < 0.8 x 25.
        let change = (0..DOWN_FRAMES)
            .find_map(|_| c.record(4.0))
            .expect("back to stride 1");
        assert_eq!(
            change,
            StrideChange {
                from: 2,
                to: 1,
                median_ms: 4.0
            }
        );
        // 12 ms at stride 2 (48 ms predicted at stride 1) keeps stride 2.
        let mut c = control(1, 4, 25.0);
        run(&mut c, 20, 60.0);
        assert!((0..200).all(|_| c.record(12.0).is_none()));
    }

    #[test]
    fn a_finer_step_that_keeps_failing_is_tried_ever_more_rarely() {
        // Stride 3 takes 26 ms against 25 (over), stride 4 11 ms, which predicts 19.6 ms at 3
        // (under 80 % of 25): the scaling by pixels is wrong on this machine.
        let mut c = control(3, 4, 25.0);
        let (mut changes, mut at_4) = (0, 0);
        for _ in 0..6000 {
            let ms = if c.stride() == 3 { 26.0 } else { 11.0 };
            changes += c.record(ms).is_some() as usize;
            at_4 += (c.stride() == 4) as usize;
        }
        // Without the growing wait: two changes every 35 frames, about 340 in all.
        assert!(changes <= 25, "{changes} changes");
        assert!(at_4 * 100 >= 95 * 6000, "{at_4} of 6000 frames at stride 4");
        // Once the finer step fits again and holds, the wait is short again.
        let mut c = control(3, 4, 25.0);
        for _ in 0..2000 {
            let ms = if c.stride() == 3 { 26.0 } else { 11.0 };
            c.record(ms);
        }
        let to_3 = (0..MAX_DOWN_WAIT + 1)
            .position(|_| {
                let ms = if c.stride() == 3 { 12.0 } else { 5.0 };
                c.record(ms);
                c.stride() == 3
            })
            .expect("stride 3 tried again within the longest wait");
        assert!(to_3 <= MAX_DOWN_WAIT, "{to_3}");
        for _ in 0..SETTLED_FRAMES {
            c.record(12.0);
        }
        assert_eq!(c.stride(), 3);
        // A later overload and recovery: back at the finer step after the short wait.
        let up = (0..100).position(|_| c.record(40.0).is_some()).unwrap();
        assert!(up < UP_FRAMES + 1, "{up}");
        let down = (0..200).position(|_| c.record(5.0).is_some()).unwrap();
        assert_eq!(
            down + 1,
            DOWN_FRAMES,
            "the wait is back to {DOWN_FRAMES} frames"
        );
    }

    #[test]
    fn nonsense_times_are_not_recorded() {
        let mut c = control(1, 4, 25.0);
        for ms in [f64::NAN, f64::INFINITY, -1.0] {
            for _ in 0..10 {
                assert_eq!(c.record(ms), None);
            }
        }
        assert_eq!(c.stride(), 1);
    }
}
