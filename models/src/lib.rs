//! The project's own models, compiled into the binaries so that the defaults work from anywhere:
//! the default robot and the forest trained for it (see models/README.md for how it was made).

use std::path::Path;

use armpose_forest::{Forest, ForestError};
use armpose_robot::{Robot, RobotError};

/// The default robot's URDF (a dual-arm robot on the published WAM kinematics; see dual_wam/generate.py).
pub const DEFAULT_ROBOT_URDF: &str = include_str!("../dual_wam/dual_wam.urdf");
/// The default robot's armpose description (parts, estimated joints, roles, camera).
pub const DEFAULT_ROBOT_DESCRIPTION: &str = include_str!("../dual_wam/armpose.toml");
/// Where the default robot lives in the source tree (for messages and manifests).
pub const DEFAULT_ROBOT_SOURCE: &str = "models/dual_wam";
/// The shipped forest file of the default robot.
pub const DEFAULT_FOREST_BYTES: &[u8] = include_bytes!("../dual_wam/dual_wam.forest");
/// Its path in the source tree (for messages).
pub const DEFAULT_FOREST_SOURCE: &str = "models/dual_wam/dual_wam.forest";

/// The third-party Franka Panda's folder in the source tree (URDF, meshes, licence; see
/// models/franka_panda/README.md), for the tests and benchmarks that need a real robot with meshes.
pub const PANDA_DIR: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/franka_panda");
/// The Panda's URDF in [`PANDA_DIR`].
pub const PANDA_URDF: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/franka_panda/panda.urdf");

/// The default robot, from the embedded files.
pub fn default_robot() -> Result<Robot, RobotError> {
    Robot::from_text(
        DEFAULT_ROBOT_SOURCE,
        DEFAULT_ROBOT_URDF,
        Some(DEFAULT_ROBOT_DESCRIPTION),
    )
}

/// The shipped forest of the default robot, from the embedded file.
pub fn default_forest() -> Result<Forest, ForestError> {
    armpose_forest::model_file::decode_embedded(
        DEFAULT_FOREST_BYTES,
        Path::new(DEFAULT_FOREST_SOURCE),
    )
}

/// The shipped forest's header (robot, classes, tuned run-time parameters), without its trees.
pub fn default_forest_header() -> Result<armpose_forest::ForestHeader, ForestError> {
    armpose_forest::model_file::decode_header(
        DEFAULT_FOREST_BYTES,
        Path::new(DEFAULT_FOREST_SOURCE),
    )
}

/// The header of the forest in `path`, or of the shipped forest when there is none.
pub fn forest_header(path: Option<&Path>) -> Result<armpose_forest::ForestHeader, ForestError> {
    match path {
        Some(p) => armpose_forest::model_file::read_header(p),
        None => default_forest_header(),
    }
}

/// The position scale of a joint estimate stored in the forest of `path` (or the shipped one)
/// by `armpose tune-votes`, else the correction's default.
pub fn position_sigma(path: Option<&Path>) -> Result<f64, ForestError> {
    Ok(forest_header(path)?
        .position_sigma_m
        .unwrap_or(armpose_robot::CorrectParams::default().position_sigma_m))
}

/// The forest in `path`, or the shipped forest when there is none; either must have been trained
/// for `robot` (same name and table hash), else [`ForestError::WrongRobot`]. Returns the forest and
/// where it came from, for messages.
pub fn forest_for(path: Option<&Path>, robot: &Robot) -> Result<(Forest, String), ForestError> {
    let hash = robot.table_hash();
    match path {
        Some(p) => Ok((
            armpose_forest::model_file::load_for_robot(p, &robot.name, &hash)?,
            p.display().to_string(),
        )),
        None => {
            let f = default_forest()?;
            if f.header.robot_name != robot.name || f.header.robot_hash != hash {
                return Err(ForestError::WrongRobot {
                    path: Path::new(DEFAULT_FOREST_SOURCE).to_path_buf(),
                    found: armpose_forest::error::robot_label(
                        &f.header.robot_name,
                        &f.header.robot_hash,
                    ),
                    expected: armpose_forest::error::robot_label(&robot.name, &hash),
                });
            }
            Ok((f, DEFAULT_FOREST_SOURCE.to_string()))
        }
    }
}
