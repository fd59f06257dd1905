//! The depth feature phi(I, x) = I(x + du) - I(x + dv), probes in pixels inside a fixed window,
//! optionally scaled by 1 m / depth(x) as in Shotton et al. (the paper drops the normalisation).

use serde::{Deserialize, Serialize};

use crate::depth::DepthView;

/// Parameters shared by training and inference; stored in the model file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FeatureParams {
    /// Largest probe offset per axis, pixels (at 1 m when normalised).
    pub window_px: i16,
    /// Scale probe offsets by 1 m / depth(x) (Shotton et al.); off in the paper.
    pub normalize: bool,
    /// What invalid and outside pixels read, millimetres (3 m in the paper; never nearer than the
    /// sensor's far range).
    pub d_max_mm: u16,
}

impl Default for FeatureParams {
    fn default() -> Self {
        FeatureParams {
            window_px: 60,
            normalize: false,
            d_max_mm: 3000,
        }
    }
}

/// Two probe offsets, (dx, dy) each, pixels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Probe {
    pub du: [i16; 2],
    pub dv: [i16; 2],
}

impl Probe {
    /// The feature at pixel (x, y) of a training image, in millimetres.
    #[inline(always)]
    pub fn eval(&self, img: &DepthView, x: i32, y: i32, params: &FeatureParams) -> i32 {
        let d_max = params.d_max_mm;
        let (du, dv) = if params.normalize {
            let dx = img.read(x, y, d_max).max(1) as i32;
            let s = |o: i16| (o as i32 * 1000 + dx / 2) / dx;
            (
                [s(self.du[0]), s(self.du[1])],
                [s(self.dv[0]), s(self.dv[1])],
            )
        } else {
            (
                [self.du[0] as i32, self.du[1] as i32],
                [self.dv[0] as i32, self.dv[1] as i32],
            )
        };
        img.read(x + du[0], y + du[1], d_max) as i32 - img.read(x + dv[0], y + dv[1], d_max) as i32
    }
}
