//! The page's unit tests: each figure's verdict rule with a case for each verdict it gives.

use super::*;

fn part(name: &str, f1: f64, pixels: u64) -> PartRow {
    (name.to_string(), Some(f1), pixels)
}

#[test]
fn fig6_agrees_within_001_of_the_best_differs_beyond_and_cannot_tell_without_f1() {
    // The grid chose the paper's own value.
    let v = fig6_verdict(15, &[(5, Some(0.70)), (15, Some(0.75)), (40, Some(0.72))]);
    assert_eq!((v.agrees, v.word()), (Some(true), "agrees"), "{}", v.why);
    // The paper's 15 is off the grid: 20 is nearest, within 0.01 of the best.
    let v = fig6_verdict(40, &[(5, Some(0.70)), (20, Some(0.745)), (40, Some(0.75))]);
    assert_eq!(v.agrees, Some(true), "{}", v.why);
    assert!(
        v.why.contains("20 (the nearest to the paper's 15)"),
        "{}",
        v.why
    );
    // More than 0.01 below the best.
    let v = fig6_verdict(40, &[(5, Some(0.70)), (15, Some(0.73)), (40, Some(0.75))]);
    assert_eq!((v.agrees, v.word()), (Some(false), "differs"), "{}", v.why);
    assert!(v.why.contains("more than 0.01"), "{}", v.why);
    // No F1 at the chosen value, or at the paper's.
    for rows in [
        &[(15, Some(0.75)), (40, None)][..],
        &[(15, None), (40, Some(0.75))][..],
        &[][..],
    ] {
        let v = fig6_verdict(40, rows);
        assert_eq!((v.agrees, v.word()), (None, "cannot tell"), "{rows:?}");
    }
}

#[test]
fn fig7_agrees_where_weighting_helps_the_small_parts_most_differs_otherwise_and_cannot_tell_without_them()
 {
    // Fingers (few pixels) and arms (many): the split goes by the weighted set's pixels.
    let weighted = [
        part("finger", 0.60, 100),
        part("upper_arm", 0.90, 9000),
        part("wrist", 0.55, 300),
        part("torso", 0.95, 20000),
    ];
    let helps_small = [
        part("finger", 0.40, 100),
        part("upper_arm", 0.91, 9000),
        part("wrist", 0.45, 300),
        part("torso", 0.95, 20000),
    ];
    let g = weighting_gains(&weighted, &helps_small);
    assert_eq!((g.small, g.large), (vec![0, 2], vec![1, 3]));
    assert!((g.small_gain.unwrap() - 0.15).abs() < 1e-12);
    assert!((g.large_gain.unwrap() + 0.005).abs() < 1e-12);
    assert_eq!(fig7_agrees(g.small_gain, g.large_gain), Some(true));
    // No large part to compare with: a gain on the small ones is enough.
    assert_eq!(fig7_agrees(Some(0.02), None), Some(true));
    // Weighting costs the small parts, or helps the large ones more.
    assert_eq!(fig7_agrees(Some(-0.02), Some(-0.05)), Some(false));
    assert_eq!(fig7_agrees(Some(0.02), Some(0.05)), Some(false));
    assert_eq!(fig7_agrees(Some(0.0), None), Some(false));
    // No F1 for the small parts: it cannot tell.
    assert_eq!(fig7_agrees(None, Some(0.05)), None);
    let hurts_small = [
        part("finger", 0.70, 100),
        part("upper_arm", 0.90, 9000),
        part("wrist", 0.60, 300),
        part("torso", 0.95, 20000),
    ];
    let g = weighting_gains(&weighted, &hurts_small);
    assert_eq!(fig7_agrees(g.small_gain, g.large_gain), Some(false));
    // Without an F1 on the small parts it cannot tell.
    let no_f1 = [
        ("finger".to_string(), None, 100),
        part("upper_arm", 0.90, 9000),
        ("wrist".to_string(), None, 300),
        part("torso", 0.95, 20000),
    ];
    let g = weighting_gains(&weighted, &no_f1);
    assert_eq!(g.small_gain, None);
    assert_eq!(fig7_agrees(g.small_gain, g.large_gain), None);
}

#[test]
fn fig8_agrees_where_the_gain_flattens_differs_where_it_keeps_rising_and_cannot_tell_below_2000() {
    let rows = |sizes: &[usize], f1: &[f64]| -> Vec<SizeRow> {
        sizes
            .iter()
            .zip(f1)
            .map(|(&n, &f)| (n, Some(f), Some(f - 0.1)))
            .collect()
    };
    let sizes = [500, 1000, 2000, 4000];
    // +0.10 per doubling at first, +0.005 at the end.
    let t = training_size_trend(&rows(&sizes, &[0.50, 0.60, 0.62, 0.625]));
    assert!(t.rising && t.flattens && t.big_enough);
    assert!((t.first.unwrap() - 0.10).abs() < 1e-12);
    assert!((t.last.unwrap() - 0.005).abs() < 1e-12);
    assert_eq!(fig8_agrees(&t), Some(true));
    // The gain falls to less than half of the first: flat enough.
    let t = training_size_trend(&rows(&sizes, &[0.50, 0.54, 0.57, 0.585]));
    assert_eq!(fig8_agrees(&t), Some(true));
    // Still +0.05 per doubling between the two largest sets.
    let t = training_size_trend(&rows(&sizes, &[0.50, 0.55, 0.60, 0.65]));
    assert!(t.rising && !t.flattens);
    assert_eq!(fig8_agrees(&t), Some(false));
    // Flat from the start, or falling: it does not rise.
    let t = training_size_trend(&rows(&sizes, &[0.60, 0.60, 0.60, 0.59]));
    assert!(!t.rising && t.flattens);
    assert_eq!(fig8_agrees(&t), Some(false));
    // No F1 on the largest set.
    let mut r = rows(&sizes, &[0.50, 0.60, 0.62, 0.625]);
    r[3].1 = None;
    assert_eq!(fig8_agrees(&training_size_trend(&r)), Some(false));
    // Sets up to 1999 images, however the F1 goes.
    for f1 in [[0.50, 0.60, 0.62, 0.625], [0.50, 0.55, 0.60, 0.65]] {
        let t = training_size_trend(&rows(&[250, 500, 1000, 1999], &f1));
        assert!(!t.big_enough);
        assert_eq!(fig8_agrees(&t), None, "{f1:?}");
    }
}

#[test]
fn fig9_agrees_where_the_presegmented_forest_labels_better_differs_otherwise_and_cannot_tell_without_both()
 {
    assert_eq!(fig9_agrees(Some(0.80), Some(0.70)), Some(true));
    assert_eq!(fig9_agrees(Some(0.70), Some(0.70)), Some(false));
    assert_eq!(fig9_agrees(Some(0.60), Some(0.70)), Some(false));
    // Without both F1s it cannot tell.
    assert_eq!(fig9_agrees(None, Some(0.70)), None);
    assert_eq!(fig9_agrees(Some(0.80), None), None);
}

#[test]
fn fig11_agrees_within_005_map_either_way_differs_beyond_and_cannot_tell_without_both() {
    for gap in [0.0, 0.03, -0.05, 0.05] {
        assert_eq!(fig11_agrees(Some(gap)), Some(true), "{gap}");
    }
    for gap in [0.051, -0.08, 0.3] {
        assert_eq!(fig11_agrees(Some(gap)), Some(false), "{gap}");
    }
    assert_eq!(fig11_agrees(None), None);
}
