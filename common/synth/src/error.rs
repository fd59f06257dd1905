//! Errors of synthetic data generation.

/// Why synthetic data could not be made.
#[derive(Debug, thiserror::Error)]
pub enum SynthError {
    #[error("invalid synthetic-data configuration: {0}")]
    Config(String),
    #[error(transparent)]
    Robot(#[from] armpose_robot::RobotError),
    #[error(transparent)]
    Dataset(#[from] armpose_dataset::DatasetError),
}
