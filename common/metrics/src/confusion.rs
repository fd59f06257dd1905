//! The pixel confusion matrix of part labels: row = true class, column = predicted class.

use serde::{Deserialize, Serialize};

use crate::error::MetricsError;

/// Counts of (true class, predicted class) pairs over `n` classes, row-major in `counts`.
///
/// Every accessor tolerates out-of-range classes (and a `counts` of the wrong length, which the
/// public fields make possible) by treating missing cells as zero; nothing panics.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Confusion {
    /// Number of classes.
    pub n: usize,
    /// `n * n` counts; `counts[truth * n + pred]`.
    pub counts: Vec<u64>,
}

impl Confusion {
    /// An all-zero matrix over `n` classes.
    pub fn new(n: usize) -> Confusion {
        Confusion {
            n,
            counts: vec![0; n.saturating_mul(n)],
        }
    }

    /// The count of pixels of true class `truth` predicted as `pred` (0 when out of range).
    pub fn get(&self, truth: usize, pred: usize) -> u64 {
        self.index(truth, pred)
            .and_then(|i| self.counts.get(i).copied())
            .unwrap_or(0)
    }

    /// Counts one (truth, pred) pair; returns false (and counts nothing) if either class is out of range.
    pub fn add(&mut self, truth: usize, pred: usize) -> bool {
        match self.index(truth, pred).and_then(|i| self.counts.get_mut(i)) {
            Some(cell) => {
                *cell = cell.saturating_add(1);
                true
            }
            None => false,
        }
    }

    /// Counts every pixel of two label images, mapping each label value to a class with `map`
    /// (None skips the pixel; a pixel is skipped when either its true or its predicted label maps
    /// to None or out of range). Returns the number of pixels counted.
    pub fn add_images(
        &mut self,
        truth: &[u8],
        pred: &[u8],
        map: impl Fn(u8) -> Option<usize>,
    ) -> Result<u64, MetricsError> {
        if truth.len() != pred.len() {
            return Err(MetricsError::LengthMismatch {
                truth: truth.len(),
                pred: pred.len(),
            });
        }
        let mut added = 0u64;
        for (&t, &p) in truth.iter().zip(pred) {
            if let (Some(t), Some(p)) = (map(t), map(p))
                && self.add(t, p)
            {
                added += 1;
            }
        }
        Ok(added)
    }

    /// Adds the counts of another matrix over the same number of classes.
    pub fn merge(&mut self, other: &Confusion) -> Result<(), MetricsError> {
        if other.n != self.n {
            return Err(MetricsError::ClassCountMismatch {
                ours: self.n,
                theirs: other.n,
            });
        }
        for t in 0..self.n {
            for p in 0..self.n {
                let add = other.get(t, p);
                if let Some(cell) = self.index(t, p).and_then(|i| self.counts.get_mut(i)) {
                    *cell = cell.saturating_add(add);
                }
            }
        }
        Ok(())
    }

    /// Pixels whose true class is `c` (the row sum).
    pub fn support(&self, c: usize) -> u64 {
        (0..self.n).fold(0, |acc, p| acc.saturating_add(self.get(c, p)))
    }

    /// Pixels predicted as class `c` (the column sum).
    pub fn predicted(&self, c: usize) -> u64 {
        (0..self.n).fold(0, |acc, t| acc.saturating_add(self.get(t, c)))
    }

    /// All counted pixels.
    pub fn total(&self) -> u64 {
        (0..self.n).fold(0, |acc, t| acc.saturating_add(self.support(t)))
    }

    /// TP / (TP + FP) of class `c`; None when nothing was predicted as `c`.
    pub fn precision(&self, c: usize) -> Option<f64> {
        ratio(self.get(c, c), self.predicted(c))
    }

    /// TP / (TP + FN) of class `c`; None when `c` has no support.
    pub fn recall(&self, c: usize) -> Option<f64> {
        ratio(self.get(c, c), self.support(c))
    }

    /// F1 of class `c` as 2 TP / (2 TP + FP + FN); None when `c` has no support.
    ///
    /// Equal to the harmonic mean of precision and recall where both are defined; 0 when the
    /// class occurs but is never predicted (precision undefined, recall 0).
    pub fn f1(&self, c: usize) -> Option<f64> {
        let support = self.support(c);
        if support == 0 {
            return None;
        }
        let tp = self.get(c, c) as f64;
        let fp = self.predicted(c).saturating_sub(self.get(c, c)) as f64;
        let fn_ = support.saturating_sub(self.get(c, c)) as f64;
        // support > 0, so the denominator is > 0.
        Some(2.0 * tp / (2.0 * tp + fp + fn_))
    }

    /// The matrix as `n` rows of `n` counts (row = truth, column = prediction).
    pub fn to_rows(&self) -> Vec<Vec<u64>> {
        (0..self.n)
            .map(|t| (0..self.n).map(|p| self.get(t, p)).collect())
            .collect()
    }

    fn index(&self, truth: usize, pred: usize) -> Option<usize> {
        (truth < self.n && pred < self.n).then(|| truth * self.n + pred)
    }
}

/// `num / den` as f64, None when `den` is 0.
fn ratio(num: u64, den: u64) -> Option<f64> {
    (den > 0).then(|| num as f64 / den as f64)
}
