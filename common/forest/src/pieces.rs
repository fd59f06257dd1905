//! Clean-up of a frame's labels by connected pieces: part pixels that touch and lie at about the
//! same depth form a piece (the background between the arms separates them).
//!
//! - Specks: pieces smaller than a few dozen pixels are noise (a patch of the room taken for a
//!   finger) and go back to background, so that they cast no stray votes.
//! - Sides (two-armed robots): the arms are mirror images, so local depth features confuse a left
//!   part with its right twin. A piece is one arm: the side holding most of its confidence wins,
//!   and its pixels of the other side are relabelled to their mirror parts, unless the piece is
//!   not clearly one side's (two arms touching).

use crate::class::BACKGROUND;
use crate::classify::Classification;
use crate::model::{ClassTable, Side, mirror_name};
use crate::{class_of_label, label_of_class};

/// What the clean-up does; the defaults were chosen on the default robot's held-out set.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PieceParams {
    /// Largest depth step between neighbouring pixels of one piece, millimetres per pixel.
    pub max_step_mm: u16,
    /// Pieces of fewer full-resolution pixels become background (0: keep every piece).
    pub min_piece_px: u32,
    /// Relabel the minority side of a piece (where the robot has left and right parts).
    pub sides: bool,
    /// Share of a piece's side weight its main side must hold for the rest to be relabelled.
    pub majority: f32,
}

impl Default for PieceParams {
    fn default() -> Self {
        PieceParams {
            max_step_mm: 25,
            min_piece_px: 100,
            sides: true,
            majority: 0.65,
        }
    }
}

/// The clean-up for one class table, with buffers reused between frames.
#[derive(Debug, Clone)]
pub struct Pieces {
    pub params: PieceParams,
    /// Per class: 0 no side, 1 left, 2 right.
    side: Vec<u8>,
    /// Per class, its mirror class (itself when it has none).
    mirror: Vec<u8>,
    parent: Vec<u32>,
    weight: Vec<[f32; 2]>,
    size: Vec<u32>,
    parts: Vec<u32>,
}

/// What a clean-up changed.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Cleaned {
    /// Pixels of specks set to background.
    pub specks: usize,
    /// Pixels moved to their mirror part.
    pub flipped: usize,
}

impl Pieces {
    /// The clean-up for a class table (sides only between `left_*` / `right_*` class pairs).
    pub fn new(table: &ClassTable, params: PieceParams) -> Self {
        let mirrors = table.mirror_classes();
        let side = table
            .class_names
            .iter()
            .zip(&mirrors)
            .map(|(n, m)| match (m, mirror_name(n)) {
                (Some(_), Some((Side::Left, _))) => 1,
                (Some(_), Some((Side::Right, _))) => 2,
                _ => 0,
            })
            .collect();
        let mirror = mirrors
            .iter()
            .enumerate()
            .map(|(c, m)| m.unwrap_or(c).min(u8::MAX as usize) as u8)
            .collect();
        Pieces {
            params,
            side,
            mirror,
            parent: Vec::new(),
            weight: Vec::new(),
            size: Vec::new(),
            parts: Vec::new(),
        }
    }

    /// True when the robot has left and right parts to keep consistent.
    pub fn has_sides(&self) -> bool {
        self.side.iter().any(|&s| s > 0)
    }

    fn find(parent: &mut [u32], mut i: u32) -> u32 {
        while parent[i as usize] != i {
            let p = parent[parent[i as usize] as usize];
            parent[i as usize] = p;
            i = p;
        }
        i
    }

    /// Cleans a classification of the frame `depth_mm` (`width` pixels a row, full resolution).
    pub fn apply(&mut self, c: &mut Classification, depth_mm: &[u16], width: u32) -> Cleaned {
        let (gw, gh, st) = (c.width as usize, c.height as usize, c.stride);
        let n = gw * gh;
        let is_part = armpose_robot::label::is_part;
        let depth = |g: usize| {
            let (gx, gy) = ((g % gw) as u32 * st, (g / gw) as u32 * st);
            depth_mm[(gy * width + gx) as usize] as i32
        };
        let step = self.params.max_step_mm as i32 * st as i32;
        let last_class = self.side.len().saturating_sub(1);
        let side_of = |l: u8| self.side.get(class_of_label(l)).copied().unwrap_or(0);
        // Only part pixels are touched: their entries are set here, the others never read.
        self.parent.resize(n, 0);
        self.weight.resize(n, [0.0; 2]);
        self.size.resize(n, 0);
        self.parts.clear();
        self.parts.extend(
            c.labels
                .iter()
                .enumerate()
                .filter(|(_, l)| is_part(**l))
                .map(|(g, _)| g as u32),
        );
        for &g in &self.parts {
            self.parent[g as usize] = g;
            self.weight[g as usize] = [0.0; 2];
            self.size[g as usize] = 0;
        }
        let parent = &mut self.parent;
        for &g in &self.parts {
            let g = g as usize;
            let d = depth(g);
            let mut join = |h: usize| {
                if is_part(c.labels[h]) && (depth(h) - d).abs() <= step {
                    let (a, b) = (Self::find(parent, g as u32), Self::find(parent, h as u32));
                    if a != b {
                        parent[a.max(b) as usize] = a.min(b);
                    }
                }
            };
            if g % gw + 1 < gw {
                join(g + 1);
            }
            if g + gw < n {
                join(g + gw);
            }
        }
        for &g in &self.parts {
            let g = g as usize;
            let r = Self::find(parent, g as u32) as usize;
            self.size[r] += 1;
            let s = side_of(c.labels[g]);
            if s > 0 {
                self.weight[r][s as usize - 1] += 1.0 + c.confidence[g] as f32;
            }
        }
        let min_piece = self.params.min_piece_px / (st * st);
        let mut out = Cleaned::default();
        for &g in &self.parts {
            let g = g as usize;
            let r = Self::find(parent, g as u32) as usize;
            if self.size[r] < min_piece {
                c.labels[g] = label_of_class(BACKGROUND);
                out.specks += 1;
                continue;
            }
            let s = side_of(c.labels[g]);
            if !self.params.sides || s == 0 {
                continue;
            }
            let w = self.weight[r];
            let (own, other) = (w[s as usize - 1], w[2 - s as usize]);
            if other >= self.params.majority * (own + other) {
                let class = class_of_label(c.labels[g]).min(last_class);
                c.labels[g] = label_of_class(self.mirror[class] as usize);
                out.flipped += 1;
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn table() -> ClassTable {
        ClassTable {
            class_names: ["background", "left_arm", "right_arm", "head"]
                .map(String::from)
                .to_vec(),
            joint_names: vec![],
            votes_for: vec![vec![]; 4],
        }
    }

    fn sides_only() -> PieceParams {
        PieceParams {
            min_piece_px: 0,
            ..PieceParams::default()
        }
    }

    /// A 6 x 2 classification of dataset labels (1 background, 3 left_arm, 4 right_arm, 5 head).
    fn classification(labels: [u8; 12]) -> Classification {
        Classification {
            width: 6,
            height: 2,
            stride: 1,
            labels: labels.to_vec(),
            confidence: vec![200; 12],
            leaves: vec![],
            n_trees: 1,
        }
    }

    #[test]
    fn minority_side_of_a_piece_is_relabelled_and_other_pieces_keep_theirs() {
        let mut fix = Pieces::new(&table(), sides_only());
        // Piece one (columns 0-2): five left pixels, one right; background column 3; piece two
        // (columns 4-5): right only. The head has no side and is left alone.
        let mut c = classification([3, 3, 4, 1, 4, 4, 3, 3, 5, 1, 4, 4]);
        let depth = vec![1000u16; 12];
        let done = fix.apply(&mut c, &depth, 6);
        assert_eq!((done.flipped, done.specks), (1, 0));
        assert_eq!(c.labels, [3, 3, 3, 1, 4, 4, 3, 3, 5, 1, 4, 4]);
    }

    #[test]
    fn a_depth_step_separates_pieces() {
        let mut fix = Pieces::new(&table(), sides_only());
        let mut c = classification([3, 3, 4, 1, 1, 1, 3, 3, 4, 1, 1, 1]);
        // Column 2 lies 0.5 m behind the rest: its own piece, which keeps its side.
        let mut depth = vec![1000u16; 12];
        depth[2] = 1500;
        depth[8] = 1500;
        assert_eq!(fix.apply(&mut c, &depth, 6).flipped, 0);
        assert_eq!(c.labels[2], 4);
    }

    #[test]
    fn an_evenly_split_piece_is_left_alone() {
        let mut fix = Pieces::new(&table(), sides_only());
        let mut c = classification([3, 3, 3, 4, 4, 4, 3, 3, 3, 4, 4, 4]);
        assert_eq!(fix.apply(&mut c, &[1000u16; 12], 6), Cleaned::default());
    }

    #[test]
    fn specks_become_background_and_larger_pieces_stay() {
        let params = PieceParams {
            min_piece_px: 3,
            ..PieceParams::default()
        };
        let mut fix = Pieces::new(&table(), params);
        // A two-pixel head speck (column 5) and a four-pixel left piece (columns 0-1).
        let mut c = classification([3, 3, 1, 1, 1, 5, 3, 3, 1, 1, 1, 5]);
        let done = fix.apply(&mut c, &[1000u16; 12], 6);
        assert_eq!((done.specks, done.flipped), (2, 0));
        assert_eq!(c.labels, [3, 3, 1, 1, 1, 1, 3, 3, 1, 1, 1, 1]);
    }

    #[test]
    fn robots_without_left_and_right_parts_have_no_sides() {
        let t = ClassTable {
            class_names: ["background", "link1", "link2"].map(String::from).to_vec(),
            joint_names: vec![],
            votes_for: vec![vec![]; 3],
        };
        assert!(!Pieces::new(&t, PieceParams::default()).has_sides());
        assert!(Pieces::new(&table(), PieceParams::default()).has_sides());
    }
}
