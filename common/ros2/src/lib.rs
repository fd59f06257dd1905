//! ROS 2 recordings in and out: the ROS 2 messages armpose reads (depth `Image`, `CameraInfo`,
//! `JointState`, `/tf`) and writes (labels, joint markers, poses, the robot description), their
//! CDR encoding, and MCAP files with the `ros2` profile, `ros2msg` schemas and `cdr` messages, as
//! `ros2 bag record` writes them (a `.mcap` file, or a rosbag2 folder holding one); and the
//! mapping from those messages to armpose frames ([`frames::FrameMapper`]), which a recording's
//! replay and a live ROS 2 source share.
//!
//! No DDS: these are files, read and written with the `mcap` and `cdr-encoding` crates, and CDR
//! bytes however they came.

pub mod cdr;
pub mod convert;
pub mod error;
pub mod frames;
pub mod msg;
pub mod read;
pub mod schema;
pub mod tf;
pub mod topics;
pub mod write;

pub use error::Ros2Error;
pub use frames::{CameraChange, CameraPoseSource, FrameMapper, ImageHead, stamp_of};
pub use read::{ChannelInfo, Recording};
pub use schema::RosMessage;
pub use write::RecordingWriter;
