//! Weighted mean-shift with a Gaussian kernel and bin seeding: the leaf votes (offsets of the
//! training samples, b* = 0.05 m) and the run-time joint estimates (votes, b = 0.07 m) both use it.

/// How to run mean-shift.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MeanShiftParams {
    /// Kernel bandwidth b (metres): K(d) = exp(-d^2 / (2 b^2)), cut off at 3 b.
    pub bandwidth: f32,
    /// Seeds are the weighted means of the points in voxels of this size (2 b in the paper).
    pub seed_voxel: f32,
    /// A voxel seeds a search when its points' total weight reaches this.
    pub seed_min_weight: f32,
    /// Iterations per seed at most.
    pub max_iter: u32,
}

impl MeanShiftParams {
    /// Bandwidth `b`, voxels of 2 b, every occupied voxel a seed.
    pub fn with_bandwidth(b: f32) -> Self {
        MeanShiftParams {
            bandwidth: b,
            seed_voxel: 2.0 * b,
            seed_min_weight: 0.0,
            max_iter: 50,
        }
    }
}

/// A mode of the density: where it is, and the points that belong to it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mode {
    pub position: [f32; 3],
    /// Total weight of the points nearest to this mode (within the kernel's reach).
    pub weight: f32,
    /// Number of those points.
    pub count: u32,
}

type Cell = (i32, i32, i32);

fn cell_of(p: &[f32; 3], size: f32) -> Cell {
    (
        (p[0] / size).floor() as i32,
        (p[1] / size).floor() as i32,
        (p[2] / size).floor() as i32,
    )
}

/// Buffers that mean-shift and the voxel binning reuse between calls, so that a service's steady
/// state does not allocate. One per thread.
#[derive(Debug, Default, Clone)]
pub struct MeanShiftScratch {
    /// (voxel, point index), sorted: points grouped by voxel, in input order within a voxel.
    keyed: Vec<(Cell, u32)>,
    /// Each occupied voxel of the neighbour grid and its range in `keyed` (cleared, not freed,
    /// between calls).
    cells: rustc_hash::FxHashMap<Cell, (u32, u32)>,
    /// Voxel binning: per voxel the weighted sum and weight (cleared, not freed, between calls).
    binned: Bins,
    seeds: Vec<([f32; 3], f64)>,
    peaks: Vec<([f32; 3], f64)>,
    modes: Vec<[f32; 3]>,
    out: Vec<Mode>,
}

/// Voxel sums and their voxel-ordered list, reused between binnings.
#[derive(Debug, Default, Clone)]
pub struct Bins {
    sums: rustc_hash::FxHashMap<Cell, ([f64; 3], f64)>,
    sorted: Vec<(Cell, [f64; 3], f64)>,
}

/// The weighted centroid and total weight of the points in each voxel of side `cell`, ordered by
/// voxel. Points that are not finite or have no positive finite weight are left out.
pub fn voxel_centroids(
    points: impl IntoIterator<Item = ([f32; 3], f32)>,
    cell: f32,
) -> Vec<([f32; 3], f64)> {
    let mut bins = Bins::default();
    let mut out = Vec::new();
    voxel_centroids_into(points, cell, &mut bins, &mut out);
    out
}

/// [`voxel_centroids`] into `out`, sorting in `scratch` (both reused: no allocation once grown).
pub fn voxel_centroids_reusing(
    points: impl IntoIterator<Item = ([f32; 3], f32)>,
    cell: f32,
    scratch: &mut MeanShiftScratch,
    out: &mut Vec<([f32; 3], f64)>,
) {
    voxel_centroids_into(points, cell, &mut scratch.binned, out);
}

/// [`voxel_centroids`] into `out`, with `bins` as working space (both reused).
fn voxel_centroids_into(
    points: impl IntoIterator<Item = ([f32; 3], f32)>,
    cell: f32,
    bins: &mut Bins,
    out: &mut Vec<([f32; 3], f64)>,
) {
    bins.sums.clear();
    bins.sorted.clear();
    out.clear();
    for (p, w) in points {
        if !w.is_finite() || w <= 0.0 || !p.iter().all(|c| c.is_finite()) {
            continue;
        }
        let e = bins
            .sums
            .entry(cell_of(&p, cell))
            .or_insert(([0.0; 3], 0.0));
        for (s, c) in e.0.iter_mut().zip(p) {
            *s += c as f64 * w as f64;
        }
        e.1 += w as f64;
    }
    bins.sorted
        .extend(bins.sums.iter().map(|(c, (s, w))| (*c, *s, *w)));
    bins.sorted.sort_unstable_by_key(|&(c, _, _)| c);
    out.extend(bins.sorted.iter().map(|(_, s, w)| {
        (
            [(s[0] / w) as f32, (s[1] / w) as f32, (s[2] / w) as f32],
            *w,
        )
    }));
}

fn dist2(a: &[f32; 3], b: &[f32; 3]) -> f32 {
    (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)
}

/// The modes of weighted points (all weights 1 when `weights` is `None`), strongest (by weight)
/// first. Modes closer than the bandwidth are merged. Non-finite points are ignored.
pub fn mean_shift(
    points: &[[f32; 3]],
    weights: Option<&[f32]>,
    params: &MeanShiftParams,
) -> Vec<Mode> {
    let mut scratch = MeanShiftScratch::default();
    mean_shift_with(points, weights, params, &mut scratch).to_vec()
}

/// [`mean_shift`] with reused buffers; the modes live in `scratch` until its next use.
pub fn mean_shift_with<'s>(
    points: &[[f32; 3]],
    weights: Option<&[f32]>,
    params: &MeanShiftParams,
    scratch: &'s mut MeanShiftScratch,
) -> &'s [Mode] {
    let w = |i: usize| weights.map_or(1.0, |w| w[i]);
    let b = params.bandwidth.max(1e-6);
    let reach = 3.0 * b;
    let inv_2b2 = 1.0 / (2.0 * b * b);
    let valid =
        |i: usize| points[i].iter().all(|c| c.is_finite()) && w(i).is_finite() && w(i) > 0.0;
    let MeanShiftScratch {
        keyed,
        cells,
        binned,
        seeds,
        peaks,
        modes,
        out,
    } = scratch;
    out.clear();

    // Neighbour grid with cells of the kernel's reach: points sorted by cell.
    keyed.clear();
    keyed.extend(
        (0..points.len())
            .filter(|&i| valid(i))
            .map(|i| (cell_of(&points[i], reach), i as u32)),
    );
    if keyed.is_empty() {
        return out;
    }
    keyed.sort_unstable();
    cells.clear();
    let mut k = 0;
    while k < keyed.len() {
        let (c, start) = (keyed[k].0, k);
        while k < keyed.len() && keyed[k].0 == c {
            k += 1;
        }
        cells.insert(c, (start as u32, k as u32));
    }
    let keyed = &*keyed;
    let cells = &*cells;
    // The points in the 27 grid cells around x, as slices of (cell, index).
    let neighbour_cells = |x: &[f32; 3]| {
        let c = cell_of(x, reach);
        let mut found: [&[(Cell, u32)]; 27] = [&[]; 27];
        let mut n = 0;
        for dx in -1..=1 {
            for dy in -1..=1 {
                for dz in -1..=1 {
                    let key = (c.0 + dx, c.1 + dy, c.2 + dz);
                    if let Some(&(s, e)) = cells.get(&key) {
                        found[n] = &keyed[s as usize..e as usize];
                        n += 1;
                    }
                }
            }
        }
        (found, n)
    };

    // Bin seeding.
    voxel_centroids_into(
        (0..points.len()).map(|i| (points[i], w(i))),
        params.seed_voxel.max(1e-6),
        binned,
        seeds,
    );
    seeds.retain(|(_, sw)| *sw >= params.seed_min_weight as f64);
    // A fixed order: heaviest first, then by position.
    seeds.sort_unstable_by(|a, b| {
        b.1.total_cmp(&a.1)
            .then(a.0[0].total_cmp(&b.0[0]))
            .then(a.0[1].total_cmp(&b.0[1]))
            .then(a.0[2].total_cmp(&b.0[2]))
    });

    // Climb from every seed; remember where it ended and the density there.
    peaks.clear();
    'seeds: for &(seed, _) in seeds.iter() {
        let mut x = seed;
        let mut density = 0.0f64;
        for _ in 0..params.max_iter {
            // A climb that reaches a peak already found would end there: stop it early.
            if peaks.iter().any(|(p, _)| dist2(p, &x) < 0.25 * b * b) {
                continue 'seeds;
            }
            let (mut acc, mut sw) = ([0f64; 3], 0f64);
            let (found, n) = neighbour_cells(&x);
            for list in &found[..n] {
                for &(_, i) in *list {
                    let i = i as usize;
                    let d2 = dist2(&points[i], &x);
                    if d2 <= reach * reach {
                        let k = (-(d2 * inv_2b2)).exp() as f64 * w(i) as f64;
                        for c in 0..3 {
                            acc[c] += points[i][c] as f64 * k;
                        }
                        sw += k;
                    }
                }
            }
            if sw <= 0.0 {
                break;
            }
            let nx = [
                (acc[0] / sw) as f32,
                (acc[1] / sw) as f32,
                (acc[2] / sw) as f32,
            ];
            let moved = dist2(&nx, &x).sqrt();
            x = nx;
            density = sw;
            if moved < 1e-2 * b {
                break;
            }
        }
        peaks.push((x, density));
    }
    // Merge close peaks, densest first (ties by position, for a fixed order).
    peaks.sort_unstable_by(|a, b| {
        b.1.total_cmp(&a.1)
            .then(a.0[0].total_cmp(&b.0[0]))
            .then(a.0[1].total_cmp(&b.0[1]))
            .then(a.0[2].total_cmp(&b.0[2]))
    });
    modes.clear();
    for &(p, _) in peaks.iter() {
        if modes.iter().all(|m| dist2(m, &p) > b * b) {
            modes.push(p);
        }
    }
    // Each point belongs to its nearest mode within reach.
    out.extend(modes.iter().map(|&m| Mode {
        position: m,
        weight: 0.0,
        count: 0,
    }));
    for i in (0..points.len()).filter(|&i| valid(i)) {
        let mut best = (f32::INFINITY, usize::MAX);
        for (k, m) in modes.iter().enumerate() {
            let d = dist2(m, &points[i]);
            if d < best.0 {
                best = (d, k);
            }
        }
        if best.1 != usize::MAX && best.0 <= reach * reach {
            out[best.1].weight += w(i);
            out[best.1].count += 1;
        }
    }
    out.retain(|m| m.count > 0);
    out.sort_unstable_by(|a, b| {
        b.weight
            .total_cmp(&a.weight)
            .then(b.count.cmp(&a.count))
            .then(a.position[0].total_cmp(&b.position[0]))
            .then(a.position[1].total_cmp(&b.position[1]))
            .then(a.position[2].total_cmp(&b.position[2]))
    });
    out
}
