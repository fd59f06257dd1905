//! The last few depth frames and label grids, kept by sequence number until the joint estimates
//! of the same frame arrive (they come a classify and a vote stage later).

/// One kept frame: its sequence number, its size and intrinsics or grid, and its values.
#[derive(Debug, Clone, Default)]
pub struct Kept<T> {
    pub seq: Option<u64>,
    pub width: u32,
    pub height: u32,
    /// Depth: fx, fy, cx, cy; labels: the stride in the first.
    pub params: [f64; 4],
    pub values: Vec<T>,
}

/// A few slots, the oldest overwritten first; after the slots have grown to the frame size no
/// frame allocates.
#[derive(Debug, Clone)]
pub struct FrameRing<T> {
    slots: Vec<Kept<T>>,
    next: usize,
}

impl<T: Copy> FrameRing<T> {
    /// A ring of `n` slots.
    pub fn new(n: usize) -> Self {
        FrameRing {
            slots: (0..n.max(1))
                .map(|_| Kept {
                    seq: None,
                    width: 0,
                    height: 0,
                    params: [0.0; 4],
                    values: Vec::new(),
                })
                .collect(),
            next: 0,
        }
    }

    /// Keeps a frame, overwriting the oldest.
    pub fn keep(
        &mut self,
        seq: u64,
        width: u32,
        height: u32,
        params: [f64; 4],
        values: impl Iterator<Item = T>,
    ) {
        let n = self.slots.len();
        let slot = &mut self.slots[self.next];
        self.next = (self.next + 1) % n;
        slot.seq = Some(seq);
        slot.width = width;
        slot.height = height;
        slot.params = params;
        slot.values.clear();
        slot.values.extend(values);
    }

    /// The kept frame of this sequence number.
    pub fn get(&self, seq: u64) -> Option<&Kept<T>> {
        self.slots.iter().find(|s| s.seq == Some(seq))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keeps_the_last_frames_by_sequence() {
        let mut r = FrameRing::new(2);
        r.keep(1, 2, 1, [0.0; 4], [1u16, 2].into_iter());
        r.keep(2, 2, 1, [0.0; 4], [3u16, 4].into_iter());
        assert_eq!(r.get(1).unwrap().values, [1, 2]);
        r.keep(3, 2, 1, [0.0; 4], [5u16, 6].into_iter());
        assert!(r.get(1).is_none());
        assert_eq!(r.get(3).unwrap().values, [5, 6]);
        assert_eq!(r.get(2).unwrap().values, [3, 4]);
    }
}
