//! Confusion matrix and per-part scores on a small hand-made case.

use armpose_metrics::{Confusion, MetricsError, PartScore, mean_f1, part_scores};

const EPS: f64 = 1e-12;

fn close(a: Option<f64>, b: f64) -> bool {
    a.is_some_and(|a| (a - b).abs() < EPS)
}

/// Label value v >= 1 is class v - 1; 0 (no return) is skipped.
fn map(v: u8) -> Option<usize> {
    v.checked_sub(1).map(usize::from)
}

/// Four classes; class 3 never occurs and is never predicted. Counts (row truth, column pred):
///
/// ```text
///        p0 p1 p2 p3   support
///   t0 [  2  1  0  0 ]  3
///   t1 [  0  3  1  0 ]  4
///   t2 [  0  2  1  0 ]  3
///   t3 [  0  0  0  0 ]  0
///   col   2  6  2  0
/// ```
///
/// class 0: TP 2, FP 0, FN 1: P = 2/2 = 1,   R = 2/3, F1 = 2*2/(4+0+1) = 4/5 = 0.8
/// class 1: TP 3, FP 3, FN 1: P = 3/6 = 1/2, R = 3/4, F1 = 2*3/(6+3+1) = 6/10 = 0.6
/// class 2: TP 1, FP 1, FN 2: P = 1/2,       R = 1/3, F1 = 2*1/(2+1+2) = 2/5 = 0.4
/// class 3: no support, never predicted: P, R, F1 undefined (None).
fn hand_case() -> Confusion {
    // Label values are class + 1; the last three pixels are skipped (0 = no return on either
    // side, 9 maps to class 8, out of range).
    let truth = [1, 1, 1, 2, 2, 2, 2, 3, 3, 3, 0, 2, 9];
    let pred = [1, 1, 2, 2, 2, 2, 3, 2, 2, 3, 1, 0, 1];
    let mut conf = Confusion::new(4);
    let added = conf.add_images(&truth, &pred, map).unwrap();
    assert_eq!(added, 10);
    conf
}

#[test]
fn hand_made_confusion_counts() {
    let conf = hand_case();
    assert_eq!(
        conf.to_rows(),
        vec![
            vec![2, 1, 0, 0],
            vec![0, 3, 1, 0],
            vec![0, 2, 1, 0],
            vec![0, 0, 0, 0],
        ]
    );
    assert_eq!(
        (0..4).map(|c| conf.support(c)).collect::<Vec<_>>(),
        [3, 4, 3, 0]
    );
    assert_eq!(conf.total(), 10);
}

#[test]
fn hand_made_precision_recall_f1() {
    let conf = hand_case();
    assert!(close(conf.precision(0), 1.0));
    assert!(close(conf.recall(0), 2.0 / 3.0));
    assert!(close(conf.f1(0), 0.8));
    assert!(close(conf.precision(1), 0.5));
    assert!(close(conf.recall(1), 0.75));
    assert!(close(conf.f1(1), 0.6));
    assert!(close(conf.precision(2), 0.5));
    assert!(close(conf.recall(2), 1.0 / 3.0));
    assert!(close(conf.f1(2), 0.4));
    assert_eq!(conf.precision(3), None);
    assert_eq!(conf.recall(3), None);
    assert_eq!(conf.f1(3), None);
    // Out of range classes are undefined, not a panic.
    assert_eq!(conf.f1(99), None);
    assert_eq!(conf.support(99), 0);
}

#[test]
fn part_scores_and_mean_f1() {
    let conf = hand_case();
    let names: Vec<String> = ["background", "base", "upper_arm"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    let scores = part_scores(&conf, &names);
    assert_eq!(scores.len(), 4);
    assert_eq!(scores[1].name, "base");
    assert_eq!(scores[3].name, "class 3"); // no name given
    assert_eq!(scores[1].support, 4);
    assert!(close(scores[2].f1, 0.4));
    // Mean over defined F1s: (0.8 + 0.6 + 0.4) / 3 = 0.6; skipping class 0: (0.6 + 0.4) / 2 = 0.5.
    assert!(close(mean_f1(&scores, &[]), 0.6));
    assert!(close(mean_f1(&scores, &[0]), 0.5));
    assert_eq!(mean_f1(&scores, &[0, 1, 2]), None);
    assert_eq!(mean_f1(&[], &[]), None);

    // Undefined values serialise as JSON null and come back as None.
    let json = serde_json::to_string(&scores[3]).unwrap();
    assert_eq!(
        json,
        r#"{"name":"class 3","precision":null,"recall":null,"f1":null,"support":0}"#
    );
    let back: PartScore = serde_json::from_str(&json).unwrap();
    assert_eq!(back, scores[3]);
}

#[test]
fn never_predicted_and_no_support_cases() {
    // Two pixels of class 0, both predicted as class 1.
    let mut conf = Confusion::new(2);
    assert!(conf.add(0, 1));
    assert!(conf.add(0, 1));
    assert!(!conf.add(2, 0)); // out of range: not counted
    // Class 0 occurs but is never predicted: precision undefined, recall 0, F1 = 0/(0+0+2) = 0.
    assert_eq!(conf.precision(0), None);
    assert_eq!(conf.recall(0), Some(0.0));
    assert_eq!(conf.f1(0), Some(0.0));
    // Class 1 is predicted but never occurs: precision 0/2 = 0, recall and F1 undefined.
    assert_eq!(conf.precision(1), Some(0.0));
    assert_eq!(conf.recall(1), None);
    assert_eq!(conf.f1(1), None);
}

#[test]
fn empty_inputs_are_not_nan() {
    let empty = Confusion::new(0);
    assert!(part_scores(&empty, &[]).is_empty());
    let zero = Confusion::new(3);
    let scores = part_scores(&zero, &[]);
    assert!(
        scores
            .iter()
            .all(|s| s.f1.is_none() && s.precision.is_none())
    );
    assert_eq!(mean_f1(&scores, &[]), None);
    let mut conf = Confusion::new(3);
    assert_eq!(conf.add_images(&[], &[], map).unwrap(), 0);
}

#[test]
fn merge_adds_counts_and_checks_class_count() {
    let mut conf = hand_case();
    conf.merge(&hand_case()).unwrap();
    assert_eq!(conf.to_rows()[1], vec![0, 6, 2, 0]);
    assert_eq!(conf.total(), 20);
    assert!(close(conf.f1(1), 0.6)); // ratios unchanged by doubling
    assert!(matches!(
        conf.merge(&Confusion::new(3)),
        Err(MetricsError::ClassCountMismatch { ours: 4, theirs: 3 })
    ));
    assert!(matches!(
        conf.add_images(&[1, 2], &[1], map),
        Err(MetricsError::LengthMismatch { truth: 2, pred: 1 })
    ));
}
