//! The structured-light sensor model (Kinect v1 / Asus Xtion), after the paper's authors' simulator:
//! projector shadows, disparity quantised to 1/8 px before and after filtering, 9 x 9 block-matching
//! validity on a dot pattern (with the smoothing that block matching brings), Gaussian disparity
//! noise, Perlin noise on depth, and a valid range. Each effect can be switched off on its own;
//! [`SensorModel::ideal`] switches all off and gives the exact rendered depth.

use armpose_robot::label;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::noise::{gaussian, hash3, unit};
use crate::raster::DepthImage;
use armpose_robot::Intrinsics;

/// Block-matching validity: a pixel is kept when more than `min_fraction` of the dots of the
/// projected pattern in its window see a consistent disparity; its disparity becomes their mean.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BlockMatching {
    /// Window side in pixels (odd).
    pub window: u32,
    /// Fraction of the window's dots that must be valid and consistent.
    pub min_fraction: f64,
    /// Fraction of pixels that carry a pattern dot.
    pub dot_density: f64,
    /// Largest disparity difference (px) between a dot and the centre that counts as consistent.
    pub consistency_px: f64,
}

/// Smooth noise on depth: amplitude grows with z^2 like the sensor's depth resolution.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PerlinNoise {
    /// Peak amplitude at 1 m, metres.
    pub amplitude_m_at_1m: f64,
    /// Feature size in pixels.
    pub scale_px: f64,
}

/// The sensor model's parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SensorModel {
    /// Camera-to-projector offset along the camera's +x axis, metres.
    pub baseline_m: f64,
    /// Pixels that the projector cannot see return nothing.
    pub shadows: bool,
    /// Disparity quantisation step in pixels (1/8 on the Kinect), applied before and after filtering.
    pub quantization_px: Option<f64>,
    pub block_matching: Option<BlockMatching>,
    /// Standard deviation of Gaussian disparity noise, pixels (0 = off).
    pub disparity_noise_px: f64,
    pub perlin: Option<PerlinNoise>,
    /// Valid depth range, metres; outside it the sensor returns nothing.
    pub range_m: Option<(f64, f64)>,
}

impl SensorModel {
    /// The Kinect / Xtion model with the paper's simulator's parameters.
    pub fn kinect() -> Self {
        SensorModel {
            baseline_m: 0.075,
            shadows: true,
            quantization_px: Some(0.125),
            block_matching: Some(BlockMatching {
                window: 9,
                min_fraction: 2.0 / 3.0,
                dot_density: 0.15,
                consistency_px: 1.0,
            }),
            disparity_noise_px: 0.15,
            perlin: Some(PerlinNoise {
                amplitude_m_at_1m: 0.002,
                scale_px: 24.0,
            }),
            range_m: Some((0.5, 3.0)),
        }
    }

    /// Every effect off: the exact rendered depth.
    pub fn ideal() -> Self {
        SensorModel {
            baseline_m: 0.075,
            shadows: false,
            quantization_px: None,
            block_matching: None,
            disparity_noise_px: 0.0,
            perlin: None,
            range_m: None,
        }
    }

    /// The far end of the valid range (the forest's d_max must not be nearer).
    pub fn far_m(&self) -> Option<f64> {
        self.range_m.map(|r| r.1)
    }

    /// Columns the projector image needs left of the camera's to cover every point nearer than
    /// `z_min` (the largest disparity).
    pub fn projector_margin(&self, intr: &Intrinsics, z_min: f64) -> u32 {
        (intr.fx * self.baseline_m.abs() / z_min).ceil() as u32 + 2
    }

    /// The projector's intrinsics: the camera's, widened by `margin` columns on the side the
    /// disparity shifts points to.
    pub fn projector_intrinsics(&self, intr: &Intrinsics, margin: u32) -> Intrinsics {
        let mut p = *intr;
        p.width += margin;
        if self.baseline_m >= 0.0 {
            p.cx += margin as f64;
        }
        p
    }

    /// Applies the model to an ideal rendering. `projector` is the depth rendered from the
    /// projector (camera pose moved by the baseline along x, [`Self::projector_intrinsics`]),
    /// needed when shadows are on. `seed` and `frame` select the noise.
    pub fn apply(
        &self,
        img: &mut DepthImage,
        projector: Option<(&[f32], &Intrinsics)>,
        intr: &Intrinsics,
        seed: u64,
        frame: u64,
    ) {
        let (w, h) = (img.width as usize, img.height as usize);
        if self.shadows
            && let Some((pdepth, pintr)) = projector
        {
            self.cast_shadows(img, pdepth, pintr, intr);
        }
        let fb = intr.fx * self.baseline_m.abs();
        let needs_disparity = self.quantization_px.is_some()
            || self.block_matching.is_some()
            || self.disparity_noise_px > 0.0;
        if needs_disparity && fb > 0.0 {
            let q = self.quantization_px;
            let quant = |d: f64| match q {
                Some(s) => (d / s).round() * s,
                None => d,
            };
            // Depth to disparity, quantised.
            let mut disp: Vec<f64> = img
                .depth
                .iter()
                .map(|&z| if z > 0.0 { quant(fb / z as f64) } else { 0.0 })
                .collect();
            if let Some(bm) = &self.block_matching {
                disp = block_match(&disp, w, h, bm);
            }
            let sigma = self.disparity_noise_px;
            img.depth
                .par_chunks_mut(w)
                .zip(disp.par_chunks(w))
                .enumerate()
                .for_each(|(v, (zrow, drow))| {
                    for (u, (z, &d)) in zrow.iter_mut().zip(drow).enumerate() {
                        if d <= 0.0 {
                            *z = 0.0;
                            continue;
                        }
                        let mut d = d;
                        if sigma > 0.0 {
                            d += sigma * gaussian(seed, frame, (v * w + u) as u64);
                        }
                        let d = quant(d);
                        *z = if d > 0.0 { (fb / d) as f32 } else { 0.0 };
                    }
                });
        }
        if let Some(p) = &self.perlin {
            use noise::NoiseFn;
            let perlin = noise::Perlin::new(hash3(seed, frame, 0x9e11) as u32);
            let inv = 1.0 / p.scale_px.max(1e-6);
            img.depth
                .par_chunks_mut(w)
                .enumerate()
                .for_each(|(v, zrow)| {
                    for (u, z) in zrow.iter_mut().enumerate() {
                        if *z > 0.0 {
                            let n = perlin.get([u as f64 * inv, v as f64 * inv]);
                            let zz = *z as f64;
                            *z = (zz + p.amplitude_m_at_1m * zz * zz * n) as f32;
                        }
                    }
                });
        }
        if let Some((near, far)) = self.range_m {
            for z in img.depth.iter_mut() {
                if (*z as f64) < near || (*z as f64) > far {
                    *z = 0.0;
                }
            }
        }
        for (z, l) in img.depth.iter_mut().zip(img.labels.iter_mut()) {
            if *z <= 0.0 || !z.is_finite() {
                *z = 0.0;
                *l = label::NO_RETURN;
            }
        }
    }

    /// Removes the points that the projector does not see: a point is lit when the projector's
    /// nearest surface along its ray is the point itself (within 2 % of the depth).
    fn cast_shadows(
        &self,
        img: &mut DepthImage,
        pdepth: &[f32],
        pintr: &Intrinsics,
        intr: &Intrinsics,
    ) {
        let (w, pw) = (img.width as usize, pintr.width as usize);
        let fb = intr.fx * self.baseline_m;
        let shift = pintr.cx - intr.cx;
        img.depth
            .par_chunks_mut(w)
            .enumerate()
            .for_each(|(v, zrow)| {
                let prow = &pdepth[v * pw..(v + 1) * pw];
                for (u, z) in zrow.iter_mut().enumerate() {
                    if *z <= 0.0 {
                        continue;
                    }
                    let zf = *z as f64;
                    // The projector sits at +baseline along x: the point moves left by f b / z.
                    let up = u as f64 - fb / zf + shift;
                    let (a, b) = (up.floor(), up.ceil());
                    let tol = 0.02 * zf;
                    let lit_at = |c: f64| {
                        if c < 0.0 || c >= pw as f64 {
                            return false;
                        }
                        let pd = prow[c as usize] as f64;
                        pd <= 0.0 || pd >= zf - tol
                    };
                    if !(lit_at(a) || lit_at(b)) {
                        *z = 0.0;
                    }
                }
            });
    }
}

/// Whether pixel (u, v) carries a dot of the fixed projected pattern.
fn is_dot(u: usize, v: usize, density: f64) -> bool {
    unit(hash3(0x00D0_7DA7, u as u64, v as u64)) < density
}

/// Block-matching validity and smoothing over the dot pattern.
fn block_match(disp: &[f64], w: usize, h: usize, bm: &BlockMatching) -> Vec<f64> {
    let r = (bm.window / 2) as isize;
    // Dot columns per row, and per row a prefix count for fast window look-ups.
    let dots: Vec<Vec<u32>> = (0..h)
        .map(|v| {
            (0..w)
                .filter(|&u| is_dot(u, v, bm.dot_density))
                .map(|u| u as u32)
                .collect()
        })
        .collect();
    let mut out = vec![0f64; w * h];
    out.par_chunks_mut(w).enumerate().for_each(|(v, orow)| {
        for (u, o) in orow.iter_mut().enumerate() {
            let d0 = disp[v * w + u];
            if d0 <= 0.0 {
                continue;
            }
            let (mut total, mut good, mut sum) = (0u32, 0u32, 0f64);
            for dv in -r..=r {
                let vv = v as isize + dv;
                if vv < 0 || vv >= h as isize {
                    continue;
                }
                let row = &dots[vv as usize];
                let lo = (u as isize - r).max(0) as u32;
                let hi = (u as isize + r).min(w as isize - 1) as u32;
                let start = row.partition_point(|&c| c < lo);
                for &c in row[start..].iter().take_while(|&&c| c <= hi) {
                    total += 1;
                    let d = disp[vv as usize * w + c as usize];
                    if d > 0.0 && (d - d0).abs() <= bm.consistency_px {
                        good += 1;
                        sum += d;
                    }
                }
            }
            if total > 0 && (good as f64) > bm.min_fraction * total as f64 {
                *o = sum / good as f64;
            }
        }
    });
    out
}
