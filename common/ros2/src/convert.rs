//! Between ROS 2 messages and armpose's own data: depth images (`16UC1` millimetres or `32FC1`
//! metres) to millimetres, a `CameraInfo` to the camera's [`Intrinsics`] and back.

use armpose_robot::Intrinsics;

use crate::msg::{CameraInfo, Header, Image, RegionOfInterest};

/// Why a depth image or camera info cannot be used; the caller names the topic.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConvertError {
    #[error("depth encoding {0:?} is not read (16UC1 or mono16 in millimetres, 32FC1 in metres)")]
    Encoding(String),
    #[error("a {width}x{height} {encoding} image with step {step} needs {need} bytes, has {have}")]
    Size {
        width: u32,
        height: u32,
        encoding: String,
        step: u32,
        need: u64,
        have: usize,
    },
    #[error(
        "distortion model {model:?} with coefficients {coefficients:?}: armpose reads rectified \
         depth only (undistorting depth would blend depths across object edges); record the \
         driver's rectified or registered depth topic, whose camera info has zero distortion"
    )]
    Distorted {
        model: String,
        coefficients: Vec<f64>,
    },
    #[error("binning {x}x{y} or a region of interest is not read (record the full image)")]
    Binned { x: u32, y: u32 },
    #[error("the camera matrix K {k:?} is not a pinhole camera's (fx, fy > 0, finite)")]
    Matrix { k: [f64; 9] },
}

/// The depth of an image in millimetres (0: no return), row after row. `32FC1` metres that are
/// not finite, not positive or beyond 65.535 m read as 0.
pub fn depth_mm(img: &Image) -> Result<Vec<u16>, ConvertError> {
    let bytes_per_px = match img.encoding.as_str() {
        "16UC1" | "mono16" => 2,
        "32FC1" => 4,
        other => return Err(ConvertError::Encoding(other.to_string())),
    };
    let (w, h, step) = (img.width as usize, img.height as usize, img.step as usize);
    let need = if h == 0 {
        0
    } else {
        (h - 1) * step + w * bytes_per_px
    };
    if step < w * bytes_per_px || img.data.len() < need {
        return Err(ConvertError::Size {
            width: img.width,
            height: img.height,
            encoding: img.encoding.clone(),
            step: img.step,
            need: need as u64,
            have: img.data.len(),
        });
    }
    let big = img.is_bigendian != 0;
    let mut out = Vec::with_capacity(w * h);
    for row in img.data.chunks(step.max(1)).take(h) {
        let px = row[..w * bytes_per_px].chunks_exact(bytes_per_px);
        if bytes_per_px == 2 {
            out.extend(px.map(|b| {
                let b = [b[0], b[1]];
                if big {
                    u16::from_be_bytes(b)
                } else {
                    u16::from_le_bytes(b)
                }
            }));
        } else {
            out.extend(px.map(|b| {
                let b = [b[0], b[1], b[2], b[3]];
                let m = if big {
                    f32::from_be_bytes(b)
                } else {
                    f32::from_le_bytes(b)
                };
                let mm = (m as f64 * 1000.0).round();
                if mm.is_finite() && mm > 0.0 && mm <= 65535.0 {
                    mm as u16
                } else {
                    0
                }
            }));
        }
    }
    Ok(out)
}

/// A `16UC1` image (millimetres, little-endian) of `depth_mm`, `width` pixels a row.
pub fn depth_image(header: Header, width: u32, height: u32, depth_mm: &[u16]) -> Image {
    let mut data = Vec::with_capacity(depth_mm.len() * 2);
    for d in depth_mm {
        data.extend_from_slice(&d.to_le_bytes());
    }
    Image {
        header,
        height,
        width,
        encoding: "16UC1".into(),
        is_bigendian: 0,
        step: width * 2,
        data,
    }
}

/// An 8-bit image of `encoding` (`mono8`: one byte a pixel, `rgb8`: three).
pub fn byte_image(header: Header, width: u32, height: u32, encoding: &str, data: Vec<u8>) -> Image {
    let channels = if encoding == "rgb8" { 3 } else { 1 };
    Image {
        header,
        height,
        width,
        encoding: encoding.into(),
        is_bigendian: 0,
        step: width * channels,
        data,
    }
}

/// The camera of a `CameraInfo`: its size and K matrix. Refused: non-zero distortion, binning or
/// a region of interest, a K that is no pinhole camera's.
pub fn intrinsics(info: &CameraInfo) -> Result<Intrinsics, ConvertError> {
    if info.d.iter().any(|&c| c != 0.0) {
        return Err(ConvertError::Distorted {
            model: info.distortion_model.clone(),
            coefficients: info.d.clone(),
        });
    }
    let roi = &info.roi;
    let full_roi = (roi.width == 0 && roi.height == 0)
        || (roi.x_offset == 0
            && roi.y_offset == 0
            && roi.width == info.width
            && roi.height == info.height);
    if info.binning_x > 1 || info.binning_y > 1 || !full_roi {
        return Err(ConvertError::Binned {
            x: info.binning_x,
            y: info.binning_y,
        });
    }
    let k = info.k;
    let (fx, fy, cx, cy) = (k[0], k[4], k[2], k[5]);
    let finite = [fx, fy, cx, cy].iter().all(|v| v.is_finite());
    if !(finite && fx > 0.0 && fy > 0.0) {
        return Err(ConvertError::Matrix { k });
    }
    Ok(Intrinsics {
        width: info.width,
        height: info.height,
        fx,
        fy,
        cx,
        cy,
    })
}

/// The `CameraInfo` of a rectified pinhole camera (no distortion, identity R, P = [K | 0]).
pub fn camera_info(header: Header, c: &Intrinsics) -> CameraInfo {
    CameraInfo {
        header,
        height: c.height,
        width: c.width,
        distortion_model: "plumb_bob".into(),
        d: vec![0.0; 5],
        k: [c.fx, 0.0, c.cx, 0.0, c.fy, c.cy, 0.0, 0.0, 1.0],
        r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: [
            c.fx, 0.0, c.cx, 0.0, 0.0, c.fy, c.cy, 0.0, 0.0, 0.0, 1.0, 0.0,
        ],
        binning_x: 0,
        binning_y: 0,
        roi: RegionOfInterest::default(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn image(encoding: &str, width: u32, height: u32, step: u32, data: Vec<u8>) -> Image {
        Image {
            encoding: encoding.into(),
            width,
            height,
            step,
            data,
            ..Default::default()
        }
    }

    #[test]
    fn metres_and_millimetres_read_as_millimetres_with_padding_rows() {
        // 2 x 2 16UC1 with two bytes of padding per row.
        let mut data = Vec::new();
        for row in [[1000u16, 0], [65535, 7]] {
            for d in row {
                data.extend_from_slice(&d.to_le_bytes());
            }
            data.extend_from_slice(&[9, 9]);
        }
        let mm = depth_mm(&image("16UC1", 2, 2, 6, data)).unwrap();
        assert_eq!(mm, vec![1000, 0, 65535, 7]);
        let mut data = Vec::new();
        for m in [1.2345f32, f32::NAN, 0.0, -1.0, 70.0, f32::INFINITY] {
            data.extend_from_slice(&m.to_le_bytes());
        }
        let mm = depth_mm(&image("32FC1", 3, 2, 12, data)).unwrap();
        assert_eq!(mm, vec![1235, 0, 0, 0, 0, 0]);
        let mut be = image("16UC1", 1, 1, 2, 1000u16.to_be_bytes().to_vec());
        be.is_bigendian = 1;
        assert_eq!(depth_mm(&be).unwrap(), vec![1000]);
        assert_eq!(
            depth_mm(&image("rgb8", 1, 1, 3, vec![0; 3])).unwrap_err(),
            ConvertError::Encoding("rgb8".into())
        );
        assert!(matches!(
            depth_mm(&image("16UC1", 2, 2, 4, vec![0; 7])).unwrap_err(),
            ConvertError::Size { need: 8, .. }
        ));
        let round = depth_image(Header::default(), 2, 1, &[5, 6]);
        assert_eq!(depth_mm(&round).unwrap(), vec![5, 6]);
    }

    #[test]
    fn a_camera_info_is_the_camera_unless_distorted_or_binned() {
        let c = Intrinsics::xtion();
        let info = camera_info(Header::default(), &c);
        assert_eq!(intrinsics(&info).unwrap(), c);
        let mut distorted = info.clone();
        distorted.d[0] = 0.1;
        let e = intrinsics(&distorted).unwrap_err().to_string();
        assert!(e.contains("plumb_bob") && e.contains("rectified"), "{e}");
        let mut binned = info.clone();
        binned.binning_x = 2;
        assert!(intrinsics(&binned).is_err());
        let mut empty = info.clone();
        empty.k = [0.0; 9];
        assert!(intrinsics(&empty).is_err());
    }
}
