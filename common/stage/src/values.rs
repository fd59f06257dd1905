//! Typed command-line values: a number an option cannot use is refused by clap before the stage
//! starts, with the option's name and what it needs (exit code 2, a configuration error).

/// A finite number above 0 (a length, a time, a scale).
pub fn positive(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 => Ok(v),
        _ => Err(format!("{s:?} is no number above 0")),
    }
}

/// [`positive`] as an `f32`.
pub fn positive_f32(s: &str) -> Result<f32, String> {
    let v = positive(s)?;
    if v > f64::from(f32::MAX) {
        return Err(format!("{s:?} is too large"));
    }
    Ok(v as f32)
}

/// A finite number of 0 or more.
pub fn non_negative(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(v) if v.is_finite() && v >= 0.0 => Ok(v),
        _ => Err(format!("{s:?} is no number of 0 or more")),
    }
}

/// A parser of finite numbers within `lo..=hi`.
pub fn within(
    lo: f64,
    hi: f64,
) -> impl Fn(&str) -> Result<f64, String> + Clone + Send + Sync + 'static {
    move |s: &str| match s.trim().parse::<f64>() {
        Ok(v) if v.is_finite() && (lo..=hi).contains(&v) => Ok(v),
        _ => Err(format!("{s:?} is not within {lo} to {hi}")),
    }
}

/// A parser of counts within `lo..=hi` (threads, frames ahead, iterations).
pub fn count(
    lo: usize,
    hi: usize,
) -> impl Fn(&str) -> Result<usize, String> + Clone + Send + Sync + 'static {
    move |s: &str| match s.trim().parse::<usize>() {
        Ok(v) if (lo..=hi).contains(&v) => Ok(v),
        _ => Err(format!("{s:?} is no whole number within {lo} to {hi}")),
    }
}

/// Whether `v` seconds between status lines can be kept: 0 (none) or 0.1 to a day.
pub fn is_status_interval(v: f64) -> bool {
    v == 0.0 || (v.is_finite() && (0.1..=86_400.0).contains(&v))
}

/// Seconds between status lines (see [`is_status_interval`]).
pub fn status_interval(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(v) if is_status_interval(v) => Ok(v),
        _ => Err(format!(
            "{s:?} is neither 0 (no status line) nor 0.1 to 86400 seconds"
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_an_option_cannot_use_are_refused() {
        for bad in ["0", "-1", "nan", "NaN", "inf", "-inf", "1e400", "", "5cm"] {
            assert!(positive(bad).is_err(), "{bad}");
        }
        assert_eq!(positive(" 0.25 "), Ok(0.25));
        assert!(positive_f32("1e39").is_err());
        assert_eq!(non_negative("0"), Ok(0.0));
        assert!(non_negative("-0.001").is_err());
        let w = within(0.01, 10.0);
        assert_eq!(w("10"), Ok(10.0));
        assert!(w("1e-300").is_err() && w("10.5").is_err() && w("nan").is_err());
        let c = count(1, 4);
        assert_eq!(c("4"), Ok(4));
        assert!(c("0").is_err() && c("5").is_err() && c("-1").is_err() && c("1.5").is_err());
        assert_eq!(status_interval("0"), Ok(0.0));
        assert_eq!(status_interval("0.1"), Ok(0.1));
        for bad in ["0.01", "1e20", "nan", "-1"] {
            assert!(status_interval(bad).is_err(), "{bad}");
        }
    }
}
