//! Charts and overlays are written as valid PNGs of the documented size, with something drawn.

use std::collections::HashSet;
use std::io::Cursor;
use std::path::Path;

use armpose_metrics::{
    BAR_CHART_SIZE, LINE_CHART_SIZE, MetricsError, PANEL_GAP, bar_chart, default_thresholds,
    grouped_bar_chart, label_colour, label_overlay_png, line_chart,
};

/// Decodes an 8-bit RGB PNG: (width, height, pixels).
fn decode_rgb(path: &Path) -> (u32, u32, Vec<[u8; 3]>) {
    let bytes = std::fs::read(path).unwrap();
    let mut reader = png::Decoder::new(Cursor::new(bytes)).read_info().unwrap();
    let mut buf = vec![0u8; reader.output_buffer_size().unwrap()];
    let info = reader.next_frame(&mut buf).unwrap();
    assert_eq!(info.color_type, png::ColorType::Rgb);
    assert_eq!(info.bit_depth, png::BitDepth::Eight);
    buf.truncate(info.buffer_size());
    let pixels = buf.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
    (info.width, info.height, pixels)
}

fn joint_names(n: usize) -> Vec<String> {
    (0..n).map(|i| format!("arm_joint_{i:02}_link")).collect()
}

/// Pixels that are near-black (text, axes) — there must be plenty when text was drawn.
fn dark_pixels(pixels: &[[u8; 3]]) -> usize {
    pixels.iter().filter(|p| p.iter().all(|&c| c < 80)).count()
}

#[test]
fn bar_chart_of_thirty_joints() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("ap_per_joint.png");
    let labels = joint_names(30);
    let values: Vec<Option<f64>> = (0..30)
        .map(|i| (i % 7 != 3).then(|| i as f64 / 29.0))
        .collect();
    bar_chart(
        &path,
        "AP per joint at 0.10 m",
        "average precision",
        &labels,
        &values,
        (0.0, 1.0),
    )
    .unwrap();
    let (w, h, pixels) = decode_rgb(&path);
    assert_eq!((w, h), BAR_CHART_SIZE);
    assert_eq!((w, h), (1200, 600));
    let colours: HashSet<[u8; 3]> = pixels.iter().copied().collect();
    assert!(colours.len() > 10, "only {} colours", colours.len());
    // Bars are filled in the bar colour; text and axes are dark.
    let bar = pixels.iter().filter(|&&p| p == [31, 119, 180]).count();
    assert!(bar > 5_000, "{bar} bar pixels");
    assert!(
        dark_pixels(&pixels) > 2_000,
        "{} dark pixels",
        dark_pixels(&pixels)
    );
}

#[test]
fn bar_chart_edge_cases_do_not_panic() {
    let dir = tempfile::tempdir().unwrap();
    // No bars at all, a reversed range, a degenerate range, values off the range, all undefined.
    bar_chart(dir.path().join("empty.png"), "", "", &[], &[], (0.0, 1.0)).unwrap();
    let labels = joint_names(3);
    let values = [Some(2.0), Some(-1.0), Some(f64::NAN)];
    bar_chart(
        dir.path().join("rev.png"),
        "t",
        "y",
        &labels,
        &values,
        (1.0, 0.0),
    )
    .unwrap();
    bar_chart(
        dir.path().join("flat.png"),
        "t",
        "y",
        &labels,
        &[None; 3],
        (0.5, 0.5),
    )
    .unwrap();
    bar_chart(
        dir.path().join("inf.png"),
        "t",
        "y",
        &labels,
        &values,
        (f64::NAN, 1.0),
    )
    .unwrap();
    assert_eq!(decode_rgb(&dir.path().join("empty.png")).0, 1200);
}

#[test]
fn bar_chart_errors_name_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("mismatch.png");
    let err = bar_chart(&path, "t", "y", &joint_names(2), &[Some(0.5)], (0.0, 1.0)).unwrap_err();
    assert!(matches!(err, MetricsError::BadInput { .. }));
    assert!(err.to_string().contains("mismatch.png"), "{err}");
    assert!(!path.exists());

    let path = dir.path().join("no_such_dir").join("f1.png");
    let err = bar_chart(&path, "t", "y", &joint_names(1), &[Some(0.5)], (0.0, 1.0)).unwrap_err();
    assert!(matches!(err, MetricsError::Io { .. }));
    assert!(err.to_string().contains("f1.png"), "{err}");
}

#[test]
fn grouped_bars_draw_each_series_in_its_colour_at_its_height() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("f1_two_forests.png");
    let labels = joint_names(14);
    // The second series is four times the first everywhere: four times its bar area.
    let series = vec![
        ("with background".to_string(), vec![Some(0.2); 14]),
        ("pre-segmented".to_string(), vec![Some(0.8); 14]),
    ];
    grouped_bar_chart(&path, "Per-part F1", "F1", &labels, &series, (0.0, 1.0)).unwrap();
    let (w, h, pixels) = decode_rgb(&path);
    assert_eq!((w, h), BAR_CHART_SIZE);
    let count = |c: [u8; 3]| pixels.iter().filter(|&&p| p == c).count() as f64;
    let (first, second) = (count([31, 119, 180]), count([214, 39, 40]));
    assert!(first > 2_000.0, "{first} pixels of the first series");
    let ratio = second / first;
    assert!(
        (3.5..4.5).contains(&ratio),
        "bar areas {second} / {first} = {ratio}"
    );

    let err = grouped_bar_chart(
        dir.path().join("short.png"),
        "t",
        "y",
        &labels,
        &[
            ("a".into(), vec![Some(0.1); 14]),
            ("b".into(), vec![Some(0.1); 3]),
        ],
        (0.0, 1.0),
    )
    .unwrap_err();
    assert!(
        err.to_string().contains("'b'") && err.to_string().contains("short.png"),
        "{err}"
    );
}

#[test]
fn line_chart_of_map_against_threshold() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("map.png");
    let t = default_thresholds();
    let series = vec![
        (
            "forest".to_string(),
            t.iter()
                .map(|&d| (d, (d * 6.0).min(1.0)))
                .collect::<Vec<_>>(),
        ),
        (
            "baseline".to_string(),
            t.iter().map(|&d| (d, d * 3.0)).collect::<Vec<_>>(),
        ),
    ];
    line_chart(&path, "mean AP", "threshold D (m)", "mAP", &series).unwrap();
    let (w, h, pixels) = decode_rgb(&path);
    assert_eq!((w, h), LINE_CHART_SIZE);
    assert_eq!((w, h), (1000, 600));
    let colours: HashSet<[u8; 3]> = pixels.iter().copied().collect();
    assert!(colours.len() > 10, "only {} colours", colours.len());
    let first = pixels.iter().filter(|&&p| p == [31, 119, 180]).count();
    let second = pixels.iter().filter(|&&p| p == [214, 39, 40]).count();
    assert!(
        first > 500 && second > 500,
        "series pixels {first} / {second}"
    );
    assert!(dark_pixels(&pixels) > 1_000);
}

#[test]
fn line_chart_edge_cases_do_not_panic() {
    let dir = tempfile::tempdir().unwrap();
    line_chart(dir.path().join("none.png"), "t", "x", "y", &[]).unwrap();
    let odd = vec![
        ("empty".to_string(), vec![]),
        ("one point".to_string(), vec![(0.1, 5.0)]),
        (
            "nan".to_string(),
            vec![(f64::NAN, 1.0), (0.1, f64::INFINITY), (0.2, -3.0)],
        ),
    ];
    line_chart(dir.path().join("odd.png"), "t", "x", "y", &odd).unwrap();
    let (w, h, _) = decode_rgb(&dir.path().join("odd.png"));
    assert_eq!((w, h), (1000, 600));
}

#[test]
fn overlay_has_three_panels() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("overlay.png");
    let (w, h) = (4u32, 3u32);
    // Depth: 0 (no return) at pixel 0, nearest 1000 mm at pixel 1, farthest 2000 mm at pixel 2.
    let mut depth = vec![1500u16; 12];
    depth[0] = 0;
    depth[1] = 1000;
    depth[2] = 2000;
    let truth: Vec<u8> = (0..12).map(|i| (i % 5) as u8).collect();
    let pred: Vec<u8> = (0..12).map(|i| (i % 3) as u8 + 2).collect();
    label_overlay_png(&path, w, h, &depth, &truth, &pred).unwrap();

    let (ow, oh, px) = decode_rgb(&path);
    assert_eq!((ow, oh), (3 * w + 2 * PANEL_GAP, h));
    assert_eq!((ow, oh), (20, 3));
    let at = |x: u32, y: u32| px[(y * ow + x) as usize];
    // Depth panel: 0 black, near white, far dark grey (48), 1500 mm halfway (255 - 103.5 -> 152).
    assert_eq!(at(0, 0), [0, 0, 0]);
    assert_eq!(at(1, 0), [255, 255, 255]);
    assert_eq!(at(2, 0), [48, 48, 48]);
    assert_eq!(at(3, 0), [152, 152, 152]);
    // Gap columns are white.
    for y in 0..h {
        for x in [w, w + 1, 2 * w + PANEL_GAP, 2 * w + PANEL_GAP + 3] {
            assert_eq!(at(x, y), [255, 255, 255]);
        }
    }
    // Label panels, pixel (x, y) holds label value index y * 4 + x.
    let truth_x0 = w + PANEL_GAP;
    let pred_x0 = 2 * (w + PANEL_GAP);
    for y in 0..h {
        for x in 0..w {
            let i = (y * w + x) as usize;
            assert_eq!(at(truth_x0 + x, y), label_colour(truth[i]));
            assert_eq!(at(pred_x0 + x, y), label_colour(pred[i]));
        }
    }
}

#[test]
fn overlay_rejects_mismatched_sizes_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad_overlay.png");
    let err = label_overlay_png(&path, 2, 2, &[0; 4], &[0; 3], &[0; 4]).unwrap_err();
    assert!(err.to_string().contains("bad_overlay.png"), "{err}");
    assert!(err.to_string().contains("true label"), "{err}");
    let err = label_overlay_png(&path, 0, 0, &[], &[], &[]).unwrap_err();
    assert!(err.to_string().contains("bad_overlay.png"), "{err}");
    assert!(!path.exists());
}

#[test]
fn label_palette_is_fixed_and_distinct() {
    assert_eq!(label_colour(0), [0, 0, 0]);
    assert_eq!(label_colour(1), [64, 64, 64]);
    assert_eq!(label_colour(2), [128, 128, 128]);
    let parts: Vec<[u8; 3]> = (3..=42).map(label_colour).collect();
    let distinct: HashSet<[u8; 3]> = parts.iter().copied().collect();
    assert_eq!(distinct.len(), parts.len());
    for c in &parts {
        // Saturated: one channel off, the brightest at least 3/4 on.
        assert_eq!(*c.iter().min().unwrap(), 0, "{c:?}");
        assert!(*c.iter().max().unwrap() >= 191, "{c:?}");
    }
    // Deterministic, and every label value has a colour.
    assert_eq!(label_colour(3), [255, 0, 0]);
    let _ = (0..=255u8).map(label_colour).count();
}
