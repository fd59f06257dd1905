//! Live ROS 2 over DDS, in pure Rust (ros2-client and rustdds): a [`Participant`] with a ROS 2
//! node, what its graph offers ([`Participant::offered`], [`Participant::events`]), readers of
//! raw CDR ([`RawReader`]: the bytes an MCAP message holds, for [`armpose_ros2::cdr::decode`])
//! and a [`DdsSink`] that publishes what an [`armpose_ros2::write::MessageSink`] is given.
//!
//! By default the participant stays on 127.0.0.1 ([`DdsOptions::from_env`]). Its sockets still
//! bind every address (rustdds's interface list chooses what it announces and where it sends
//! multicast, not what it accepts), so tests run in a private network namespace ([`netns`]).

mod buffer;
mod error;
mod graph;
pub mod names;
pub mod netns;
mod options;
mod participant;
mod qos;
mod raw;
mod sink;

pub use buffer::RECEIVE_BUFFER;
pub use error::DdsError;
pub use graph::GraphEvent;
pub use options::{DdsOptions, MAX_DOMAIN_ID, domain_id_of};
pub use participant::{Participant, RawReader};
pub use qos::{FRAME_WINDOW, OfferedTopic, ReaderQos};
pub use sink::DdsSink;
