//! Recent encoder readings, and the reading at a frame's capture time.

use std::collections::VecDeque;

use armpose_robot::JointConfig;

/// The last readings, in time order.
pub struct EncoderHistory {
    readings: VecDeque<(u64, Vec<f64>)>,
    capacity: usize,
    max_gap_ns: u64,
}

impl EncoderHistory {
    /// Keeps up to `capacity` readings; a reading farther than `max_gap_ns` from a frame is not used.
    pub fn new(capacity: usize, max_gap_ns: u64) -> Self {
        EncoderHistory {
            readings: VecDeque::with_capacity(capacity),
            capacity: capacity.max(2),
            max_gap_ns,
        }
    }

    /// Adds a reading (out-of-order readings are placed by time).
    pub fn push(&mut self, time_ns: u64, angles: &[f64]) {
        if self.readings.len() == self.capacity {
            if let Some((_, mut v)) = self.readings.pop_front() {
                v.clear();
                v.extend_from_slice(angles);
                return self.insert(time_ns, v);
            }
        }
        self.insert(time_ns, angles.to_vec());
    }

    fn insert(&mut self, time_ns: u64, v: Vec<f64>) {
        let at = self.readings.partition_point(|(t, _)| *t <= time_ns);
        self.readings.insert(at, (time_ns, v));
    }

    /// The joint values at `time_ns`: linearly interpolated between the readings around it, or
    /// the nearest reading when it is within the allowed gap. Returns the time of the reading used
    /// (`time_ns` when interpolated).
    pub fn at(&self, time_ns: u64) -> Option<(u64, JointConfig)> {
        let i = self.readings.partition_point(|(t, _)| *t < time_ns);
        let after = self.readings.get(i);
        let before = i.checked_sub(1).and_then(|b| self.readings.get(b));
        match (before, after) {
            (_, Some((ta, a))) if *ta == time_ns => Some((*ta, JointConfig(a.clone()))),
            (Some((tb, b)), Some((ta, a))) if ta - tb <= 2 * self.max_gap_ns => {
                let s = (time_ns - tb) as f64 / (ta - tb) as f64;
                Some((
                    time_ns,
                    JointConfig(b.iter().zip(a).map(|(x, y)| x + s * (y - x)).collect()),
                ))
            }
            (b, a) => {
                let near = [b, a]
                    .into_iter()
                    .flatten()
                    .min_by_key(|(t, _)| t.abs_diff(time_ns))?;
                (near.0.abs_diff(time_ns) <= self.max_gap_ns)
                    .then(|| (near.0, JointConfig(near.1.clone())))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exact_interpolated_nearest_and_too_far() {
        let mut h = EncoderHistory::new(4, 100);
        h.push(1000, &[0.0, 10.0]);
        h.push(1200, &[2.0, 10.0]);
        assert_eq!(h.at(1000).unwrap().1.0, vec![0.0, 10.0]);
        let (t, q) = h.at(1050).unwrap();
        assert_eq!(t, 1050);
        assert!((q.0[0] - 0.5).abs() < 1e-12);
        assert_eq!(h.at(1250).unwrap().0, 1200);
        assert!(h.at(1400).is_none());
        assert!(h.at(800).is_none());
        // Capacity: the oldest readings go.
        for k in 0..5 {
            h.push(2000 + k, &[k as f64, 0.0]);
        }
        assert!(h.at(1000).is_none());
        // Out of order readings are placed by time.
        h.push(1990, &[-1.0, 0.0]);
        assert_eq!(h.at(1990).unwrap().1.0[0], -1.0);
    }
}
