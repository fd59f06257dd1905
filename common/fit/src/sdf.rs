//! Signed-distance grids of each link's geometry, in the link's frame, built once at start-up
//! (DART's representation): negative inside, positive outside, metres.

use std::sync::Arc;

use armpose_robot::{Robot, Shape, TriMesh, Visual};
use nalgebra::{Point3, Vector3};
use parry3d::query::PointQuery;
use rayon::prelude::*;

use crate::error::FitError;

/// Settings of the grids.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GridParams {
    /// Edge of a cell, metres.
    pub voxel_m: f64,
    /// How far beyond the geometry the grid reaches, metres: points farther from a link than
    /// this have no distance to it.
    pub margin_m: f64,
    /// Cells per link at most; a larger link gets coarser cells.
    pub max_cells: usize,
}

impl Default for GridParams {
    fn default() -> Self {
        GridParams {
            voxel_m: 0.005,
            margin_m: 0.08,
            max_cells: 2_000_000,
        }
    }
}

/// The signed distance to one link's geometry, sampled on a regular grid in the link's frame and
/// read back with trilinear interpolation.
#[derive(Debug, Clone)]
pub struct SdfGrid {
    /// Centre of cell (0, 0, 0) in the link frame.
    origin: Vector3<f64>,
    voxel: f64,
    dims: [usize; 3],
    values: Vec<f32>,
    /// Per block of `BLOCK`^3 cells, the least value in it: a lower bound that is small enough to
    /// stay in cache, so that most links can be ruled out for a point without touching `values`.
    blocks: Vec<f32>,
    block_dims: [usize; 3],
}

/// Cells per block edge of [`SdfGrid`]'s lower bounds.
const BLOCK: usize = 4;

impl SdfGrid {
    fn new(origin: Vector3<f64>, voxel: f64, dims: [usize; 3], values: Vec<f32>) -> SdfGrid {
        let block_dims = dims.map(|d| d.div_ceil(BLOCK));
        let mut blocks = vec![f32::INFINITY; block_dims[0] * block_dims[1] * block_dims[2]];
        for z in 0..dims[2] {
            for y in 0..dims[1] {
                for x in 0..dims[0] {
                    let b = ((z / BLOCK) * block_dims[1] + y / BLOCK) * block_dims[0] + x / BLOCK;
                    let v = values[(z * dims[1] + y) * dims[0] + x];
                    if v < blocks[b] {
                        blocks[b] = v;
                    }
                }
            }
        }
        SdfGrid {
            origin,
            voxel,
            dims,
            values,
            blocks,
            block_dims,
        }
    }

    /// The nearest cell's index of `p` (link frame), `None` outside the grid.
    #[inline]
    fn nearest_cell(&self, p: &Vector3<f64>) -> Option<[usize; 3]> {
        let g = (p - self.origin) / self.voxel;
        if !(g.x >= -0.5 && g.y >= -0.5 && g.z >= -0.5) {
            return None;
        }
        let c = [
            (g.x + 0.5) as usize,
            (g.y + 0.5) as usize,
            (g.z + 0.5) as usize,
        ];
        (c[0] < self.dims[0] && c[1] < self.dims[1] && c[2] < self.dims[2]).then_some(c)
    }

    /// A lower bound of [`SdfGrid::nearest`] at `p` (the least value of its block), `None`
    /// outside the grid.
    #[inline]
    pub fn lower_bound(&self, p: &Vector3<f64>) -> Option<f64> {
        let [x, y, z] = self.nearest_cell(p)?;
        let [bx, by, _] = self.block_dims;
        Some(self.blocks[((z / BLOCK) * by + y / BLOCK) * bx + x / BLOCK] as f64)
    }

    /// The grid's bounds in the link frame: the centres of its first and last cells.
    pub fn bounds(&self) -> (Vector3<f64>, Vector3<f64>) {
        let d = Vector3::new(
            (self.dims[0] - 1) as f64,
            (self.dims[1] - 1) as f64,
            (self.dims[2] - 1) as f64,
        );
        (self.origin, self.origin + d * self.voxel)
    }

    /// Cell edge, metres.
    pub fn voxel(&self) -> f64 {
        self.voxel
    }

    /// Number of cells.
    pub fn cells(&self) -> usize {
        self.values.len()
    }

    /// Bytes of distance values (cells and block bounds).
    pub fn bytes(&self) -> usize {
        4 * (self.values.len() + self.blocks.len())
    }

    /// The signed distance at `p` (link frame) and its gradient, or `None` outside the grid.
    #[inline]
    pub fn sample(&self, p: &Vector3<f64>) -> Option<(f64, Vector3<f64>)> {
        let g = (p - self.origin) / self.voxel;
        let [nx, ny, nz] = self.dims;
        if !(g.x >= 0.0 && g.y >= 0.0 && g.z >= 0.0) {
            return None;
        }
        let (ix, iy, iz) = (g.x as usize, g.y as usize, g.z as usize);
        if ix + 1 >= nx || iy + 1 >= ny || iz + 1 >= nz {
            return None;
        }
        let (fx, fy, fz) = (g.x - ix as f64, g.y - iy as f64, g.z - iz as f64);
        let at = |x: usize, y: usize, z: usize| self.values[(z * ny + y) * nx + x] as f64;
        let c000 = at(ix, iy, iz);
        let c100 = at(ix + 1, iy, iz);
        let c010 = at(ix, iy + 1, iz);
        let c110 = at(ix + 1, iy + 1, iz);
        let c001 = at(ix, iy, iz + 1);
        let c101 = at(ix + 1, iy, iz + 1);
        let c011 = at(ix, iy + 1, iz + 1);
        let c111 = at(ix + 1, iy + 1, iz + 1);
        // Along x, then y, then z; the gradient is the interpolant's own derivative.
        let c00 = c000 + (c100 - c000) * fx;
        let c10 = c010 + (c110 - c010) * fx;
        let c01 = c001 + (c101 - c001) * fx;
        let c11 = c011 + (c111 - c011) * fx;
        let c0 = c00 + (c10 - c00) * fy;
        let c1 = c01 + (c11 - c01) * fy;
        let value = c0 + (c1 - c0) * fz;
        let dx0 = (c100 - c000) + ((c110 - c010) - (c100 - c000)) * fy;
        let dx1 = (c101 - c001) + ((c111 - c011) - (c101 - c001)) * fy;
        let dx = dx0 + (dx1 - dx0) * fz;
        let dy = (c10 - c00) + ((c11 - c01) - (c10 - c00)) * fz;
        let dz = c1 - c0;
        Some((value, Vector3::new(dx, dy, dz) / self.voxel))
    }

    /// The distance at the cell centre nearest to `p` (link frame), `None` outside the grid: a
    /// quick look, within about a cell of [`SdfGrid::sample`].
    #[inline]
    pub fn nearest(&self, p: &Vector3<f64>) -> Option<f64> {
        let [x, y, z] = self.nearest_cell(p)?;
        Some(self.values[(z * self.dims[1] + y) * self.dims[0] + x] as f64)
    }

    /// Cell centres near the surface (|distance| below half a cell), projected onto it, with
    /// their outward normals: every `every`-th such cell.
    pub fn surface_points(&self, every: usize) -> Vec<(Vector3<f64>, Vector3<f64>)> {
        let [nx, ny, nz] = self.dims;
        let mut out = Vec::new();
        let mut k = 0usize;
        for z in 1..nz.saturating_sub(1) {
            for y in 1..ny.saturating_sub(1) {
                for x in 1..nx.saturating_sub(1) {
                    let v = self.values[(z * ny + y) * nx + x] as f64;
                    if v.abs() >= 0.5 * self.voxel {
                        continue;
                    }
                    k += 1;
                    if !k.is_multiple_of(every.max(1)) {
                        continue;
                    }
                    let c = self.origin + Vector3::new(x as f64, y as f64, z as f64) * self.voxel;
                    let Some((d, g)) = self.sample(&c) else {
                        continue;
                    };
                    let n = g.norm();
                    if n < 0.5 {
                        continue;
                    }
                    let normal = g / n;
                    out.push((c - normal * d, normal));
                }
            }
        }
        out
    }

    /// Cells whose centre lies within half a cell of the surface.
    pub fn surface_cells(&self) -> usize {
        self.values
            .iter()
            .filter(|v| (v.abs() as f64) < 0.5 * self.voxel)
            .count()
    }
}

/// One visual's exact signed distance, in the link frame.
enum Exact {
    Primitive {
        inv: nalgebra::Isometry3<f64>,
        shape: Shape,
    },
    Mesh {
        inv: nalgebra::Isometry3<f64>,
        mesh: Box<parry3d::shape::TriMesh>,
        oriented: bool,
    },
}

impl Exact {
    fn distance(&self, p: &Point3<f64>) -> f64 {
        match self {
            Exact::Primitive { inv, shape } => primitive_distance(shape, &(inv * p).coords),
            Exact::Mesh {
                inv,
                mesh,
                oriented,
            } => {
                let q = inv * p;
                let q = parry3d::math::Vector::new(q.x as f32, q.y as f32, q.z as f32);
                let proj = mesh.project_local_point(q, false);
                let d = (proj.point - q).length() as f64;
                if *oriented && proj.is_inside { -d } else { d }
            }
        }
    }
}

/// The signed distance to a URDF primitive centred the URDF way (see [`Shape`]); meshes have
/// none here (0).
pub fn primitive_distance(shape: &Shape, p: &Vector3<f64>) -> f64 {
    match shape {
        Shape::Box { size } => {
            let q = Vector3::new(
                p.x.abs() - 0.5 * size[0],
                p.y.abs() - 0.5 * size[1],
                p.z.abs() - 0.5 * size[2],
            );
            let outside = Vector3::new(q.x.max(0.0), q.y.max(0.0), q.z.max(0.0)).norm();
            outside + q.x.max(q.y).max(q.z).min(0.0)
        }
        Shape::Cylinder { radius, length } => {
            let dr = (p.x * p.x + p.y * p.y).sqrt() - radius;
            let dz = p.z.abs() - 0.5 * length;
            dr.max(dz).min(0.0) + (dr.max(0.0).powi(2) + dz.max(0.0).powi(2)).sqrt()
        }
        Shape::Capsule { radius, length } => {
            let z = p.z.clamp(-0.5 * length, 0.5 * length);
            (p - Vector3::new(0.0, 0.0, z)).norm() - radius
        }
        Shape::Sphere { radius } => p.norm() - radius,
        Shape::Mesh { .. } => 0.0,
    }
}

/// Corners of a visual's bounding box, in the link frame.
fn visual_corners(v: &Visual) -> Vec<Point3<f64>> {
    let local: Vec<Point3<f64>> = match &v.shape {
        Shape::Box { size } => box_corners([0.5 * size[0], 0.5 * size[1], 0.5 * size[2]]),
        Shape::Cylinder { radius, length } => box_corners([*radius, *radius, 0.5 * length]),
        Shape::Capsule { radius, length } => box_corners([*radius, *radius, 0.5 * length + radius]),
        Shape::Sphere { radius } => box_corners([*radius; 3]),
        Shape::Mesh { mesh, .. } => mesh
            .vertices
            .iter()
            .map(|v| Point3::new(v[0] as f64, v[1] as f64, v[2] as f64))
            .collect(),
    };
    local.into_iter().map(|p| v.origin * p).collect()
}

fn box_corners(h: [f64; 3]) -> Vec<Point3<f64>> {
    (0..8)
        .map(|i| {
            Point3::new(
                if i & 1 == 0 { -h[0] } else { h[0] },
                if i & 2 == 0 { -h[1] } else { h[1] },
                if i & 4 == 0 { -h[2] } else { h[2] },
            )
        })
        .collect()
}

fn parry_mesh(
    robot: &Robot,
    link: &str,
    m: &TriMesh,
) -> Result<(parry3d::shape::TriMesh, bool), FitError> {
    let vertices = || {
        m.vertices
            .iter()
            .map(|v| parry3d::math::Vector::new(v[0], v[1], v[2]))
            .collect::<Vec<_>>()
    };
    use parry3d::shape::TriMeshFlags;
    let oriented = TriMeshFlags::ORIENTED | TriMeshFlags::MERGE_DUPLICATE_VERTICES;
    if let Ok(mesh) = parry3d::shape::TriMesh::with_flags(vertices(), m.triangles.clone(), oriented)
    {
        return Ok((mesh, true));
    }
    tracing::warn!(
        "robot '{}', link '{link}': the mesh has no consistent orientation; its distance is unsigned",
        robot.name
    );
    parry3d::shape::TriMesh::new(vertices(), m.triangles.clone())
        .map(|mesh| (mesh, false))
        .map_err(|e| FitError::Geometry {
            robot: robot.name.clone(),
            link: link.to_string(),
            message: format!("the mesh cannot be indexed for distance queries: {e:?}"),
        })
}

/// Builds the grid of one link, `None` for a link without geometry.
pub fn link_grid(
    robot: &Robot,
    link: usize,
    params: &GridParams,
) -> Result<Option<SdfGrid>, FitError> {
    let l = &robot.links[link];
    if l.visuals.is_empty() {
        return Ok(None);
    }
    let mut exact = Vec::with_capacity(l.visuals.len());
    let (mut lo, mut hi) = (
        Vector3::repeat(f64::INFINITY),
        Vector3::repeat(f64::NEG_INFINITY),
    );
    for v in &l.visuals {
        for c in visual_corners(v) {
            lo = lo.inf(&c.coords);
            hi = hi.sup(&c.coords);
        }
        let inv = v.origin.inverse();
        exact.push(match &v.shape {
            Shape::Mesh { mesh, .. } => {
                let (mesh, oriented) = parry_mesh(robot, &l.name, mesh)?;
                Exact::Mesh {
                    inv,
                    mesh: Box::new(mesh),
                    oriented,
                }
            }
            shape => Exact::Primitive {
                inv,
                shape: shape.clone(),
            },
        });
    }
    if !(lo.iter().chain(hi.iter()).all(|v| v.is_finite())) {
        return Err(FitError::Geometry {
            robot: robot.name.clone(),
            link: l.name.clone(),
            message: "its geometry has non-finite bounds".into(),
        });
    }
    lo -= Vector3::repeat(params.margin_m);
    hi += Vector3::repeat(params.margin_m);
    let extent = hi - lo;
    let mut voxel = params.voxel_m;
    let cells = |voxel: f64| {
        let d = extent.map(|e| (e / voxel).ceil() as usize + 1);
        (d, d.x * d.y * d.z)
    };
    while cells(voxel).1 > params.max_cells {
        voxel *= 1.25;
    }
    let (d, _) = cells(voxel);
    let dims = [d.x, d.y, d.z];
    let values: Vec<f32> = (0..dims[2])
        .into_par_iter()
        .flat_map_iter(|z| {
            let exact = &exact;
            (0..dims[1]).flat_map(move |y| {
                (0..dims[0]).map(move |x| {
                    let p = Point3::from(lo + Vector3::new(x as f64, y as f64, z as f64) * voxel);
                    exact
                        .iter()
                        .map(|e| e.distance(&p))
                        .fold(f64::INFINITY, f64::min) as f32
                })
            })
        })
        .collect();
    Ok(Some(SdfGrid::new(lo, voxel, dims, values)))
}

/// Every link's grid (`None` for links without geometry), shared between fits.
pub fn robot_grids(
    robot: &Robot,
    params: &GridParams,
) -> Result<Arc<Vec<Option<SdfGrid>>>, FitError> {
    let grids = (0..robot.links.len())
        .map(|l| link_grid(robot, l, params))
        .collect::<Result<Vec<_>, _>>()?;
    Ok(Arc::new(grids))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn primitive_distances_are_exact_on_axes() {
        let b = Shape::Box {
            size: [0.2, 0.4, 0.6],
        };
        assert!((primitive_distance(&b, &Vector3::new(0.3, 0.0, 0.0)) - 0.2).abs() < 1e-12);
        assert!((primitive_distance(&b, &Vector3::new(0.0, 0.0, 0.0)) + 0.1).abs() < 1e-12);
        // Beyond a corner: the distance to the corner.
        let d = primitive_distance(&b, &Vector3::new(0.2, 0.3, 0.4));
        assert!((d - (0.1f64 * 0.1 * 3.0).sqrt()).abs() < 1e-12);
        let c = Shape::Cylinder {
            radius: 0.05,
            length: 0.3,
        };
        assert!((primitive_distance(&c, &Vector3::new(0.0, 0.08, 0.0)) - 0.03).abs() < 1e-12);
        assert!((primitive_distance(&c, &Vector3::new(0.0, 0.0, 0.2)) - 0.05).abs() < 1e-12);
        assert!((primitive_distance(&c, &Vector3::new(0.0, 0.0, 0.1)) + 0.05).abs() < 1e-12);
        let s = Shape::Capsule {
            radius: 0.05,
            length: 0.3,
        };
        assert!((primitive_distance(&s, &Vector3::new(0.0, 0.0, 0.25)) - 0.05).abs() < 1e-12);
        let ball = Shape::Sphere { radius: 0.1 };
        assert!((primitive_distance(&ball, &Vector3::new(0.0, 0.3, 0.0)) - 0.2).abs() < 1e-12);
    }
}
