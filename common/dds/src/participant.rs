//! One DDS participant with a ROS 2 node: discovery of the graph, raw-CDR readers, the sink.

use ros2_client::dds::rustdds::{
    DomainParticipant, DomainParticipantBuilder, DomainParticipantStatusListener, QosPolicies,
    RTPSEntity, StatusEvented, Subscriber, TopicKind, no_key::SimpleDataReader,
};
use ros2_client::{Context, Node, NodeName, NodeOptions};

use crate::buffer::{self, RECEIVE_BUFFER};
use crate::error::DdsError;
use crate::graph::{Graph, GraphEvent, offered_topics};
use crate::names;
use crate::options::{DdsOptions, MAX_DOMAIN_ID};
use crate::qos::{OfferedTopic, ReaderQos};
use crate::raw::{RawCdr, RawCdrAdapter};
use crate::sink::DdsSink;

/// One DDS participant with a ROS 2 node (rosout and parameter services off).
pub struct Participant {
    dp: DomainParticipant,
    /// Kept so that the node stays on the graph (`ros2 node list`).
    _node: Node,
    /// Kept: the node's context announces the node.
    _context: Context,
    status: DomainParticipantStatusListener,
    graph: Graph,
    subscriber: Option<Subscriber>,
}

impl Participant {
    /// Joins domain `opts.domain_id` on `opts.interfaces` as node `node_name` (`name`, or
    /// `/namespace/name`).
    pub fn new(opts: &DdsOptions, node_name: &str) -> Result<Participant, DdsError> {
        let participant_err = |reason: String| DdsError::Participant {
            domain_id: opts.domain_id,
            reason,
        };
        if opts.domain_id > MAX_DOMAIN_ID {
            return Err(participant_err(format!(
                "domain ids go up to {MAX_DOMAIN_ID}"
            )));
        }
        buffer::warn_if_capped();
        let mut builder = DomainParticipantBuilder::new(opts.domain_id)
            .socket_receive_buffer_size(RECEIVE_BUFFER);
        if !opts.interfaces.is_empty() {
            builder = builder.with_only_networks(opts.interfaces.iter().copied());
        }
        let dp = builder
            .build()
            .map_err(|e| participant_err(e.to_string()))?;
        let status = dp.status_listener();
        let context = Context::from_domain_participant(dp.clone())
            .map_err(|e| participant_err(format!("its ROS 2 context: {e}")))?;
        let node_err = |reason: String| DdsError::Node {
            name: node_name.to_string(),
            reason,
        };
        let (namespace, base) = match node_name.rsplit_once('/') {
            Some(("", base)) => ("/", base),
            Some((ns, base)) => (ns, base),
            None => ("/", node_name),
        };
        let name = NodeName::new(namespace, base).map_err(|e| node_err(format!("{e:?}")))?;
        let node = context
            .new_node(
                name,
                NodeOptions::new()
                    .enable_rosout(false)
                    .start_parameter_services(false),
            )
            .map_err(|e| node_err(format!("{e:?}")))?;
        let graph = Graph::new(dp.guid());
        Ok(Participant {
            dp,
            _node: node,
            _context: context,
            status,
            graph,
            subscriber: None,
        })
    }

    /// The writers on the graph now (discovered by SEDP), deduplicated by topic, in ROS names
    /// and types; leaves out writers of this participant. A topic is reliable (transient-local)
    /// when every writer of it is; only ROS 2 topics (`rt/...`) are listed.
    pub fn offered(&self) -> Vec<OfferedTopic> {
        offered_topics(self.dp.guid(), &self.dp.discovered_writers())
    }

    /// A reader of raw CDR (each sample = the 4-byte encapsulation header then the body, the
    /// same bytes as an MCAP message) on `topic` of `ros_type`. The body may end in up to 3 zero
    /// bytes of padding to a multiple of 4 (RTPS aligns a sample so, and rustdds does not say by
    /// how much); CDR decoding ignores them.
    pub fn reader(
        &mut self,
        topic: &str,
        ros_type: &str,
        qos: ReaderQos,
    ) -> Result<RawReader, DdsError> {
        if qos.depth < 1 {
            return Err(DdsError::Depth {
                topic: topic.to_string(),
                depth: qos.depth,
            });
        }
        let create_err = |what: &'static str, reason: String| DdsError::Create {
            topic: topic.to_string(),
            what,
            reason,
        };
        let policies = qos.policies();
        let dds_topic = self
            .dp
            .create_topic(
                names::dds_topic(topic)?,
                names::dds_type(ros_type)?,
                &policies,
                TopicKind::NoKey,
            )
            .map_err(|e| create_err("topic", e.to_string()))?;
        let subscriber = match &self.subscriber {
            Some(s) => s,
            None => {
                let s = self
                    .dp
                    .create_subscriber(&QosPolicies::qos_none())
                    .map_err(|e| create_err("subscriber", e.to_string()))?;
                self.subscriber.insert(s)
            }
        };
        let reader = subscriber
            .create_simple_datareader_no_key::<RawCdr, RawCdrAdapter>(&dds_topic, Some(policies))
            .map_err(|e| create_err("reader", e.to_string()))?;
        Ok(RawReader {
            topic: topic.to_string(),
            reader,
        })
    }

    /// A sink that publishes what [`armpose_ros2::write::MessageSink`] is given, each channel a
    /// reliable writer (latched channels transient-local, depth 1; frame channels volatile,
    /// keep-last 1, never blocking the caller: a writer with [`crate::FRAME_WINDOW`] samples
    /// unacknowledged drops the sample and counts it, [`DdsSink::dropped`]).
    pub fn sink(&mut self) -> DdsSink {
        DdsSink::new(self.dp.clone())
    }

    /// Events since the last call: writers found and lost, QoS mismatches, as log-ready lines.
    pub fn events(&mut self) -> Vec<GraphEvent> {
        let mut events = Vec::new();
        while let Some(ev) = self.status.try_recv_status() {
            events.extend(self.graph.event(ev, &self.dp));
        }
        events
    }
}

/// A reader of one topic's samples as raw CDR.
pub struct RawReader {
    topic: String,
    reader: SimpleDataReader<RawCdr, RawCdrAdapter>,
}

impl RawReader {
    /// The next sample not yet taken, without blocking.
    pub fn take(&mut self) -> Result<Option<Vec<u8>>, DdsError> {
        self.reader
            .try_take_one()
            .map(|c| c.map(|c| c.into_value().0))
            .map_err(|e| DdsError::Read {
                topic: self.topic.clone(),
                reason: e.to_string(),
            })
    }

    /// The ROS 2 topic read.
    pub fn topic(&self) -> &str {
        &self.topic
    }
}
