//! Recent encoder readings, and the reading at a frame's capture time.

use std::collections::VecDeque;

use armpose_robot::JointConfig;

/// The last readings, in time order. After the first reading it does not allocate: the vectors of
/// all `capacity` readings are made then, and reused as old readings go.
pub struct EncoderHistory {
    readings: VecDeque<(u64, Vec<f64>)>,
    /// Vectors for readings not yet received (filled on the first push).
    spare: Vec<Vec<f64>>,
    capacity: usize,
    max_gap_ns: u64,
}

impl EncoderHistory {
    /// Keeps up to `capacity` readings; a reading farther than `max_gap_ns` from a frame is not used.
    pub fn new(capacity: usize, max_gap_ns: u64) -> Self {
        let capacity = capacity.max(2);
        EncoderHistory {
            readings: VecDeque::with_capacity(capacity),
            spare: Vec::new(),
            capacity,
            max_gap_ns,
        }
    }

    /// Adds a reading (out-of-order readings are placed by time).
    pub fn push(&mut self, time_ns: u64, angles: &[f64]) {
        if self.readings.is_empty() && self.spare.is_empty() {
            self.spare = (0..self.capacity)
                .map(|_| Vec::with_capacity(angles.len()))
                .collect();
        }
        let reused = if self.readings.len() == self.capacity {
            self.readings.pop_front().map(|(_, v)| v)
        } else {
            self.spare.pop()
        };
        let mut v = reused.unwrap_or_default();
        v.clear();
        v.extend_from_slice(angles);
        self.insert(time_ns, v);
    }

    fn insert(&mut self, time_ns: u64, v: Vec<f64>) {
        let at = self.readings.partition_point(|(t, _)| *t <= time_ns);
        self.readings.insert(at, (time_ns, v));
    }

    /// The joint values at `time_ns`, written into `out` (its vector reused: no allocation once
    /// it has the capacity): linearly interpolated between the readings around it, or the nearest
    /// reading when it is within the allowed gap. Returns the time of the reading used (`time_ns`
    /// when interpolated), or `None`, `out` unchanged, when no reading is near enough.
    pub fn at_into(&self, time_ns: u64, out: &mut JointConfig) -> Option<u64> {
        let i = self.readings.partition_point(|(t, _)| *t < time_ns);
        let after = self.readings.get(i);
        let before = i.checked_sub(1).and_then(|b| self.readings.get(b));
        let out = &mut out.0;
        match (before, after) {
            (_, Some((ta, a))) if *ta == time_ns => {
                out.clear();
                out.extend_from_slice(a);
                Some(*ta)
            }
            (Some((tb, b)), Some((ta, a))) if ta - tb <= 2 * self.max_gap_ns => {
                let s = (time_ns - tb) as f64 / (ta - tb) as f64;
                out.clear();
                out.extend(b.iter().zip(a).map(|(x, y)| x + s * (y - x)));
                Some(time_ns)
            }
            (b, a) => {
                let near = [b, a]
                    .into_iter()
                    .flatten()
                    .min_by_key(|(t, _)| t.abs_diff(time_ns))?;
                if near.0.abs_diff(time_ns) > self.max_gap_ns {
                    return None;
                }
                out.clear();
                out.extend_from_slice(&near.1);
                Some(near.0)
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
        let mut q = JointConfig(Vec::new());
        h.push(1000, &[0.0, 10.0]);
        h.push(1200, &[2.0, 10.0]);
        assert_eq!(h.at_into(1000, &mut q), Some(1000));
        assert_eq!(q.0, vec![0.0, 10.0]);
        assert_eq!(h.at_into(1050, &mut q), Some(1050));
        assert!((q.0[0] - 0.5).abs() < 1e-12);
        assert_eq!(q.0.len(), 2);
        assert_eq!(h.at_into(1250, &mut q), Some(1200));
        assert_eq!(q.0, vec![2.0, 10.0]);
        // Too far: `None`, and the output keeps its last value.
        assert!(h.at_into(1400, &mut q).is_none());
        assert!(h.at_into(800, &mut q).is_none());
        assert_eq!(q.0, vec![2.0, 10.0]);
        // Capacity: the oldest readings go.
        for k in 0..5 {
            h.push(2000 + k, &[k as f64, 0.0]);
        }
        assert!(h.at_into(1000, &mut q).is_none());
        // Out of order readings are placed by time.
        h.push(1990, &[-1.0, 0.0]);
        assert_eq!(h.at_into(1990, &mut q), Some(1990));
        assert_eq!(q.0[0], -1.0);
        // The output's vector is reused.
        let ptr = q.0.as_ptr();
        assert_eq!(h.at_into(2002, &mut q), Some(2002));
        assert_eq!(q.0, vec![2.0, 0.0]);
        assert_eq!(q.0.as_ptr(), ptr);
    }
}
