//! Side consistency for two-armed robots: the two arms are mirror images, so local depth features
//! confuse a left part with its right twin. An arm seen in the depth image is one connected surface
//! (the torso between the arms is background), so every part pixel of a connected piece should be
//! on one side: the side holding most of the piece's confidence. Pixels on the other side are
//! relabelled to their mirror part, unless the piece is not clearly one side's (two arms touching).

use crate::classify::Classification;
use crate::model::{ClassTable, Side, mirror_name};
use crate::{class_of_label, label_of_class};

/// Relabels the part pixels that disagree with the side of their connected piece; reuses its
/// buffers between frames.
#[derive(Debug, Clone)]
pub struct SideConsistency {
    /// Per class: 0 no side, 1 left, 2 right.
    side: Vec<u8>,
    /// Per class, its mirror class (itself when it has none).
    mirror: Vec<u8>,
    /// Largest depth step between neighbouring pixels of one piece, millimetres per pixel.
    pub max_step_mm: u16,
    /// Share of a piece's side weight its main side must hold for the rest to be relabelled.
    pub majority: f32,
    parent: Vec<u32>,
    weight: Vec<[f32; 2]>,
    parts: Vec<u32>,
}

impl SideConsistency {
    /// The fix for a class table, or `None` when it has no left/right part pairs.
    pub fn for_classes(table: &ClassTable) -> Option<Self> {
        let mirrors = table.mirror_classes();
        if mirrors.iter().all(Option::is_none) || table.n_classes() > 250 {
            return None;
        }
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
            .map(|(c, m)| m.unwrap_or(c) as u8)
            .collect();
        Some(SideConsistency {
            side,
            mirror,
            max_step_mm: 25,
            majority: 0.65,
            parent: Vec::new(),
            weight: Vec::new(),
            parts: Vec::new(),
        })
    }

    fn find(parent: &mut [u32], mut i: u32) -> u32 {
        while parent[i as usize] != i {
            let p = parent[parent[i as usize] as usize];
            parent[i as usize] = p;
            i = p;
        }
        i
    }

    /// Applies the fix to a classification of the frame `depth_mm` (`width` pixels a row, full
    /// resolution). Returns the number of relabelled pixels.
    pub fn apply(&mut self, c: &mut Classification, depth_mm: &[u16], width: u32) -> usize {
        let (gw, gh, st) = (c.width as usize, c.height as usize, c.stride);
        let n = gw * gh;
        let is_part = |l: u8| l >= 3;
        let depth = |g: usize| {
            let (gx, gy) = ((g % gw) as u32 * st, (g / gw) as u32 * st);
            depth_mm[(gy * width + gx) as usize] as i32
        };
        let step = self.max_step_mm as i32 * st as i32;
        // Only part pixels are touched: their entries are set here, the others never read.
        self.parent.resize(n, 0);
        self.weight.resize(n, [0.0; 2]);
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
            let s = self.side[class_of_label(c.labels[g]).min(self.side.len() - 1)];
            if s > 0 {
                let r = Self::find(parent, g as u32) as usize;
                self.weight[r][s as usize - 1] += 1.0 + c.confidence[g] as f32;
            }
        }
        let mut changed = 0;
        for &g in &self.parts {
            let g = g as usize;
            let class = class_of_label(c.labels[g]).min(self.side.len() - 1);
            let s = self.side[class];
            if s == 0 {
                continue;
            }
            let w = self.weight[Self::find(parent, g as u32) as usize];
            let (own, other) = (w[s as usize - 1], w[2 - s as usize]);
            if other >= self.majority * (own + other) {
                c.labels[g] = label_of_class(self.mirror[class] as usize);
                changed += 1;
            }
        }
        changed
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
        let mut fix = SideConsistency::for_classes(&table()).unwrap();
        // Piece one (columns 0-2): five left pixels, one right; background column 3; piece two
        // (columns 4-5): right only. The head has no side and is left alone.
        let mut c = classification([3, 3, 4, 1, 4, 4, 3, 3, 5, 1, 4, 4]);
        let depth = vec![1000u16; 12];
        assert_eq!(fix.apply(&mut c, &depth, 6), 1);
        assert_eq!(c.labels, [3, 3, 3, 1, 4, 4, 3, 3, 5, 1, 4, 4]);
    }

    #[test]
    fn a_depth_step_separates_pieces() {
        let mut fix = SideConsistency::for_classes(&table()).unwrap();
        let mut c = classification([3, 3, 4, 1, 1, 1, 3, 3, 4, 1, 1, 1]);
        // Column 2 lies 0.5 m behind the rest: its own piece, which keeps its side.
        let mut depth = vec![1000u16; 12];
        depth[2] = 1500;
        depth[8] = 1500;
        assert_eq!(fix.apply(&mut c, &depth, 6), 0);
        assert_eq!(c.labels[2], 4);
    }

    #[test]
    fn an_evenly_split_piece_is_left_alone() {
        let mut fix = SideConsistency::for_classes(&table()).unwrap();
        let mut c = classification([3, 3, 3, 4, 4, 4, 3, 3, 3, 4, 4, 4]);
        assert_eq!(fix.apply(&mut c, &[1000u16; 12], 6), 0);
    }

    #[test]
    fn robots_without_left_and_right_parts_get_no_fix() {
        let t = ClassTable {
            class_names: ["background", "link1", "link2"].map(String::from).to_vec(),
            joint_names: vec![],
            votes_for: vec![vec![]; 3],
        };
        assert!(SideConsistency::for_classes(&t).is_none());
    }
}
