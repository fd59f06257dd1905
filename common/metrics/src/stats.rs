//! Order statistics, with one convention for every figure the project reports (eval, the
//! benchmarks, the classify stage's stride control): the q-quantile interpolates linearly between
//! the two closest ranks of the sorted values (Hyndman and Fan's type 7, numpy's default), so the
//! median of an even count is the mean of the middle two, the 0-quantile the least value and the
//! 1-quantile the greatest. Python's `statistics.median` gives the same medians.

/// The `q`-quantile of `v`, 0 <= q <= 1 (sorts `v` in place; NaN sorts above every number);
/// `None` when `v` is empty or `q` is outside 0..=1.
pub fn quantile(v: &mut [f64], q: f64) -> Option<f64> {
    if v.is_empty() || !(0.0..=1.0).contains(&q) {
        return None;
    }
    v.sort_by(f64::total_cmp);
    Some(quantile_of_sorted(v, q))
}

/// The `q`-quantile of values already sorted ascending (see the module for the convention).
pub fn quantile_of_sorted(sorted: &[f64], q: f64) -> f64 {
    let rank = q * (sorted.len() - 1) as f64;
    let (lo, hi) = (rank.floor() as usize, rank.ceil() as usize);
    sorted[lo] + (rank - lo as f64) * (sorted[hi] - sorted[lo])
}

/// The median of `v` (sorts it in place); `None` when empty.
pub fn median(v: &mut [f64]) -> Option<f64> {
    quantile(v, 0.5)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_interpolate_between_the_closest_ranks() {
        // numpy.quantile([1, 2, 3, 4], [0, 0.5, 0.99, 1]) = [1, 2.5, 3.97, 4]
        let mut v = [4.0, 1.0, 3.0, 2.0];
        assert_eq!(median(&mut v), Some(2.5));
        assert_eq!(quantile(&mut v, 0.0), Some(1.0));
        assert!((quantile(&mut v, 0.99).unwrap() - 3.97).abs() < 1e-12);
        assert_eq!(quantile(&mut v, 1.0), Some(4.0));
        assert_eq!(median(&mut [7.0, 1.0, 5.0]), Some(5.0));
        assert_eq!(median(&mut [3.0]), Some(3.0));
        assert_eq!(median(&mut []), None);
        assert_eq!(quantile(&mut v, 1.5), None);
    }
}
