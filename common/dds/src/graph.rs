//! The graph as discovery sees it: the topics remote writers offer, and what changed since the
//! last look (writers found and lost, QoS that keeps a reader and a writer apart).

use std::collections::{BTreeMap, HashMap};
use std::fmt;

use ros2_client::dds::rustdds::{
    DomainParticipant, DomainParticipantStatusEvent, GUID, QosPolicies,
    discovery::DiscoveredWriterData,
};

use crate::names;
use crate::qos::{OfferedTopic, offered};

/// A change on the graph, as [`crate::Participant::events`] reports it; its `Display` is a log line.
#[derive(Debug, Clone, PartialEq)]
pub enum GraphEvent {
    /// A remote writer appeared.
    WriterFound(OfferedTopic),
    /// A remote writer left (or its participant's lease ran out); `None`: of a topic not seen.
    WriterLost {
        /// The ROS 2 topic it wrote, when known.
        topic: Option<String>,
    },
    /// A reader and a writer on `topic` do not match because of their QoS.
    QosMismatch {
        /// The ROS 2 topic.
        topic: String,
        /// Who asks for what and who offers what.
        what: String,
    },
}

impl fmt::Display for GraphEvent {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            GraphEvent::WriterFound(o) => write!(
                f,
                "writer found: {} ({}, {})",
                o.topic,
                o.ros_type,
                describe(o.reliable, o.transient_local)
            ),
            GraphEvent::WriterLost { topic: Some(t) } => write!(f, "writer lost: {t}"),
            GraphEvent::WriterLost { topic: None } => {
                write!(f, "writer lost (of a topic not seen)")
            }
            GraphEvent::QosMismatch { topic, what } => write!(f, "QoS mismatch on {topic}: {what}"),
        }
    }
}

/// `reliable, transient-local` and the like.
fn describe(reliable: bool, transient_local: bool) -> String {
    format!(
        "{}, {}",
        if reliable { "reliable" } else { "best effort" },
        if transient_local {
            "transient-local"
        } else {
            "volatile"
        }
    )
}

fn describe_qos(q: &QosPolicies) -> String {
    let (r, t) = offered(q);
    describe(r, t)
}

/// What one writer offers, when it writes a ROS 2 topic.
fn offer_of(topic: &str, type_name: &str, qos: &QosPolicies) -> Option<OfferedTopic> {
    let (reliable, transient_local) = offered(qos);
    Some(OfferedTopic {
        topic: names::ros_topic(topic)?,
        ros_type: names::ros_type(type_name).unwrap_or_else(|| type_name.to_string()),
        reliable,
        transient_local,
    })
}

/// The topics of remote writers, one per topic: reliable (transient-local) only when every
/// writer of it is, so that a reader asking for that matches them all.
pub(crate) fn offered_topics(own: GUID, writers: &[DiscoveredWriterData]) -> Vec<OfferedTopic> {
    let mut topics: BTreeMap<String, OfferedTopic> = BTreeMap::new();
    for w in writers {
        let d = &w.publication_topic_data;
        if d.key.prefix == own.prefix {
            continue;
        }
        let Some(o) = offer_of(&d.topic_name, &d.type_name, &d.qos()) else {
            continue;
        };
        topics
            .entry(o.topic.clone())
            .and_modify(|t| {
                t.reliable &= o.reliable;
                t.transient_local &= o.transient_local;
            })
            .or_insert(o);
    }
    topics.into_values().collect()
}

/// Turns the participant's status events into [`GraphEvent`]s, remembering each remote writer's
/// topic so that its loss can name it.
pub(crate) struct Graph {
    /// This participant (its endpoints share its GUID's prefix).
    own: GUID,
    /// Remote writers seen: their ROS 2 topic, `None` for a writer of no ROS 2 topic.
    writers: HashMap<GUID, Option<String>>,
}

impl Graph {
    pub(crate) fn new(own: GUID) -> Graph {
        Graph {
            own,
            writers: HashMap::new(),
        }
    }

    /// The event `ev` is on the ROS 2 graph, if it is one worth reporting.
    pub(crate) fn event(
        &mut self,
        ev: DomainParticipantStatusEvent,
        dp: &DomainParticipant,
    ) -> Option<GraphEvent> {
        match ev {
            DomainParticipantStatusEvent::WriterDetected { writer } => {
                if writer.guid.prefix == self.own.prefix || self.writers.contains_key(&writer.guid)
                {
                    return None;
                }
                let offer = offer_of(&writer.topic_name, &writer.type_name, &writer.qos);
                self.writers
                    .insert(writer.guid, offer.as_ref().map(|o| o.topic.clone()));
                offer.map(GraphEvent::WriterFound)
            }
            DomainParticipantStatusEvent::WriterLost { guid, .. } => {
                if guid.prefix == self.own.prefix {
                    return None;
                }
                match self.writers.remove(&guid) {
                    Some(None) => None,
                    Some(Some(topic)) => Some(GraphEvent::WriterLost { topic: Some(topic) }),
                    None => Some(GraphEvent::WriterLost { topic: None }),
                }
            }
            DomainParticipantStatusEvent::RemoteWriterQosIncompatible {
                remote_writer,
                requested_qos,
                offered_qos,
                ..
            } => {
                let topic = match self.writers.get(&remote_writer) {
                    Some(t) => t.clone(),
                    None => dp
                        .discovered_writers()
                        .iter()
                        .find(|w| w.writer_proxy.remote_writer_guid == remote_writer)
                        .and_then(|w| names::ros_topic(&w.publication_topic_data.topic_name)),
                }?;
                Some(GraphEvent::QosMismatch {
                    topic,
                    what: mismatch(
                        "a reader here",
                        &requested_qos,
                        "the remote writer",
                        &offered_qos,
                    ),
                })
            }
            DomainParticipantStatusEvent::RemoteReaderQosIncompatible {
                remote_reader,
                requested_qos,
                offered_qos,
                ..
            } => {
                let topic = dp
                    .discovered_readers()
                    .iter()
                    .find(|r| r.reader_proxy.remote_reader_guid == remote_reader)
                    .and_then(|r| names::ros_topic(r.subscription_topic_data.topic_name()))?;
                Some(GraphEvent::QosMismatch {
                    topic,
                    what: mismatch(
                        "a remote reader",
                        &requested_qos,
                        "a writer here",
                        &offered_qos,
                    ),
                })
            }
            _ => None,
        }
    }
}

/// `a remote reader asks for reliable, transient-local; a writer here offers reliable, volatile
/// (Durability)`.
fn mismatch(reader: &str, requested: &QosPolicies, writer: &str, offered: &QosPolicies) -> String {
    let policy = offered
        .compliance_failure_wrt(requested)
        .map(|p| format!(" ({p:?})"))
        .unwrap_or_default();
    format!(
        "{reader} asks for {}; {writer} offers {}{policy}",
        describe_qos(requested),
        describe_qos(offered)
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use ros2_client::dds::rustdds::{QosPolicyBuilder, policy};

    #[test]
    fn events_read_as_log_lines() {
        let o = OfferedTopic {
            topic: "/camera/depth/image_raw".into(),
            ros_type: "sensor_msgs/msg/Image".into(),
            reliable: false,
            transient_local: false,
        };
        assert_eq!(
            GraphEvent::WriterFound(o).to_string(),
            "writer found: /camera/depth/image_raw (sensor_msgs/msg/Image, best effort, volatile)"
        );
        assert_eq!(
            GraphEvent::WriterLost {
                topic: Some("/tf".into())
            }
            .to_string(),
            "writer lost: /tf"
        );
        let requested = QosPolicyBuilder::new()
            .reliable(ros2_client::dds::rustdds::Duration::from_millis(100))
            .durability(policy::Durability::TransientLocal)
            .build();
        let offered = QosPolicyBuilder::new().best_effort().build();
        let what = mismatch("a reader here", &requested, "the remote writer", &offered);
        assert_eq!(
            what,
            "a reader here asks for reliable, transient-local; the remote writer offers best \
             effort, volatile (Durability)"
        );
    }

    #[test]
    fn only_ros_topics_are_offered() {
        let q = QosPolicies::qos_none();
        assert_eq!(
            offer_of(
                "ros_discovery_info",
                "rmw_dds_common::msg::dds_::ParticipantEntitiesInfo_",
                &q
            ),
            None
        );
        let o = offer_of("rt/tf", "tf2_msgs::msg::dds_::TFMessage_", &q).unwrap();
        assert_eq!(
            (o.topic.as_str(), o.ros_type.as_str()),
            ("/tf", "tf2_msgs/msg/TFMessage")
        );
    }
}
