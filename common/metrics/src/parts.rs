//! Per-part scores (precision, recall, F1, support) read off a confusion matrix.

use serde::{Deserialize, Serialize};

use crate::confusion::Confusion;

/// The classification scores of one part (class); undefined values are None (JSON null).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PartScore {
    /// The part's name (or `class N` when no name was given).
    pub name: String,
    /// TP / (TP + FP); None when the part was never predicted.
    pub precision: Option<f64>,
    /// TP / (TP + FN); None when the part has no support.
    pub recall: Option<f64>,
    /// 2 TP / (2 TP + FP + FN); None when the part has no support.
    pub f1: Option<f64>,
    /// Pixels whose true class is this part.
    pub support: u64,
}

/// One [`PartScore`] per class of `conf`, named from `names` (missing names become `class N`).
pub fn part_scores(conf: &Confusion, names: &[String]) -> Vec<PartScore> {
    (0..conf.n)
        .map(|c| PartScore {
            name: names
                .get(c)
                .cloned()
                .unwrap_or_else(|| format!("class {c}")),
            precision: conf.precision(c),
            recall: conf.recall(c),
            f1: conf.f1(c),
            support: conf.support(c),
        })
        .collect()
}

/// The mean F1 over the classes with a defined F1, leaving out the class indices in `skip`
/// (e.g. background); None when no class is left.
pub fn mean_f1(scores: &[PartScore], skip: &[usize]) -> Option<f64> {
    let f1s: Vec<f64> = scores
        .iter()
        .enumerate()
        .filter(|(i, _)| !skip.contains(i))
        .filter_map(|(_, s)| s.f1)
        .collect();
    (!f1s.is_empty()).then(|| f1s.iter().sum::<f64>() / f1s.len() as f64)
}
