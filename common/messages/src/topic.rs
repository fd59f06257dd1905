//! The topics: their names and the limits each service is created with.

/// The namespace of the pipeline's topics unless one is given (`--namespace`, `ARMPOSE_NAMESPACE`).
pub const DEFAULT_NAMESPACE: &str = "armpose";

/// What a topic carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TopicKind {
    /// `[u16]` slice with [`crate::DepthHeader`].
    Depth,
    /// [`crate::EncoderReading`].
    Encoders,
    /// `[LabelPixel]` slice with [`crate::LabelHeader`].
    Labels,
    /// `[Vote]` slice with [`crate::VotesHeader`].
    Votes,
    /// [`crate::JointEstimates`].
    Joints,
    /// [`crate::Pose`].
    Pose,
    /// [`crate::Truth`].
    Truth,
    /// [`crate::RobotInfo`].
    Robot,
    /// [`crate::FrameMeta`] of each frame a recorder has written.
    Recorded,
}

/// A topic: its name under the pipeline's namespace and its iceoryx2 limits. Every process opens
/// a topic with these same limits, so whichever starts first creates it the same way.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Topic {
    /// Name under the namespace: the service is `<namespace>/<name>` (publish-subscribe, plus an
    /// event service of the same name that wakes the subscribers).
    pub name: &'static str,
    pub kind: TopicKind,
    /// Publishers at once (a restarted stage's new publisher may overlap the dead one's).
    pub max_publishers: usize,
    /// Subscribers at once: the pipeline's own plus room for plug-in consumers.
    pub max_subscribers: usize,
    /// Samples a subscriber buffers; older ones are overwritten (safe overflow).
    pub buffer: usize,
    /// Samples a late subscriber may request from the past.
    pub history: usize,
    /// Samples a subscriber may hold at once.
    pub borrowed: usize,
}

/// The pipeline's topics.
pub mod topics {
    use super::{Topic, TopicKind};

    /// Depth frames from the source (or any camera driver).
    pub const DEPTH: Topic = Topic {
        name: "depth",
        kind: TopicKind::Depth,
        max_publishers: 2,
        max_subscribers: 6,
        buffer: 2,
        history: 0,
        borrowed: 1,
    };
    /// Joint encoder readings (the source or the robot's driver, at its own rate).
    pub const ENCODERS: Topic = Topic {
        name: "encoders",
        kind: TopicKind::Encoders,
        max_publishers: 2,
        max_subscribers: 6,
        buffer: 256,
        history: 0,
        borrowed: 2,
    };
    /// Per-pixel part labels and confidences.
    pub const LABELS: Topic = Topic {
        name: "labels",
        kind: TopicKind::Labels,
        max_publishers: 2,
        max_subscribers: 6,
        buffer: 2,
        history: 0,
        borrowed: 1,
    };
    /// Joint votes, at most K per joint.
    pub const VOTES: Topic = Topic {
        name: "votes",
        kind: TopicKind::Votes,
        max_publishers: 2,
        max_subscribers: 6,
        buffer: 2,
        history: 0,
        borrowed: 1,
    };
    /// Joint estimates with confidences.
    pub const JOINTS: Topic = Topic {
        name: "joints",
        kind: TopicKind::Joints,
        max_publishers: 2,
        max_subscribers: 8,
        buffer: 4,
        history: 0,
        borrowed: 2,
    };
    /// The corrected pose: the pipeline's output.
    pub const POSE: Topic = Topic {
        name: "pose",
        kind: TopicKind::Pose,
        max_publishers: 2,
        max_subscribers: 12,
        buffer: 16,
        history: 1,
        borrowed: 2,
    };
    /// Ground truth, for evaluators only.
    pub const TRUTH: Topic = Topic {
        name: "truth",
        kind: TopicKind::Truth,
        max_publishers: 2,
        max_subscribers: 8,
        buffer: 64,
        history: 0,
        borrowed: 2,
    };

    /// The robot the pipeline runs, with its joint names in the order of a pose's angles; a
    /// late subscriber gets the last one.
    pub const ROBOT: Topic = Topic {
        name: "robot",
        kind: TopicKind::Robot,
        max_publishers: 2,
        max_subscribers: 12,
        buffer: 2,
        history: 1,
        borrowed: 1,
    };

    /// A recorder's acknowledgement of each frame it has written (`armpose record --format
    /// mcap`), which a lockstep source with `--lockstep-recorder` waits for.
    pub const RECORDED: Topic = Topic {
        name: "recorded",
        kind: TopicKind::Recorded,
        max_publishers: 2,
        max_subscribers: 4,
        buffer: 16,
        history: 0,
        borrowed: 2,
    };

    /// Every topic.
    pub const ALL: [Topic; 9] = [
        DEPTH, ENCODERS, LABELS, VOTES, JOINTS, POSE, TRUTH, ROBOT, RECORDED,
    ];

    /// The topic of a name.
    pub fn by_name(name: &str) -> Option<Topic> {
        ALL.into_iter().find(|t| t.name == name)
    }
}

impl Topic {
    /// The iceoryx2 service name of this topic in `namespace`.
    pub fn service_name(&self, namespace: &str) -> String {
        format!("{namespace}/{}", self.name)
    }
}
