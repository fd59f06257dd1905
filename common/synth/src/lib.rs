//! Synthetic training data, the way the paper made it: the robot in many joint configurations,
//! camera poses and backgrounds, rendered through the structured-light sensor model, with the
//! ground truth of every joint and simulated encoders.
//!
//! Every frame is a pure function of the configuration's seed and the frame's index, so frames can
//! be rendered in parallel and the same seed gives the same bytes whatever the thread count.

pub mod camera;
pub mod config;
pub mod encoders;
pub mod error;
pub mod generator;
pub mod motion;
mod occluders;
mod rng;
pub mod room;
pub mod write;

pub use config::{Background, CameraPoseError, CameraSpec, OccluderConfig, SynthConfig};
pub use error::SynthError;
pub use generator::{Generator, SynthFrame};
pub use write::write_dataset;
