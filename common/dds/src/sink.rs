//! Publishing armpose's ROS 2 messages on the graph: a [`MessageSink`] whose channels are DDS
//! writers of raw CDR, so that a subscriber gets the bytes a recording would hold.

use armpose_ros2::Ros2Error;
use armpose_ros2::write::MessageSink;
use ros2_client::dds::rustdds::{
    DomainParticipant, Publisher, QosPolicies, Timestamp, TopicKind, dds::WriteError,
    no_key::DataWriter,
};

use crate::names;
use crate::qos::writer_policies;
use crate::raw::{RawCdr, RawCdrAdapter};

/// One channel: its topic and writer.
struct SinkChannel {
    topic: String,
    writer: DataWriter<RawCdr, RawCdrAdapter>,
}

/// A [`MessageSink`] that publishes each channel on the ROS 2 graph (see
/// [`crate::Participant::sink`] for the QoS).
pub struct DdsSink {
    dp: DomainParticipant,
    publisher: Option<Publisher>,
    channels: Vec<SinkChannel>,
    dropped: u64,
}

impl DdsSink {
    pub(crate) fn new(dp: DomainParticipant) -> DdsSink {
        DdsSink {
            dp,
            publisher: None,
            channels: Vec::new(),
            dropped: 0,
        }
    }

    /// Samples dropped so far because their writer's window of unacknowledged samples was full.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }
}

/// The DDS timestamp of `ns` nanoseconds since the Unix epoch.
fn timestamp(ns: u64) -> Timestamp {
    let (secs, nanos) = (ns / 1_000_000_000, ns % 1_000_000_000);
    Timestamp::from_ticks((secs << 32) + ((nanos << 32) / 1_000_000_000))
}

impl MessageSink for DdsSink {
    fn add_channel(
        &mut self,
        topic: &str,
        type_name: &str,
        _schema: &str,
        latched: bool,
    ) -> Result<u16, Ros2Error> {
        let err = |what: String| Ros2Error::Content {
            topic: topic.to_string(),
            what,
        };
        let qos = writer_policies(latched);
        let dds_topic = self
            .dp
            .create_topic(
                names::dds_topic(topic).map_err(|e| err(e.to_string()))?,
                names::dds_type(type_name).map_err(|e| err(e.to_string()))?,
                &qos,
                TopicKind::NoKey,
            )
            .map_err(|e| err(format!("creating the DDS topic: {e}")))?;
        let publisher = match &self.publisher {
            Some(p) => p,
            None => {
                let p = self
                    .dp
                    .create_publisher(&QosPolicies::qos_none())
                    .map_err(|e| err(format!("creating the DDS publisher: {e}")))?;
                self.publisher.insert(p)
            }
        };
        let writer = publisher
            .create_datawriter_no_key::<RawCdr, RawCdrAdapter>(&dds_topic, Some(qos))
            .map_err(|e| err(format!("creating the DDS writer: {e}")))?;
        let id = u16::try_from(self.channels.len())
            .map_err(|_| err("more channels than a sink holds".into()))?;
        self.channels.push(SinkChannel {
            topic: topic.to_string(),
            writer,
        });
        Ok(id)
    }

    fn send(
        &mut self,
        id: u16,
        _sequence: u32,
        cdr: &[u8],
        log_time_ns: u64,
    ) -> Result<(), Ros2Error> {
        let channel = self
            .channels
            .get(usize::from(id))
            .ok_or_else(|| Ros2Error::Content {
                topic: format!("channel {id}"),
                what: "no such channel of this sink".into(),
            })?;
        match channel
            .writer
            .write(RawCdr(cdr.to_vec()), Some(timestamp(log_time_ns)))
        {
            Ok(()) => Ok(()),
            Err(WriteError::WouldBlock { .. }) => {
                self.dropped += 1;
                Ok(())
            }
            Err(e) => Err(Ros2Error::Content {
                topic: channel.topic.clone(),
                what: format!("publishing: {e}"),
            }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_stamp_becomes_seconds_and_fractions_of_2_to_the_32() {
        let t = timestamp(1_700_000_000_500_000_000);
        assert_eq!(t.to_ticks() >> 32, 1_700_000_000);
        assert_eq!(t.to_ticks() & 0xffff_ffff, 1 << 31);
    }
}
