//! What can go wrong on the ROS 2 graph; every error names the setting, topic or type concerned.

/// An error of the DDS participant, its readers or its writers.
#[derive(Debug, thiserror::Error)]
pub enum DdsError {
    /// `ROS_DOMAIN_ID` holds something other than a domain id.
    #[error("ROS_DOMAIN_ID={value:?} is not a ROS 2 domain id (a number 0..=232)")]
    DomainId { value: String },
    /// The DDS participant could not be created (its sockets, its discovery).
    #[error("creating the DDS participant on domain {domain_id}: {reason}")]
    Participant { domain_id: u16, reason: String },
    /// The ROS 2 node could not be created.
    #[error("creating the ROS 2 node {name:?}: {reason}")]
    Node { name: String, reason: String },
    /// A topic name that is no absolute ROS 2 name.
    #[error("{topic:?} is not an absolute ROS 2 topic name ({reason})")]
    TopicName { topic: String, reason: String },
    /// A type name that is not of the form `package/msg/Type`.
    #[error("{type_name:?} is not a ROS 2 message type (package/msg/Type)")]
    TypeName { type_name: String },
    /// A reader's history depth below 1.
    #[error("{topic}: a reader's history depth must be at least 1, not {depth}")]
    Depth { topic: String, depth: i32 },
    /// A topic, reader or writer could not be created.
    #[error("{topic}: creating the {what}: {reason}")]
    Create {
        topic: String,
        what: &'static str,
        reason: String,
    },
    /// Taking a sample from a reader failed.
    #[error("{topic}: reading: {reason}")]
    Read { topic: String, reason: String },
}
