//! ROS 2 recordings in and out: the ROS 2 messages armpose reads (depth `Image`, `CameraInfo`,
//! `JointState`, `/tf`) and writes (labels, joint markers, poses, the robot description), their
//! CDR encoding, and MCAP files with the `ros2` profile, `ros2msg` schemas and `cdr` messages, as
//! `ros2 bag record` writes them (a `.mcap` file, or a rosbag2 folder holding one).
//!
//! No DDS: these are files, read and written with the `mcap` and `cdr-encoding` crates.

pub mod cdr;
pub mod convert;
pub mod error;
pub mod msg;
pub mod read;
pub mod schema;
pub mod tf;
pub mod topics;
pub mod write;

pub use error::Ros2Error;
pub use read::{ChannelInfo, Recording};
pub use schema::RosMessage;
pub use write::RecordingWriter;
