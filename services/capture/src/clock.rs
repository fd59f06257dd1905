//! The sensor time a frame carries (`FrameMeta::capture_time_ns`): a live source's is the wall
//! clock when the frame is made; a dataset replay's is the recorded time, rebased onto the wall
//! clock at the first frame, so that a sequence keeps its own timing whatever the replay rate
//! (lockstep included); a ROS 2 recording's is its header stamp as recorded, so that what the
//! pipeline makes of a frame lines up with the recording.

/// Stamps frames with their sensor time.
pub struct SensorClock {
    replay: bool,
    period_ns: u64,
    /// Replay: wall time of the first frame, the first recorded time (ns), and what is added to
    /// the recorded time after each wrap of a looping replay.
    base: Option<(u64, i128)>,
    offset_ns: i128,
    last_ns: Option<u64>,
}

impl SensorClock {
    /// A clock for a replay (recorded times) or a live source (the wall clock); `rate_hz` spaces
    /// a looping replay's wrap-around. `origin_ns`: the recorded times are seconds after this
    /// instant and are kept as they are (not rebased onto the wall clock).
    pub fn new(replay: bool, rate_hz: f64, origin_ns: Option<u64>) -> SensorClock {
        SensorClock {
            replay,
            period_ns: (1e9 / rate_hz.max(1e-3)) as u64,
            base: origin_ns.map(|o| (o, 0)),
            offset_ns: 0,
            last_ns: None,
        }
    }

    /// The sensor time of a frame recorded at `timestamp_s` and taken from the source at `now_ns`.
    /// Never goes backwards: a looping replay continues one frame period after its last frame.
    pub fn stamp(&mut self, timestamp_s: f64, now_ns: u64) -> u64 {
        if !self.replay || !timestamp_s.is_finite() {
            let t = self.last_ns.map_or(now_ns, |l| now_ns.max(l + 1));
            self.last_ns = Some(t);
            return t;
        }
        let recorded = (timestamp_s * 1e9).round() as i128;
        let (wall0, rec0) = *self.base.get_or_insert((now_ns, recorded));
        let mut t = wall0 as i128 + recorded - rec0 + self.offset_ns;
        if let Some(last) = self.last_ns
            && t <= last as i128
        {
            // The recording started again (a loop) or its times went backwards.
            self.offset_ns += last as i128 + self.period_ns as i128 - t;
            t = last as i128 + self.period_ns as i128;
        }
        let t = t.max(0) as u64;
        self.last_ns = Some(t);
        t
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_replay_keeps_its_recorded_spacing_whatever_the_wall_clock_does() {
        let mut c = SensorClock::new(true, 30.0, None);
        let wall = 1_000_000_000_000u64;
        // Frames at 1/30 s recorded spacing, taken from the source 0.5 s apart (a slow lockstep).
        let t: Vec<u64> = (0..4)
            .map(|i| c.stamp(10.0 + i as f64 / 30.0, wall + i * 500_000_000))
            .collect();
        assert_eq!(t[0], wall);
        for w in t.windows(2) {
            assert!((w[1] - w[0]).abs_diff(33_333_333) <= 1, "{t:?}");
        }
    }

    #[test]
    fn a_looping_replay_continues_one_period_after_its_last_frame() {
        let mut c = SensorClock::new(true, 10.0, None);
        let a = c.stamp(0.0, 5);
        let b = c.stamp(0.1, 6);
        // The dataset starts again.
        let d = c.stamp(0.0, 7);
        let e = c.stamp(0.1, 8);
        assert_eq!(
            (b - a, d - b, e - d),
            (100_000_000, 100_000_000, 100_000_000)
        );
    }

    #[test]
    fn a_live_source_is_stamped_with_the_wall_clock_and_never_twice_the_same() {
        let mut c = SensorClock::new(false, 30.0, None);
        assert_eq!(c.stamp(123.0, 1000), 1000);
        assert_eq!(c.stamp(0.0, 1000), 1001);
        assert_eq!(c.stamp(0.0, 5000), 5000);
    }

    #[test]
    fn a_recordings_stamps_are_kept_to_the_nanosecond_and_continue_after_a_loop() {
        let origin = 1_734_000_000_123_456_789u64;
        let mut c = SensorClock::new(true, 30.0, Some(origin));
        let wall = 42; // the wall clock plays no part
        assert_eq!(c.stamp(0.0, wall), origin);
        assert_eq!(c.stamp(0.033_333_333, wall), origin + 33_333_333);
        assert_eq!(c.stamp(0.0, wall), origin + 33_333_333 + 33_333_333);
    }
}
