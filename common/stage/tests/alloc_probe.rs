//! Where the per-frame allocations of a stage come from: counts heap allocations of one
//! publish + notify + wake + receive of a pose through real iceoryx2 services.

use std::time::Duration;

use armpose_messages::{Pose, topics};
use armpose_stage::{CountingAlloc, Ports, Shutdown, allocations};

#[global_allocator]
static ALLOC: CountingAlloc = CountingAlloc;

#[test]
fn allocations_of_the_transport_per_message() {
    let ns = format!("allocprobe{}", std::process::id());
    let ports = Ports::new("alloc-probe", &ns).unwrap();
    let out = ports.output::<Pose>(topics::POSE).unwrap();
    let input = ports
        .input::<Pose>(topics::POSE, |p| p.meta.seq_key())
        .unwrap();
    let shutdown = Shutdown::install().unwrap();
    let mut pose = Pose::default();
    let mut counts = [0u64; 3];
    for seq in 0..60u64 {
        pose.meta.seq = seq;
        let a0 = allocations();
        out.send(&pose).unwrap();
        let a1 = allocations();
        let mut got = false;
        ports
            .run(
                &shutdown,
                &[input.listener()],
                Duration::from_millis(100),
                |_| {
                    let a = allocations();
                    got |= input.newest().unwrap().is_some();
                    counts[2] += if seq >= 10 { allocations() - a } else { 0 };
                    Ok(!got)
                },
            )
            .unwrap();
        let a2 = allocations();
        if seq >= 10 {
            counts[0] += a1 - a0;
            counts[1] += a2 - a1;
        }
        assert!(got);
    }
    eprintln!(
        "per message after warm-up: send+notify {:.1}, run loop (wait set + receive) {:.1}, receive {:.1}",
        counts[0] as f64 / 50.0,
        counts[1] as f64 / 50.0,
        counts[2] as f64 / 50.0
    );
}
