//! The messages and topics of the armpose pipeline, and nothing else: every type that crosses a
//! process boundary is defined here, once.
//!
//! All messages are `#[repr(C)]` plain data (fixed-size integers, floats and arrays of them) so that
//! a consumer in another language (Python through the `iceoryx2` package, C, C++) can read them
//! from shared memory with the same layout; each has an explicit iceoryx2 type name. Images and
//! votes are iceoryx2 slices with a user header; everything else has a fixed capacity.
//!
//! Every frame-derived message starts with a [`FrameMeta`]: format version, sequence number,
//! capture time, robot identity and a trace of per-stage receive/publish times.

mod meta;
mod payload;
mod topic;

pub use meta::{FrameMeta, StageId, Trace, flags, now_ns, robot_hash_u64};
pub use payload::{
    DepthHeader, EncoderReading, JointEstimate, JointEstimates, LabelHeader, LabelPixel, Pose,
    PoseStatus, ROBOT_NAMES_BYTES, RobotInfo, Truth, Vote, VotesHeader,
};
pub use topic::{DEFAULT_NAMESPACE, Topic, TopicKind, topics};

/// Version of the message layouts; a consumer refuses messages of another version.
pub const FORMAT_VERSION: u32 = 2;
/// Capacity for actuated joints (encoder readings, corrected angles).
pub const MAX_JOINTS: usize = 64;
/// Capacity for estimated joints (joint estimates, joint positions).
pub const MAX_ESTIMATED: usize = 48;
/// Default cap on the votes per joint in a votes message.
pub const DEFAULT_VOTES_PER_JOINT: usize = 1024;
