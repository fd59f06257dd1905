//! Link geometry: primitives and triangle meshes, in the link's frame.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use nalgebra::Isometry3;

use crate::error::RobotError;

/// A triangle mesh in its own frame, already scaled.
#[derive(Debug, Clone, PartialEq)]
pub struct TriMesh {
    /// Vertex positions, metres.
    pub vertices: Vec<[f32; 3]>,
    /// Triangles as vertex indices.
    pub triangles: Vec<[u32; 3]>,
}

impl TriMesh {
    /// Number of triangles.
    pub fn len(&self) -> usize {
        self.triangles.len()
    }

    /// True when the mesh has no triangle.
    pub fn is_empty(&self) -> bool {
        self.triangles.is_empty()
    }
}

/// The shape of one visual element, centred the way URDF defines it
/// (boxes and spheres on their centre, cylinders along z centred on their middle).
#[derive(Debug, Clone, PartialEq)]
pub enum Shape {
    /// Full edge lengths along x, y, z.
    Box { size: [f64; 3] },
    /// Radius and full length along z.
    Cylinder { radius: f64, length: f64 },
    /// Radius and length of the cylindrical part along z.
    Capsule { radius: f64, length: f64 },
    /// Radius.
    Sphere { radius: f64 },
    /// A mesh file's triangles, shared between links that use the same file and scale.
    Mesh { mesh: Arc<TriMesh>, source: PathBuf },
}

/// One visual element of a link: a shape placed in the link frame.
#[derive(Debug, Clone)]
pub struct Visual {
    /// Pose of the shape in the link frame.
    pub origin: Isometry3<f64>,
    /// The shape.
    pub shape: Shape,
}

/// Loads the triangles of a mesh file (STL, OBJ, COLLADA) and applies `scale`.
pub(crate) fn load_mesh(
    urdf: &Path,
    link: &str,
    path: &Path,
    scale: [f64; 3],
) -> Result<TriMesh, RobotError> {
    let err = |message: String| RobotError::MeshLoad {
        urdf: urdf.to_path_buf(),
        link: link.to_string(),
        path: path.to_path_buf(),
        message,
    };
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(|e| e.to_ascii_lowercase())
        .unwrap_or_default();
    if !matches!(ext.as_str(), "stl" | "obj" | "dae") {
        return Err(err(format!(
            "unsupported mesh format '.{ext}' (STL, OBJ and COLLADA .dae are supported)"
        )));
    }
    // Sub-meshes are loaded unmerged (the default) and offset by the running vertex count below:
    // mesh-loader 0.1.13's `merge_meshes(true)` offsets each sub-mesh's faces by the previous
    // sub-mesh's last index + 1 instead of the vertices so far, so from the third sub-mesh on
    // faces point at the wrong vertices (end caps and holes lost on the Panda's OBJ files).
    let loader = mesh_loader::Loader::default();
    // mesh-loader can panic on some malformed inputs; keep a bad file an error, not a crash.
    let scene = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| loader.load(path)))
        .map_err(|_| err("the mesh parser failed on this file".into()))?
        .map_err(|e| err(e.to_string()))?;
    let mut out = TriMesh {
        vertices: Vec::new(),
        triangles: Vec::new(),
    };
    for mesh in scene.meshes {
        let base = out.vertices.len() as u32;
        let n = mesh.vertices.len() as u32;
        out.vertices.extend(mesh.vertices.iter().map(|v| {
            [
                (v[0] as f64 * scale[0]) as f32,
                (v[1] as f64 * scale[1]) as f32,
                (v[2] as f64 * scale[2]) as f32,
            ]
        }));
        for f in &mesh.faces {
            if f.iter().any(|&i| i >= n) {
                return Err(err(format!(
                    "face {f:?} refers to a vertex beyond the {n} vertices"
                )));
            }
            out.triangles.push([f[0] + base, f[1] + base, f[2] + base]);
        }
    }
    if out.triangles.is_empty() {
        return Err(err("the file holds no triangles".into()));
    }
    if out.vertices.iter().flatten().any(|c| !c.is_finite()) {
        return Err(err("the file holds a non-finite vertex coordinate".into()));
    }
    Ok(out)
}
