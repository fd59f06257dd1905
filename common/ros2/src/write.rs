//! Writing a ROS 2 recording: an MCAP file with the `ros2` profile, one `ros2msg` schema per
//! message type and `cdr` channels, as rosbag2 writes them (Foxglove opens it, `ros2 bag play`
//! plays it).

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use mcap::records::MessageHeader;

use crate::error::Ros2Error;
use crate::schema::{RosMessage, schema_text};

/// The QoS rosbag2 records for a latched topic (transient local, as `/tf_static` and
/// `/robot_description` are published), so that `ros2 bag play` offers it latched.
const LATCHED_QOS: &str = "- history: 3\n  depth: 0\n  reliability: 1\n  durability: 1\n  \
deadline:\n    sec: 2147483647\n    nsec: 4294967295\n  lifespan:\n    sec: 2147483647\n    \
nsec: 4294967295\n  liveliness: 1\n  liveliness_lease_duration:\n    sec: 2147483647\n    \
nsec: 4294967295\n  avoid_ros_namespace_conventions: false\n";

/// Where ROS 2 messages go: a recording file, or a live viewer's connection.
pub trait MessageSink {
    /// Adds topic `topic` of type `type_name` with its `ros2msg` schema; `latched`: a late
    /// subscriber gets its last message. Returns the channel's id.
    fn add_channel(
        &mut self,
        topic: &str,
        type_name: &str,
        schema: &str,
        latched: bool,
    ) -> Result<u16, Ros2Error>;

    /// Sends a message's CDR bytes on channel `id`, at `log_time_ns`.
    fn send(
        &mut self,
        id: u16,
        sequence: u32,
        cdr: &[u8],
        log_time_ns: u64,
    ) -> Result<(), Ros2Error>;
}

/// A channel of a [`MessageSink`] for messages of type `M`.
pub struct Channel<M> {
    id: u16,
    sequence: u32,
    _type: std::marker::PhantomData<M>,
}

impl<M: RosMessage> Channel<M> {
    /// Adds topic `topic` to `sink`; `latched`: offered with transient-local QoS.
    pub fn add(sink: &mut dyn MessageSink, topic: &str, latched: bool) -> Result<Self, Ros2Error> {
        let schema = schema_text(M::NAME).ok_or_else(|| Ros2Error::Encode {
            type_name: M::NAME.to_string(),
            what: "no schema for this type".into(),
        })?;
        let id = sink.add_channel(topic, M::NAME, &schema, latched)?;
        Ok(Channel {
            id,
            sequence: 0,
            _type: std::marker::PhantomData,
        })
    }

    /// Encodes `msg` and sends it on this channel, at `log_time_ns`.
    pub fn write(
        &mut self,
        sink: &mut dyn MessageSink,
        msg: &M,
        log_time_ns: u64,
    ) -> Result<(), Ros2Error> {
        let data = crate::cdr::encode(msg)?;
        self.sequence = self.sequence.wrapping_add(1);
        sink.send(self.id, self.sequence, &data, log_time_ns)
    }
}

/// Writes a ROS 2 MCAP recording; [`RecordingWriter::finish`] writes its index and summary.
pub struct RecordingWriter {
    path: PathBuf,
    writer: mcap::Writer<BufWriter<File>>,
    messages: u64,
}

impl RecordingWriter {
    /// Creates `path` (replacing a file there).
    pub fn create(path: &Path) -> Result<RecordingWriter, Ros2Error> {
        let file = File::create(path).map_err(|source| Ros2Error::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let writer = mcap::WriteOptions::new()
            .profile("ros2")
            .library(concat!("armpose ", env!("CARGO_PKG_VERSION")))
            .compression(Some(mcap::Compression::Zstd))
            .create(BufWriter::new(file))
            .map_err(|e| Ros2Error::Write {
                path: path.to_path_buf(),
                what: e.to_string(),
            })?;
        Ok(RecordingWriter {
            path: path.to_path_buf(),
            writer,
            messages: 0,
        })
    }

    fn werr(&self, e: impl std::fmt::Display) -> Ros2Error {
        Ros2Error::Write {
            path: self.path.clone(),
            what: e.to_string(),
        }
    }

    /// Adds topic `topic` of message type `M`; `latched`: recorded with transient-local QoS.
    pub fn channel<M: RosMessage>(
        &mut self,
        topic: &str,
        latched: bool,
    ) -> Result<Channel<M>, Ros2Error> {
        Channel::add(self, topic, latched)
    }

    /// Writes `msg` on `channel`, logged at `log_time_ns` (nanoseconds since the Unix epoch).
    pub fn write<M: RosMessage>(
        &mut self,
        channel: &mut Channel<M>,
        msg: &M,
        log_time_ns: u64,
    ) -> Result<(), Ros2Error> {
        channel.write(self, msg, log_time_ns)
    }

    /// Messages written so far.
    pub fn messages(&self) -> u64 {
        self.messages
    }

    /// Writes the index and summary and closes the file.
    pub fn finish(mut self) -> Result<(), Ros2Error> {
        self.writer.finish().map_err(|e| self.werr(e))?;
        Ok(())
    }
}

impl MessageSink for RecordingWriter {
    fn add_channel(
        &mut self,
        topic: &str,
        type_name: &str,
        schema: &str,
        latched: bool,
    ) -> Result<u16, Ros2Error> {
        let schema = self
            .writer
            .add_schema(type_name, "ros2msg", schema.as_bytes())
            .map_err(|e| self.werr(e))?;
        let mut metadata = BTreeMap::new();
        if latched {
            metadata.insert("offered_qos_profiles".to_string(), LATCHED_QOS.to_string());
        }
        self.writer
            .add_channel(schema, topic, "cdr", &metadata)
            .map_err(|e| self.werr(e))
    }

    fn send(
        &mut self,
        id: u16,
        sequence: u32,
        cdr: &[u8],
        log_time_ns: u64,
    ) -> Result<(), Ros2Error> {
        let header = MessageHeader {
            channel_id: id,
            sequence,
            log_time: log_time_ns,
            publish_time: log_time_ns,
        };
        self.writer
            .write_to_known_channel(&header, cdr)
            .map_err(|e| self.werr(e))?;
        self.messages += 1;
        Ok(())
    }
}
