//! Plausibility checks of what arrives on the wire, before a stage computes on it: a frame that
//! fails is skipped with the kind of problem, which the runner counts and logs per kind.

use armpose_messages::DepthHeader;
use armpose_robot::Intrinsics;

/// The widest or tallest depth frame taken, pixels.
pub const MAX_SIDE: u32 = 8192;
/// The narrowest or lowest depth frame taken, pixels.
pub const MIN_SIDE: u32 = 8;
/// The most one side of a frame may exceed the other (a 4:1 strip at most).
pub const MAX_ASPECT: u32 = 4;

/// Why a depth frame cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DepthProblem {
    #[error("{values} depth values for a {width}x{height} frame")]
    WrongLength {
        values: usize,
        width: u32,
        height: u32,
    },
    #[error(
        "a {width}x{height} frame is no camera image ({MIN_SIDE} to {MAX_SIDE} pixels a side, \
         at most {MAX_ASPECT}:1)"
    )]
    Size { width: u32, height: u32 },
    #[error("implausible intrinsics fx {fx} fy {fy} cx {cx} cy {cy} for a {width}x{height} frame")]
    Intrinsics {
        fx: f64,
        fy: f64,
        cx: f64,
        cy: f64,
        width: u32,
        height: u32,
    },
    #[error(
        "a frame of the camera {frame}, but the forest was trained for {trained}: train a forest \
         for this camera (armpose synth --intrinsics W H FX FY CX CY, then armpose train)"
    )]
    Camera {
        frame: Box<Intrinsics>,
        trained: Box<Intrinsics>,
    },
}

impl DepthProblem {
    /// The kind of problem, for counting and rate-limited logging.
    pub fn kind(&self) -> &'static str {
        match self {
            DepthProblem::WrongLength { .. } => "depth length",
            DepthProblem::Size { .. } => "frame size",
            DepthProblem::Intrinsics { .. } => "intrinsics",
            DepthProblem::Camera { .. } => "camera",
        }
    }
}

/// Checks a depth frame's header against its `values` depth values: the size is a camera's, the
/// values fill it, the intrinsics are finite and fit it (focal lengths 0.1 to 10 times the width
/// and within 2:1 of each other, the principal point inside the image).
pub fn check_depth(h: &DepthHeader, values: usize) -> Result<(), DepthProblem> {
    let (w, ht) = (h.width, h.height);
    if w as usize * ht as usize != values {
        return Err(DepthProblem::WrongLength {
            values,
            width: w,
            height: ht,
        });
    }
    let side = MIN_SIDE..=MAX_SIDE;
    if !side.contains(&w) || !side.contains(&ht) || w > MAX_ASPECT * ht || ht > MAX_ASPECT * w {
        return Err(DepthProblem::Size {
            width: w,
            height: ht,
        });
    }
    let (fx, fy, cx, cy) = (h.fx, h.fy, h.cx, h.cy);
    let (wf, hf) = (f64::from(w), f64::from(ht));
    let focal = |f: f64| f.is_finite() && f >= 0.1 * wf && f <= 10.0 * wf;
    let plausible = focal(fx)
        && focal(fy)
        && fx <= 2.0 * fy
        && fy <= 2.0 * fx
        && cx.is_finite()
        && cy.is_finite()
        && (0.0..=wf).contains(&cx)
        && (0.0..=hf).contains(&cy);
    if !plausible {
        return Err(DepthProblem::Intrinsics {
            fx,
            fy,
            cx,
            cy,
            width: w,
            height: ht,
        });
    }
    Ok(())
}

/// Checks that a depth frame comes from the camera a forest was trained for (`trained`; `None`:
/// not known, any camera passes): its features are scaled for that focal length.
pub fn check_camera(h: &DepthHeader, trained: Option<&Intrinsics>) -> Result<(), DepthProblem> {
    let frame = crate::frames::camera_of(h);
    match trained {
        Some(t) if !t.same_camera(&frame) => Err(DepthProblem::Camera {
            frame: Box::new(frame),
            trained: Box::new(*t),
        }),
        _ => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn header(width: u32, height: u32, fx: f64, fy: f64, cx: f64, cy: f64) -> DepthHeader {
        DepthHeader {
            width,
            height,
            fx,
            fy,
            cx,
            cy,
            ..Default::default()
        }
    }

    #[test]
    fn a_frame_of_another_camera_than_the_forests_names_both() {
        let trained = Intrinsics::xtion();
        let same = header(640, 480, 580.0, 580.0, 320.0, 240.0);
        assert_eq!(check_camera(&same, Some(&trained)), Ok(()));
        assert_eq!(check_camera(&same, None), Ok(()));
        let big = header(1280, 960, 1160.0, 1160.0, 640.0, 480.0);
        let e = check_camera(&big, Some(&trained)).unwrap_err();
        assert_eq!(e.kind(), "camera");
        let text = e.to_string();
        assert!(text.contains("1280x960 px, fx 1160") && text.contains("640x480 px, fx 580"));
        let other_lens = header(640, 480, 525.0, 525.0, 320.0, 240.0);
        assert!(check_camera(&other_lens, Some(&trained)).is_err());
    }

    #[test]
    fn a_camera_frame_passes_and_each_kind_of_problem_is_named() {
        let xtion = header(640, 480, 570.3, 570.3, 319.5, 239.5);
        assert_eq!(check_depth(&xtion, 640 * 480), Ok(()));
        let big = header(1280, 960, 1140.6, 1140.6, 639.5, 479.5);
        assert_eq!(check_depth(&big, 1280 * 960), Ok(()));
        let kind = |h: &DepthHeader, n| check_depth(h, n).unwrap_err().kind();
        assert_eq!(kind(&xtion, 640 * 479), "depth length");
        // One row of 307200 pixels: the values fill it, but it is no camera's image.
        let strip = header(307_200, 1, 570.3, 570.3, 319.5, 0.5);
        assert_eq!(kind(&strip, 307_200), "frame size");
        assert_eq!(kind(&header(4, 4, 3.0, 3.0, 2.0, 2.0), 16), "frame size");
        for bad in [
            header(640, 480, f64::NAN, 570.3, 319.5, 239.5),
            header(640, 480, 570.3, 0.0, 319.5, 239.5),
            header(640, 480, 570.3, 570.3, -1.0, 239.5),
            header(640, 480, 570.3, 570.3, 319.5, 1e9),
            header(640, 480, 1e6, 1e6, 319.5, 239.5),
            header(640, 480, 570.3, 100.0, 319.5, 239.5),
        ] {
            assert_eq!(kind(&bad, 640 * 480), "intrinsics", "{bad:?}");
        }
    }
}
