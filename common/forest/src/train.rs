//! Breadth-first forest training with Gini impurity, features computed from the depth images on the
//! fly, and mean-shift leaf votes.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::depth::DepthView;
use crate::error::ForestError;
use crate::feature::{FeatureParams, Probe};
use crate::meanshift::{MeanShiftParams, mean_shift};
use crate::model::{Forest, ForestHeader, LeafVote, Node, Tree};
use crate::training_set::TrainingSet;

/// Training parameters (the paper's values by default).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainParams {
    pub trees: u32,
    pub max_depth: u32,
    pub min_samples_leaf: u32,
    /// Candidate features per split node.
    pub candidates: u32,
    /// Candidate thresholds per feature.
    pub thresholds: u32,
    /// A split must reduce the Gini impurity by more than this.
    pub min_gain: f64,
    /// Fraction of the images each tree sees (overlapping subsets).
    pub image_fraction: f64,
    /// Split candidates are scored on at most this many of a node's samples.
    pub max_split_samples: u32,
    /// Weight classes by inverse frequency (the paper's Fig. 7).
    pub class_weighting: bool,
    pub seed: u64,
    /// Leaf-vote mean-shift bandwidth b*, metres.
    pub vote_bandwidth: f32,
    /// Offsets per leaf and joint fed to the leaf mean-shift at most (evenly sub-sampled).
    pub max_vote_samples: u32,
    /// Votes whose mode holds fewer samples are dropped.
    pub min_vote_weight: u32,
    /// Votes longer than this (metres) are dropped.
    pub max_vote_offset_m: f32,
    /// How a leaf vote's weight is computed.
    pub vote_weighting: VoteWeighting,
    /// Split nodes that hold (95 % or more) one part by the spread of their offsets to that part's
    /// joints (as Hough forests do), so that leaves localise joints and not only classes. Off: the
    /// paper's pure-Gini trees, which stop at pure nodes.
    pub split_pure_by_offsets: bool,
    /// The share of a node's weight its main part must hold for the node to be split by offsets.
    pub offset_split_purity: f64,
}

/// The weight of a leaf's vote for a joint.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum VoteWeighting {
    /// The number of training offsets in the largest mode (the paper).
    Count,
    /// That number times the fraction of the leaf's offsets in the mode.
    #[default]
    Agreement,
}

impl Default for TrainParams {
    fn default() -> Self {
        TrainParams {
            trees: 5,
            max_depth: 20,
            min_samples_leaf: 15,
            candidates: 100,
            thresholds: 10,
            min_gain: 1e-7,
            image_fraction: 0.5,
            max_split_samples: 20_000,
            class_weighting: false,
            seed: 1,
            vote_bandwidth: 0.05,
            max_vote_samples: 400,
            min_vote_weight: 3,
            max_vote_offset_m: 0.3,
            vote_weighting: VoteWeighting::Agreement,
            split_pure_by_offsets: true,
            offset_split_purity: 0.95,
        }
    }
}

/// The deepest [`TrainParams::max_depth`] accepted: a guard against a mistyped depth; nothing in
/// the trainer, the file or the walk depends on it.
pub const MAX_DEPTH: u32 = 64;

impl TrainParams {
    /// Checks the numbers before any work starts.
    pub fn validate(&self) -> Result<(), ForestError> {
        let bad = |m: &str| Err(ForestError::Params(m.to_string()));
        if self.trees == 0 || self.candidates == 0 || self.thresholds == 0 {
            return bad("trees, candidates and thresholds must be at least 1");
        }
        if self.min_samples_leaf == 0 {
            return bad("min_samples_leaf must be at least 1");
        }
        if !(self.image_fraction > 0.0 && self.image_fraction <= 1.0) {
            return bad("image_fraction must be in (0, 1]");
        }
        if self.max_depth > MAX_DEPTH {
            return bad(&format!("max_depth must be at most {MAX_DEPTH}"));
        }
        if self.vote_bandwidth.is_nan() || self.vote_bandwidth <= 0.0 {
            return bad("vote_bandwidth must be positive");
        }
        if !(self.offset_split_purity > 0.0 && self.offset_split_purity <= 1.0) {
            return bad("offset_split_purity must be in (0, 1]");
        }
        Ok(())
    }
}

/// A training sample: a pixel of an image.
#[derive(Debug, Clone, Copy)]
struct Sample {
    img: u32,
    x: u16,
    y: u16,
    class: u8,
}

/// What happens to a node.
enum Decision {
    Leaf,
    Split {
        probe: Probe,
        threshold: i16,
        n_left: usize,
    },
}

/// Progress of training: (tree, level, nodes at this level, samples).
pub type Progress<'a> = &'a (dyn Fn(u32, u32, usize) + Sync);

/// Trains a forest on the set. `robot` is (name, table hash); `progress` hears of every level.
pub fn train_forest(
    set: &TrainingSet,
    params: &TrainParams,
    features: &FeatureParams,
    with_background: bool,
    robot: (&str, &str),
    progress: Progress,
) -> Result<Forest, ForestError> {
    params.validate()?;
    if features.window_px <= 0 {
        return Err(ForestError::Params(
            "feature window must be at least 1 pixel".into(),
        ));
    }
    let trees = (0..params.trees)
        .map(|t| train_tree(set, params, features, with_background, t, progress))
        .collect::<Result<Vec<_>, _>>()?;
    let training = serde_json::json!({
        "params": params,
        "images": set.images.len(),
        "samples": set.n_samples(),
        "skipped_frames": set.skipped.len(),
        "camera": set.camera,
    });
    let forest = Forest {
        header: ForestHeader {
            robot_name: robot.0.to_string(),
            robot_hash: robot.1.to_string(),
            classes: set.classes.clone(),
            features: features.clone(),
            with_background,
            training: training.to_string(),
            vote_lengths_m: Vec::new(),
            position_sigma_m: None,
            vote_sources: Vec::new(),
            camera: Some(set.camera),
        },
        trees,
    };
    forest.validate().map_err(ForestError::Data)?;
    Ok(forest)
}

/// Gini impurity of a (weighted) class histogram, and its total weight.
pub fn gini(h: &[f64]) -> (f64, f64) {
    let n: f64 = h.iter().sum();
    if n <= 0.0 {
        return (0.0, 0.0);
    }
    (1.0 - h.iter().map(|c| (c / n) * (c / n)).sum::<f64>(), n)
}

fn train_tree(
    set: &TrainingSet,
    params: &TrainParams,
    features: &FeatureParams,
    with_background: bool,
    t: u32,
    progress: Progress,
) -> Result<Tree, ForestError> {
    let nc = set.classes.n_classes();
    // This tree's images: an overlapping random subset.
    let mut rng = ChaCha8Rng::seed_from_u64(params.seed);
    rng.set_stream(0x7ee0_0000 + t as u64);
    let mut samples: Vec<Sample> = Vec::new();
    for (i, img) in set.images.iter().enumerate() {
        if rng.random::<f64>() < params.image_fraction {
            samples.extend(
                img.samples
                    .iter()
                    .filter(|s| with_background || s.class as usize != crate::class::BACKGROUND)
                    .map(|s| Sample {
                        img: i as u32,
                        x: s.x,
                        y: s.y,
                        class: s.class,
                    }),
            );
        }
    }
    if samples.is_empty() {
        return Err(ForestError::Data(format!(
            "tree {t}: no training samples (too few images or no foreground)"
        )));
    }
    // Class weights.
    let mut counts = vec![0f64; nc];
    for s in &samples {
        counts[s.class as usize] += 1.0;
    }
    let present = counts.iter().filter(|&&c| c > 0.0).count().max(1) as f64;
    let total = samples.len() as f64;
    let class_w: Vec<f64> = counts
        .iter()
        .map(|&c| {
            if params.class_weighting && c > 0.0 {
                total / (present * c)
            } else {
                1.0
            }
        })
        .collect();

    let views: Vec<DepthView> = set
        .images
        .iter()
        .map(|i| DepthView {
            width: set.camera.width,
            height: set.camera.height,
            depth_mm: &i.depth_mm,
        })
        .collect();
    let ctx = Ctx {
        views: &views,
        features,
        params,
        class_w: &class_w,
        nc,
        set,
    };

    let mut nodes: Vec<Node> = vec![Node::leaf(0)];
    let mut leaves: Vec<(usize, usize)> = Vec::new(); // sample range per leaf
    let mut frontier: Vec<(usize, usize, usize)> = vec![(0, 0, samples.len())]; // node, start, end
    let mut depth = 0u32;
    while !frontier.is_empty() {
        progress(t, depth, frontier.len());
        // Disjoint slices, one per frontier node (ranges are ordered; leaves leave gaps between them).
        let mut slices: Vec<&mut [Sample]> = Vec::with_capacity(frontier.len());
        let mut rest: &mut [Sample] = &mut samples[..];
        let mut pos = 0;
        for &(_, s, e) in &frontier {
            let (_, from_s) = rest.split_at_mut(s - pos);
            let (head, tail) = from_s.split_at_mut(e - s);
            slices.push(head);
            rest = tail;
            pos = e;
        }
        let decisions: Vec<Decision> = slices
            .into_par_iter()
            .zip(frontier.par_iter())
            .map(|(slice, &(node, _, _))| {
                let mut r = ChaCha8Rng::seed_from_u64(params.seed ^ 0x5eed_f0e5);
                r.set_stream(((t as u64) << 40) | node as u64);
                decide(&ctx, slice, depth, &mut r)
            })
            .collect();
        let mut next = Vec::new();
        for (d, &(node, s, e)) in decisions.into_iter().zip(&frontier) {
            match d {
                Decision::Leaf => {
                    nodes[node] = Node::leaf(leaves.len() as u32);
                    leaves.push((s, e));
                }
                Decision::Split {
                    probe,
                    threshold,
                    n_left,
                } => {
                    let left = nodes.len();
                    nodes.push(Node::leaf(0));
                    nodes.push(Node::leaf(0));
                    nodes[node] = Node {
                        du: probe.du,
                        dv: probe.dv,
                        threshold,
                        child: left as u32,
                    };
                    next.push((left, s, s + n_left));
                    next.push((left + 1, s + n_left, e));
                }
            }
        }
        frontier = next;
        depth += 1;
    }

    // Leaf statistics: class histograms and joint votes, in parallel over leaves.
    let leaf_data: Vec<(Vec<u8>, Vec<LeafVote>)> = leaves
        .par_iter()
        .map(|&(s, e)| leaf_stats(set, &ctx, &samples[s..e]))
        .collect();
    let mut tree = Tree {
        nodes,
        leaf_hist: Vec::with_capacity(leaves.len() * nc),
        vote_start: vec![0],
        votes: Vec::new(),
    };
    for (h, v) in leaf_data {
        tree.leaf_hist.extend(h);
        tree.votes.extend(v);
        tree.vote_start.push(tree.votes.len() as u32);
    }
    Ok(tree)
}

struct Ctx<'a> {
    set: &'a TrainingSet,
    views: &'a [DepthView<'a>],
    features: &'a FeatureParams,
    params: &'a TrainParams,
    class_w: &'a [f64],
    nc: usize,
}

impl Ctx<'_> {
    #[inline(always)]
    fn value(&self, probe: &Probe, s: &Sample) -> i32 {
        probe.eval(
            &self.views[s.img as usize],
            s.x as i32,
            s.y as i32,
            self.features,
        )
    }
}

fn random_probe(r: &mut ChaCha8Rng, w: i16) -> Probe {
    let mut o = || [r.random_range(-w..=w), r.random_range(-w..=w)];
    let du = o();
    let dv = o();
    // Half the features compare against the pixel itself.
    if r.random::<bool>() {
        Probe { du, dv: [0, 0] }
    } else {
        Probe { du, dv }
    }
}

/// Up to `n` distinct thresholds drawn from a candidate feature's values, ascending.
fn candidate_thresholds(vals: &[i32], seed: u64, n: u32) -> Vec<i32> {
    let mut tr = ChaCha8Rng::seed_from_u64(seed);
    let mut thr: Vec<i32> = (0..n)
        .map(|_| vals[tr.random_range(0..vals.len())])
        .collect();
    thr.sort_unstable();
    thr.dedup();
    thr
}

/// Scores every candidate (in parallel for large nodes) and keeps the first best, so that the
/// choice does not depend on scheduling.
fn best_candidate(
    probes: &[(Probe, u64)],
    n_eval: usize,
    score: impl Fn(&(Probe, u64)) -> (f64, Probe, i16) + Sync,
) -> Option<(f64, Probe, i16)> {
    let scored: Vec<(f64, Probe, i16)> = if n_eval >= 4096 {
        probes.par_iter().map(&score).collect()
    } else {
        probes.iter().map(&score).collect()
    };
    let mut best: Option<(f64, Probe, i16)> = None;
    for s in scored {
        if best.is_none_or(|b| s.0 > b.0) {
            best = Some(s);
        }
    }
    best
}

fn decide(ctx: &Ctx, slice: &mut [Sample], depth: u32, r: &mut ChaCha8Rng) -> Decision {
    let p = ctx.params;
    let nc = ctx.nc;
    let mut hist = vec![0f64; nc];
    for s in slice.iter() {
        hist[s.class as usize] += ctx.class_w[s.class as usize];
    }
    let n = slice.len();
    let min_leaf = p.min_samples_leaf as usize;
    if depth >= p.max_depth || n < 2 * min_leaf {
        return Decision::Leaf;
    }
    // A node (nearly) of one part: split it by the spread of that part's joint offsets.
    let total: f64 = hist.iter().sum();
    let (dominant, share) = (0..nc)
        .map(|c| (c, hist[c] / total.max(1e-12)))
        .fold((0, 0.0), |a, b| if b.1 > a.1 { b } else { a });
    if share >= 1.0 - 1e-12 || (p.split_pure_by_offsets && share >= p.offset_split_purity) {
        if p.split_pure_by_offsets
            && dominant != crate::class::BACKGROUND
            && !ctx.set.classes.votes_for[dominant].is_empty()
        {
            return decide_by_offsets(ctx, slice, dominant, r);
        }
        if share >= 1.0 - 1e-12 {
            return Decision::Leaf;
        }
    }
    let (g_parent, _) = gini(&hist);
    // Score on an evenly spaced subset of large nodes.
    let step = n.div_ceil(p.max_split_samples.max(1) as usize).max(1);
    let eval: Vec<Sample> = slice.iter().step_by(step).copied().collect();
    let min_leaf_eval = (min_leaf / step).max(1);
    let probes: Vec<(Probe, u64)> = (0..p.candidates)
        .map(|_| (random_probe(r, ctx.features.window_px), r.random()))
        .collect();
    let score = |(probe, tseed): &(Probe, u64)| -> (f64, Probe, i16) {
        let vals: Vec<i32> = eval.iter().map(|s| ctx.value(probe, s)).collect();
        let thr = candidate_thresholds(&vals, *tseed, p.thresholds);
        // bins[b] holds samples with thr[b-1] <= v < thr[b]; left of threshold t: bins 0..=t.
        let nb = thr.len() + 1;
        let mut bins = vec![0f64; nb * nc];
        let mut counts = vec![0usize; nb];
        for (v, s) in vals.iter().zip(&eval) {
            let b = thr.partition_point(|&t| t <= *v);
            bins[b * nc + s.class as usize] += ctx.class_w[s.class as usize];
            counts[b] += 1;
        }
        let mut left = vec![0f64; nc];
        let all: Vec<f64> = (0..nc)
            .map(|c| (0..nb).map(|b| bins[b * nc + c]).sum())
            .collect();
        let (_, w_all) = gini(&all);
        let mut n_left = 0usize;
        let mut best = (f64::NEG_INFINITY, 0i32);
        for (t, &th) in thr.iter().enumerate() {
            for c in 0..nc {
                left[c] += bins[t * nc + c];
            }
            n_left += counts[t];
            if n_left < min_leaf_eval || eval.len() - n_left < min_leaf_eval {
                continue;
            }
            let right: Vec<f64> = (0..nc).map(|c| all[c] - left[c]).collect();
            let (gl, wl) = gini(&left);
            let (gr, wr) = gini(&right);
            let gain = g_parent - (wl / w_all) * gl - (wr / w_all) * gr;
            if gain > best.0 {
                best = (gain, th);
            }
        }
        (
            best.0,
            *probe,
            best.1.clamp(i16::MIN as i32, i16::MAX as i32) as i16,
        )
    };
    let Some((gain, probe, threshold)) = best_candidate(&probes, eval.len(), score) else {
        return Decision::Leaf;
    };
    if gain.is_nan() || gain <= p.min_gain {
        return Decision::Leaf;
    }
    partition(ctx, slice, probe, threshold, min_leaf)
}

/// The offsets (metres, flattened per joint) from a sample's 3D point to the joints of `joints`.
fn offsets(ctx: &Ctx, s: &Sample, joints: &[u16], out: &mut Vec<f32>) {
    let set = ctx.set;
    let img = &set.images[s.img as usize];
    let d = img.depth_mm[s.y as usize * set.camera.width as usize + s.x as usize];
    let x = set.camera.back_project(s.x as f64, s.y as f64, d);
    for &j in joints {
        match img.joints[j as usize] {
            Some(t) => out.extend_from_slice(&[t[0] - x[0], t[1] - x[1], t[2] - x[2]]),
            None => out.extend_from_slice(&[0.0; 3]),
        }
    }
}

/// Splits a node that holds (nearly) one part by the reduction of the squared spread of that part's
/// samples' offsets to the joints the part votes for.
fn decide_by_offsets(
    ctx: &Ctx,
    slice: &mut [Sample],
    class: usize,
    r: &mut ChaCha8Rng,
) -> Decision {
    let p = ctx.params;
    let n = slice.len();
    let min_leaf = p.min_samples_leaf as usize;
    let joints = &ctx.set.classes.votes_for[class];
    let dim = joints.len() * 3;
    let step = n.div_ceil(p.max_split_samples.max(1) as usize).max(1);
    // Only the part's own samples have offsets to fit.
    let eval: Vec<Sample> = slice
        .iter()
        .step_by(step)
        .filter(|s| s.class as usize == class)
        .copied()
        .collect();
    if eval.len() < 2 {
        return Decision::Leaf;
    }
    let min_leaf_eval = (min_leaf / step).max(1);
    let mut targets = Vec::with_capacity(eval.len() * dim);
    for s in &eval {
        offsets(ctx, s, joints, &mut targets);
    }
    // Sum of squared deviations from the mean: sum |t|^2 - |sum t|^2 / n.
    let sse = |sum: &[f64], sq: f64, cnt: f64| {
        if cnt > 0.0 {
            sq - sum.iter().map(|v| v * v).sum::<f64>() / cnt
        } else {
            0.0
        }
    };
    let mut total = vec![0f64; dim];
    let mut total_sq = 0f64;
    for t in targets.chunks_exact(dim) {
        for (a, &v) in total.iter_mut().zip(t) {
            *a += v as f64;
        }
        total_sq += t.iter().map(|&v| (v as f64) * (v as f64)).sum::<f64>();
    }
    let parent = sse(&total, total_sq, eval.len() as f64);
    let probes: Vec<(Probe, u64)> = (0..p.candidates)
        .map(|_| (random_probe(r, ctx.features.window_px), r.random()))
        .collect();
    let score = |(probe, tseed): &(Probe, u64)| -> (f64, Probe, i16) {
        let vals: Vec<i32> = eval.iter().map(|s| ctx.value(probe, s)).collect();
        let thr = candidate_thresholds(&vals, *tseed, p.thresholds);
        let nb = thr.len() + 1;
        let mut sums = vec![0f64; nb * dim];
        let mut sqs = vec![0f64; nb];
        let mut cnt = vec![0usize; nb];
        for (v, t) in vals.iter().zip(targets.chunks_exact(dim)) {
            let b = thr.partition_point(|&x| x <= *v);
            for (a, &x) in sums[b * dim..(b + 1) * dim].iter_mut().zip(t) {
                *a += x as f64;
            }
            sqs[b] += t.iter().map(|&x| (x as f64) * (x as f64)).sum::<f64>();
            cnt[b] += 1;
        }
        let (mut ls, mut lq, mut ln) = (vec![0f64; dim], 0f64, 0usize);
        let mut best = (f64::NEG_INFINITY, 0i32);
        for (t, &th) in thr.iter().enumerate() {
            for (a, &x) in ls.iter_mut().zip(&sums[t * dim..(t + 1) * dim]) {
                *a += x;
            }
            lq += sqs[t];
            ln += cnt[t];
            if ln < min_leaf_eval || eval.len() - ln < min_leaf_eval {
                continue;
            }
            let rs: Vec<f64> = total.iter().zip(&ls).map(|(a, b)| a - b).collect();
            let gain = parent
                - sse(&ls, lq, ln as f64)
                - sse(&rs, total_sq - lq, (eval.len() - ln) as f64);
            if gain > best.0 {
                best = (gain, th);
            }
        }
        (
            best.0,
            *probe,
            best.1.clamp(i16::MIN as i32, i16::MAX as i32) as i16,
        )
    };
    // Stop when no split reduces the spread by a meaningful amount (1 mm^2 per sample).
    let Some((gain, probe, threshold)) = best_candidate(&probes, eval.len(), score) else {
        return Decision::Leaf;
    };
    if gain.is_nan() || gain <= 1e-6 * eval.len() as f64 {
        return Decision::Leaf;
    }
    partition(ctx, slice, probe, threshold, min_leaf)
}

/// Stable partition of a node's samples, left (phi < threshold) first; a leaf if a side is too small.
fn partition(
    ctx: &Ctx,
    slice: &mut [Sample],
    probe: Probe,
    threshold: i16,
    min_leaf: usize,
) -> Decision {
    let n = slice.len();
    let goes_left: Vec<bool> = slice
        .iter()
        .map(|s| ctx.value(&probe, s) < threshold as i32)
        .collect();
    let n_left = goes_left.iter().filter(|&&l| l).count();
    if n_left < min_leaf || n - n_left < min_leaf {
        return Decision::Leaf;
    }
    let mut l: Vec<Sample> = Vec::with_capacity(n_left);
    let mut rgt: Vec<Sample> = Vec::with_capacity(n - n_left);
    for (s, &gl) in slice.iter().zip(&goes_left) {
        if gl { l.push(*s) } else { rgt.push(*s) }
    }
    slice[..n_left].copy_from_slice(&l);
    slice[n_left..].copy_from_slice(&rgt);
    Decision::Split {
        probe,
        threshold,
        n_left,
    }
}

/// A leaf's class histogram (0..=255) and its votes: per joint, the largest mode of the offsets
/// from the samples allowed to vote for it (own part and neighbours; never background).
fn leaf_stats(set: &TrainingSet, ctx: &Ctx, samples: &[Sample]) -> (Vec<u8>, Vec<LeafVote>) {
    let nc = ctx.nc;
    let mut hist = vec![0f64; nc];
    for s in samples {
        hist[s.class as usize] += ctx.class_w[s.class as usize];
    }
    let total: f64 = hist.iter().sum::<f64>().max(1e-12);
    let qhist: Vec<u8> = hist
        .iter()
        .map(|&h| (h / total * 255.0).round().clamp(0.0, 255.0) as u8)
        .collect();

    let p = ctx.params;
    let classes = &set.classes;
    let mut votes = Vec::new();
    let ms = MeanShiftParams::with_bandwidth(p.vote_bandwidth);
    for j in 0..classes.n_joints() as u16 {
        let voters: Vec<&Sample> = samples
            .iter()
            .filter(|s| {
                s.class as usize != crate::class::BACKGROUND
                    && classes.votes_for[s.class as usize].contains(&j)
            })
            .filter(|s| set.images[s.img as usize].joints[j as usize].is_some())
            .collect();
        if voters.len() < p.min_vote_weight as usize {
            continue;
        }
        let step = voters
            .len()
            .div_ceil(p.max_vote_samples.max(1) as usize)
            .max(1);
        let offsets: Vec<[f32; 3]> = voters
            .iter()
            .step_by(step)
            .map(|s| {
                let img = &set.images[s.img as usize];
                let d = img.depth_mm[s.y as usize * set.camera.width as usize + s.x as usize];
                let x = set.camera.back_project(s.x as f64, s.y as f64, d);
                let t = img.joints[j as usize].expect("filtered above");
                [t[0] - x[0], t[1] - x[1], t[2] - x[2]]
            })
            .collect();
        let modes = mean_shift(&offsets, None, &ms);
        // The mode of largest cardinality. Its weight is its count times the fraction of the leaf's
        // voters that agree with it, so that a leaf whose offsets scatter (a pixel that cannot tell
        // where along a link it is) counts for less than one whose offsets agree.
        let Some(best) = modes
            .iter()
            .max_by(|a, b| a.count.cmp(&b.count).then(b.weight.total_cmp(&a.weight)))
        else {
            continue;
        };
        let count = best.count as usize * step;
        let weight = match p.vote_weighting {
            VoteWeighting::Count => count,
            VoteWeighting::Agreement => count * best.count as usize / offsets.len().max(1),
        }
        .min(u16::MAX as usize);
        let o = best.position;
        if weight < p.min_vote_weight as usize
            || (o[0] * o[0] + o[1] * o[1] + o[2] * o[2]).sqrt() > p.max_vote_offset_m
        {
            continue;
        }
        let mm = |v: f32| (v * 1000.0).round().clamp(i16::MIN as f32, i16::MAX as f32) as i16;
        votes.push(LeafVote {
            joint: j,
            offset_mm: [mm(o[0]), mm(o[1]), mm(o[2])],
            weight: weight as u16,
        });
    }
    (qhist, votes)
}
