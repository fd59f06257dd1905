//! A listener beside a running service set that keeps what the kinematics stage received for
//! each frame (depth, labels, joint estimates), so that `armpose demo` can run the other
//! correction methods on the same frames once the set has stopped.

use std::collections::BTreeMap;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

use armpose_messages::{DepthHeader, JointEstimates, LabelHeader, LabelPixel, topics};
use armpose_robot::JointObservation;
use armpose_stage::Ports;

/// One frame's inputs of the kinematics stage.
pub struct TappedFrame {
    pub seq: u64,
    pub time_ns: u64,
    pub depth: DepthHeader,
    pub depth_mm: Vec<u16>,
    pub labels: LabelHeader,
    pub label_values: Vec<u8>,
    pub estimates: Vec<Option<JointObservation>>,
}

/// Frames kept at most: when full, every other one is dropped and from then on only every
/// second (fourth, ...) frame is kept, so that the kept ones cover the whole run.
const MAX_FRAMES: usize = 160;

/// The running listener.
pub struct FrameTap {
    stop: Arc<AtomicBool>,
    thread: JoinHandle<anyhow::Result<Vec<TappedFrame>>>,
}

impl FrameTap {
    /// Starts listening in `namespace` for a robot with `n_estimated` estimated joints.
    pub fn start(namespace: &str, n_estimated: usize) -> anyhow::Result<FrameTap> {
        let stop = Arc::new(AtomicBool::new(false));
        let (ready_tx, ready_rx) = std::sync::mpsc::channel();
        let (ns, flag) = (namespace.to_string(), stop.clone());
        let thread = std::thread::spawn(move || -> anyhow::Result<Vec<TappedFrame>> {
            let ports = Ports::new("armpose-demo-tap", &ns)?;
            let depth =
                ports.slice_input::<u16, DepthHeader>(topics::DEPTH, |h| h.meta.seq_key())?;
            let labels = ports
                .slice_input::<LabelPixel, LabelHeader>(topics::LABELS, |h| h.meta.seq_key())?;
            let joints = ports.input::<JointEstimates>(topics::JOINTS, |m| m.meta.seq_key())?;
            let _ = ready_tx.send(());
            let mut depths: BTreeMap<u64, (DepthHeader, Vec<u16>)> = BTreeMap::new();
            let mut grids: BTreeMap<u64, (LabelHeader, Vec<u8>)> = BTreeMap::new();
            let mut kept = Vec::new();
            let mut every = 1u64;
            let mut seen = 0u64;
            while !flag.load(Ordering::Relaxed) {
                depth.drain(|h, d| {
                    depths.insert(h.meta.seq, (*h, d.to_vec()));
                })?;
                labels.drain(|h, l| {
                    grids.insert(h.meta.seq, (*h, l.iter().map(|p| p.label).collect()));
                })?;
                joints.drain(|m| {
                    let seq = m.meta.seq;
                    let (Some((dh, d)), Some((lh, l))) = (depths.remove(&seq), grids.remove(&seq))
                    else {
                        return;
                    };
                    seen += 1;
                    if !seen.is_multiple_of(every) {
                        return;
                    }
                    let mut estimates = vec![None; n_estimated];
                    armpose_stage::frames::joint_observations(m, &mut estimates);
                    kept.push(TappedFrame {
                        seq,
                        time_ns: m.meta.capture_time_ns,
                        depth: dh,
                        depth_mm: d,
                        labels: lh,
                        label_values: l,
                        estimates,
                    });
                    if kept.len() >= MAX_FRAMES {
                        let mut i = 0;
                        kept.retain(|_| {
                            i += 1;
                            i % 2 == 0
                        });
                        every *= 2;
                    }
                })?;
                // Inputs whose estimates never came (a frame a stage skipped) are not kept.
                while depths.len() > 64 {
                    depths.pop_first();
                }
                while grids.len() > 64 {
                    grids.pop_first();
                }
                std::thread::sleep(Duration::from_millis(5));
            }
            Ok(kept)
        });
        if ready_rx.recv_timeout(Duration::from_secs(10)).is_err() {
            stop.store(true, Ordering::Relaxed);
            return Err(match thread.join() {
                Ok(Err(e)) => e.context("the demo's frame listener did not start"),
                _ => anyhow::anyhow!("the demo's frame listener did not start"),
            });
        }
        Ok(FrameTap { stop, thread })
    }

    /// Stops listening and returns the kept frames, in order.
    pub fn finish(self) -> anyhow::Result<Vec<TappedFrame>> {
        self.stop.store(true, Ordering::Relaxed);
        self.thread
            .join()
            .map_err(|_| anyhow::anyhow!("the demo's frame listener panicked"))?
    }
}
