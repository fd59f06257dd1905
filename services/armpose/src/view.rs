//! `armpose view`: the live topics of a namespace served to Foxglove over its WebSocket protocol,
//! on the loopback interface: the channels `armpose record --format mcap` writes (depth, labels,
//! joint spheres, the corrected pose and encoders, `/tf` and the robot's URDF), live.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};

use armpose_ros2::Ros2Error;
use armpose_ros2::write::MessageSink;
use clap::Args;
use foxglove::{ChannelBuilder, PartialMetadata, RawChannel, Schema, WebSocketServer};

/// Arguments of `armpose view`.
#[derive(Args)]
pub struct ViewArgs {
    /// Namespace of the pipeline.
    #[arg(long, env = "ARMPOSE_NAMESPACE", default_value = armpose_messages::DEFAULT_NAMESPACE)]
    namespace: String,
    /// The robot of the pipeline (default: the default robot).
    #[arg(long)]
    robot: Option<PathBuf>,
    /// The port on 127.0.0.1 (0: any free one, printed at start).
    #[arg(long, default_value_t = 8765)]
    port: u16,
    /// End after this many seconds (default: until Ctrl-C).
    #[arg(long, value_parser = armpose_stage::values::positive)]
    seconds: Option<f64>,
}

/// How often a latched message (the URDF) is sent again, for clients that connected later.
const LATCHED_EVERY: Duration = Duration::from_secs(1);

/// The Foxglove channels of the view.
struct FoxgloveSink {
    channels: Vec<Arc<RawChannel>>,
    /// Latched channels' last message, sent again every [`LATCHED_EVERY`].
    latched: BTreeMap<u16, Option<Vec<u8>>>,
    last_latched: Instant,
}

impl MessageSink for FoxgloveSink {
    fn add_channel(
        &mut self,
        topic: &str,
        type_name: &str,
        schema: &str,
        latched: bool,
    ) -> Result<u16, Ros2Error> {
        let channel = ChannelBuilder::new(topic)
            .message_encoding("cdr")
            .schema(Schema::new(
                type_name,
                "ros2msg",
                schema.as_bytes().to_vec(),
            ))
            .build_raw()
            .map_err(|e| Ros2Error::Encode {
                type_name: type_name.to_string(),
                what: format!("advertising {topic}: {e}"),
            })?;
        self.channels.push(channel);
        let id = (self.channels.len() - 1) as u16;
        if latched {
            self.latched.insert(id, None);
        }
        Ok(id)
    }

    fn send(
        &mut self,
        id: u16,
        _sequence: u32,
        cdr: &[u8],
        log_time_ns: u64,
    ) -> Result<(), Ros2Error> {
        let meta = PartialMetadata {
            log_time: Some(log_time_ns),
        };
        self.channels[id as usize].log_with_meta(cdr, meta);
        if let Some(last) = self.latched.get_mut(&id) {
            *last = Some(cdr.to_vec());
        }
        if self.last_latched.elapsed() >= LATCHED_EVERY {
            self.last_latched = Instant::now();
            for (&lid, msg) in &self.latched {
                if let Some(m) = msg
                    && lid != id
                {
                    self.channels[lid as usize].log_with_meta(m, meta);
                }
            }
        }
        Ok(())
    }
}

pub fn run(args: ViewArgs) -> anyhow::Result<()> {
    let robot = crate::robot_arg::load(args.robot.as_ref())?;
    let server = WebSocketServer::new()
        .name("armpose")
        .bind("127.0.0.1", args.port)
        .start_blocking()
        .map_err(|e| {
            anyhow::anyhow!(
                "starting the Foxglove server on 127.0.0.1:{}: {e}",
                args.port
            )
        })?;
    eprintln!(
        "serving {}/* to Foxglove at ws://127.0.0.1:{} (open a connection there)",
        args.namespace,
        server.port()
    );
    let mut sink = FoxgloveSink {
        channels: Vec::new(),
        latched: BTreeMap::new(),
        last_latched: Instant::now(),
    };
    let sent = crate::record_mcap::stream(
        &mut sink,
        "armpose-view",
        &args.namespace,
        &robot,
        &crate::record_mcap::Naming::RECORDING,
        crate::record_mcap::Limits {
            frames: None,
            seconds: args.seconds,
            acknowledge: false,
        },
    )?;
    eprintln!("served {sent} frames");
    server.stop().wait_blocking();
    Ok(())
}
