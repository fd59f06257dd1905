//! The rules that turn each figure's numbers into its verdict (agrees, differs, cannot tell):
//! small pure functions, each tested with a case for each verdict it gives.

use super::PAPER_LEAF;

/// The mean of the defined values.
pub(super) fn mean(values: impl IntoIterator<Item = Option<f64>>) -> Option<f64> {
    let v: Vec<f64> = values
        .into_iter()
        .flatten()
        .filter(|v| v.is_finite())
        .collect();
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

/// One figure's verdict: agrees, differs or cannot tell, and why, in numbers.
pub(super) struct Verdict {
    /// None: this run cannot tell (e.g. its sets are too small for the paper's claim).
    pub(super) agrees: Option<bool>,
    pub(super) why: String,
}

impl Verdict {
    pub(super) fn word(&self) -> &'static str {
        match self.agrees {
            Some(true) => "agrees",
            Some(false) => "differs",
            None => "cannot tell",
        }
    }
}

/// Fig. 6's rule: the paper's minimum samples per leaf (or the grid's value nearest it) scores
/// within 0.01 mean F1 of the grid's best, `chosen` (agrees) or not (differs); without those F1s
/// the run cannot tell. `rows`: per grid value, the mean part F1 on the validation set.
pub(super) fn fig6_verdict(chosen: u32, rows: &[(u32, Option<f64>)]) -> Verdict {
    let best = rows.iter().find(|(l, _)| *l == chosen).and_then(|r| r.1);
    // The grid value nearest the paper's.
    let near = rows
        .iter()
        .min_by_key(|(l, _)| l.abs_diff(PAPER_LEAF))
        .copied();
    match (best, near) {
        (Some(b), Some((l, Some(f)))) => {
            let gap = b - f;
            Verdict {
                agrees: Some(gap <= 0.01),
                why: format!(
                    "the grid's best is {chosen} samples per leaf (F1 {b:.3}); {} scores {f:.3}, {gap:.3} below it{}",
                    if l == PAPER_LEAF {
                        format!("the paper's {PAPER_LEAF}")
                    } else {
                        format!("{l} (the nearest to the paper's {PAPER_LEAF})")
                    },
                    if gap <= 0.01 {
                        " (within 0.01: the paper's choice is as good here)"
                    } else {
                        " (more than 0.01)"
                    }
                ),
            }
        }
        _ => Verdict {
            agrees: None,
            why: "no F1 could be computed on the validation set".into(),
        },
    }
}

/// A part's name, F1 and true pixels, as [`Report::parts`] gives them.
pub(super) type PartRow = (String, Option<f64>, u64);

/// Fig. 7's numbers: the parts split by their true pixels in the test set (`small`: the half with
/// the fewest, by index into the parts), and the mean F1 that weighting adds on each half.
pub(super) struct WeightingGains {
    pub(super) small: Vec<usize>,
    pub(super) large: Vec<usize>,
    pub(super) small_gain: Option<f64>,
    pub(super) large_gain: Option<f64>,
}

/// [`WeightingGains`] of the weighted forest's parts `wp` over the unweighted one's `up`.
pub(super) fn weighting_gains(wp: &[PartRow], up: &[PartRow]) -> WeightingGains {
    // The small parts: the half with the fewest true pixels in the test set.
    let mut by_size: Vec<usize> = (0..wp.len()).collect();
    by_size.sort_by_key(|&i| wp[i].2);
    let (small, large) = by_size.split_at(by_size.len() / 2);
    let gain = |ids: &[usize]| mean(ids.iter().map(|&i| Some(wp[i].1? - up.get(i)?.1?)));
    WeightingGains {
        small_gain: gain(small),
        large_gain: gain(large),
        small: small.to_vec(),
        large: large.to_vec(),
    }
}

/// Fig. 7's rule: weighting helps the small parts, i.e. raises their F1 on average, and by at
/// least as much as the large parts' (agrees); otherwise it differs; without the small parts'
/// gain (no F1 defined for them) it cannot tell.
pub(super) fn fig7_agrees(small_gain: Option<f64>, large_gain: Option<f64>) -> Option<bool> {
    small_gain.map(|s| s > 0.0 && large_gain.is_none_or(|l| s >= l))
}

/// A training set's size, and the mean part F1 and mAP@0.05 of its forest on the test set.
pub(super) type SizeRow = (usize, Option<f64>, Option<f64>);

/// Fig. 8's numbers: how the mean F1 grows with the training set (at least two sizes, smallest
/// first).
#[derive(Clone, Copy)]
pub(super) struct SizeTrend {
    /// The F1 gained per doubling of the data between the two smallest sets.
    pub(super) first: Option<f64>,
    /// The same between the two largest.
    pub(super) last: Option<f64>,
    /// The largest set scores above the smallest.
    pub(super) rising: bool,
    /// The gain per doubling falls to half of the first or less, or to at most 0.01.
    pub(super) flattens: bool,
    /// The largest set reaches a few thousand images, where the paper's claim is.
    pub(super) big_enough: bool,
}

/// [`SizeTrend`] of `rows`.
pub(super) fn training_size_trend(rows: &[SizeRow]) -> SizeTrend {
    // Gain in F1 per doubling of the data: over the first step and over the last.
    let per_doubling =
        |a: &SizeRow, b: &SizeRow| Some((b.1? - a.1?) / (b.0 as f64 / a.0 as f64).log2());
    let k = rows.len();
    let first = per_doubling(&rows[0], &rows[1]);
    let last = per_doubling(&rows[k - 2], &rows[k - 1]);
    let rising = match (rows[0].1, rows[k - 1].1) {
        (Some(a), Some(b)) => b > a,
        _ => false,
    };
    let flattens = match (first, last) {
        (Some(f), Some(l)) => l <= 0.5 * f.max(0.0) || l <= 0.01,
        _ => false,
    };
    SizeTrend {
        first,
        last,
        rising,
        flattens,
        // The paper's claim is about a few thousand images and more.
        big_enough: rows[k - 1].0 >= 2000,
    }
}

/// Fig. 8's rule: accuracy rises with the training set and its gain flattens out (agrees), or
/// not (differs); sets that stay below a few thousand images cannot tell.
pub(super) fn fig8_agrees(t: &SizeTrend) -> Option<bool> {
    t.big_enough.then_some(t.rising && t.flattens)
}

/// Fig. 9's rule: the pre-segmented forest's mean part F1 `pre` is above the one with a
/// background class, `bg` (agrees); otherwise it differs; without both F1s it cannot tell.
pub(super) fn fig9_agrees(pre: Option<f64>, bg: Option<f64>) -> Option<bool> {
    Some(pre? > bg?)
}

/// Fig. 11's rule: the pre-segmented forest finds the joints about as well as the one with a
/// background class: its mAP@0.05 is at most 0.05 from the other's either way, `gap` being the
/// difference (agrees), or not (differs); without both mAPs the run cannot tell.
pub(super) fn fig11_agrees(gap: Option<f64>) -> Option<bool> {
    gap.map(|g| g.abs() <= 0.05)
}
