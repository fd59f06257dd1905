//! `armpose bridge ros2`: the pipeline's frames live on a ROS 2 graph, over DDS: what
//! `record --format mcap` writes, under the graph's names (`record_mcap::Naming::ROS_GRAPH`), as
//! one ROS 2 node's reliable writers, each frame topic keeping no subscriber waiting and none
//! holding the pipeline back.

use std::net::{IpAddr, Ipv4Addr};
use std::path::PathBuf;
use std::time::{Duration, Instant};

use armpose_dds::{DdsOptions, DdsSink, GraphEvent, Participant};
use armpose_ros2::Ros2Error;
use armpose_ros2::write::MessageSink;
use clap::{Args, Subcommand};

use crate::record_mcap::{Limits, Naming};

/// What `armpose bridge` connects the pipeline to.
#[derive(Subcommand)]
pub enum BridgeCommand {
    /// Publish the pipeline's frames on a ROS 2 graph (DDS): depth, labels, joint estimates,
    /// the corrected pose and the encoders, /tf of the corrected robot and its URDF.
    Ros2(Ros2Args),
}

/// Arguments of `armpose bridge ros2`.
#[derive(Args)]
pub struct Ros2Args {
    /// Namespace of the pipeline.
    #[arg(long, env = "ARMPOSE_NAMESPACE", default_value = armpose_messages::DEFAULT_NAMESPACE)]
    namespace: String,
    /// The robot of the pipeline (default: the default robot).
    #[arg(long)]
    robot: Option<PathBuf>,
    /// The ROS 2 domain (default: ROS_DOMAIN_ID, else 0).
    #[arg(long, value_parser = clap::value_parser!(u16).range(0..=i64::from(armpose_dds::MAX_DOMAIN_ID)))]
    domain_id: Option<u16>,
    /// An address of the interface DDS uses, repeatable (default: 127.0.0.1, this machine
    /// only; give a network interface's address to reach other machines).
    #[arg(long = "interface", value_name = "IP")]
    interfaces: Vec<IpAddr>,
    /// End after this many frames.
    #[arg(long)]
    frames: Option<u64>,
    /// End after this many seconds.
    #[arg(long, value_parser = armpose_stage::values::positive)]
    seconds: Option<f64>,
}

/// The node's name on the graph.
const NODE: &str = "armpose_bridge";

/// How often the graph's events (and messages dropped since the last time) are logged.
const EVENTS_EVERY: Duration = Duration::from_secs(1);

pub fn run(command: BridgeCommand) -> anyhow::Result<()> {
    match command {
        BridgeCommand::Ros2(args) => ros2(args),
    }
}

fn ros2(args: Ros2Args) -> anyhow::Result<()> {
    let robot = crate::robot_arg::load(args.robot.as_ref())?;
    let mut opts = match args.domain_id {
        Some(domain_id) => DdsOptions {
            domain_id,
            interfaces: Vec::new(),
        },
        None => DdsOptions::from_env()?,
    };
    opts.interfaces = if args.interfaces.is_empty() {
        vec![IpAddr::V4(Ipv4Addr::LOCALHOST)]
    } else {
        args.interfaces.clone()
    };
    let mut participant = Participant::new(&opts, NODE)?;
    let interfaces: Vec<String> = opts.interfaces.iter().map(IpAddr::to_string).collect();
    let naming = &Naming::ROS_GRAPH;
    eprintln!(
        "publishing {}/* on ROS 2 domain {} ({}) as node /{NODE}: {}, {}, {}, {}, {}, {}, {}, {}, {}",
        args.namespace,
        opts.domain_id,
        interfaces.join(", "),
        naming.corrected,
        naming.encoders,
        naming.tf,
        naming.markers,
        naming.labels,
        naming.labels_colour,
        naming.depth,
        naming.camera_info,
        naming.robot_description,
    );
    let mut sink = LoggingSink {
        sink: participant.sink(),
        participant: &mut participant,
        topics: Vec::new(),
        last_events: Instant::now(),
        dropped_logged: 0,
    };
    let sent = crate::record_mcap::stream(
        &mut sink,
        "armpose-bridge",
        &args.namespace,
        &robot,
        naming,
        Limits {
            frames: args.frames,
            seconds: args.seconds,
            acknowledge: false,
        },
    )?;
    sink.log_events();
    eprintln!(
        "published {sent} frames; {} messages dropped (a reliable subscriber's window full)",
        sink.sink.dropped()
    );
    Ok(())
}

/// The DDS sink, logging what happens on the graph as the frames go out.
struct LoggingSink<'a> {
    sink: DdsSink,
    participant: &'a mut Participant,
    /// The topics published.
    topics: Vec<String>,
    last_events: Instant,
    /// The sink's dropped messages when last logged.
    dropped_logged: u64,
}

impl LoggingSink<'_> {
    fn log_events(&mut self) {
        let dropped = self.sink.dropped();
        if dropped > self.dropped_logged {
            tracing::warn!(
                "{} messages dropped in the last {:.0} s: a reliable subscriber is {} messages \
                 behind (or gone without saying so)",
                dropped - self.dropped_logged,
                self.last_events.elapsed().as_secs_f64(),
                armpose_dds::FRAME_WINDOW
            );
            self.dropped_logged = dropped;
        }
        self.last_events = Instant::now();
        for e in self.participant.events() {
            let ours = match &e {
                GraphEvent::WriterFound(o) => Some(&o.topic),
                GraphEvent::WriterLost { topic } => topic.as_ref(),
                GraphEvent::QosMismatch { .. } => None,
            }
            .is_some_and(|t| self.topics.contains(t));
            match e {
                GraphEvent::QosMismatch { .. } => tracing::warn!("{e}"),
                GraphEvent::WriterFound(_) if ours => {
                    tracing::warn!("{e}: another node publishes a topic of this bridge")
                }
                _ if ours => tracing::info!("{e}"),
                _ => tracing::debug!("{e}"),
            }
        }
    }
}

impl MessageSink for LoggingSink<'_> {
    fn add_channel(
        &mut self,
        topic: &str,
        type_name: &str,
        schema: &str,
        latched: bool,
    ) -> Result<u16, Ros2Error> {
        self.topics.push(topic.to_string());
        self.sink.add_channel(topic, type_name, schema, latched)
    }

    fn send(
        &mut self,
        id: u16,
        sequence: u32,
        cdr: &[u8],
        log_time_ns: u64,
    ) -> Result<(), Ros2Error> {
        self.sink.send(id, sequence, cdr, log_time_ns)?;
        if self.last_events.elapsed() >= EVENTS_EVERY {
            self.log_events();
        }
        Ok(())
    }
}
