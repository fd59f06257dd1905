//! A three-panel PNG for looking at one frame: depth | true labels | predicted labels.

use armpose_robot::label;

use std::path::Path;

use crate::error::MetricsError;
use crate::png_out::write_rgb_png;

/// White pixels between the panels of [`label_overlay_png`].
pub const PANEL_GAP: u32 = 4;

/// The display colour of a label value: 0 black, 1 dark grey, 2 mid grey, 3 and up distinct
/// saturated colours (hues spaced by the golden angle, alternately full and 3/4 brightness).
pub fn label_colour(label: u8) -> [u8; 3] {
    match label {
        label::NO_RETURN => [0, 0, 0],
        label::BACKGROUND => [64, 64, 64],
        label::ROBOT_STATIC => [128, 128, 128],
        _ => {
            let k = u32::from(label - label::FIRST_PART);
            // Golden-ratio hue steps keep neighbouring labels far apart on the colour wheel.
            let hue = (f64::from(k) * 0.618_033_988_749_895).fract() * 6.0;
            let value = if k % 2 == 0 { 1.0 } else { 0.75 };
            hsv_full_saturation(hue, value)
        }
    }
}

/// Writes `path`: one PNG of (3 * width + 2 * [`PANEL_GAP`]) x height with, left to right, the
/// depth as grey (nearest valid depth white, farthest dark grey, 0 = no return black), the true
/// labels and the predicted labels coloured by [`label_colour`]. All slices are row-major,
/// `width * height` long.
pub fn label_overlay_png(
    path: impl AsRef<Path>,
    width: u32,
    height: u32,
    depth_mm: &[u16],
    truth: &[u8],
    pred: &[u8],
) -> Result<(), MetricsError> {
    let path = path.as_ref();
    let bad = |message: String| MetricsError::BadInput {
        path: path.to_path_buf(),
        message,
    };
    if width == 0 || height == 0 {
        return Err(bad(format!("overlay image size {width}x{height} is empty")));
    }
    let pixels = usize::try_from(u64::from(width) * u64::from(height))
        .map_err(|_| bad(format!("overlay image size {width}x{height} is too large")))?;
    for (what, len) in [
        ("depth", depth_mm.len()),
        ("true label", truth.len()),
        ("predicted label", pred.len()),
    ] {
        if len != pixels {
            return Err(bad(format!(
                "{what} image has {len} pixels, expected {pixels} ({width}x{height})"
            )));
        }
    }
    let out_width = width
        .checked_mul(3)
        .and_then(|w| w.checked_add(2 * PANEL_GAP))
        .ok_or_else(|| bad(format!("overlay of width {width} is too wide")))?;
    let (w, ow) = (width as usize, out_width as usize);
    let mut rgb = vec![255u8; ow * height as usize * 3];

    let (near, far) = depth_span(depth_mm);
    for row in 0..height as usize {
        let out_row = &mut rgb[row * ow * 3..(row + 1) * ow * 3];
        for col in 0..w {
            let i = row * w + col;
            let panels = [
                depth_grey(depth_mm[i], near, far),
                label_colour(truth[i]),
                label_colour(pred[i]),
            ];
            for (p, colour) in panels.iter().enumerate() {
                let x = p * (w + PANEL_GAP as usize) + col;
                out_row[x * 3..x * 3 + 3].copy_from_slice(colour);
            }
        }
    }
    write_rgb_png(path, out_width, height, &rgb)
}

/// The nearest and farthest non-zero depth, (0, 0) when there is none.
fn depth_span(depth_mm: &[u16]) -> (u16, u16) {
    depth_mm
        .iter()
        .copied()
        .filter(|&d| d > 0)
        .fold(None, |acc: Option<(u16, u16)>, d| match acc {
            None => Some((d, d)),
            Some((lo, hi)) => Some((lo.min(d), hi.max(d))),
        })
        .unwrap_or((0, 0))
}

/// Grey of one depth: 0 black; `near` 255 falling linearly to 48 at `far`.
fn depth_grey(d: u16, near: u16, far: u16) -> [u8; 3] {
    if d == 0 {
        return [0, 0, 0];
    }
    let span = f64::from(far.saturating_sub(near));
    let t = if span > 0.0 {
        (f64::from(d.saturating_sub(near)) / span).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let g = (255.0 - t * (255.0 - 48.0)).round() as u8;
    [g, g, g]
}

/// RGB of a fully saturated colour of `hue` in [0, 6) sextants and brightness `value` in [0, 1].
fn hsv_full_saturation(hue: f64, value: f64) -> [u8; 3] {
    let sextant = hue.floor();
    let f = hue - sextant;
    let v = value;
    let (q, t) = (v * (1.0 - f), v * f);
    let (r, g, b) = match sextant as u8 {
        0 => (v, t, 0.0),
        1 => (q, v, 0.0),
        2 => (0.0, v, t),
        3 => (0.0, q, v),
        4 => (t, 0.0, v),
        _ => (v, 0.0, q),
    };
    let byte = |c: f64| (c * 255.0).round().clamp(0.0, 255.0) as u8;
    [byte(r), byte(g), byte(b)]
}
