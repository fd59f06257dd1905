//! The trained forest in its compact form: flat node arrays, quantised leaf histograms, leaf votes
//! as millimetre offsets with integer weights.

use serde::{Deserialize, Serialize};

use crate::feature::FeatureParams;

/// What the classes and joints are: names, and which joints each class votes for.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ClassTable {
    /// Class names; class 0 is "background", class k + 1 is part k.
    pub class_names: Vec<String>,
    /// The estimated joints, in order.
    pub joint_names: Vec<String>,
    /// Per class, the indices (into `joint_names`) of the joints its pixels vote for. Background: none.
    pub votes_for: Vec<Vec<u16>>,
}

impl ClassTable {
    /// Number of classes, background included.
    pub fn n_classes(&self) -> usize {
        self.class_names.len()
    }

    /// Number of joints.
    pub fn n_joints(&self) -> usize {
        self.joint_names.len()
    }

    /// Per class, its mirror-image class (`left_x` for `right_x` and back), if the table has one.
    pub fn mirror_classes(&self) -> Vec<Option<usize>> {
        mirrors(&self.class_names)
    }
}

/// The side a name's prefix puts it on, and the name on the other side.
pub fn mirror_name(name: &str) -> Option<(Side, String)> {
    if let Some(rest) = name.strip_prefix("left_") {
        Some((Side::Left, format!("right_{rest}")))
    } else {
        name.strip_prefix("right_")
            .map(|rest| (Side::Right, format!("left_{rest}")))
    }
}

/// Which side of a two-armed robot a part is on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    Left,
    Right,
}

fn mirrors(names: &[String]) -> Vec<Option<usize>> {
    names
        .iter()
        .map(|n| {
            let (_, other) = mirror_name(n)?;
            names.iter().position(|m| *m == other)
        })
        .collect()
}

/// Everything about a forest but its trees: who it is for and how it was made.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ForestHeader {
    pub robot_name: String,
    /// The robot's table hash (see `armpose_robot::hash`).
    pub robot_hash: String,
    pub classes: ClassTable,
    pub features: FeatureParams,
    /// False for a forest trained on pre-segmented data without a background class.
    pub with_background: bool,
    /// The training parameters and data, as JSON text (for reports).
    pub training: String,
    /// Per joint, the longest leaf vote cast at run time, metres, chosen on validation data by
    /// `armpose tune-votes` (empty: not chosen; the run-time default applies to every joint).
    pub vote_lengths_m: Vec<f32>,
    /// The expected error of this forest's correct joint estimates, metres: the kinematic
    /// correction's position scale (`CorrectParams::position_sigma_m`) that fits the forest,
    /// chosen on validation data by `armpose tune-votes` (`None`: not chosen; the correction's
    /// default applies).
    pub position_sigma_m: Option<f64>,
    /// Per joint, the classes whose pixels cast its votes at run time, chosen on validation data
    /// by `armpose tune-votes` among those the class table lets vote for it (empty: not chosen;
    /// an empty entry: every class the table names, as for a joint never seen in validation).
    pub vote_sources: Vec<Vec<u16>>,
    /// The camera the forest was trained for: the image size and intrinsics of its training
    /// images (`None`: not known, for a forest built by hand). Its features are scaled for this
    /// camera's focal length, so frames of another camera are refused.
    pub camera: Option<armpose_robot::intrinsics::Intrinsics>,
}

/// Marks a node's `child` as a leaf index.
pub const LEAF_BIT: u32 = 1 << 31;

/// A split node (`phi < threshold` goes to `child`, else `child + 1`) or a leaf (`child` has
/// [`LEAF_BIT`] set and holds the leaf's index).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Node {
    pub du: [i16; 2],
    pub dv: [i16; 2],
    pub threshold: i16,
    pub child: u32,
}

impl Node {
    /// A leaf node.
    pub fn leaf(index: u32) -> Self {
        Node {
            du: [0; 2],
            dv: [0; 2],
            threshold: 0,
            child: index | LEAF_BIT,
        }
    }

    /// The leaf index, if this is a leaf.
    #[inline(always)]
    pub fn leaf_index(&self) -> Option<u32> {
        (self.child & LEAF_BIT != 0).then_some(self.child & !LEAF_BIT)
    }
}

/// One vote of a leaf: an offset from the pixel's 3D point to a joint, and its weight.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct LeafVote {
    pub joint: u16,
    pub offset_mm: [i16; 3],
    /// Training samples in the offset's mode.
    pub weight: u16,
}

/// One tree: nodes (root first), per-leaf class histograms and votes.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Tree {
    pub nodes: Vec<Node>,
    /// `n_leaves * n_classes` probabilities scaled to 0..=255.
    pub leaf_hist: Vec<u8>,
    /// Leaf `l`'s votes are `votes[vote_start[l]..vote_start[l + 1]]`.
    pub vote_start: Vec<u32>,
    pub votes: Vec<LeafVote>,
}

impl Tree {
    /// Number of leaves.
    pub fn n_leaves(&self) -> usize {
        self.vote_start.len().saturating_sub(1)
    }

    /// The votes of leaf `l`.
    pub fn leaf_votes(&self, l: u32) -> &[LeafVote] {
        &self.votes[self.vote_start[l as usize] as usize..self.vote_start[l as usize + 1] as usize]
    }

    /// Depth of the deepest leaf (the root alone is depth 0).
    pub fn depth(&self) -> usize {
        fn walk(t: &Tree, n: usize, d: usize) -> usize {
            match t.nodes[n].leaf_index() {
                Some(_) => d,
                None => walk(t, t.nodes[n].child as usize, d + 1).max(walk(
                    t,
                    t.nodes[n].child as usize + 1,
                    d + 1,
                )),
            }
        }
        if self.nodes.is_empty() {
            0
        } else {
            walk(self, 0, 0)
        }
    }
}

/// A trained forest.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Forest {
    pub header: ForestHeader,
    pub trees: Vec<Tree>,
}

impl Forest {
    /// Checks that every index in the trees is in range, so that inference cannot go astray.
    pub fn validate(&self) -> Result<(), String> {
        let nc = self.header.classes.n_classes();
        let nj = self.header.classes.n_joints();
        if self.header.classes.votes_for.len() != nc {
            return Err(format!(
                "{} vote lists for {nc} classes",
                self.header.classes.votes_for.len()
            ));
        }
        if self.trees.is_empty() {
            return Err("no trees".into());
        }
        let lengths = &self.header.vote_lengths_m;
        if !lengths.is_empty()
            && (lengths.len() != nj || lengths.iter().any(|l| !(l.is_finite() && *l > 0.0)))
        {
            return Err(format!(
                "{} vote lengths for {nj} joints, or one not a positive length",
                lengths.len()
            ));
        }
        if let Some(s) = self.header.position_sigma_m
            && !(s.is_finite() && s > 0.0)
        {
            return Err(format!("position scale {s} m is not a positive length"));
        }
        let sources = &self.header.vote_sources;
        if !sources.is_empty() && sources.len() != nj {
            return Err(format!("vote sources for {} of {nj} joints", sources.len()));
        }
        for (j, classes) in sources.iter().enumerate() {
            let voter = |&c: &u16| {
                self.header
                    .classes
                    .votes_for
                    .get(c as usize)
                    .is_some_and(|js| js.contains(&(j as u16)))
            };
            if let Some(c) = classes.iter().find(|c| !voter(c)) {
                return Err(format!(
                    "joint {j}'s vote source {c} is not a class that votes for it"
                ));
            }
        }
        for (t, tree) in self.trees.iter().enumerate() {
            let nl = tree.n_leaves();
            if tree.nodes.is_empty() || tree.leaf_hist.len() != nl * nc {
                return Err(format!(
                    "tree {t}: {} nodes, {} histogram entries for {nl} leaves",
                    tree.nodes.len(),
                    tree.leaf_hist.len()
                ));
            }
            for (i, n) in tree.nodes.iter().enumerate() {
                match n.leaf_index() {
                    Some(l) if (l as usize) < nl => {}
                    Some(l) => return Err(format!("tree {t} node {i}: leaf {l} of {nl}")),
                    None if (n.child as usize) > i && (n.child as usize + 1) < tree.nodes.len() => {
                    }
                    None => {
                        return Err(format!(
                            "tree {t} node {i}: child {} out of order or range",
                            n.child
                        ));
                    }
                }
            }
            if tree.vote_start.windows(2).any(|w| w[0] > w[1])
                || tree.vote_start.last().copied().unwrap_or(0) as usize != tree.votes.len()
            {
                return Err(format!("tree {t}: vote table out of range"));
            }
            if let Some(v) = tree.votes.iter().find(|v| v.joint as usize >= nj) {
                return Err(format!("tree {t}: vote for joint {} of {nj}", v.joint));
            }
        }
        Ok(())
    }

    /// Total nodes over all trees.
    pub fn n_nodes(&self) -> usize {
        self.trees.iter().map(|t| t.nodes.len()).sum()
    }
}
