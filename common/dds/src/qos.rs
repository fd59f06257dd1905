//! What a writer offers and how a reader subscribes, and the DDS QoS of each.

use std::time::Duration as StdDuration;

use ros2_client::dds::rustdds::{
    Duration, QosPolicies, QosPolicyBuilder,
    policy::{self, History, Reliability, ResourceLimits},
};

/// How long a reliable reader's or latched writer's operations may wait (the DDS default).
const MAX_BLOCKING: StdDuration = StdDuration::from_millis(100);

/// Unacknowledged samples a frame writer keeps for a reliable reader before it drops new ones.
pub const FRAME_WINDOW: i32 = 4;

/// What a remote writer offers on a topic.
#[derive(Debug, Clone, PartialEq)]
pub struct OfferedTopic {
    /// The ROS 2 topic name, e.g. `/camera/depth/image_raw`.
    pub topic: String,
    /// The ROS 2 type name, e.g. `sensor_msgs/msg/Image`.
    pub ros_type: String,
    /// Every writer of the topic is reliable.
    pub reliable: bool,
    /// Every writer of the topic is transient-local (latched).
    pub transient_local: bool,
}

/// How a reader subscribes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReaderQos {
    /// Reliable (else best effort).
    pub reliable: bool,
    /// Transient-local: a late reader gets the writer's kept samples (else volatile).
    pub transient_local: bool,
    /// Keep-last depth: the samples kept until taken.
    pub depth: i32,
}

impl ReaderQos {
    /// What matches the offer: reliable iff offered reliable, transient-local iff offered.
    pub fn matching(o: &OfferedTopic, depth: i32) -> ReaderQos {
        ReaderQos {
            reliable: o.reliable,
            transient_local: o.transient_local,
            depth,
        }
    }

    /// The DDS QoS of this reader.
    pub(crate) fn policies(&self) -> QosPolicies {
        QosPolicyBuilder::new()
            .reliability(reliability(self.reliable, MAX_BLOCKING))
            .durability(durability(self.transient_local))
            .history(History::KeepLast {
                depth: self.depth.max(1),
            })
            .build()
    }
}

/// The DDS QoS of a [`crate::DdsSink`] channel's writer. Both are reliable (a reliable writer
/// serves best-effort readers too). Latched: transient-local, keep-last 1. Frames: volatile,
/// keep-last 1, at most [`FRAME_WINDOW`] samples unacknowledged, and no wait when that is full.
pub(crate) fn writer_policies(latched: bool) -> QosPolicies {
    let b = QosPolicyBuilder::new()
        .durability(durability(latched))
        .history(History::KeepLast { depth: 1 });
    if latched {
        b.reliability(reliability(true, MAX_BLOCKING)).build()
    } else {
        b.reliability(reliability(true, StdDuration::ZERO))
            .resource_limits(ResourceLimits {
                max_samples: FRAME_WINDOW,
                max_instances: 1,
                max_samples_per_instance: FRAME_WINDOW,
            })
            .build()
    }
}

fn reliability(reliable: bool, max_blocking: StdDuration) -> Reliability {
    if reliable {
        Reliability::Reliable {
            max_blocking_time: Duration::from_std(max_blocking),
        }
    } else {
        Reliability::BestEffort
    }
}

fn durability(transient_local: bool) -> policy::Durability {
    if transient_local {
        policy::Durability::TransientLocal
    } else {
        policy::Durability::Volatile
    }
}

/// Whether a writer's SEDP announcement offers reliable and transient-local delivery. A policy
/// left out of the announcement has its DDS default for writers: reliable, volatile.
pub(crate) fn offered(qos: &QosPolicies) -> (bool, bool) {
    let reliable = !matches!(qos.reliability(), Some(Reliability::BestEffort));
    let transient_local = matches!(
        qos.durability(),
        Some(
            policy::Durability::TransientLocal
                | policy::Durability::Transient
                | policy::Durability::Persistent
        )
    );
    (reliable, transient_local)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn offer(reliable: bool, transient_local: bool) -> OfferedTopic {
        OfferedTopic {
            topic: "/tf_static".into(),
            ros_type: "tf2_msgs/msg/TFMessage".into(),
            reliable,
            transient_local,
        }
    }

    #[test]
    fn a_reader_asks_for_what_is_offered() {
        for (r, t) in [(true, true), (true, false), (false, false), (false, true)] {
            let q = ReaderQos::matching(&offer(r, t), 5);
            assert_eq!(
                q,
                ReaderQos {
                    reliable: r,
                    transient_local: t,
                    depth: 5
                }
            );
            let p = q.policies();
            assert_eq!(p.is_reliable(), r);
            assert_eq!(offered(&p), (r, t));
            assert_eq!(p.history(), Some(History::KeepLast { depth: 5 }));
            // a reader asking no more than the offer matches it (DDS's requested-offered rule)
            let writer = QosPolicyBuilder::new()
                .reliability(reliability(r, MAX_BLOCKING))
                .durability(durability(t))
                .build();
            assert_eq!(writer.compliance_failure_wrt(&p), None, "{r} {t}");
        }
    }

    #[test]
    fn an_announcement_without_a_policy_has_the_writer_defaults() {
        assert_eq!(offered(&QosPolicies::qos_none()), (true, false));
    }

    #[test]
    fn frame_writers_never_wait_and_latched_ones_keep_their_last_sample() {
        let frames = writer_policies(false);
        assert_eq!(
            frames.reliable_max_blocking_time(),
            Some(Duration::from_std(StdDuration::ZERO))
        );
        assert_eq!(offered(&frames), (true, false));
        assert_eq!(
            frames.resource_limits().map(|r| r.max_samples),
            Some(FRAME_WINDOW)
        );
        let latched = writer_policies(true);
        assert_eq!(offered(&latched), (true, true));
        assert_eq!(latched.history(), Some(History::KeepLast { depth: 1 }));
        // every reader armpose's own `matching` could ask for is served by both
        for w in [&frames, &latched] {
            for r in [false, true] {
                let reader = ReaderQos {
                    reliable: r,
                    transient_local: false,
                    depth: 1,
                }
                .policies();
                assert_eq!(w.compliance_failure_wrt(&reader), None);
            }
        }
    }
}
