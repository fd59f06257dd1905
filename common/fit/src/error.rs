//! Errors of the dense fit.

/// What can go wrong setting up or running a dense fit.
#[derive(Debug, thiserror::Error)]
pub enum FitError {
    /// A link's geometry cannot be turned into a distance grid.
    #[error("robot '{robot}', link '{link}': {message}")]
    Geometry {
        robot: String,
        link: String,
        message: String,
    },
    /// A setting is out of range.
    #[error("dense fit setting {name}: {message}")]
    Params { name: &'static str, message: String },
    /// The frame does not fit what the fit was given (sizes, intrinsics, lengths).
    #[error("dense fit input: {0}")]
    Input(String),
    /// The fit was built for another robot.
    #[error("the dense fit was built for robot '{built_for}', not '{got}'")]
    Robot { built_for: String, got: String },
    /// The kinematics refused the configuration.
    #[error(transparent)]
    Kinematics(#[from] armpose_robot::RobotError),
}
