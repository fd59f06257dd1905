//! PNG encoding and decoding of depth (16-bit gray) and label (8-bit gray) images.

use std::io::Cursor;
use std::path::Path;

use crate::error::DatasetError;

/// Encodes a grayscale image with fixed, deterministic settings (no metadata chunks).
pub(crate) fn encode_gray(
    what: &'static str,
    width: u32,
    height: u32,
    depth: png::BitDepth,
    data: &[u8],
) -> Result<Vec<u8>, DatasetError> {
    let err = |e: png::EncodingError| DatasetError::Encode {
        what,
        message: e.to_string(),
    };
    if width == 0 || height == 0 {
        return Err(DatasetError::Encode {
            what,
            message: format!("image size {width}x{height} is empty"),
        });
    }
    let mut out = Vec::with_capacity(data.len() / 2 + 1024);
    let mut enc = png::Encoder::new(&mut out, width, height);
    enc.set_color(png::ColorType::Grayscale);
    enc.set_depth(depth);
    enc.set_deflate_compression(png::DeflateCompression::FdeflateUltraFast);
    enc.set_filter(png::Filter::Adaptive);
    let mut writer = enc.write_header().map_err(err)?;
    writer.write_image_data(data).map_err(err)?;
    writer.finish().map_err(err)?;
    Ok(out)
}

/// Decodes a grayscale PNG of the given bit depth and size; returns the raw sample bytes (big-endian for 16-bit).
pub(crate) fn decode_gray(
    path: &Path,
    bytes: &[u8],
    depth: png::BitDepth,
    expected: &'static str,
    width: u32,
    height: u32,
) -> Result<Vec<u8>, DatasetError> {
    let corrupt = |e: png::DecodingError| DatasetError::CorruptPng {
        path: path.to_path_buf(),
        message: e.to_string(),
    };
    let decoder = png::Decoder::new(Cursor::new(bytes));
    let mut reader = decoder.read_info().map_err(corrupt)?;
    let info = reader.info();
    let (found_width, found_height) = (info.width, info.height);
    if info.color_type != png::ColorType::Grayscale || info.bit_depth != depth {
        return Err(DatasetError::PngFormat {
            path: path.to_path_buf(),
            expected,
            found: format!("{}-bit {:?}", info.bit_depth as u8, info.color_type),
        });
    }
    if (found_width, found_height) != (width, height) {
        return Err(DatasetError::ImageSize {
            path: path.to_path_buf(),
            width,
            height,
            found_width,
            found_height,
        });
    }
    let size = reader
        .output_buffer_size()
        .ok_or_else(|| DatasetError::CorruptPng {
            path: path.to_path_buf(),
            message: "image too large".to_string(),
        })?;
    let mut buf = vec![0u8; size];
    let out = reader.next_frame(&mut buf).map_err(corrupt)?;
    reader.finish().map_err(corrupt)?;
    buf.truncate(out.buffer_size());
    let samples = usize::try_from(u64::from(width) * u64::from(height)).unwrap_or(usize::MAX);
    let want = samples.saturating_mul(depth as usize / 8);
    if buf.len() != want {
        return Err(DatasetError::CorruptPng {
            path: path.to_path_buf(),
            message: format!("decoded {} bytes, expected {want}", buf.len()),
        });
    }
    Ok(buf)
}
