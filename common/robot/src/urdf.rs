//! URDF parsing into a [`Robot`], with mesh files resolved and loaded.

use std::collections::{HashMap, VecDeque};
use std::path::{Component, Path, PathBuf};
use std::sync::Arc;

use nalgebra::{Unit, Vector3};

use crate::error::RobotError;
use crate::geometry::{Shape, TriMesh, Visual, load_mesh};
use crate::model::{Joint, JointKind, Link, Mimic, Robot};
use crate::spatial::pose_from_xyz_rpy;

/// The largest URDF file the loader reads, bytes.
pub const MAX_URDF_BYTES: u64 = 32 << 20;
/// The most XML nodes (elements, text, comments) a URDF may hold.
pub const MAX_XML_NODES: u32 = 2_000_000;
/// The deepest nesting of XML elements in a URDF (a URDF needs 5: robot, link, visual,
/// geometry, mesh).
pub const MAX_XML_DEPTH: u64 = 64;
/// The most links (and so joints) of a robot.
pub const MAX_LINKS: u64 = 4096;

/// Reads and checks a URDF file. Mesh paths resolve against `package_dirs`
/// (package name to directory), `ROS_PACKAGE_PATH`, and the URDF's own folder and its parents.
pub(crate) fn load_urdf(
    path: &Path,
    package_dirs: &HashMap<String, PathBuf>,
) -> Result<Robot, RobotError> {
    let io = |source| RobotError::Io {
        path: path.to_path_buf(),
        source,
    };
    let size = std::fs::metadata(path).map_err(io)?.len();
    if size > MAX_URDF_BYTES {
        return Err(RobotError::TooLarge {
            path: path.to_path_buf(),
            what: "file size in bytes",
            found: size,
            limit: MAX_URDF_BYTES,
        });
    }
    let text = std::fs::read_to_string(path).map_err(io)?;
    parse_urdf(path, &text, package_dirs)
}

/// Parses URDF text; `path` names it in errors and anchors relative mesh paths.
pub(crate) fn parse_urdf(
    path: &Path,
    text: &str,
    package_dirs: &HashMap<String, PathBuf>,
) -> Result<Robot, RobotError> {
    check_document(path, text)?;
    let urdf = urdf_rs::read_from_string(text).map_err(|e| RobotError::Urdf {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    check_numbers(path, &urdf)?;

    let mut link_index = HashMap::new();
    for (i, l) in urdf.links.iter().enumerate() {
        if link_index.insert(l.name.clone(), i).is_some() {
            return Err(RobotError::Urdf {
                path: path.to_path_buf(),
                message: format!("link '{}' is defined twice", l.name),
            });
        }
    }
    let mut joint_index = HashMap::new();
    for (i, j) in urdf.joints.iter().enumerate() {
        if joint_index.insert(j.name.clone(), i).is_some() {
            return Err(RobotError::Urdf {
                path: path.to_path_buf(),
                message: format!("joint '{}' is defined twice", j.name),
            });
        }
    }

    // Joints, with their links resolved.
    let mut joints = Vec::with_capacity(urdf.joints.len());
    let mut parent_joint: Vec<Option<usize>> = vec![None; urdf.links.len()];
    for (ji, j) in urdf.joints.iter().enumerate() {
        let find = |name: &str, role: &'static str| {
            link_index
                .get(name)
                .copied()
                .ok_or_else(|| RobotError::UnknownLink {
                    path: path.to_path_buf(),
                    joint: j.name.clone(),
                    role,
                    link: name.to_string(),
                })
        };
        let parent = find(&j.parent.link, "parent")?;
        let child = find(&j.child.link, "child")?;
        if let Some(first) = parent_joint[child] {
            return Err(RobotError::TwoParents {
                path: path.to_path_buf(),
                link: j.child.link.clone(),
                first: urdf.joints[first].name.clone(),
                second: j.name.clone(),
            });
        }
        parent_joint[child] = Some(ji);
        let kind = match j.joint_type {
            urdf_rs::JointType::Revolute => JointKind::Revolute,
            urdf_rs::JointType::Continuous => JointKind::Continuous,
            urdf_rs::JointType::Prismatic => JointKind::Prismatic,
            urdf_rs::JointType::Fixed => JointKind::Fixed,
            ref other => {
                return Err(RobotError::UnsupportedJointType {
                    path: path.to_path_buf(),
                    joint: j.name.clone(),
                    kind: format!("{other:?}").to_lowercase(),
                });
            }
        };
        let axis = Vector3::from(j.axis.xyz.0);
        if kind != JointKind::Fixed && (axis.norm().is_nan() || axis.norm() <= 1e-9) {
            return Err(RobotError::ZeroAxis {
                path: path.to_path_buf(),
                joint: j.name.clone(),
            });
        }
        let axis = Unit::new_normalize(if axis.norm() > 1e-9 {
            axis
        } else {
            Vector3::z()
        });
        let limits = match kind {
            JointKind::Continuous => (-std::f64::consts::PI, std::f64::consts::PI),
            JointKind::Fixed => (0.0, 0.0),
            JointKind::Revolute | JointKind::Prismatic => {
                let (lo, hi) = (j.limit.lower, j.limit.upper);
                if lo.is_nan() || hi.is_nan() || lo > hi {
                    return Err(RobotError::BadLimits {
                        path: path.to_path_buf(),
                        joint: j.name.clone(),
                        lower: lo,
                        upper: hi,
                    });
                }
                if kind == JointKind::Revolute {
                    (
                        lo.max(-std::f64::consts::PI * 4.0),
                        hi.min(std::f64::consts::PI * 4.0),
                    )
                } else if lo.is_finite() && hi.is_finite() {
                    (lo, hi)
                } else {
                    return Err(RobotError::BadLimits {
                        path: path.to_path_buf(),
                        joint: j.name.clone(),
                        lower: lo,
                        upper: hi,
                    });
                }
            }
        };
        joints.push(Joint {
            name: j.name.clone(),
            kind,
            parent,
            child,
            origin: pose_from_xyz_rpy(j.origin.xyz.0, j.origin.rpy.0),
            axis,
            limits,
            mimic: None,
        });
    }

    // Mimics, once every joint is known.
    for (ji, j) in urdf.joints.iter().enumerate() {
        if let Some(m) = &j.mimic {
            let target = *joint_index
                .get(&m.joint)
                .ok_or_else(|| RobotError::UnknownMimic {
                    path: path.to_path_buf(),
                    joint: j.name.clone(),
                    target: m.joint.clone(),
                })?;
            if urdf.joints[target].mimic.is_some()
                || joints[target].kind == JointKind::Fixed
                || target == ji
            {
                return Err(RobotError::BadMimic {
                    path: path.to_path_buf(),
                    joint: j.name.clone(),
                    target: m.joint.clone(),
                });
            }
            if joints[ji].kind != JointKind::Fixed {
                joints[ji].mimic = Some(Mimic {
                    target,
                    multiplier: m.multiplier.unwrap_or(1.0),
                    offset: m.offset.unwrap_or(0.0),
                });
            }
        }
    }

    // One root, no cycle: breadth-first from the root must reach every link.
    let roots: Vec<usize> = (0..urdf.links.len())
        .filter(|&l| parent_joint[l].is_none())
        .collect();
    if roots.len() != 1 {
        if roots.is_empty() {
            return Err(RobotError::Cycle {
                path: path.to_path_buf(),
                link: urdf
                    .links
                    .first()
                    .map(|l| l.name.clone())
                    .unwrap_or_default(),
            });
        }
        return Err(RobotError::Roots {
            path: path.to_path_buf(),
            roots: roots.iter().map(|&l| urdf.links[l].name.clone()).collect(),
        });
    }
    let root = roots[0];
    let mut children: Vec<Vec<usize>> = vec![Vec::new(); urdf.links.len()];
    for (ji, j) in joints.iter().enumerate() {
        children[j.parent].push(ji);
    }
    let mut topo = Vec::with_capacity(joints.len());
    let mut seen = vec![false; urdf.links.len()];
    seen[root] = true;
    let mut queue = VecDeque::from([root]);
    while let Some(l) = queue.pop_front() {
        for &ji in &children[l] {
            let c = joints[ji].child;
            if !seen[c] {
                seen[c] = true;
                topo.push(ji);
                queue.push_back(c);
            }
        }
    }
    if let Some(l) = seen.iter().position(|s| !s) {
        return Err(RobotError::Cycle {
            path: path.to_path_buf(),
            link: urdf.links[l].name.clone(),
        });
    }

    // Visual geometry.
    let base_dir = path.parent().unwrap_or(Path::new(".")).to_path_buf();
    let mut cache: HashMap<(PathBuf, [u64; 3]), Arc<TriMesh>> = HashMap::new();
    let mut links = Vec::with_capacity(urdf.links.len());
    for (li, l) in urdf.links.iter().enumerate() {
        let mut visuals = Vec::new();
        for v in &l.visual {
            let shape = match &v.geometry {
                urdf_rs::Geometry::Box { size } => Shape::Box { size: size.0 },
                urdf_rs::Geometry::Cylinder { radius, length } => Shape::Cylinder {
                    radius: *radius,
                    length: *length,
                },
                urdf_rs::Geometry::Capsule { radius, length } => Shape::Capsule {
                    radius: *radius,
                    length: *length,
                },
                urdf_rs::Geometry::Sphere { radius } => Shape::Sphere { radius: *radius },
                urdf_rs::Geometry::Mesh { filename, scale } => {
                    let file = resolve_uri(path, &l.name, filename, &base_dir, package_dirs)?;
                    let scale = scale.as_ref().map(|s| s.0).unwrap_or([1.0; 3]);
                    let key = (file.clone(), scale.map(f64::to_bits));
                    let mesh = match cache.get(&key) {
                        Some(m) => m.clone(),
                        None => {
                            let m = Arc::new(load_mesh(path, &l.name, &file, scale)?);
                            cache.insert(key, m.clone());
                            m
                        }
                    };
                    Shape::Mesh { mesh, source: file }
                }
            };
            if let Shape::Box { size } = &shape
                && size.iter().any(|s| s.is_nan() || *s < 0.0)
            {
                return Err(RobotError::Urdf {
                    path: path.to_path_buf(),
                    message: format!("link '{}': box with size {size:?}", l.name),
                });
            }
            visuals.push(Visual {
                origin: pose_from_xyz_rpy(v.origin.xyz.0, v.origin.rpy.0),
                shape,
            });
        }
        links.push(Link {
            name: l.name.clone(),
            parent_joint: parent_joint[li],
            visuals,
        });
    }

    Ok(Robot::assemble(
        urdf.name.clone(),
        path.to_path_buf(),
        links,
        joints,
        root,
        topo,
    ))
}

/// Checks the XML before serde reads it: its size (nodes, nesting, links and joints, within the
/// limits above, so that no file exhausts the stack or memory) and each joint's `type`, named
/// more clearly than serde would.
fn check_document(path: &Path, text: &str) -> Result<(), RobotError> {
    let too_large = |what, found, limit| RobotError::TooLarge {
        path: path.to_path_buf(),
        what,
        found,
        limit,
    };
    if text.len() as u64 > MAX_URDF_BYTES {
        return Err(too_large(
            "size in bytes",
            text.len() as u64,
            MAX_URDF_BYTES,
        ));
    }
    check_nesting(path, text)?;
    let options = roxmltree::ParsingOptions {
        nodes_limit: MAX_XML_NODES,
        ..roxmltree::ParsingOptions::default()
    };
    let doc = roxmltree::Document::parse_with_options(text, options).map_err(|e| match e {
        roxmltree::Error::NodesLimitReached => too_large(
            "number of XML nodes",
            u64::from(MAX_XML_NODES) + 1,
            u64::from(MAX_XML_NODES),
        ),
        e => RobotError::Urdf {
            path: path.to_path_buf(),
            message: e.to_string(),
        },
    })?;
    let robot = doc.root_element();
    for tag in ["link", "joint"] {
        let n = robot.children().filter(|c| c.has_tag_name(tag)).count() as u64;
        if n > MAX_LINKS {
            return Err(too_large(
                if tag == "link" {
                    "number of links"
                } else {
                    "number of joints"
                },
                n,
                MAX_LINKS,
            ));
        }
    }
    check_joint_types(path, &doc)
}

/// Refuses elements nested deeper than [`MAX_XML_DEPTH`], with a streaming reader that does not
/// recurse (the tree parser and serde recurse per level and would overflow the stack). Malformed
/// XML is left to the tree parser to describe.
fn check_nesting(path: &Path, text: &str) -> Result<(), RobotError> {
    use quick_xml::events::Event;
    let mut reader = quick_xml::Reader::from_str(text);
    let mut depth = 0u64;
    loop {
        match reader.read_event() {
            Ok(Event::Start(_)) => {
                depth += 1;
                if depth > MAX_XML_DEPTH {
                    return Err(RobotError::TooLarge {
                        path: path.to_path_buf(),
                        what: "XML nesting depth",
                        found: depth,
                        limit: MAX_XML_DEPTH,
                    });
                }
            }
            Ok(Event::End(_)) => depth = depth.saturating_sub(1),
            Ok(Event::Eof) | Err(_) => return Ok(()),
            Ok(_) => {}
        }
    }
}

/// Refuses a number that is not finite (NaN, inf) wherever the loader uses one: origins, axes,
/// mimic factors, visual geometry. Joint limits are checked where they are read.
fn check_numbers(path: &Path, urdf: &urdf_rs::Robot) -> Result<(), RobotError> {
    let check =
        |element: &dyn Fn() -> String, values: &[f64]| match values.iter().find(|v| !v.is_finite())
        {
            Some(&value) => Err(RobotError::NotFinite {
                path: path.to_path_buf(),
                element: element(),
                value,
            }),
            None => Ok(()),
        };
    for j in &urdf.joints {
        let at = |what: &str| format!("joint '{}' {what}", j.name);
        check(&|| at("<origin xyz>"), &j.origin.xyz.0)?;
        check(&|| at("<origin rpy>"), &j.origin.rpy.0)?;
        check(&|| at("<axis xyz>"), &j.axis.xyz.0)?;
        if let Some(m) = &j.mimic {
            check(
                &|| at("<mimic multiplier/offset>"),
                &[m.multiplier.unwrap_or(1.0), m.offset.unwrap_or(0.0)],
            )?;
        }
    }
    for l in &urdf.links {
        for v in &l.visual {
            let at = |what: &str| format!("link '{}' <visual> {what}", l.name);
            check(&|| at("<origin xyz>"), &v.origin.xyz.0)?;
            check(&|| at("<origin rpy>"), &v.origin.rpy.0)?;
            let dims: Vec<f64> = match &v.geometry {
                urdf_rs::Geometry::Box { size } => size.0.to_vec(),
                urdf_rs::Geometry::Cylinder { radius, length }
                | urdf_rs::Geometry::Capsule { radius, length } => vec![*radius, *length],
                urdf_rs::Geometry::Sphere { radius } => vec![*radius],
                urdf_rs::Geometry::Mesh { scale, .. } => {
                    scale.as_ref().map_or(Vec::new(), |s| s.0.to_vec())
                }
            };
            check(&|| at("<geometry>"), &dims)?;
        }
    }
    Ok(())
}

/// Names the joint element whose `type` attribute is unknown, before serde's less specific error.
fn check_joint_types(path: &Path, doc: &roxmltree::Document) -> Result<(), RobotError> {
    if doc.root_element().tag_name().name() != "robot" {
        return Err(RobotError::Urdf {
            path: path.to_path_buf(),
            message: format!(
                "root element is <{}>, expected <robot>",
                doc.root_element().tag_name().name()
            ),
        });
    }
    for node in doc
        .root_element()
        .children()
        .filter(|n| n.has_tag_name("joint"))
    {
        let name = node.attribute("name").unwrap_or("?").to_string();
        let kind = node.attribute("type").unwrap_or("");
        match kind {
            "revolute" | "continuous" | "prismatic" | "fixed" => {}
            "floating" | "planar" | "spherical" => {
                return Err(RobotError::UnsupportedJointType {
                    path: path.to_path_buf(),
                    joint: name,
                    kind: kind.to_string(),
                });
            }
            _ => {
                return Err(RobotError::UnknownJointType {
                    path: path.to_path_buf(),
                    joint: name,
                    kind: kind.to_string(),
                });
            }
        }
    }
    Ok(())
}

/// Resolves a URDF mesh reference (`package://pkg/rest`, `file://path`, or a relative path).
fn resolve_uri(
    urdf: &Path,
    link: &str,
    uri: &str,
    base_dir: &Path,
    package_dirs: &HashMap<String, PathBuf>,
) -> Result<PathBuf, RobotError> {
    let mut tried = Vec::new();
    let outside = |root: PathBuf| RobotError::MeshOutside {
        urdf: urdf.to_path_buf(),
        link: link.to_string(),
        uri: uri.to_string(),
        root,
    };
    let allowed = outside_meshes_allowed();
    if let Some(rest) = uri.strip_prefix("package://") {
        let (pkg, sub) = rest.split_once('/').unwrap_or((rest, ""));
        if !allowed && climbs(Path::new(sub)) > 0 {
            return Err(outside(PathBuf::from(format!("package://{pkg}"))));
        }
        let mut candidates = Vec::new();
        if let Some(dir) = package_dirs.get(pkg) {
            candidates.push(dir.join(sub));
        }
        if let Ok(ros) = std::env::var("ROS_PACKAGE_PATH") {
            for root in std::env::split_paths(&ros) {
                candidates.push(root.join(pkg).join(sub));
            }
        }
        // The URDF's folder and its parents: either a folder named after the package,
        // or the package folder itself.
        for dir in base_dir.ancestors() {
            candidates.push(dir.join(pkg).join(sub));
            if dir.file_name().and_then(|n| n.to_str()) == Some(pkg) {
                candidates.push(dir.join(sub));
            }
        }
        candidates.push(base_dir.join(sub));
        for c in candidates {
            if c.is_file() {
                return Ok(c);
            }
            tried.push(c);
        }
    } else {
        let p = uri.strip_prefix("file://").unwrap_or(uri);
        let p = Path::new(p);
        let c = if p.is_absolute() {
            if !allowed && p.components().any(|c| c == Component::ParentDir) {
                let before: PathBuf = p
                    .components()
                    .take_while(|c| *c != Component::ParentDir)
                    .collect();
                return Err(outside(before));
            }
            p.to_path_buf()
        } else {
            // The URDF's folder and its parent: the package folder of the ROS layout, with the
            // URDF in urdf/ beside meshes/.
            let root = base_dir.parent().unwrap_or(base_dir);
            if !allowed && climbs(p) > 1 {
                return Err(outside(root.to_path_buf()));
            }
            base_dir.join(p)
        };
        if c.is_file() {
            return Ok(c);
        }
        tried.push(c);
    }
    tried.dedup();
    Err(RobotError::MeshNotFound {
        urdf: urdf.to_path_buf(),
        link: link.to_string(),
        uri: uri.to_string(),
        tried,
    })
}

/// Whether mesh paths may lead out of the robot's folders (see [`crate::ALLOW_OUTSIDE_MESHES_ENV`]).
fn outside_meshes_allowed() -> bool {
    std::env::var_os(crate::error::ALLOW_OUTSIDE_MESHES_ENV).is_some_and(|v| v == "1")
}

/// How many folders `path` climbs above where it starts with `..`, at its highest point (an
/// absolute path starts at its root).
fn climbs(path: &Path) -> usize {
    let (mut depth, mut lowest) = (0isize, 0isize);
    for c in path.components() {
        match c {
            Component::ParentDir => depth -= 1,
            Component::Normal(_) => depth += 1,
            _ => {}
        }
        lowest = lowest.min(depth);
    }
    lowest.unsigned_abs()
}
