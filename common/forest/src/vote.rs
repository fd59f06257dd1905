//! Joint voting at run time: every foreground pixel casts its leaves' votes (3D point plus offset,
//! weight times depth squared), at most K per joint, pooled per joint by weighted mean-shift.

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::classify::Classification;
use crate::meanshift::{
    MeanShiftParams, MeanShiftScratch, mean_shift_with, voxel_centroids_reusing,
};
use crate::model::Forest;
use armpose_dataset::Intrinsics;
// A vote and a joint's estimate are the messages' (the classify and vote stages send them as they
// are); re-exported so that the forest's users need not name the messages crate.
pub use armpose_messages::{JointEstimate, Vote};

/// Voting parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VoteParams {
    /// Votes kept per joint at most (evenly sub-sampled), so that they fit a fixed-size message.
    pub max_votes_per_joint: usize,
    /// Mean-shift bandwidth b, metres.
    pub bandwidth: f32,
    /// Weight votes by the pixel's depth squared (Girshick et al.) so far parts are not outvoted.
    pub depth_squared: bool,
    /// A pixel casts only its leaves' votes for the joints its own class votes for, not those the
    /// leaf learned from other parts' samples (the mirror arm's, most often). The figures behind
    /// this and the next default are in models/README.md.
    pub own_joints_only: bool,
    /// Leaf votes longer than this are not cast, metres: a pixel far from a joint (the shoulder end
    /// of a long upper arm, for the elbow) cannot tell how far along its link it is.
    pub max_offset_m: f32,
    /// Per joint, the same limit (as `armpose tune-votes` chooses them); empty: `max_offset_m`
    /// for every joint.
    pub per_joint_max_offset_m: Vec<f32>,
    /// Per joint, the classes whose pixels cast its votes (as `armpose tune-votes` chooses them,
    /// among those the class table names); empty, or an empty entry: the table's. Applies with
    /// `own_joints_only`.
    pub per_joint_sources: Vec<Vec<u16>>,
}

impl Default for VoteParams {
    fn default() -> Self {
        VoteParams {
            max_votes_per_joint: 1024,
            bandwidth: 0.07,
            depth_squared: true,
            own_joints_only: true,
            max_offset_m: 0.12,
            per_joint_max_offset_m: Vec::new(),
            per_joint_sources: Vec::new(),
        }
    }
}

impl VoteParams {
    /// These parameters with what `armpose tune-votes` stored in `forest`: the per-joint vote
    /// lengths (or `every_joint` for all joints when given; the default length for a forest
    /// without them) and the per-joint vote sources.
    pub fn tuned_for(self, forest: &Forest, every_joint: Option<f32>) -> Self {
        let per_joint_max_offset_m = match every_joint {
            Some(_) => Vec::new(),
            None => forest.header.vote_lengths_m.clone(),
        };
        VoteParams {
            max_offset_m: every_joint.unwrap_or(self.max_offset_m),
            per_joint_max_offset_m,
            per_joint_sources: forest.header.vote_sources.clone(),
            ..self
        }
    }
}

/// The votes of a frame, per joint.
#[derive(Debug, Clone, Default)]
pub struct Votes {
    pub per_joint: Vec<Vec<Vote>>,
    /// Per-class counts reused between frames.
    class_scratch: Vec<usize>,
    /// Per class and joint, whether the class's pixels cast the joint's leaf votes.
    votes_for: Vec<bool>,
    /// Per joint, the longest vote cast, squared millimetres.
    caps_mm2: Vec<i32>,
}

impl Votes {
    /// Votes with one (empty) list per joint.
    pub fn with_joints(n: usize) -> Votes {
        Votes {
            per_joint: vec![Vec::new(); n],
            class_scratch: Vec::new(),
            votes_for: Vec::new(),
            caps_mm2: Vec::new(),
        }
    }
}

/// Casts the votes of the pixels classified as robot parts. Each class's pixels are sub-sampled
/// evenly (every m-th in scan order) so that a class casts about `max_votes_per_joint` votes per
/// joint; then each joint's votes are thinned evenly to at most `max_votes_per_joint`.
/// `depth_mm` is the full-resolution frame.
pub fn cast_votes(
    forest: &Forest,
    c: &Classification,
    depth_mm: &[u16],
    camera: &Intrinsics,
    params: &VoteParams,
) -> Votes {
    let mut votes = Votes::default();
    cast_votes_into(forest, c, depth_mm, camera, params, &mut votes);
    votes
}

/// [`cast_votes`] into `out`, reusing its buffers (no allocation in the steady state).
pub fn cast_votes_into(
    forest: &Forest,
    c: &Classification,
    depth_mm: &[u16],
    camera: &Intrinsics,
    params: &VoteParams,
    out: &mut Votes,
) {
    let nj = forest.header.classes.n_joints();
    let nc = forest.header.classes.n_classes();
    let nt = c.n_trees.max(1);
    let k = params.max_votes_per_joint.max(1);
    // Pixels per class, then the sub-sampling step of each class.
    let counts = &mut out.class_scratch;
    counts.clear();
    counts.resize(2 * (nc + 3), 0);
    let (step, seen) = counts.split_at_mut(nc + 3);
    for &l in &c.labels {
        if armpose_robot::label::is_part(l) {
            step[crate::class_of_label(l).min(nc + 2)] += 1;
        }
    }
    for s in step.iter_mut() {
        *s = (*s * nt).div_ceil(k).max(1);
    }
    out.per_joint.resize_with(nj, || Vec::with_capacity(2 * k));
    out.per_joint.truncate(nj);
    let table = &forest.header.classes;
    // Which joints each class's pixels vote for (rebuilt each frame: a few hundred entries).
    out.votes_for.clear();
    out.votes_for.resize((nc + 3) * nj, !params.own_joints_only);
    if params.own_joints_only {
        for (c, js) in table.votes_for.iter().enumerate() {
            for &j in js {
                out.votes_for[c * nj + j as usize] = true;
            }
        }
    }
    if params.own_joints_only {
        // A joint with sources of its own takes its votes from those classes only.
        for (j, sources) in params.per_joint_sources.iter().enumerate().take(nj) {
            if sources.is_empty() {
                continue;
            }
            for c in 0..nc + 3 {
                out.votes_for[c * nj + j] &= sources.contains(&(c as u16));
            }
        }
    }
    let votes_for = &out.votes_for;
    let mm2 = |m: f32| (m as f64 * 1e3).powi(2).min(i32::MAX as f64) as i32;
    out.caps_mm2.clear();
    out.caps_mm2.extend((0..nj).map(|j| {
        mm2(params
            .per_joint_max_offset_m
            .get(j)
            .copied()
            .unwrap_or(params.max_offset_m))
    }));
    let caps_mm2 = &out.caps_mm2;
    let per_joint = &mut out.per_joint;
    for v in per_joint.iter_mut() {
        v.clear();
    }
    for gy in 0..c.height {
        for gx in 0..c.width {
            let g = (gy * c.width + gx) as usize;
            if c.labels[g] < 3 {
                continue;
            }
            let class = crate::class_of_label(c.labels[g]).min(nc + 2);
            seen[class] += 1;
            if seen[class] % step[class] != 0 {
                continue;
            }
            let (x, y) = (gx * c.stride, gy * c.stride);
            let d = depth_mm[(y * camera.width + x) as usize];
            let p = camera.back_project(x as f64, y as f64, d);
            let zw = if params.depth_squared {
                p[2] * p[2]
            } else {
                1.0
            };
            for t in 0..c.n_trees {
                let leaf = c.leaves[g * c.n_trees + t];
                if leaf == u32::MAX {
                    continue;
                }
                for v in forest.trees[t].leaf_votes(leaf) {
                    if !votes_for[class * nj + v.joint as usize] {
                        continue;
                    }
                    let o = v.offset_mm;
                    if (o[0] as i32).pow(2) + (o[1] as i32).pow(2) + (o[2] as i32).pow(2)
                        > caps_mm2[v.joint as usize]
                    {
                        continue;
                    }
                    per_joint[v.joint as usize].push(Vote {
                        point: [
                            p[0] + o[0] as f32 * 1e-3,
                            p[1] + o[1] as f32 * 1e-3,
                            p[2] + o[2] as f32 * 1e-3,
                        ],
                        weight: v.weight as f32 * zw,
                    });
                }
            }
        }
    }
    for votes in per_joint.iter_mut() {
        if votes.len() > k {
            let n = votes.len();
            // Evenly spaced over the image: keeps the spatial spread. In place: i * n / k >= i.
            for i in 0..k {
                votes[i] = votes[i * n / k];
            }
            votes.truncate(k);
        }
    }
}

/// Pools each joint's votes by weighted mean-shift (seeds: voxels of 2 b whose weight reaches the
/// mean vote weight); the strongest mode is the estimate.
pub fn estimate_joints(votes: &Votes, params: &VoteParams) -> Vec<Option<JointEstimate>> {
    let mut out = Vec::new();
    estimate_joints_into(votes, params, &mut out);
    out
}

/// A worker thread's vote positions, weights, modes and mean-shift buffers.
type EstimateScratch = (
    Vec<[f32; 3]>,
    Vec<f32>,
    Vec<([f32; 3], f64)>,
    MeanShiftScratch,
);

thread_local! {
    /// Per worker thread: vote bins and mean-shift buffers, kept between frames.
    static ESTIMATE_SCRATCH: std::cell::RefCell<EstimateScratch> =
        std::cell::RefCell::new(Default::default());
}

/// [`estimate_joints`] into `out` (one entry per joint), with per-thread buffers reused: no
/// allocation in the steady state.
pub fn estimate_joints_into(
    votes: &Votes,
    params: &VoteParams,
    out: &mut Vec<Option<JointEstimate>>,
) {
    out.clear();
    out.resize(votes.per_joint.len(), None);
    out.par_iter_mut()
        .zip(votes.per_joint.par_iter())
        .for_each(|(slot, vs)| {
            with_joint_modes(vs, params, |modes| *slot = modes.first().map(estimate_of));
        });
}

/// Per joint, its strongest `keep` modes, strongest first (the first is [`estimate_joints`]'
/// estimate); buffers reused as in [`estimate_joints_into`].
pub fn joint_modes_into(
    votes: &Votes,
    params: &VoteParams,
    keep: usize,
    out: &mut Vec<Vec<JointEstimate>>,
) {
    out.resize_with(votes.per_joint.len(), Vec::new);
    out.par_iter_mut()
        .zip(votes.per_joint.par_iter())
        .for_each(|(slot, vs)| {
            slot.clear();
            with_joint_modes(vs, params, |modes| {
                slot.extend(modes.iter().take(keep).map(estimate_of))
            });
        });
}

/// The estimate of a mode: its position, weight and vote bins (voxels of half the bandwidth).
fn estimate_of(m: &crate::meanshift::Mode) -> JointEstimate {
    JointEstimate::new(m.position, m.weight, m.count)
}

/// Runs `f` on the modes of one joint's votes, strongest first (none for no votes): weighted
/// mean-shift, seeds the voxels of 2 b whose weight reaches the mean vote weight.
fn with_joint_modes(vs: &[Vote], params: &VoteParams, f: impl FnOnce(&[crate::meanshift::Mode])) {
    if vs.is_empty() {
        return f(&[]);
    }
    ESTIMATE_SCRATCH.with_borrow_mut(|(points, weights, bins, ms_scratch)| {
        let mean = vs.iter().map(|v| v.weight).sum::<f32>() / vs.len() as f32;
        // Votes in the same small voxel (half the bandwidth) merge into their weighted centroid:
        // the density mean-shift sees is the same to well under a centimetre, with far fewer
        // points.
        voxel_centroids_reusing(
            vs.iter().map(|v| (v.point, v.weight)),
            params.bandwidth / 2.0,
            ms_scratch,
            bins,
        );
        points.clear();
        weights.clear();
        for &(p, w) in bins.iter() {
            points.push(p);
            weights.push(w as f32);
        }
        let ms = MeanShiftParams {
            seed_min_weight: mean,
            ..MeanShiftParams::with_bandwidth(params.bandwidth)
        };
        f(mean_shift_with(points, Some(weights), &ms, ms_scratch))
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{ClassTable, ForestHeader, LeafVote, Node, Tree};

    /// A one-tree forest of one leaf (`hist`, `votes`) for the classes `classes` (background
    /// first), the joints `joints` and each class's voted joints `votes_for`.
    fn one_leaf_forest(
        classes: &[&str],
        joints: &[&str],
        votes_for: Vec<Vec<u16>>,
        hist: Vec<u8>,
        votes: Vec<LeafVote>,
    ) -> Forest {
        Forest {
            header: ForestHeader {
                robot_name: "toy".into(),
                robot_hash: "00".into(),
                classes: ClassTable {
                    class_names: classes.iter().map(|c| c.to_string()).collect(),
                    joint_names: joints.iter().map(|j| j.to_string()).collect(),
                    votes_for,
                },
                features: Default::default(),
                with_background: true,
                training: String::new(),
                vote_lengths_m: Vec::new(),
                position_sigma_m: None,
                vote_sources: Vec::new(),
                camera: None,
            },
            trees: vec![Tree {
                nodes: vec![Node::leaf(0)],
                leaf_hist: hist,
                vote_start: vec![0, votes.len() as u32],
                votes,
            }],
        }
    }

    #[test]
    fn a_pixel_casts_only_short_votes_for_its_own_parts_joints_unless_asked_for_all() {
        // One leaf that learned votes for both joints, one of them longer than the default cap;
        // the part votes for joint 0 only.
        let forest = one_leaf_forest(
            &["background", "left_arm"],
            &["left_j1", "right_j1"],
            vec![vec![], vec![0]],
            vec![0, 255],
            vec![
                LeafVote {
                    joint: 0,
                    offset_mm: [0, 0, 100],
                    weight: 10,
                },
                LeafVote {
                    joint: 0,
                    offset_mm: [0, 200, 0],
                    weight: 10,
                },
                LeafVote {
                    joint: 1,
                    offset_mm: [100, 0, 0],
                    weight: 10,
                },
            ],
        );
        let c = Classification {
            width: 1,
            height: 1,
            stride: 1,
            labels: vec![crate::label_of_class(1)],
            confidence: vec![255],
            leaves: vec![0],
            n_trees: 1,
        };
        let camera = Intrinsics {
            width: 1,
            height: 1,
            fx: 500.0,
            fy: 500.0,
            cx: 0.0,
            cy: 0.0,
        };
        let own = cast_votes(&forest, &c, &[1000], &camera, &VoteParams::default());
        assert_eq!(own.per_joint[0].len(), 1);
        assert!((own.per_joint[0][0].point[2] - 1.1).abs() < 1e-6);
        assert!(own.per_joint[1].is_empty(), "{:?}", own.per_joint[1]);
        let all = VoteParams {
            own_joints_only: false,
            max_offset_m: 0.3,
            ..VoteParams::default()
        };
        let all = cast_votes(&forest, &c, &[1000], &camera, &all);
        assert_eq!((all.per_joint[0].len(), all.per_joint[1].len()), (2, 1));
    }

    #[test]
    fn a_joint_with_vote_sources_takes_its_votes_from_those_classes_only() {
        // Two parts that both vote for joint 0; a two-pixel image, one pixel of each part, both
        // reaching the one leaf.
        let forest = one_leaf_forest(
            &["background", "arm", "hand"],
            &["j1"],
            vec![vec![], vec![0], vec![0]],
            vec![0, 128, 127],
            vec![LeafVote {
                joint: 0,
                offset_mm: [0, 0, 50],
                weight: 10,
            }],
        );
        let c = Classification {
            width: 2,
            height: 1,
            stride: 1,
            labels: vec![crate::label_of_class(1), crate::label_of_class(2)],
            confidence: vec![255, 255],
            leaves: vec![0, 0],
            n_trees: 1,
        };
        let camera = Intrinsics {
            width: 2,
            height: 1,
            fx: 500.0,
            fy: 500.0,
            cx: 0.0,
            cy: 0.0,
        };
        let cast = |sources: Vec<Vec<u16>>| {
            let params = VoteParams {
                per_joint_sources: sources,
                ..VoteParams::default()
            };
            cast_votes(&forest, &c, &[1000, 1000], &camera, &params).per_joint[0]
                .iter()
                .map(|v| v.point[0])
                .collect::<Vec<f32>>()
        };
        // Pixel x = 1 back-projects to 2 mm right of pixel x = 0.
        assert_eq!(cast(vec![]), vec![0.0, 0.002], "no sources: both parts");
        assert_eq!(
            cast(vec![vec![]]),
            vec![0.0, 0.002],
            "an empty entry: both parts"
        );
        assert_eq!(cast(vec![vec![2]]), vec![0.002], "the hand's pixel only");
        assert_eq!(cast(vec![vec![1]]), vec![0.0], "the arm's pixel only");
        // The sources apply to the own-part votes; all leaf votes ignore them.
        let all = VoteParams {
            own_joints_only: false,
            per_joint_sources: vec![vec![2]],
            ..VoteParams::default()
        };
        assert_eq!(
            cast_votes(&forest, &c, &[1000, 1000], &camera, &all).per_joint[0].len(),
            2
        );
        // tuned_for takes them from the forest's header.
        let mut tuned = forest.clone();
        tuned.header.vote_sources = vec![vec![1]];
        let p = VoteParams::default().tuned_for(&tuned, None);
        assert_eq!(p.per_joint_sources, vec![vec![1u16]]);
    }
}
