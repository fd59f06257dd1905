//! Per-pixel inference: every tree walked for every (strided) pixel of a padded depth image, the
//! class histograms averaged, the leaves kept for voting.

use rayon::prelude::*;

use crate::depth::{DepthView, PaddedDepth};
use crate::error::ForestError;
use crate::feature::Probe;
use crate::model::{Forest, LEAF_BIT, Node};
use crate::pieces::{PieceParams, Pieces};

/// Pixels walked through a tree together.
const LANES: usize = 16;

thread_local! {
    /// Per worker thread: a row's valid pixels and their class sums, kept between frames.
    static ROW_SCRATCH: std::cell::RefCell<(Vec<u32>, Vec<u32>)> =
        const { std::cell::RefCell::new((Vec::new(), Vec::new())) };
}

/// A split node compiled for one image layout: probe offsets as flat indices into the padded image.
#[derive(Debug, Clone, Copy)]
#[repr(C)]
struct CNode {
    off_u: i32,
    off_v: i32,
    threshold: i32,
    child: u32,
}

/// The per-pixel result of a frame.
#[derive(Debug, Clone, Default)]
pub struct Classification {
    /// Size of the classified grid (the image size divided by the stride, rounded up).
    pub width: u32,
    pub height: u32,
    pub stride: u32,
    /// Dataset label values per grid pixel: 0 no return, 1 background, 3 + k part k.
    pub labels: Vec<u8>,
    /// Mean probability of the chosen class, 0..=255.
    pub confidence: Vec<u8>,
    /// Per grid pixel and tree, the leaf reached (`u32::MAX` for pixels not classified).
    pub leaves: Vec<u32>,
    pub n_trees: usize,
}

impl Classification {
    /// Whether grid pixel `g`'s label could differ from the one full-precision leaf histograms
    /// would give: what the u8 histograms cost, bounded. Each stored probability is within half a
    /// step (of 255) of the exact one, so the label is certain when the chosen class's summed
    /// lead over every other class exceeds one step per tree. `None`: not every tree was walked
    /// (a pixel not classified, or one decided as background early, beyond any rounding).
    pub fn label_within_rounding(&self, forest: &Forest, g: usize) -> Option<bool> {
        let nt = self.n_trees;
        let nc = forest.header.classes.n_classes();
        let first = if forest.header.with_background { 0 } else { 1 };
        let (mut top, mut second) = (0u32, 0u32);
        for c in first..nc {
            let mut sum = 0u32;
            for t in 0..nt {
                let leaf = *self.leaves.get(g * nt + t)?;
                if leaf == u32::MAX {
                    return None;
                }
                sum += forest.trees[t].leaf_hist[leaf as usize * nc + c] as u32;
            }
            if sum > top {
                second = top;
                top = sum;
            } else if sum > second {
                second = sum;
            }
        }
        Some(top - second <= nt as u32)
    }
}

/// A forest compiled for one image size and stride.
#[derive(Debug, Clone)]
pub struct Classifier {
    pub forest: Forest,
    width: u32,
    height: u32,
    stride: u32,
    trees: Vec<Vec<CNode>>,
    /// The trees' nodes in the compiled order, for depth-normalised probes (else empty).
    raw: Vec<Vec<Node>>,
    padded: PaddedDepth,
    /// Clean-up of the labels by connected pieces (specks, left/right consistency).
    pieces: Option<Pieces>,
}

impl Classifier {
    /// Compiles the forest for `width x height` frames, classifying every `stride`-th pixel.
    pub fn new(forest: Forest, width: u32, height: u32, stride: u32) -> Self {
        let f = &forest.header.features;
        // Fixed probes reach no farther than the largest offset in the trees (depth-normalised ones
        // are read with bounds checks, not through the border).
        let reach = forest
            .trees
            .iter()
            .flat_map(|t| &t.nodes)
            .map(|n| {
                n.du.iter()
                    .chain(&n.dv)
                    .map(|v| v.unsigned_abs())
                    .max()
                    .unwrap_or(0)
            })
            .max()
            .unwrap_or(0) as u32;
        let padded = PaddedDepth::new(width, height, reach + 1, f.d_max_mm);
        let s = padded.stride as i32;
        let (trees, raw): (Vec<Vec<CNode>>, Vec<Vec<Node>>) = forest
            .trees
            .iter()
            .map(|t| {
                let (order, child) = depth_first(&t.nodes);
                let compiled = order
                    .iter()
                    .zip(&child)
                    .map(|(&o, &c)| {
                        let n = &t.nodes[o];
                        CNode {
                            off_u: n.du[1] as i32 * s + n.du[0] as i32,
                            off_v: n.dv[1] as i32 * s + n.dv[0] as i32,
                            threshold: n.threshold as i32,
                            child: c,
                        }
                    })
                    .collect();
                // The raw probes, in the same order, only where normalised probes need them.
                let raw = if f.normalize {
                    order.iter().map(|&o| t.nodes[o]).collect()
                } else {
                    Vec::new()
                };
                (compiled, raw)
            })
            .unzip();
        let pieces = Some(Pieces::new(&forest.header.classes, PieceParams::default()));
        Classifier {
            forest,
            width,
            height,
            stride: stride.max(1),
            pieces,
            trees,
            raw,
            padded,
        }
    }

    /// Sets how the labels are cleaned up by connected pieces (`None`: the forest's labels as
    /// they are, the paper's).
    pub fn set_cleanup(&mut self, params: Option<PieceParams>) {
        self.pieces = params.map(|p| Pieces::new(&self.forest.header.classes, p));
    }

    /// The frame size this classifier is set up for.
    pub fn size(&self) -> (u32, u32) {
        (self.width, self.height)
    }

    /// The grid step: every `stride`-th pixel in x and y is classified.
    pub fn stride(&self) -> u32 {
        self.stride
    }

    /// Classifies every `stride`-th pixel from the next frame on (0 counts as 1); the compiled
    /// trees do not depend on it, so a change costs nothing.
    pub fn set_stride(&mut self, stride: u32) {
        self.stride = stride.max(1);
    }

    /// Classifies a frame of depth in millimetres (0 = invalid).
    pub fn classify(&mut self, depth_mm: &[u16]) -> Result<Classification, ForestError> {
        let mut out = Classification::default();
        self.classify_into(depth_mm, &mut out)?;
        Ok(out)
    }

    /// Classifies a frame into `out`, reusing its buffers (no allocation once they have grown to
    /// the frame's size: the steady state of a service).
    pub fn classify_into(
        &mut self,
        depth_mm: &[u16],
        out: &mut Classification,
    ) -> Result<(), ForestError> {
        if depth_mm.len() != (self.width * self.height) as usize {
            return Err(ForestError::FrameSize {
                width: self.width,
                height: self.height,
                got: depth_mm.len(),
            });
        }
        self.padded.fill(depth_mm);
        let st = self.stride;
        let (gw, gh) = (self.width.div_ceil(st), self.height.div_ceil(st));
        let nt = self.trees.len();
        let nc = self.forest.header.classes.n_classes();
        let with_bg = self.forest.header.with_background;
        out.width = gw;
        out.height = gh;
        out.stride = st;
        out.n_trees = nt;
        let n = (gw * gh) as usize;
        // Sized here, cleared row by row in the parallel loop (a 640 x 480 frame's leaves are
        // 6 MB: one thread clearing them was a millisecond on the frame's critical path).
        for v in [&mut out.labels, &mut out.confidence] {
            v.resize(n, 0);
        }
        out.leaves.resize(n * nt, u32::MAX);
        let padded = &self.padded;
        let trees = &self.trees;
        let raw_trees = &self.raw;
        let forest = &self.forest;
        let width = self.width;
        // Depth-normalised probes scale with each pixel's depth: read them as training does,
        // with bounds checks, since a near pixel can reach beyond any fixed border.
        let features = &forest.header.features;
        let view = DepthView {
            width: self.width,
            height: self.height,
            depth_mm,
        };
        out.labels
            .par_chunks_mut(gw as usize)
            .zip(out.confidence.par_chunks_mut(gw as usize))
            .zip(out.leaves.par_chunks_mut(gw as usize * nt))
            .enumerate()
            .for_each(|(gy, ((lrow, crow), leafrow))| {
                let y = gy as u32 * st;
                lrow.fill(0);
                crow.fill(0);
                leafrow.fill(u32::MAX);
                // The row's valid pixels, walked through each tree 16 at a time in lockstep so that
                // their node loads overlap instead of waiting on each other.
                ROW_SCRATCH.with_borrow_mut(|(xs, acc)| {
                    xs.clear();
                    xs.extend((0..gw).filter(|&gx| depth_mm[(y * width + gx * st) as usize] != 0));
                    acc.clear();
                    acc.resize(xs.len() * nc, 0);
                    for (t, nodes) in trees.iter().enumerate() {
                        let hist = &forest.trees[t].leaf_hist;
                        let raw = &raw_trees[t];
                        let mut on_leaf = |k: usize, leaf: u32| {
                            leafrow[xs[k] as usize * nt + t] = leaf;
                            let h = &hist[leaf as usize * nc..(leaf as usize + 1) * nc];
                            for (a, &p) in acc[k * nc..(k + 1) * nc].iter_mut().zip(h) {
                                *a += p as u32;
                            }
                        };
                        let row = Row {
                            xs,
                            st,
                            y,
                            padded,
                            view: &view,
                            features,
                        };
                        if features.normalize {
                            walk_lanes::<true>(&row, nodes, raw, &mut on_leaf);
                        } else {
                            walk_lanes::<false>(&row, nodes, raw, &mut on_leaf);
                        }
                        // Pixels that are background whatever the remaining trees say leave
                        // early: the label is the full forest's, the confidence the mean over
                        // the trees walked, and their remaining leaves stay unset (background
                        // casts no votes).
                        if with_bg && t + 1 < nt {
                            let rest = ((nt - t - 1) * 255) as u32;
                            let mut w = 0;
                            for k in 0..xs.len() {
                                let a = &acc[k * nc..(k + 1) * nc];
                                let other = a[1..].iter().copied().max().unwrap_or(0);
                                if a[0] > other + rest {
                                    let gx = xs[k] as usize;
                                    lrow[gx] = crate::label_of_class(crate::class::BACKGROUND);
                                    crow[gx] = (a[0] / (t as u32 + 1)).min(255) as u8;
                                } else {
                                    if w != k {
                                        xs[w] = xs[k];
                                        acc.copy_within(k * nc..(k + 1) * nc, w * nc);
                                    }
                                    w += 1;
                                }
                            }
                            xs.truncate(w);
                            acc.truncate(w * nc);
                        }
                    }
                    // Argmax; with no background class every valid pixel is a part.
                    let first = if with_bg { 0 } else { 1 };
                    for (k, &gx) in xs.iter().enumerate() {
                        let a = &acc[k * nc..(k + 1) * nc];
                        let (mut best, mut bv) = (first, 0u32);
                        for (c, &v) in a.iter().enumerate().skip(first) {
                            if v > bv {
                                best = c;
                                bv = v;
                            }
                        }
                        lrow[gx as usize] = crate::label_of_class(best);
                        crow[gx as usize] = (bv / nt as u32).min(255) as u8;
                    }
                });
            });
        if let Some(pieces) = &mut self.pieces {
            pieces.apply(out, depth_mm, self.width);
        }
        Ok(())
    }
}

/// One row's pixels to walk: their grid columns, the grid step, the image row, the image.
struct Row<'a> {
    xs: &'a [u32],
    st: u32,
    y: u32,
    padded: &'a PaddedDepth,
    view: &'a DepthView<'a>,
    features: &'a crate::feature::FeatureParams,
}

/// Walks the row's pixels through one tree, LANES in flight so that their node loads overlap
/// instead of waiting on each other, and calls `on_leaf(k, leaf)` for pixel `xs[k]`. A lane whose
/// pixel reached its leaf takes the next pixel at once, so that no lane idles while others walk
/// deeper paths. `NORMALIZE`: probes scaled by the pixel's depth, read with bounds checks as in
/// training (a near pixel can reach beyond any fixed border); else the compiled flat offsets.
#[inline(always)]
fn walk_lanes<const NORMALIZE: bool>(
    row: &Row,
    nodes: &[CNode],
    raw: &[Node],
    on_leaf: &mut impl FnMut(usize, u32),
) {
    let (xs, st, y) = (row.xs, row.st, row.y);
    let data = &row.padded.data;
    let mut lane_px = [usize::MAX; LANES];
    let mut base = [0i64; LANES];
    let mut node = [0u32; LANES];
    let mut next = 0usize;
    let mut active = 0usize;
    for i in 0..LANES.min(xs.len()) {
        lane_px[i] = next;
        base[i] = row.padded.index(xs[next] * st, y) as i64;
        next += 1;
        active += 1;
    }
    while active > 0 {
        for i in 0..LANES {
            let k = lane_px[i];
            if k == usize::MAX {
                continue;
            }
            let nd = nodes[node[i] as usize];
            if nd.child & LEAF_BIT == 0 {
                let v = if NORMALIZE {
                    let r = &raw[node[i] as usize];
                    let probe = Probe { du: r.du, dv: r.dv };
                    probe.eval(row.view, (xs[k] * st) as i32, y as i32, row.features)
                } else {
                    data[(base[i] + nd.off_u as i64) as usize] as i32
                        - data[(base[i] + nd.off_v as i64) as usize] as i32
                };
                node[i] = nd.child + (v >= nd.threshold) as u32;
                continue;
            }
            on_leaf(k, nd.child & !LEAF_BIT);
            if next < xs.len() {
                lane_px[i] = next;
                base[i] = row.padded.index(xs[next] * st, y) as i64;
                node[i] = 0;
                next += 1;
            } else {
                lane_px[i] = usize::MAX;
                active -= 1;
            }
        }
    }
}

/// A tree's nodes in depth-first order: each split's two children side by side, and the left
/// child's own pair right after them, so that half the steps of a walk land next to the node just
/// read (the training's level order puts every deep step far away). Returns, per new position, the
/// node's old index and its `child` field remapped (leaves keep theirs).
fn depth_first(nodes: &[Node]) -> (Vec<usize>, Vec<u32>) {
    let mut order = Vec::with_capacity(nodes.len());
    let mut child = Vec::with_capacity(nodes.len());
    if nodes.is_empty() {
        return (order, child);
    }
    order.push(0);
    child.push(0);
    // (old index, new position) of nodes placed whose children are not yet.
    let mut stack = vec![(0usize, 0usize)];
    while let Some((old, new)) = stack.pop() {
        let n = &nodes[old];
        if n.child & LEAF_BIT != 0 {
            child[new] = n.child;
            continue;
        }
        let (c, at) = (n.child as usize, order.len());
        order.extend([c, c + 1]);
        child.extend([0, 0]);
        child[new] = at as u32;
        // The left child next, so that its pair follows this one.
        stack.push((c + 1, at + 1));
        stack.push((c, at));
    }
    (order, child)
}
