//! The robot description beside the URDF (`armpose.toml`): which links form each part,
//! which joints are estimated from the image, which joints each part votes for, the joints' roles,
//! the camera link, and hints for synthetic data. A robot without one gets a default table.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::error::RobotError;
use crate::model::{JointId, JointKind, LinkId, Robot};

/// Values of the 8-bit part-label image.
pub mod label {
    /// The sensor returned nothing (out of range, shadowed, or nothing hit).
    pub const NO_RETURN: u8 = 0;
    /// Scene background (room, furniture, floor).
    pub const BACKGROUND: u8 = 1;
    /// A robot link that belongs to no part (for example a static torso): background to the classifier.
    pub const ROBOT_STATIC: u8 = 2;
    /// Part `k` has label `FIRST_PART + k`.
    pub const FIRST_PART: u8 = 3;
    /// At most this many parts fit in a label image.
    pub const MAX_PARTS: usize = (u8::MAX - FIRST_PART) as usize + 1;

    /// Whether a label value is one of the robot's parts.
    #[inline]
    pub fn is_part(label: u8) -> bool {
        label >= FIRST_PART
    }
}

/// A classification part: a group of links, and the joints its pixels vote for.
#[derive(Debug, Clone)]
pub struct Part {
    pub name: String,
    pub links: Vec<LinkId>,
    /// Estimated joints that pixels of this part vote for: its own and its neighbours'.
    pub votes_for: Vec<JointId>,
}

/// The part table of a robot, with the estimated joints and their roles.
#[derive(Debug, Clone, Default)]
pub struct PartTable {
    /// Part `k` is labelled `label::FIRST_PART + k`.
    pub parts: Vec<Part>,
    /// For each link, its part.
    pub link_part: Vec<Option<usize>>,
    /// Joints whose 3D position is estimated from the image, in URDF order.
    pub estimated: Vec<JointId>,
    /// For each joint, the part of its child link.
    pub joint_part: Vec<Option<usize>>,
    /// Role name (shoulder, elbow, wrist, ...) to joints.
    pub roles: BTreeMap<String, Vec<JointId>>,
}

impl PartTable {
    /// The label-image value of link `l`.
    pub fn link_label(&self, l: LinkId) -> u8 {
        match self.link_part[l] {
            Some(p) => label::FIRST_PART + p as u8,
            None => label::ROBOT_STATIC,
        }
    }

    /// The label-image value of part `p`.
    pub fn part_label(p: usize) -> u8 {
        label::FIRST_PART + p as u8
    }
}

/// The description file as written (`armpose.toml`).
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Description {
    /// The URDF, relative to the description file.
    pub urdf: PathBuf,
    /// The link whose frame is the depth camera's optical frame (x right, y down, z forward).
    #[serde(default)]
    pub camera_link: Option<String>,
    /// Moving joints that are not estimated from the image (for example a head's pan and tilt).
    #[serde(default)]
    pub not_estimated: Vec<String>,
    /// Role name to joint names, for reports (shoulder, elbow, wrist).
    #[serde(default)]
    pub roles: BTreeMap<String, Vec<String>>,
    /// The parts; when empty, one part per moving link group.
    #[serde(default, rename = "part")]
    pub parts: Vec<PartSpec>,
    /// Package name to directory (relative to the description) for `package://` mesh paths.
    #[serde(default)]
    pub packages: BTreeMap<String, PathBuf>,
    /// Hints for synthetic data.
    #[serde(default)]
    pub synth: SynthHints,
}

/// One part in the description file.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PartSpec {
    pub name: String,
    pub links: Vec<String>,
    /// Joints this part votes for; default: its own joints and those of neighbouring parts.
    #[serde(default)]
    pub votes_for: Option<Vec<String>>,
}

/// Robot-specific hints for synthetic data: camera joint settings and motion ranges.
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SynthHints {
    /// Camera poses given as joint settings in degrees (for example head pan and tilt).
    #[serde(default)]
    pub camera_poses: Vec<BTreeMap<String, f64>>,
    /// Joint ranges in degrees for sampled motion, narrower than the limits (for example to keep
    /// the arms in front of the camera).
    #[serde(default)]
    pub motion_ranges_deg: BTreeMap<String, [f64; 2]>,
}

/// Loads a robot from a `.urdf`, an `armpose.toml` description, or a directory with either.
pub(crate) fn load_robot(path: &Path) -> Result<Robot, RobotError> {
    let (urdf_path, desc, desc_path) = locate(path)?;
    let base = desc_path
        .as_ref()
        .and_then(|p| p.parent())
        .unwrap_or(Path::new("."))
        .to_path_buf();
    let packages: HashMap<String, PathBuf> = desc
        .packages
        .iter()
        .map(|(k, v)| (k.clone(), base.join(v)))
        .collect();
    let mut robot = crate::urdf::load_urdf(&urdf_path, &packages)?;
    let where_ = desc_path.clone().unwrap_or_else(|| urdf_path.clone());
    apply(&mut robot, &desc, &where_)?;
    robot.synth_hints = desc.synth.clone();
    Ok(robot)
}

/// Loads a robot from URDF and description text (for models compiled into a binary). `source`
/// names the files in errors: `source/<urdf>` and `source/armpose.toml`.
pub(crate) fn load_robot_from_text(
    source: &str,
    urdf_text: &str,
    description: Option<&str>,
) -> Result<Robot, RobotError> {
    let base = Path::new(source);
    let desc_path = base.join("armpose.toml");
    let desc: Description = match description {
        Some(text) => toml::from_str(text).map_err(|e| RobotError::Description {
            path: desc_path.clone(),
            message: e.to_string(),
        })?,
        None => Description::default(),
    };
    let urdf_path = base.join(if desc.urdf.as_os_str().is_empty() {
        Path::new("robot.urdf")
    } else {
        desc.urdf.as_path()
    });
    let packages: HashMap<String, PathBuf> = desc
        .packages
        .iter()
        .map(|(k, v)| (k.clone(), base.join(v)))
        .collect();
    let mut robot = crate::urdf::parse_urdf(&urdf_path, urdf_text, &packages)?;
    apply(
        &mut robot,
        &desc,
        if description.is_some() {
            &desc_path
        } else {
            &urdf_path
        },
    )?;
    robot.synth_hints = desc.synth.clone();
    Ok(robot)
}

fn read_description(path: &Path) -> Result<Description, RobotError> {
    let text = std::fs::read_to_string(path).map_err(|source| RobotError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    toml::from_str(&text).map_err(|e| RobotError::Description {
        path: path.to_path_buf(),
        message: e.to_string(),
    })
}

/// Finds the URDF and its description for a user-given path.
fn locate(path: &Path) -> Result<(PathBuf, Description, Option<PathBuf>), RobotError> {
    let io_err = |p: &Path, msg: &str| RobotError::Io {
        path: p.to_path_buf(),
        source: std::io::Error::new(std::io::ErrorKind::NotFound, msg.to_string()),
    };
    if path.is_dir() {
        let desc = path.join("armpose.toml");
        if desc.is_file() {
            return locate(&desc);
        }
        let urdfs: Vec<PathBuf> = std::fs::read_dir(path)
            .map_err(|source| RobotError::Io {
                path: path.to_path_buf(),
                source,
            })?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|e| e == "urdf"))
            .collect();
        return match urdfs.as_slice() {
            [one] => locate(one),
            [] => Err(io_err(
                path,
                "no armpose.toml and no .urdf file in this directory",
            )),
            _ => Err(io_err(
                path,
                "several .urdf files and no armpose.toml naming one",
            )),
        };
    }
    if !path.exists() {
        return Err(io_err(path, "no such file or directory"));
    }
    match path.extension().and_then(|e| e.to_str()) {
        Some("toml") => {
            let desc = read_description(path)?;
            let urdf = path.parent().unwrap_or(Path::new(".")).join(&desc.urdf);
            Ok((urdf, desc, Some(path.to_path_buf())))
        }
        _ => {
            // A description beside the URDF that names it applies to it.
            let sibling = path.parent().unwrap_or(Path::new(".")).join("armpose.toml");
            if sibling.is_file() {
                let desc = read_description(&sibling)?;
                if desc.urdf.file_name() == path.file_name() {
                    return Ok((path.to_path_buf(), desc, Some(sibling)));
                }
            }
            Ok((path.to_path_buf(), Description::default(), None))
        }
    }
}

/// Builds the part table from the description (or the defaults) and checks every name in it.
fn apply(robot: &mut Robot, desc: &Description, path: &Path) -> Result<(), RobotError> {
    let err = |message: String| RobotError::Description {
        path: path.to_path_buf(),
        message,
    };
    let link_id = |name: &str| {
        robot
            .link(name)
            .ok_or_else(|| err(format!("unknown link '{name}'")))
    };
    let joint_id = |name: &str| {
        robot
            .joint(name)
            .ok_or_else(|| err(format!("unknown joint '{name}'")))
    };

    let n_links = robot.links.len();
    let mut link_part = vec![None; n_links];
    let mut parts: Vec<(String, Vec<LinkId>)> = Vec::new();
    if desc.parts.is_empty() {
        // Default: the links rigidly attached below each moving joint form one part,
        // named after its top link; links rigid with the root belong to no part.
        for &j in &robot.topo_order {
            let joint = &robot.joints[j];
            let part = if joint.kind == JointKind::Fixed {
                link_part[joint.parent]
            } else {
                parts.push((robot.links[joint.child].name.clone(), Vec::new()));
                Some(parts.len() - 1)
            };
            link_part[joint.child] = part;
            if let Some(p) = part {
                parts[p].1.push(joint.child);
            }
        }
    } else {
        for spec in &desc.parts {
            if parts.iter().any(|(n, _)| n == &spec.name) {
                return Err(err(format!("part '{}' is listed twice", spec.name)));
            }
            let mut links = Vec::new();
            for l in &spec.links {
                let id = link_id(l)?;
                if let Some(other) = link_part[id] {
                    let other: usize = other;
                    return Err(err(format!(
                        "link '{l}' is in parts '{}' and '{}'",
                        parts[other].0, spec.name
                    )));
                }
                link_part[id] = Some(parts.len());
                links.push(id);
            }
            parts.push((spec.name.clone(), links));
        }
    }
    if parts.len() > label::MAX_PARTS {
        return Err(err(format!(
            "{} parts, at most {} fit in a label image",
            parts.len(),
            label::MAX_PARTS
        )));
    }

    let joint_part: Vec<Option<usize>> = robot.joints.iter().map(|j| link_part[j.child]).collect();
    let mut excluded = Vec::new();
    for name in &desc.not_estimated {
        excluded.push(joint_id(name)?);
    }
    let estimated: Vec<JointId> = (0..robot.joints.len())
        .filter(|&j| {
            robot.joints[j].kind != JointKind::Fixed
                && !excluded.contains(&j)
                && joint_part[j].is_some()
        })
        .collect();

    // Neighbouring parts: a joint joins a link of one part to a link of another.
    let mut neighbours = vec![Vec::new(); parts.len()];
    for j in &robot.joints {
        if let (Some(a), Some(b)) = (link_part[j.parent], link_part[j.child])
            && a != b
        {
            neighbours[a].push(b);
            neighbours[b].push(a);
        }
    }
    let mut table_parts = Vec::with_capacity(parts.len());
    for (p, (name, links)) in parts.into_iter().enumerate() {
        let spec = desc.parts.iter().find(|s| s.name == name);
        let votes_for = match spec.and_then(|s| s.votes_for.as_ref()) {
            Some(names) => {
                let mut v = Vec::new();
                for n in names {
                    let j = joint_id(n)?;
                    if !estimated.contains(&j) {
                        return Err(err(format!(
                            "part '{name}' votes for joint '{n}', which is not estimated"
                        )));
                    }
                    v.push(j);
                }
                v.sort_unstable();
                v
            }
            None => estimated
                .iter()
                .copied()
                .filter(|&j| joint_part[j].is_some_and(|q| q == p || neighbours[p].contains(&q)))
                .collect(),
        };
        table_parts.push(Part {
            name,
            links,
            votes_for,
        });
    }

    let mut roles = BTreeMap::new();
    for (role, names) in &desc.roles {
        let mut ids = Vec::new();
        for n in names {
            let j = joint_id(n)?;
            if !estimated.contains(&j) {
                return Err(err(format!(
                    "role '{role}' names joint '{n}', which is not estimated"
                )));
            }
            ids.push(j);
        }
        roles.insert(role.clone(), ids);
    }
    let camera_link = match &desc.camera_link {
        Some(name) => Some(link_id(name)?),
        None => None,
    };
    for (joint, _) in desc.synth.motion_ranges_deg.iter() {
        joint_id(joint)?;
    }
    for pose in &desc.synth.camera_poses {
        for joint in pose.keys() {
            joint_id(joint)?;
        }
    }
    robot.camera_link = camera_link;
    robot.parts = PartTable {
        parts: table_parts,
        link_part,
        estimated,
        joint_part,
        roles,
    };
    Ok(())
}
