//! PNG charts drawn with plotters into an RGB buffer, text in the embedded DejaVu Sans: no
//! fontconfig, freetype or other system library is needed.

use std::fmt::Display;
use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::error::MetricsError;
use crate::font::{FAMILY, ensure_registered};
use crate::png_out::write_rgb_png;

/// Pixel size (width, height) of [`bar_chart`] images.
pub const BAR_CHART_SIZE: (u32, u32) = (1200, 600);

/// Pixel size (width, height) of [`line_chart`] images.
pub const LINE_CHART_SIZE: (u32, u32) = (1000, 600);

/// Series colours of line charts, used in order and then repeated.
const SERIES_COLOURS: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(23, 190, 207),
];

/// Colour of the bars of bar charts.
const BAR_COLOUR: RGBColor = RGBColor(31, 119, 180);

/// A vertical bar chart (e.g. F1 per part, AP per joint) written as a PNG of [`BAR_CHART_SIZE`].
///
/// One bar per label, its value written above it; a None or non-finite value draws no bar but an
/// "n/a" mark. Bars are clipped to `y_range`; a reversed `y_range` is swapped, an empty one
/// widened, a non-finite one replaced by 0..1. X labels are written vertically, in a font sized
/// so that 30 joint names fit side by side.
pub fn bar_chart(
    path: impl AsRef<Path>,
    title: &str,
    y_label: &str,
    labels: &[String],
    values: &[Option<f64>],
    y_range: (f64, f64),
) -> Result<(), MetricsError> {
    grouped_bar_chart(
        path,
        title,
        y_label,
        labels,
        &[(String::new(), values.to_vec())],
        y_range,
    )
}

/// A bar chart of several named series side by side per label (e.g. per-part F1 of two forests),
/// written as a PNG of [`BAR_CHART_SIZE`], with a legend when there is more than one series.
///
/// As [`bar_chart`], whose single series it draws in the same way; values are written above the
/// bars where the bars are wide enough for them. Every series must have one value per label.
pub fn grouped_bar_chart(
    path: impl AsRef<Path>,
    title: &str,
    y_label: &str,
    labels: &[String],
    series: &[(String, Vec<Option<f64>>)],
    y_range: (f64, f64),
) -> Result<(), MetricsError> {
    let path = path.as_ref();
    if let Some((name, values)) = series.iter().find(|(_, v)| v.len() != labels.len()) {
        let which = if name.is_empty() {
            String::new()
        } else {
            format!(" (series '{name}')")
        };
        return Err(MetricsError::BadInput {
            path: path.to_path_buf(),
            message: format!(
                "bar chart has {} labels but {} values{which}",
                labels.len(),
                values.len()
            ),
        });
    }
    let (lo, hi) = sane_range(y_range.0, y_range.1);
    let m = series.len().max(1);
    render(path, BAR_CHART_SIZE, |root| {
        let n = labels.len().max(1);
        let (width, _) = BAR_CHART_SIZE;
        // Each label gets `pitch` pixels; the vertical label font must fit in it.
        let pitch = f64::from(width - 120) / n as f64;
        let label_size = (pitch * 0.55).clamp(8.0, 16.0);
        let label_style = TextStyle::from((FAMILY, label_size).into_font())
            .transform(FontTransform::Rotate270)
            .pos(Pos::new(HPos::Right, VPos::Center));
        let mut longest = 0u32;
        for label in labels {
            let (w, _) = root.estimate_text_size(label, &label_style)?;
            longest = longest.max(w);
        }
        let x_area = (longest + 16).clamp(30, BAR_CHART_SIZE.1 / 2);

        let mut chart = ChartBuilder::on(root)
            .caption(title, (FAMILY, 24))
            .margin(12)
            .x_label_area_size(x_area)
            .y_label_area_size(70)
            .build_cartesian_2d(-0.5..(n as f64 - 0.5), lo..hi)?;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(0)
            .y_labels(11)
            .y_desc(y_label)
            .axis_desc_style((FAMILY, 16))
            .label_style((FAMILY, 13))
            .draw()?;

        let base = 0.0f64.clamp(lo, hi);
        // The bars of one label share 0.76 of its slot.
        let bar_w = 0.76 / m as f64;
        let text_size = label_size.min(12.0);
        // A value is written only where it fits above its bar: about 2.2 em for "0.85".
        let write_values = pitch * bar_w >= text_size * 2.2 || m == 1;
        let value_style = TextStyle::from((FAMILY, text_size).into_font())
            .pos(Pos::new(HPos::Center, VPos::Bottom));
        let na_style = TextStyle::from((FAMILY, text_size).into_font())
            .color(&RGBColor(128, 128, 128))
            .pos(Pos::new(HPos::Center, VPos::Bottom));
        for (k, (_, values)) in series.iter().enumerate() {
            let colour = if m == 1 {
                BAR_COLOUR
            } else {
                SERIES_COLOURS[k % SERIES_COLOURS.len()]
            };
            for (i, value) in values.iter().enumerate() {
                let left = i as f64 - 0.38 + k as f64 * bar_w;
                let centre = left + bar_w / 2.0;
                match value.filter(|v| v.is_finite()) {
                    Some(v) => {
                        let top = v.clamp(lo, hi);
                        chart.draw_series(std::iter::once(Rectangle::new(
                            [(left, base), (left + bar_w, top)],
                            colour.filled(),
                        )))?;
                        if write_values {
                            let (px, py) = chart.backend_coord(&(centre, top.max(base)));
                            root.draw(&Text::new(format!("{v:.2}"), (px, py - 2), &value_style))?;
                        }
                    }
                    None => {
                        let (px, py) = chart.backend_coord(&(centre, base));
                        let mark = if write_values { "n/a" } else { "-" };
                        root.draw(&Text::new(mark, (px, py - 2), &na_style))?;
                    }
                }
            }
        }
        for (i, label) in labels.iter().enumerate() {
            let (px, py) = chart.backend_coord(&(i as f64, lo));
            root.draw(&Text::new(label.as_str(), (px, py + 6), &label_style))?;
        }
        if m > 1 {
            // The legend: a swatch and the name of each series, top right, one per line.
            let legend_style =
                TextStyle::from((FAMILY, 14).into_font()).pos(Pos::new(HPos::Left, VPos::Center));
            let (right, top) = chart.backend_coord(&(n as f64 - 0.5, hi));
            let mut widest = 0u32;
            for (name, _) in series {
                widest = widest.max(root.estimate_text_size(name, &legend_style)?.0);
            }
            let x0 = right - widest as i32 - 40;
            for (k, (name, _)) in series.iter().enumerate() {
                let y = top + 14 + 20 * k as i32;
                let colour = SERIES_COLOURS[k % SERIES_COLOURS.len()];
                root.draw(&Rectangle::new(
                    [(x0, y - 6), (x0 + 14, y + 6)],
                    colour.filled(),
                ))?;
                root.draw(&Text::new(name.as_str(), (x0 + 20, y), &legend_style))?;
            }
        }
        Ok(())
    })
}

/// A line chart of one or more named series of (x, y) points (e.g. mAP against the distance
/// threshold) written as a PNG of [`LINE_CHART_SIZE`], with a legend.
///
/// Non-finite points are left out; a series of one point is drawn as a large dot, a mark. The
/// axes span the data; y starts at 0 when all y are
/// non-negative and ends at 1 when all y are in [0, 1]; with no data both axes are 0..1.
pub fn line_chart(
    path: impl AsRef<Path>,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[(String, Vec<(f64, f64)>)],
) -> Result<(), MetricsError> {
    let path = path.as_ref();
    let finite: Vec<(&str, Vec<(f64, f64)>)> = series
        .iter()
        .map(|(name, pts)| {
            let pts = pts
                .iter()
                .copied()
                .filter(|(x, y)| x.is_finite() && y.is_finite())
                .collect();
            (name.as_str(), pts)
        })
        .collect();
    let all = || finite.iter().flat_map(|(_, pts)| pts.iter().copied());
    let (x_min, x_max) = min_max(all().map(|p| p.0)).unwrap_or((0.0, 1.0));
    let (y_min, y_max) = min_max(all().map(|p| p.1)).unwrap_or((0.0, 1.0));
    let (x_lo, x_hi) = sane_range(x_min, x_max);
    let (y_lo, y_hi) = if y_min >= 0.0 && y_max <= 1.0 {
        (0.0, 1.0)
    } else {
        let lo = if y_min >= 0.0 { 0.0 } else { y_min };
        let pad = (y_max - lo) * 0.05;
        sane_range(lo, y_max + pad)
    };
    render(path, LINE_CHART_SIZE, |root| {
        let mut chart = ChartBuilder::on(root)
            .caption(title, (FAMILY, 24))
            .margin(16)
            .x_label_area_size(50)
            .y_label_area_size(70)
            .build_cartesian_2d(x_lo..x_hi, y_lo..y_hi)?;
        chart
            .configure_mesh()
            .x_labels(11)
            .y_labels(11)
            .x_desc(x_label)
            .y_desc(y_label)
            .axis_desc_style((FAMILY, 16))
            .label_style((FAMILY, 13))
            .draw()?;
        for (k, (name, pts)) in finite.iter().enumerate() {
            let colour = SERIES_COLOURS[k % SERIES_COLOURS.len()];
            chart
                .draw_series(LineSeries::new(pts.iter().copied(), colour.stroke_width(2)))?
                .label(*name)
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
                });
            // A series of one point is a mark (e.g. a chosen value): a large dot.
            let radius = if pts.len() == 1 { 8 } else { 3 };
            chart.draw_series(pts.iter().map(|&p| Circle::new(p, radius, colour.filled())))?;
        }
        if !finite.is_empty() {
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::LowerRight)
                .label_font((FAMILY, 14))
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .draw()?;
        }
        Ok(())
    })
}

/// Draws into a white RGB buffer of `size` with `draw`, then writes it to `path` as a PNG.
fn render<F>(path: &Path, size: (u32, u32), draw: F) -> Result<(), MetricsError>
where
    F: FnOnce(
        &DrawingArea<BitMapBackend<'_>, Shift>,
    ) -> Result<
        (),
        DrawingAreaErrorKind<<BitMapBackend<'static> as DrawingBackend>::ErrorType>,
    >,
{
    if !ensure_registered() {
        return Err(draw_failed(path, "the embedded font could not be parsed"));
    }
    let (width, height) = size;
    let mut buf = vec![0u8; width as usize * height as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut buf, size).into_drawing_area();
        root.fill(&WHITE).map_err(|e| draw_failed(path, e))?;
        draw(&root).map_err(|e| draw_failed(path, e))?;
        root.present().map_err(|e| draw_failed(path, e))?;
    }
    write_rgb_png(path, width, height, &buf)
}

/// A [`MetricsError::Draw`] naming `path`.
fn draw_failed(path: &Path, e: impl Display) -> MetricsError {
    MetricsError::Draw {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

/// The smallest and largest of `values`, None when empty.
fn min_max(values: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    values.fold(None, |acc, v| match acc {
        None => Some((v, v)),
        Some((lo, hi)) => Some((lo.min(v), hi.max(v))),
    })
}

/// A drawable axis range: a non-finite end or span gives 0..1, a reversed range is swapped, an
/// empty one widened by 0.5 each side.
fn sane_range(lo: f64, hi: f64) -> (f64, f64) {
    if !(hi - lo).is_finite() {
        return (0.0, 1.0);
    }
    let (lo, hi) = if lo <= hi { (lo, hi) } else { (hi, lo) };
    if hi - lo > f64::EPSILON * lo.abs().max(1.0) {
        (lo, hi)
    } else {
        (lo - 0.5, hi + 0.5)
    }
}
