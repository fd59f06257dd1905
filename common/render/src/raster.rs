//! The z-buffer rasteriser: triangles into a depth and label image, banded rows in parallel.

use nalgebra::{Isometry3, Matrix3, Vector3};
use rayon::prelude::*;

use crate::scene::RenderScene;
use armpose_robot::Intrinsics;

/// A rendered image: depth as z along the optical axis in metres (0 = nothing), and labels.
#[derive(Debug, Clone, PartialEq)]
pub struct DepthImage {
    pub width: u32,
    pub height: u32,
    /// Row-major z in metres; 0 where nothing was hit or the sensor returned nothing.
    pub depth: Vec<f32>,
    /// Row-major label per pixel (see `armpose_robot::label`).
    pub labels: Vec<u8>,
}

impl DepthImage {
    /// An image with nothing in it.
    pub fn empty(width: u32, height: u32) -> Self {
        let n = width as usize * height as usize;
        DepthImage {
            width,
            height,
            depth: vec![0.0; n],
            labels: vec![0; n],
        }
    }

    /// Depth in millimetres for a 16-bit image (0 = no return; saturates at 65535 mm).
    pub fn depth_mm(&self) -> Vec<u16> {
        self.depth
            .iter()
            .map(|&z| {
                if z > 0.0 {
                    (z * 1000.0).round().min(65535.0) as u16
                } else {
                    0
                }
            })
            .collect()
    }

    /// Depth at pixel (u, v).
    pub fn at(&self, u: u32, v: u32) -> f32 {
        self.depth[(v * self.width + u) as usize]
    }

    /// Label at pixel (u, v).
    pub fn label_at(&self, u: u32, v: u32) -> u8 {
        self.labels[(v * self.width + u) as usize]
    }
}

/// A triangle set up in screen space: three edge functions and the plane of 1/z.
#[derive(Clone, Copy)]
struct Tri {
    /// Edge functions `a x + b y + c >= 0` inside.
    edges: [[f32; 3]; 3],
    /// 1/z = a x + b y + c.
    inv_z: [f32; 3],
    y0: u32,
    y1: u32,
    x0: f32,
    x1: f32,
    label: u8,
}

/// Rasterises a [`RenderScene`] for one camera.
#[derive(Debug, Clone)]
pub struct Rasterizer {
    pub intrinsics: Intrinsics,
    /// Near clipping distance, metres.
    pub near: f64,
    /// Rows per band (the unit of parallel work).
    pub band_rows: u32,
}

impl Rasterizer {
    /// A rasteriser for these intrinsics.
    pub fn new(intrinsics: Intrinsics) -> Self {
        Rasterizer {
            intrinsics,
            near: 0.05,
            band_rows: 16,
        }
    }

    /// Renders the scene (body poses in the root frame) seen from `camera` (camera pose in the root frame).
    pub fn render(
        &self,
        scene: &RenderScene,
        poses: &[Isometry3<f64>],
        camera: &Isometry3<f64>,
    ) -> DepthImage {
        let intr = self.intrinsics;
        let (w, h) = (intr.width, intr.height);
        let cam_inv = camera.inverse();
        let near = self.near;

        // Transform, clip and set up every triangle; bodies in parallel, order kept.
        let per_body: Vec<Vec<Tri>> = scene
            .bodies
            .par_iter()
            .zip(poses.par_iter())
            .map(|(body, pose)| {
                let t = cam_inv * pose;
                let r: Matrix3<f64> = t.rotation.to_rotation_matrix().into_inner();
                let tr: Vector3<f64> = t.translation.vector;
                let verts: Vec<[f64; 3]> = body
                    .mesh
                    .vertices
                    .iter()
                    .map(|v| {
                        let p = r * Vector3::new(v[0] as f64, v[1] as f64, v[2] as f64) + tr;
                        [p.x, p.y, p.z]
                    })
                    .collect();
                let mut out = Vec::new();
                for tri in &body.mesh.triangles {
                    let p = [
                        verts[tri[0] as usize],
                        verts[tri[1] as usize],
                        verts[tri[2] as usize],
                    ];
                    clip_and_setup(&p, near, &intr, w, h, body.label, &mut out);
                }
                out
            })
            .collect();
        let tris: Vec<Tri> = per_body.into_iter().flatten().collect();

        // Bin by band.
        let band = self.band_rows.max(1);
        let n_bands = h.div_ceil(band) as usize;
        let mut bins: Vec<Vec<u32>> = vec![Vec::new(); n_bands];
        for (i, t) in tris.iter().enumerate() {
            for b in (t.y0 / band)..=(t.y1 / band) {
                bins[b as usize].push(i as u32);
            }
        }

        // Rasterise the bands in parallel; within a band triangles go in a fixed order.
        let mut inv_z = vec![0f32; (w * h) as usize];
        let mut labels = vec![0u8; (w * h) as usize];
        let band_len = (band * w) as usize;
        inv_z
            .par_chunks_mut(band_len)
            .zip(labels.par_chunks_mut(band_len))
            .enumerate()
            .for_each(|(b, (zbuf, lbuf))| {
                let row0 = b as u32 * band;
                let row1 = (row0 + band).min(h) - 1;
                for &ti in &bins[b] {
                    raster_tri(&tris[ti as usize], row0, row1, w, zbuf, lbuf);
                }
            });
        let depth = inv_z
            .iter()
            .map(|&iz| if iz > 0.0 { 1.0 / iz } else { 0.0 })
            .collect();
        DepthImage {
            width: w,
            height: h,
            depth,
            labels,
        }
    }
}

/// Clips a camera-frame triangle against the near plane and sets up what remains.
fn clip_and_setup(
    p: &[[f64; 3]; 3],
    near: f64,
    intr: &Intrinsics,
    w: u32,
    h: u32,
    label: u8,
    out: &mut Vec<Tri>,
) {
    let inside = [p[0][2] >= near, p[1][2] >= near, p[2][2] >= near];
    match inside.iter().filter(|&&b| b).count() {
        0 => {}
        3 => setup(p, intr, w, h, label, out),
        _ => {
            // Sutherland-Hodgman against z = near: at most 4 vertices.
            let mut poly: [[f64; 3]; 4] = [[0.0; 3]; 4];
            let mut n = 0;
            for i in 0..3 {
                let a = p[i];
                let b = p[(i + 1) % 3];
                let (ia, ib) = (a[2] >= near, b[2] >= near);
                if ia {
                    poly[n] = a;
                    n += 1;
                }
                if ia != ib {
                    let t = (near - a[2]) / (b[2] - a[2]);
                    poly[n] = [a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1]), near];
                    n += 1;
                }
            }
            for k in 1..n - 1 {
                setup(&[poly[0], poly[k], poly[k + 1]], intr, w, h, label, out);
            }
        }
    }
}

/// Projects a triangle in front of the camera and computes its edge functions and 1/z plane.
fn setup(p: &[[f64; 3]; 3], intr: &Intrinsics, w: u32, h: u32, label: u8, out: &mut Vec<Tri>) {
    let mut s = [[0f64; 3]; 3]; // x, y, 1/z
    for i in 0..3 {
        let iz = 1.0 / p[i][2];
        s[i] = [
            intr.fx * p[i][0] * iz + intr.cx,
            intr.fy * p[i][1] * iz + intr.cy,
            iz,
        ];
    }
    let xmin = s[0][0].min(s[1][0]).min(s[2][0]);
    let xmax = s[0][0].max(s[1][0]).max(s[2][0]);
    let ymin = s[0][1].min(s[1][1]).min(s[2][1]);
    let ymax = s[0][1].max(s[1][1]).max(s[2][1]);
    // Pixel centres are at integer coordinates; cull what covers none on screen.
    if xmax < 0.0 || ymax < 0.0 || xmin > (w - 1) as f64 || ymin > (h - 1) as f64 {
        return;
    }
    let y0 = ymin.ceil().max(0.0);
    let y1 = ymax.floor().min((h - 1) as f64);
    if y0 > y1 || xmin.ceil() > xmax.floor() {
        return;
    }
    let mut area =
        (s[1][0] - s[0][0]) * (s[2][1] - s[0][1]) - (s[2][0] - s[0][0]) * (s[1][1] - s[0][1]);
    if area.abs() < 1e-12 {
        return;
    }
    if area < 0.0 {
        s.swap(1, 2);
        area = -area;
    }
    let mut edges = [[0f32; 3]; 3];
    for i in 0..3 {
        let (a, b) = (s[i], s[(i + 1) % 3]);
        // cross(b - a, p - a) >= 0 inside.
        let ea = -(b[1] - a[1]);
        let eb = b[0] - a[0];
        let ec = -(eb * a[1]) - ea * a[0];
        edges[i] = [ea as f32, eb as f32, ec as f32];
    }
    let (d1, d2) = (s[1][2] - s[0][2], s[2][2] - s[0][2]);
    let ga = (d1 * (s[2][1] - s[0][1]) - d2 * (s[1][1] - s[0][1])) / area;
    let gb = (d2 * (s[1][0] - s[0][0]) - d1 * (s[2][0] - s[0][0])) / area;
    let gc = s[0][2] - ga * s[0][0] - gb * s[0][1];
    out.push(Tri {
        edges,
        inv_z: [ga as f32, gb as f32, gc as f32],
        y0: y0 as u32,
        y1: y1 as u32,
        x0: xmin.max(0.0) as f32,
        x1: xmax.min((w - 1) as f64) as f32,
        label,
    });
}

/// Fills the rows of a triangle that fall in a band, keeping the nearest surface (largest 1/z).
#[inline]
fn raster_tri(t: &Tri, row0: u32, row1: u32, w: u32, zbuf: &mut [f32], lbuf: &mut [u8]) {
    const EPS: f32 = 1e-4;
    let ya = t.y0.max(row0);
    let yb = t.y1.min(row1);
    for y in ya..=yb {
        let yc = y as f32;
        let mut xl = t.x0;
        let mut xr = t.x1;
        for e in &t.edges {
            let k = e[1] * yc + e[2];
            if e[0] > 1e-12 {
                xl = xl.max(-k / e[0]);
            } else if e[0] < -1e-12 {
                xr = xr.min(-k / e[0]);
            } else if k < -EPS {
                xr = -1.0;
            }
        }
        let xs = (xl - EPS).ceil().max(0.0);
        let xe = (xr + EPS).floor().min((w - 1) as f32);
        if xs > xe {
            continue;
        }
        let row = ((y - row0) * w) as usize;
        let rowc = t.inv_z[1] * yc + t.inv_z[2];
        let (xs, xe) = (xs as usize, xe as usize);
        let zrow = &mut zbuf[row + xs..=row + xe];
        let lrow = &mut lbuf[row + xs..=row + xe];
        for (i, (z, l)) in zrow.iter_mut().zip(lrow.iter_mut()).enumerate() {
            let iz = t.inv_z[0] * (xs + i) as f32 + rowc;
            if iz > *z {
                *z = iz;
                *l = t.label;
            }
        }
    }
}
