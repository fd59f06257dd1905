//! The loaded meshes against a reference that does not use mesh-loader: a minimal OBJ (and ASCII
//! STL) reader written here. Every triangle `Robot::load` gives must be the file's triangle, in
//! the file's order, with the same three corners (after the URDF's scale).
//!
//! mesh-loader keeps the file's face order and each face's corner order (polygons fanned from
//! their first corner), and the loader appends its sub-meshes (one per `g` group or `usemtl`
//! switch) in file order, so the comparison is triangle by triangle, not as a multiset.

use std::path::{Path, PathBuf};

use armpose_robot::{Robot, Shape, TriMesh};

use armpose_models::PANDA_DIR;
/// Largest allowed distance between a loaded corner and the reference's, metres.
const TOL_M: f64 = 1e-6;

type Tri = [[f64; 3]; 3];

/// Resolves an OBJ index (1-based, or negative: relative to the end) against `n` elements so far.
fn obj_index(s: &str, n: usize, line: usize) -> usize {
    let i: i64 = s
        .parse()
        .unwrap_or_else(|_| panic!("line {line}: bad index '{s}'"));
    let k = if i < 0 { n as i64 + i } else { i - 1 };
    assert!(
        (0..n as i64).contains(&k),
        "line {line}: index {i} out of 1..={n}"
    );
    k as usize
}

/// The triangles of an OBJ file: `v` lines; `f` lines in the v, v/vt, v/vt/vn and v//vn forms,
/// negative indices allowed, polygons fan-triangulated from their first corner; faces with fewer
/// than three corners, `o`/`g`/`usemtl` and everything else ignored.
fn read_obj(path: &Path) -> Vec<Tri> {
    let text =
        std::fs::read_to_string(path).unwrap_or_else(|e| panic!("reading {}: {e}", path.display()));
    let mut v: Vec<[f64; 3]> = Vec::new();
    let mut tris = Vec::new();
    for (ln, line) in text.lines().enumerate() {
        let mut it = line.split_whitespace();
        match it.next() {
            Some("v") => {
                let c: Vec<f64> = it
                    .take(3)
                    .map(|s| {
                        s.parse()
                            .unwrap_or_else(|_| panic!("line {}: '{s}'", ln + 1))
                    })
                    .collect();
                assert_eq!(c.len(), 3, "line {}: a vertex needs 3 coordinates", ln + 1);
                v.push([c[0], c[1], c[2]]);
            }
            Some("f") => {
                let idx: Vec<usize> = it
                    .map(|w| obj_index(w.split('/').next().unwrap(), v.len(), ln + 1))
                    .collect();
                for k in 1..idx.len().saturating_sub(1) {
                    tris.push([v[idx[0]], v[idx[k]], v[idx[k + 1]]]);
                }
            }
            _ => {}
        }
    }
    tris
}

/// The triangles of an ASCII STL file (`vertex x y z` lines, three per facet).
fn read_ascii_stl(path: &Path) -> Vec<Tri> {
    let text = std::fs::read_to_string(path).unwrap();
    let corners: Vec<[f64; 3]> = text
        .lines()
        .filter_map(|l| {
            let mut it = l.split_whitespace();
            (it.next() == Some("vertex")).then(|| {
                let c: Vec<f64> = it.map(|s| s.parse().unwrap()).collect();
                [c[0], c[1], c[2]]
            })
        })
        .collect();
    assert_eq!(corners.len() % 3, 0);
    corners.chunks(3).map(|c| [c[0], c[1], c[2]]).collect()
}

/// Reads a mesh file with the reference readers and applies the scale.
fn reference(path: &Path, scale: [f64; 3]) -> Vec<Tri> {
    let tris = match path.extension().and_then(|e| e.to_str()) {
        Some("obj") => read_obj(path),
        Some("stl") => read_ascii_stl(path),
        other => panic!("no reference reader for {other:?}"),
    };
    tris.into_iter()
        .map(|t| t.map(|p| [p[0] * scale[0], p[1] * scale[1], p[2] * scale[2]]))
        .collect()
}

/// Compares a loaded mesh with the reference triangles; returns a description of what differs.
fn compare(what: &str, got: &TriMesh, want: &[Tri]) -> Result<(), String> {
    if got.triangles.len() != want.len() {
        return Err(format!(
            "{what}: {} triangles loaded, the file has {}",
            got.triangles.len(),
            want.len()
        ));
    }
    let mut bad = Vec::new();
    let mut worst = 0f64;
    for (i, (t, w)) in got.triangles.iter().zip(want).enumerate() {
        let mut err = 0f64;
        for k in 0..3 {
            let p = got.vertices[t[k] as usize];
            for a in 0..3 {
                err = err.max((p[a] as f64 - w[k][a]).abs());
            }
        }
        if err > TOL_M {
            bad.push(i);
            worst = worst.max(err);
        }
    }
    if bad.is_empty() {
        Ok(())
    } else {
        Err(format!(
            "{what}: {} of {} triangles have a corner off by more than {TOL_M} m (worst {worst:.4} m), \
             the first at triangles {:?}",
            bad.len(),
            want.len(),
            &bad[..bad.len().min(5)]
        ))
    }
}

/// For each link of the URDF, in order, its visuals' mesh filename and scale (the reference's own
/// reading of the URDF, with roxmltree; None for a non-mesh visual).
/// A link's name and, per visual, its mesh file and scale (None: not a mesh).
type LinkMeshes = (String, Vec<Option<(String, [f64; 3])>>);

fn urdf_visual_meshes(urdf: &Path) -> Vec<LinkMeshes> {
    let text = std::fs::read_to_string(urdf).unwrap();
    let doc = roxmltree::Document::parse(&text).unwrap();
    doc.root_element()
        .children()
        .filter(|n| n.has_tag_name("link"))
        .map(|link| {
            let visuals = link
                .children()
                .filter(|n| n.has_tag_name("visual"))
                .map(|v| {
                    let mesh = v
                        .descendants()
                        .find(|n| n.has_tag_name("geometry"))?
                        .children()
                        .find(|n| n.has_tag_name("mesh"))?;
                    let scale = mesh.attribute("scale").map_or([1.0; 3], |s| {
                        let c: Vec<f64> =
                            s.split_whitespace().map(|x| x.parse().unwrap()).collect();
                        [c[0], c[1], c[2]]
                    });
                    Some((mesh.attribute("filename").unwrap().to_string(), scale))
                })
                .collect();
            (link.attribute("name").unwrap().to_string(), visuals)
        })
        .collect()
}

/// Loads `urdf` and checks every mesh visual against the reference; returns the number checked.
fn check_robot(urdf: &Path, resolve: impl Fn(&str) -> PathBuf) -> usize {
    let robot = Robot::load(urdf).unwrap_or_else(|e| panic!("loading {}: {e}", urdf.display()));
    let mut errors = Vec::new();
    let mut checked = 0;
    for (name, visuals) in urdf_visual_meshes(urdf) {
        let link = &robot.links[robot
            .link(&name)
            .unwrap_or_else(|| panic!("link {name} missing"))];
        assert_eq!(link.visuals.len(), visuals.len(), "{name}: visual count");
        for (vis, want) in link.visuals.iter().zip(&visuals) {
            let Some((filename, scale)) = want else {
                continue;
            };
            let Shape::Mesh { mesh, source } = &vis.shape else {
                panic!("{name}: {filename} did not load as a mesh")
            };
            let file = resolve(filename);
            assert_eq!(source, &file, "{name}: mesh source");
            let what = format!("{name} ({})", file.display());
            if let Err(e) = compare(&what, mesh, &reference(&file, *scale)) {
                errors.push(e);
            }
            checked += 1;
        }
    }
    assert!(errors.is_empty(), "\n{}", errors.join("\n"));
    checked
}

#[test]
fn panda_meshes_match_the_files() {
    let dir = Path::new(PANDA_DIR);
    assert!(
        dir.join("panda.urdf").is_file(),
        "this test needs {PANDA_DIR}/panda.urdf (models/franka_panda); it is missing from this checkout"
    );
    let checked = check_robot(&dir.join("panda.urdf"), |f| {
        dir.join(f.strip_prefix("package://").expect("package:// URI"))
    });
    // link0..link7, hand and both fingers.
    assert_eq!(checked, 11);
}

/// The OBJ forms the Panda's files do not use (v/vt, v, negative indices, a quad and a pentagon,
/// `g` groups), four sub-meshes, a non-uniform scale, a non-mesh visual between meshes, and an
/// ASCII STL.
#[test]
fn synthetic_obj_and_stl_match_the_files() {
    let dir = tempfile::tempdir().unwrap();
    let obj = "\
# four groups, so that a third and a fourth sub-mesh exist
o first
g a
v 0 0 0
v 1 0 0
v 1 1 0
v 0 1 0
vt 0 0
vt 1 0
vt 1 1
vn 0 0 1
f 1/1/1 2/2/1 3/3/1
f 1/1/1 3/3/1 4/2/1
usemtl red
g b
v 0 0 1
v 1 0 1
v 1 1 1
v 0 1 1
f -4 -3 -2 -1
f 5 8 1
o second
g c
v 2 0 0
v 3 0 0
v 3.5 1 0
v 2.5 2 0
v 1.5 1 0
f -5//-1 -4//-1 -3//-1 -2//-1 -1//-1
f 9//1 10//1 6//1
g d
f 1/1 5/2 9/-1
f 1 2
";
    std::fs::write(dir.path().join("parts.obj"), obj).unwrap();
    let stl = "\
solid s
facet normal 0 0 1
outer loop
vertex 0 0 0
vertex 1 0 0
vertex 0 1 0
endloop
endfacet
facet normal 0 0 1
outer loop
vertex 1 0 0
vertex 1 1 0.5
vertex 0 1 0
endloop
endfacet
endsolid s
";
    std::fs::write(dir.path().join("plate.stl"), stl).unwrap();
    let urdf = dir.path().join("parts.urdf");
    std::fs::write(
        &urdf,
        r#"<?xml version="1.0"?>
<robot name="parts">
  <link name="base">
    <visual><geometry><mesh filename="parts.obj" scale="0.5 -2 0.25"/></geometry></visual>
    <visual><geometry><box size="1 1 1"/></geometry></visual>
    <visual><geometry><mesh filename="plate.stl" scale="0.001 0.001 0.001"/></geometry></visual>
  </link>
</robot>
"#,
    )
    .unwrap();
    // 2 + 3 + 4 + 1 triangles in the groups (the quad fans into two, the pentagon into three),
    // the two-corner face dropped. (mesh-loader wants one face form per group.)
    assert_eq!(read_obj(&dir.path().join("parts.obj")).len(), 10);
    let checked = check_robot(&urdf, |f| dir.path().join(f));
    assert_eq!(checked, 2);
}
