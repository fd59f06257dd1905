//! The `--robot` argument: a path, or the project's default robot when none is given.

use std::path::PathBuf;

use anyhow::Context;
use armpose_robot::Robot;

/// Loads the robot named on the command line, or the embedded default robot.
pub fn load(path: Option<&PathBuf>) -> anyhow::Result<Robot> {
    match path {
        Some(p) => Robot::load(p).with_context(|| format!("loading robot from {}", p.display())),
        None => armpose_models::default_robot().context("loading the default robot"),
    }
}
