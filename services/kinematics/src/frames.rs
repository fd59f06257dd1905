//! The last few depth frames and label grids, kept by sequence number until the joint estimates
//! of the same frame arrive (they come a classify and a vote stage later).

/// One kept frame: its sequence number, what its header says of it (a depth frame's camera, a
/// label grid's size and stride) and its values.
#[derive(Debug, Clone)]
pub struct Kept<H, T> {
    pub seq: Option<u64>,
    pub header: Option<H>,
    pub values: Vec<T>,
}

/// A label grid's size and stride, as its header gives them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GridSize {
    pub width: u32,
    pub height: u32,
    pub stride: u32,
}

/// A few slots, the oldest overwritten first; after the slots have grown to the frame size no
/// frame allocates.
#[derive(Debug, Clone)]
pub struct FrameRing<H, T> {
    slots: Vec<Kept<H, T>>,
    next: usize,
}

impl<H: Copy, T: Copy> FrameRing<H, T> {
    /// A ring of `n` slots.
    pub fn new(n: usize) -> Self {
        FrameRing {
            slots: (0..n.max(1))
                .map(|_| Kept {
                    seq: None,
                    header: None,
                    values: Vec::new(),
                })
                .collect(),
            next: 0,
        }
    }

    /// Keeps a frame, overwriting the oldest.
    pub fn keep(&mut self, seq: u64, header: H, values: impl Iterator<Item = T>) {
        let n = self.slots.len();
        let slot = &mut self.slots[self.next];
        self.next = (self.next + 1) % n;
        slot.seq = Some(seq);
        slot.header = Some(header);
        slot.values.clear();
        slot.values.extend(values);
    }

    /// The kept frame of this sequence number, with its header.
    pub fn get(&self, seq: u64) -> Option<(H, &[T])> {
        self.slots
            .iter()
            .find(|s| s.seq == Some(seq))
            .and_then(|s| Some((s.header?, s.values.as_slice())))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keeps_the_last_frames_by_sequence() {
        let mut r = FrameRing::new(2);
        r.keep(1, 'a', [1u16, 2].into_iter());
        r.keep(2, 'b', [3u16, 4].into_iter());
        assert_eq!(r.get(1).unwrap(), ('a', &[1, 2][..]));
        r.keep(3, 'c', [5u16, 6].into_iter());
        assert!(r.get(1).is_none());
        assert_eq!(r.get(3).unwrap(), ('c', &[5, 6][..]));
        assert_eq!(r.get(2).unwrap(), ('b', &[3, 4][..]));
    }
}
