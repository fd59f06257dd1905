//! Writing 8-bit RGB PNG files with fixed, deterministic settings.

use std::path::Path;

use crate::error::MetricsError;

/// Encodes `rgb` (row-major, 3 bytes a pixel) as a PNG and writes it to `path`.
pub(crate) fn write_rgb_png(
    path: &Path,
    width: u32,
    height: u32,
    rgb: &[u8],
) -> Result<(), MetricsError> {
    let expected = u64::from(width) * u64::from(height) * 3;
    if width == 0 || height == 0 || rgb.len() as u64 != expected {
        return Err(MetricsError::BadInput {
            path: path.to_path_buf(),
            message: format!(
                "RGB image {width}x{height} needs {expected} bytes, got {} (and must not be empty)",
                rgb.len()
            ),
        });
    }
    let encode = |e: png::EncodingError| MetricsError::Encode {
        path: path.to_path_buf(),
        message: e.to_string(),
    };
    let mut out = Vec::with_capacity(rgb.len() / 4 + 1024);
    let mut enc = png::Encoder::new(&mut out, width, height);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    enc.set_filter(png::Filter::Adaptive);
    let mut writer = enc.write_header().map_err(encode)?;
    writer.write_image_data(rgb).map_err(encode)?;
    writer.finish().map_err(encode)?;
    std::fs::write(path, &out).map_err(|source| MetricsError::Io {
        path: path.to_path_buf(),
        source,
    })
}
