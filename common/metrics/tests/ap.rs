//! Per-joint average precision (Shotton et al. 2011 protocol, VOC 2010+ area).

use armpose_metrics::{
    JointFrame, average_precision, default_thresholds, map_curve, precision_recall,
};

const EPS: f64 = 1e-12;

fn close(a: Option<f64>, b: f64) -> bool {
    a.is_some_and(|a| (a - b).abs() < EPS)
}

fn seen(confidence: f64, distance_m: f64) -> JointFrame {
    JointFrame {
        visible: true,
        proposal: Some((confidence, distance_m)),
    }
}

/// Six frames, threshold D = 0.10 m:
///
/// ```text
/// frame  visible  proposal (conf, dist)  at D = 0.10
///   0    yes      (0.90, 0.05)           TP
///   1    yes      (0.80, 0.30)           FP
///   2    yes      none                   miss (positive without proposal)
///   3    no       (0.95, 0.01)           ignored (would be the top TP otherwise)
///   4    yes      (0.70, 0.08)           TP
///   5    yes      (0.75, 0.09)           TP
/// ```
///
/// 5 visible frames = 5 positives. Ranked: 0.90 TP, 0.80 FP, 0.75 TP, 0.70 TP.
/// precision: 1/1, 1/2, 2/3, 3/4;  recall: 1/5, 1/5, 2/5, 3/5.
/// Interpolated (max to the right): 1, 3/4, 3/4, 3/4, then 0 for recall 3/5 -> 1.
/// AP = 1/5 * 1 + 1/5 * 3/4 + 1/5 * 3/4 + 2/5 * 0 = 0.2 + 0.15 + 0.15 = 0.5.
fn hand_frames() -> Vec<JointFrame> {
    vec![
        seen(0.90, 0.05),
        seen(0.80, 0.30),
        JointFrame {
            visible: true,
            proposal: None,
        },
        JointFrame {
            visible: false,
            proposal: Some((0.95, 0.01)),
        },
        seen(0.70, 0.08),
        seen(0.75, 0.09),
    ]
}

#[test]
fn hand_made_ap() {
    let frames = hand_frames();
    assert!(close(average_precision(&frames, 0.10), 0.5));

    let curve = precision_recall(&frames, 0.10);
    let expected = [(0.2, 1.0), (0.2, 0.5), (0.4, 2.0 / 3.0), (0.6, 0.75)];
    assert_eq!(curve.len(), expected.len());
    for (got, want) in curve.iter().zip(expected) {
        assert!(
            (got.0 - want.0).abs() < EPS && (got.1 - want.1).abs() < EPS,
            "{got:?} vs {want:?}"
        );
    }

    // D = 0.06: only frame 0 is a TP: precision 1, 1/2, 1/3, 1/4 at recall 1/5 -> AP = 1/5.
    assert!(close(average_precision(&frames, 0.06), 0.2));
    // D = 0.30 (inclusive): all four proposals are TPs, the miss caps recall at 4/5 -> AP = 0.8.
    assert!(close(average_precision(&frames, 0.30), 0.8));
    // D = 0.01: no TP among the visible frames -> AP = 0.
    assert!(close(average_precision(&frames, 0.01), 0.0));
}

#[test]
fn all_correct_and_ranked_gives_one() {
    let frames: Vec<JointFrame> = (0..7)
        .map(|i| seen(1.0 - i as f64 * 0.1, 0.01 + i as f64 * 0.001))
        .collect();
    assert!(close(average_precision(&frames, 0.05), 1.0));
}

#[test]
fn no_visible_frame_is_undefined() {
    assert_eq!(average_precision(&[], 0.1), None);
    let invisible = vec![
        JointFrame {
            visible: false,
            proposal: Some((0.9, 0.01)),
        },
        JointFrame {
            visible: false,
            proposal: None,
        },
    ];
    assert_eq!(average_precision(&invisible, 0.1), None);
    assert!(precision_recall(&invisible, 0.1).is_empty());
}

#[test]
fn visible_frames_without_proposals_give_zero() {
    let frames = vec![JointFrame {
        visible: true,
        proposal: None,
    }];
    assert_eq!(average_precision(&frames, 0.1), Some(0.0));
}

#[test]
fn proposal_in_invisible_frame_is_ignored() {
    let mut frames = hand_frames();
    let base = average_precision(&frames, 0.10);
    // Frame 3's proposal (strongest and correct) is left out, so dropping it changes nothing...
    frames[3].proposal = None;
    assert_eq!(average_precision(&frames, 0.10), base);
    // ...nor does a strong false proposal there, nor removing the frame altogether.
    frames[3].proposal = Some((0.99, 5.0));
    assert_eq!(average_precision(&frames, 0.10), base);
    frames.remove(3);
    assert_eq!(average_precision(&frames, 0.10), base);
}

#[test]
fn visibility_needs_more_than_ten_pixels() {
    assert!(!JointFrame::from_part_pixels(10, None).visible);
    assert!(JointFrame::from_part_pixels(11, None).visible);
}

#[test]
fn ties_keep_input_order() {
    // Same confidence: TP then FP -> precision 1, 1/2 at recall 1/2 -> AP 0.5;
    // FP then TP -> precision 0, 1/2 with the recall step at rank 2 -> AP 1/2 * 1/2 = 0.25.
    let tp = seen(0.5, 0.01);
    let fp = seen(0.5, 1.0);
    assert!(close(average_precision(&[tp, fp], 0.1), 0.5));
    assert!(close(average_precision(&[fp, tp], 0.1), 0.25));
}

#[test]
fn nan_inputs_do_not_poison_the_result() {
    let frames = vec![seen(f64::NAN, 0.01), seen(0.9, f64::NAN), seen(0.5, 0.02)];
    // Ranked: 0.9 (NaN distance: FP), 0.5 TP, NaN confidence last (TP).
    // precision 0, 1/2, 2/3; recall 0, 1/3, 2/3 -> AP = 1/3 * 2/3 + 1/3 * 2/3 = 4/9.
    assert!(close(average_precision(&frames, 0.1), 4.0 / 9.0));
    assert_eq!(average_precision(&frames, f64::NAN), Some(0.0));
}

#[test]
fn ap_grows_weakly_with_threshold() {
    // A deterministic pseudo-random mix of visible / invisible frames, distances and confidences.
    let mut state = 0x2545_f491_4f6c_dd1du64;
    let mut next = || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    let frames: Vec<JointFrame> = (0..200)
        .map(|_| {
            let visible = next() < 0.8;
            let proposal = (next() < 0.9).then(|| (next(), next() * 0.25));
            JointFrame { visible, proposal }
        })
        .collect();
    let aps: Vec<f64> = default_thresholds()
        .iter()
        .map(|&t| average_precision(&frames, t).unwrap())
        .collect();
    for pair in aps.windows(2) {
        assert!(pair[1] >= pair[0], "{aps:?}");
    }
    assert!(aps[0] < aps[19], "{aps:?}");
    assert!(aps.iter().all(|a| (0.0..=1.0).contains(a)));
}

#[test]
fn map_curve_averages_defined_joints() {
    let perfect: Vec<JointFrame> = (0..4).map(|i| seen(1.0 - i as f64 * 0.1, 0.01)).collect();
    let never_visible = vec![JointFrame {
        visible: false,
        proposal: Some((0.9, 0.01)),
    }];
    let joints = vec![hand_frames(), perfect, never_visible];
    let curve = map_curve(&joints, &[0.06, 0.10]);
    // 0.06: (0.2 + 1.0) / 2 = 0.6; 0.10: (0.5 + 1.0) / 2 = 0.75; the invisible joint is left out.
    assert_eq!(curve.len(), 2);
    assert_eq!(curve[0].0, 0.06);
    assert!(close(curve[0].1, 0.6));
    assert!(close(curve[1].1, 0.75));
    assert_eq!(map_curve(&[], &[0.1]), vec![(0.1, None)]);
    assert!(map_curve(&joints, &[]).is_empty());
}

#[test]
fn default_thresholds_are_one_to_twenty_cm() {
    let t = default_thresholds();
    assert_eq!(t.len(), 20);
    assert_eq!(t[0], 0.01);
    assert_eq!(t[4], 0.05);
    assert_eq!(t[9], 0.1);
    assert_eq!(t[19], 0.2);
}
