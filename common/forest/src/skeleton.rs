//! Joint estimates that agree with the robot's bones. Each joint keeps its few strongest vote
//! modes; the choice of one mode per joint that best fits the bones' lengths (max-sum over the
//! tree of bones) gives the estimates. A joint whose mode sits the wrong distance from its
//! neighbours' loses confidence. Beyond the paper, which takes each joint's strongest mode alone;
//! the figures are in models/README.md.

use armpose_robot::{Bone, Robot};

use crate::vote::{JointEstimate, VoteParams, Votes, joint_modes_into};

/// How the bones weigh in.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SkeletonParams {
    /// Modes considered per joint, strongest first; 1 keeps every joint's strongest mode (the
    /// paper), and only the confidences change.
    pub modes_per_joint: usize,
    /// How far (metres) a bone may seem longer or shorter than it is: the scale of the Gaussian
    /// that scores a pair of modes by their distance against the bone's length.
    pub sigma_m: f32,
    /// The same scale for the confidence, which each bone's misfit lowers: wider, because the
    /// kinematic correction weighs estimates by their confidence and loses more from a good
    /// estimate made weak than it gains from a bad one made weaker.
    pub confidence_sigma_m: f32,
}

impl Default for SkeletonParams {
    fn default() -> Self {
        SkeletonParams {
            modes_per_joint: 3,
            sigma_m: 0.05,
            confidence_sigma_m: 0.1,
        }
    }
}

/// Turns votes into joint estimates, the bones considered; holds its buffers between frames (no
/// allocation in the steady state).
#[derive(Debug, Clone)]
pub struct SkeletonEstimator {
    params: SkeletonParams,
    /// Per joint, its bone to the joint above it: (parent, length).
    parent: Vec<Option<(usize, f32)>>,
    /// Joints ordered leaves first (every joint before the joint above it).
    leaves_first: Vec<usize>,
    modes: Vec<Vec<JointEstimate>>,
    /// Per joint and mode, the best total score of the subtree below with this mode chosen.
    score: Vec<f32>,
    choice: Vec<Option<usize>>,
}

impl SkeletonEstimator {
    /// An estimator for `n_joints` joints linked by `bones` (from
    /// [`armpose_robot::Robot::estimated_bones`]); bones naming a joint beyond `n_joints` are
    /// ignored. No bones: every joint's strongest mode, as [`crate::vote::estimate_joints`].
    pub fn new(n_joints: usize, bones: &[Bone], params: SkeletonParams) -> SkeletonEstimator {
        let mut parent = vec![None; n_joints];
        for b in bones {
            if b.parent < n_joints && b.child < n_joints && b.parent != b.child {
                parent[b.child] = Some((b.parent, b.length_m as f32));
            }
        }
        // Depth below a root; a cycle (impossible for bones of a kinematic tree) is cut.
        let depth = |mut j: usize| {
            let mut d = 0;
            while let Some((p, _)) = parent[j] {
                d += 1;
                j = p;
                if d > n_joints {
                    break;
                }
            }
            d
        };
        let depths: Vec<usize> = (0..n_joints).map(depth).collect();
        if depths.iter().any(|&d| d > n_joints) {
            parent.iter_mut().for_each(|p| *p = None);
        }
        let mut leaves_first: Vec<usize> = (0..n_joints).collect();
        leaves_first.sort_by_key(|&j| std::cmp::Reverse(depths[j]));
        let k = params.modes_per_joint.max(1);
        SkeletonEstimator {
            params: SkeletonParams {
                modes_per_joint: k,
                ..params
            },
            parent,
            leaves_first,
            modes: (0..n_joints).map(|_| Vec::with_capacity(k)).collect(),
            score: vec![0.0; n_joints * k],
            choice: vec![None; n_joints],
        }
    }

    /// The estimator for a robot's estimated joints with the default parameters: by its bones,
    /// or, with `bones` false, every joint's strongest mode (the paper's choice).
    pub fn for_robot(robot: &Robot, bones: bool) -> SkeletonEstimator {
        let linked = if bones {
            robot.estimated_bones()
        } else {
            Vec::new()
        };
        SkeletonEstimator::new(
            robot.parts.estimated.len(),
            &linked,
            SkeletonParams::default(),
        )
    }

    /// The bones it weighs (0: every joint's strongest mode).
    pub fn n_bones(&self) -> usize {
        self.parent.iter().flatten().count()
    }

    /// Its parameters.
    pub fn params(&self) -> &SkeletonParams {
        &self.params
    }

    /// The joints' estimates from their votes (one entry per joint of `votes`, `None` for a
    /// joint without votes). Votes for another number of joints than the estimator was made for
    /// get every joint's strongest mode.
    pub fn estimate_into(
        &mut self,
        votes: &Votes,
        vote_params: &VoteParams,
        out: &mut Vec<Option<JointEstimate>>,
    ) {
        joint_modes_into(
            votes,
            vote_params,
            self.params.modes_per_joint,
            &mut self.modes,
        );
        if self.modes.len() != self.parent.len() {
            out.clear();
            out.extend(self.modes.iter().map(|m| m.first().copied()));
            return;
        }
        self.choose(out);
    }

    /// Max-sum over the tree of bones: up from the leaves, each joint's mode scores its own
    /// strength (log of its weight against the joint's strongest) plus, for each joint below, the
    /// best of that joint's scores less its bone's misfit; then down from the roots, the best
    /// choice given the joint above.
    fn choose(&mut self, out: &mut Vec<Option<JointEstimate>>) {
        let n = self.modes.len();
        let k = self.params.modes_per_joint;
        let inv_2s2 = 1.0 / (2.0 * self.params.sigma_m.max(1e-6).powi(2));
        // The confidence's misfit, at its own (wider) scale.
        let soften = (self.params.sigma_m / self.params.confidence_sigma_m.max(1e-6)).powi(2);
        let misfit = |a: &JointEstimate, b: &JointEstimate, length: f32| {
            let d = dist(&a.position, &b.position);
            (d - length).powi(2) * inv_2s2
        };
        // The bone above j, when both ends have modes.
        let linked = |modes: &[Vec<JointEstimate>], j: usize| match self.parent[j] {
            Some((p, l)) if !modes[j].is_empty() && !modes[p].is_empty() => Some((p, l)),
            _ => None,
        };
        let modes = &self.modes;
        for (j, m) in modes.iter().enumerate().take(n) {
            let strongest = m
                .first()
                .map_or(1.0, |e| e.confidence.max(f32::MIN_POSITIVE));
            for (s, e) in m.iter().enumerate() {
                self.score[j * k + s] = (e.confidence.max(f32::MIN_POSITIVE) / strongest).ln();
            }
        }
        for &j in &self.leaves_first {
            if let Some((p, l)) = linked(modes, j) {
                for s in 0..modes[p].len() {
                    let best = (0..modes[j].len())
                        .map(|t| self.score[j * k + t] - misfit(&modes[j][t], &modes[p][s], l))
                        .fold(f32::NEG_INFINITY, f32::max);
                    self.score[p * k + s] += best;
                }
            }
        }
        for &j in self.leaves_first.iter().rev() {
            let parent_mode =
                linked(modes, j).and_then(|(p, l)| Some((&modes[p][self.choice[p]?], l)));
            self.choice[j] = (0..modes[j].len())
                .map(|t| {
                    let fit = parent_mode.map_or(0.0, |(pm, l)| misfit(&modes[j][t], pm, l));
                    (t, self.score[j * k + t] - fit)
                })
                .max_by(|a, b| a.1.total_cmp(&b.1).then(b.0.cmp(&a.0)))
                .map(|(t, _)| t);
        }
        // Confidence: the chosen mode's weight, times the fit of each of its bones to the
        // chosen neighbour's mode.
        out.clear();
        out.extend((0..n).map(|j| self.choice[j].map(|s| modes[j][s])));
        for j in 0..n {
            let Some((p, l)) = linked(modes, j) else {
                continue;
            };
            let (Some(s), Some(t)) = (self.choice[j], self.choice[p]) else {
                continue;
            };
            let fit = (-misfit(&modes[j][s], &modes[p][t], l) * soften).exp();
            for end in [j, p] {
                if let Some(e) = out[end].as_mut() {
                    e.confidence *= fit;
                }
            }
        }
    }
}

fn dist(a: &[f32; 3], b: &[f32; 3]) -> f32 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vote::Vote;

    /// Votes for three joints: `clusters[j]` lists (x position, number of unit votes) at y = 0,
    /// z = 1 m.
    fn votes(clusters: &[&[(f32, usize)]]) -> Votes {
        let mut v = Votes::with_joints(clusters.len());
        for (j, cs) in clusters.iter().enumerate() {
            for &(x, n) in cs.iter() {
                v.per_joint[j].extend(std::iter::repeat_n(
                    Vote {
                        point: [x, 0.0, 1.0],
                        weight: 1.0,
                    },
                    n,
                ));
            }
        }
        v
    }

    fn bone(parent: usize, child: usize, length_m: f64) -> Bone {
        Bone {
            parent,
            child,
            length_m,
        }
    }

    #[test]
    fn a_weaker_mode_that_fits_the_bones_wins_over_a_stronger_one_that_does_not() {
        // Joint 1's strongest mode lies 0.2 m from joint 0 on a 0.6 m bone; its second fits both
        // its bones (0.6 m to joint 0, 0.4 m to joint 2).
        let v = votes(&[&[(0.0, 10)], &[(0.2, 10), (0.6, 6)], &[(1.0, 10)]]);
        let bones = [bone(0, 1, 0.6), bone(1, 2, 0.4)];
        let params = VoteParams::default();
        let mut out = Vec::new();
        SkeletonEstimator::new(3, &bones, SkeletonParams::default())
            .estimate_into(&v, &params, &mut out);
        let e1 = out[1].expect("joint 1");
        assert!((e1.position[0] - 0.6).abs() < 1e-4, "{e1:?}");
        // Both its bones fit: its confidence is its mode's weight.
        assert!((e1.confidence - 6.0).abs() < 1e-3, "{e1:?}");
        assert!((out[0].unwrap().confidence - 10.0).abs() < 1e-3);

        // Without bones, or with one mode per joint, the strongest mode is the estimate.
        let mut plain = Vec::new();
        SkeletonEstimator::new(3, &[], SkeletonParams::default())
            .estimate_into(&v, &params, &mut plain);
        assert!((plain[1].unwrap().position[0] - 0.2).abs() < 1e-4);
        assert_eq!(plain, crate::vote::estimate_joints(&v, &params));
        let one = SkeletonParams {
            modes_per_joint: 1,
            ..SkeletonParams::default()
        };
        let mut single = Vec::new();
        SkeletonEstimator::new(3, &bones, one).estimate_into(&v, &params, &mut single);
        let s1 = single[1].unwrap();
        assert!((s1.position[0] - 0.2).abs() < 1e-4);
        // ... whose bones misfit by 0.4 m each, at the confidence's sigma 0.1 m: exp(-8) twice.
        assert!(((s1.confidence / 10.0).ln() + 16.0).abs() < 1e-3, "{s1:?}");
    }

    #[test]
    fn a_joint_without_votes_breaks_the_chain_but_not_the_others() {
        let v = votes(&[&[(0.0, 10)], &[], &[(0.2, 10), (0.6, 6)]]);
        let bones = [bone(0, 1, 0.6), bone(1, 2, 0.4)];
        let mut out = Vec::new();
        SkeletonEstimator::new(3, &bones, SkeletonParams::default()).estimate_into(
            &v,
            &VoteParams::default(),
            &mut out,
        );
        assert!(out[1].is_none());
        // Joint 2 has no neighbour with votes: its strongest mode, its weight unchanged.
        let e2 = out[2].unwrap();
        assert!((e2.position[0] - 0.2).abs() < 1e-4 && (e2.confidence - 10.0).abs() < 1e-3);
        assert!((out[0].unwrap().confidence - 10.0).abs() < 1e-3);
        // Votes for two joints given to an estimator for three: the strongest modes.
        let two = votes(&[&[(0.0, 10)], &[(0.2, 10), (0.6, 6)]]);
        SkeletonEstimator::new(3, &bones, SkeletonParams::default()).estimate_into(
            &two,
            &VoteParams::default(),
            &mut out,
        );
        assert_eq!(out.len(), 2);
        assert!((out[1].unwrap().position[0] - 0.2).abs() < 1e-4);
    }
}
