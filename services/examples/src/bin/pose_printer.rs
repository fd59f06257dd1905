//! A plug-in consumer to copy: subscribes to the pipeline's pose topic with plain iceoryx2 and
//! prints each corrected pose as it arrives. It needs only `armpose-messages` (the layouts) and
//! `iceoryx2`; it sleeps on the topic's event service until a pose is published.
//!
//! `armpose-pose-printer [NAMESPACE] [COUNT]` (defaults: `armpose`, endless).

use std::time::Duration;

use armpose_messages::{Pose, now_ns, topics};
use iceoryx2::prelude::*;

fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    let namespace = args.next().unwrap_or_else(|| "armpose".into());
    let count: Option<u64> = args.next().map(|c| c.parse()).transpose()?;
    let topic = topics::POSE;
    let name = ServiceName::new(&topic.service_name(&namespace))
        .map_err(|e| anyhow::anyhow!("service name: {e:?}"))?;

    let node = NodeBuilder::new()
        .create::<ipc::Service>()
        .map_err(|e| anyhow::anyhow!("iceoryx2 node: {e:?}"))?;
    // Open with the limits the pipeline creates the topic with (they must not exceed them).
    let service = node
        .service_builder(&name)
        .publish_subscribe::<Pose>()
        .enable_safe_overflow(true)
        .max_publishers(topic.max_publishers)
        .max_subscribers(topic.max_subscribers)
        .subscriber_max_buffer_size(topic.buffer)
        .history_size(topic.history)
        .subscriber_max_borrowed_samples(topic.borrowed.max(2))
        .open_or_create()
        .map_err(|e| anyhow::anyhow!("opening {}: {e:?}", name.as_str()))?;
    let subscriber = service
        .subscriber_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("subscriber: {e:?}"))?;
    let listener = node
        .service_builder(&name)
        .event()
        .max_notifiers(topic.max_publishers + 2)
        .max_listeners(topic.max_subscribers + 2)
        .open_or_create()
        .map_err(|e| anyhow::anyhow!("opening the event {}: {e:?}", name.as_str()))?
        .listener_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("listener: {e:?}"))?;

    eprintln!("waiting for poses on {}", name.as_str());
    let mut seen = 0u64;
    // node.wait returns an error on Ctrl-C / SIGTERM (iceoryx2's own signal handling).
    while node.wait(Duration::ZERO).is_ok() {
        // Sleep until a publisher notifies (or a second passes).
        listener
            .timed_wait(|_| {}, Duration::from_secs(1))
            .map_err(|e| anyhow::anyhow!("waiting: {e:?}"))?;
        while let Some(sample) = subscriber
            .receive()
            .map_err(|e| anyhow::anyhow!("receive: {e:?}"))?
        {
            let p = sample.payload();
            let n = p.n_joints as usize;
            println!(
                "pose seq {} status {} latency {:.1} ms residual {:.3} m angles {:.3?}",
                p.meta.seq,
                p.status,
                now_ns().saturating_sub(p.meta.published_at_source_ns()) as f64 / 1e6,
                p.residual_m,
                &p.corrected[..n.min(7)]
            );
            seen += 1;
            if count.is_some_and(|c| seen >= c) {
                return Ok(());
            }
        }
    }
    Ok(())
}
