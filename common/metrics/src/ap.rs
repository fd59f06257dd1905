//! Per-joint average precision of joint proposals, as Shotton et al. (CVPR 2011) evaluate them.
//!
//! For one joint, every test frame contributes at most one proposal (its strongest). A frame is a
//! positive when the joint is visible in it (its part covers more than [`MIN_VISIBLE_PIXELS`]
//! pixels of the label image); frames where the joint is not visible are left out entirely, their
//! proposals included. Proposals are ranked by confidence, highest first; one within the distance
//! threshold D of the truth is a true positive, one farther a false positive. Recall is over all
//! visible frames, so a visible frame without a proposal is a miss that caps the recall. AP is the
//! area under the precision-recall curve as PASCAL VOC 2010+ computes it: precision made monotone
//! non-increasing from the right, summed over the recall steps.

/// A joint is visible in a frame when its part covers more than this many label pixels.
pub const MIN_VISIBLE_PIXELS: u64 = 10;

/// One test frame's evidence for one joint.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JointFrame {
    /// Whether the joint is visible (counts as a positive); invisible frames are ignored.
    pub visible: bool,
    /// The strongest proposal: (confidence, distance in metres from the true joint position).
    pub proposal: Option<(f64, f64)>,
}

impl JointFrame {
    /// A frame whose visibility is decided from the pixel count of the joint's part.
    pub fn from_part_pixels(part_pixels: u64, proposal: Option<(f64, f64)>) -> JointFrame {
        JointFrame {
            visible: part_pixels > MIN_VISIBLE_PIXELS,
            proposal,
        }
    }
}

/// The (recall, precision) after each ranked proposal of the visible frames at threshold `threshold_m`.
///
/// Ranking is by confidence, highest first; a NaN confidence ranks last; ties keep the order of
/// `frames` (stable sort), so the result is deterministic. A proposal is a true positive when its
/// distance is `<= threshold_m` (a NaN distance is never one). Empty when no frame is visible.
pub fn precision_recall(frames: &[JointFrame], threshold_m: f64) -> Vec<(f64, f64)> {
    let positives = frames.iter().filter(|f| f.visible).count();
    if positives == 0 {
        return Vec::new();
    }
    let mut ranked: Vec<(f64, f64)> = frames
        .iter()
        .filter(|f| f.visible)
        .filter_map(|f| f.proposal)
        .map(|(conf, dist)| {
            (
                if conf.is_nan() {
                    f64::NEG_INFINITY
                } else {
                    conf
                },
                dist,
            )
        })
        .collect();
    ranked.sort_by(|a, b| b.0.total_cmp(&a.0));
    let mut tp = 0usize;
    ranked
        .iter()
        .enumerate()
        .map(|(k, &(_, dist))| {
            if dist <= threshold_m {
                tp += 1;
            }
            (tp as f64 / positives as f64, tp as f64 / (k + 1) as f64)
        })
        .collect()
}

/// The average precision of one joint at distance threshold `threshold_m` (metres); None when
/// the joint is visible in no frame.
pub fn average_precision(frames: &[JointFrame], threshold_m: f64) -> Option<f64> {
    if !frames.iter().any(|f| f.visible) {
        return None;
    }
    let curve = precision_recall(frames, threshold_m);
    // VOC 2010+: mrec = [0, recalls.., 1], mpre = [0, precisions.., 0]; make mpre non-increasing
    // from the right; AP = sum over i with mrec[i+1] != mrec[i] of (mrec[i+1] - mrec[i]) * mpre[i+1].
    let mut mrec = Vec::with_capacity(curve.len() + 2);
    let mut mpre = Vec::with_capacity(curve.len() + 2);
    mrec.push(0.0);
    mpre.push(0.0);
    for &(r, p) in &curve {
        mrec.push(r);
        mpre.push(p);
    }
    mrec.push(1.0);
    mpre.push(0.0);
    for i in (0..mpre.len() - 1).rev() {
        mpre[i] = f64::max(mpre[i], mpre[i + 1]);
    }
    let ap = (0..mrec.len() - 1)
        .filter(|&i| mrec[i + 1] != mrec[i])
        .map(|i| (mrec[i + 1] - mrec[i]) * mpre[i + 1])
        .sum();
    Some(ap)
}

/// Mean AP over the joints with a defined AP, for each threshold: `(threshold_m, mAP)`; mAP is
/// None when no joint is visible anywhere.
pub fn map_curve(per_joint: &[Vec<JointFrame>], thresholds: &[f64]) -> Vec<(f64, Option<f64>)> {
    thresholds
        .iter()
        .map(|&t| {
            let aps: Vec<f64> = per_joint
                .iter()
                .filter_map(|frames| average_precision(frames, t))
                .collect();
            let mean = (!aps.is_empty()).then(|| aps.iter().sum::<f64>() / aps.len() as f64);
            (t, mean)
        })
        .collect()
}

/// The distance thresholds of the mAP curve: 0.01, 0.02, ..., 0.20 m (20 values).
pub fn default_thresholds() -> Vec<f64> {
    (1..=20).map(|i| i as f64 / 100.0).collect()
}
