//! Errors of robot loading and description parsing.

use std::path::PathBuf;

/// The environment variable that lets mesh paths lead out of the robot's folders with `..`
/// (`armpose --allow-outside-meshes` sets it for itself and the stages it starts).
pub const ALLOW_OUTSIDE_MESHES_ENV: &str = "ARMPOSE_ALLOW_OUTSIDE_MESHES";

/// Why a robot could not be loaded. Every variant names the file and the element at fault.
#[derive(Debug, thiserror::Error)]
pub enum RobotError {
    #[error("cannot read {path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: not a valid URDF: {message}")]
    Urdf { path: PathBuf, message: String },
    #[error("{path}: {element}: {value} is not a finite number")]
    NotFinite {
        path: PathBuf,
        element: String,
        value: f64,
    },
    #[error("{path}: {what} ({found}) is more than this loader takes ({limit})")]
    TooLarge {
        path: PathBuf,
        what: &'static str,
        found: u64,
        limit: u64,
    },
    #[error(
        "{urdf}: link '{link}': mesh '{uri}' leads out of {root} (with `..`); allow it with \
         --allow-outside-meshes (or {ALLOW_OUTSIDE_MESHES_ENV}=1) if it is meant"
    )]
    MeshOutside {
        urdf: PathBuf,
        link: String,
        uri: String,
        root: PathBuf,
    },
    #[error(
        "{path}: joint '{joint}' has unknown type '{kind}' (expected revolute, continuous, prismatic or fixed)"
    )]
    UnknownJointType {
        path: PathBuf,
        joint: String,
        kind: String,
    },
    #[error(
        "{path}: joint '{joint}' has type '{kind}', which armpose does not support (revolute, continuous, prismatic or fixed)"
    )]
    UnsupportedJointType {
        path: PathBuf,
        joint: String,
        kind: String,
    },
    #[error("{path}: joint '{joint}' names unknown {role} link '{link}'")]
    UnknownLink {
        path: PathBuf,
        joint: String,
        role: &'static str,
        link: String,
    },
    #[error("{path}: link '{link}' is the child of two joints ('{first}' and '{second}')")]
    TwoParents {
        path: PathBuf,
        link: String,
        first: String,
        second: String,
    },
    #[error("{path}: the kinematic tree must have exactly one root link, found {}: {}", roots.len(), roots.join(", "))]
    Roots { path: PathBuf, roots: Vec<String> },
    #[error("{path}: the joints form a cycle through link '{link}'")]
    Cycle { path: PathBuf, link: String },
    #[error("{path}: joint '{joint}' mimics unknown joint '{target}'")]
    UnknownMimic {
        path: PathBuf,
        joint: String,
        target: String,
    },
    #[error("{path}: joint '{joint}' mimics '{target}', which is itself fixed or a mimic")]
    BadMimic {
        path: PathBuf,
        joint: String,
        target: String,
    },
    #[error("{path}: joint '{joint}' has a zero-length axis")]
    ZeroAxis { path: PathBuf, joint: String },
    #[error("{path}: joint '{joint}' has limits lower {lower} > upper {upper}")]
    BadLimits {
        path: PathBuf,
        joint: String,
        lower: f64,
        upper: f64,
    },
    #[error("{urdf}: link '{link}': mesh '{uri}' not found (looked for {})", tried.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", "))]
    MeshNotFound {
        urdf: PathBuf,
        link: String,
        uri: String,
        tried: Vec<PathBuf>,
    },
    #[error("{urdf}: link '{link}': cannot load mesh {path}: {message}")]
    MeshLoad {
        urdf: PathBuf,
        link: String,
        path: PathBuf,
        message: String,
    },
    #[error("{path}: robot description: {message}")]
    Description { path: PathBuf, message: String },
    #[error("unknown joint '{0}'")]
    UnknownJoint(String),
    #[error("joint configuration has {got} values, the robot has {expected} actuated joints")]
    ConfigLength { expected: usize, got: usize },
    #[error(
        "robot '{robot}': {got} joint estimates given, the robot has {expected} estimated joints"
    )]
    EstimateCount {
        robot: String,
        expected: usize,
        got: usize,
    },
    #[error(
        "robot '{robot}' carries no camera link: the camera pose in the robot base frame must be given"
    )]
    NoCameraPose { robot: String },
    #[error("robot '{robot}': {what} is not finite")]
    NonFiniteInput { robot: String, what: String },
    #[error("kinematic correction parameters: {0}")]
    CorrectParams(String),
    #[error(
        "this corrector was built for robot '{built_for}'; robot '{got}' differs from it (name, actuated joints, estimated joints or camera link)"
    )]
    CorrectorRobot { built_for: String, got: String },
}
