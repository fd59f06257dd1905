//! Transport comparison: one hop of a depth frame between two processes, through iceoryx2 shared
//! memory against the copying baseline a user would otherwise write (a Unix domain stream socket
//! carrying length-prefixed, bincode-serialized frames), for payloads from 4 KB to 2.4 MB
//! (614400 B is one 640 x 480 u16 depth frame; 2.4 MB is four of them).
//!
//! The binary spawns itself (`--role receiver`) as the receiving process, once per payload size
//! and receiver mode, so that sender and receiver are two real processes.
//!
//! What one hop measures (CLOCK_MONOTONIC, which is system-wide on Linux, read in both processes):
//! - iceoryx2: from just before `send()` (the sender has loaned the sample and written the whole
//!   frame into it: a real source writes its frame there, so that write is the sender's cost,
//!   not the hop's) until the receiver holds the sample and has read one u16 in every 4 KB page
//!   of it (so that the receiver could read the whole frame and any page fault is paid; after
//!   the warm-up the sample pool's pages are mapped and none is left). Then the sender calls
//!   `notify()` on the event service of the same name to wake a sleeping receiver.
//! - Unix socket: from just before serialization (the frame sits in the sender's `Vec<u16>`)
//!   until the receiver has read the length prefix and all the bytes and decoded them into its
//!   own `Frame { seq, t_ns, data: Vec<u16> }` (bincode 2, `config::standard()`).
//!
//! Receiver modes: `poll` spins on `subscriber.receive()` / on a nonblocking socket (the cost of
//! moving the data); the sleeping modes pay the wake-up: `listener` (`Listener::blocking_wait`),
//! `waitset` (a `WaitSet` with the listener attached), `spin+block` (sleeps in `ppoll` on the
//! listener's file descriptor until `--spin-lead-us` before the frame expected from the recent
//! send times and their mean interval, so that an early frame still wakes it, spins
//! on `receive()` until `--spin-after-us` past the expected time, then blocks on the listener),
//! and for the socket a blocking read.
//!
//! The sender is paced, not back-to-back, so that sleeping receivers really sleep between
//! messages: it writes the frame, then sends it on a steady clock (sleeping, then spinning the
//! last millisecond), as a camera delivers frames at its frame rate. Every size and mode runs
//! unpinned (the scheduler places both processes, as services run by default); the frame size
//! runs again with the sender pinned to CPU 0 and the receiver to CPU 1. Finally each receiver's
//! CPU use (getrusage RUSAGE_SELF in the receiver, user + system) is measured idle (no messages)
//! and while receiving 614 KB frames at 30 Hz. Where the machine allows it, the sleeping
//! receivers run once more with the idle CPUs held awake (PM QoS), and once more with that and
//! both sides under real-time scheduling (SCHED_FIFO 10): the default service set's set-up.
//!
//! Usage: `cargo run --release -p armpose-benches --bin transport [-- --quick]`; writes
//! `benches/results/transport.json`, `transport_p50.png` and `transport_p99.png` (not with
//! `--quick` unless `--out-dir` is given).

use std::hint::black_box;
use std::io::{BufRead, BufReader, ErrorKind, Read, Write};
use std::os::fd::BorrowedFd;
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::mpsc::{Receiver, RecvTimeoutError, channel};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use anyhow::{Context, anyhow, bail};
use clap::Parser;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::sample_mut::SampleMut;
use nix::poll::{PollFd, PollFlags, ppoll};
use nix::sched::{CpuSet, sched_setaffinity};
use nix::sys::resource::{UsageWho, getrusage};
use nix::sys::time::TimeSpec;

use armpose_stage::WakeupHold;
use nix::time::{ClockId, clock_gettime};
use nix::unistd::Pid;
use serde::{Deserialize, Serialize};
use serde_json::json;

/// Payload sizes in bytes (all even: they are sent as u16 slices), with their labels.
const SIZES: [(usize, &str); 7] = [
    (4096, "4 KB"),
    (16384, "16 KB"),
    (65536, "64 KB"),
    (262144, "256 KB"),
    (614400, "614 KB"),
    (1048576, "1 MB"),
    (2457600, "2.4 MB"),
];

/// One 640 x 480 u16 depth frame.
const FRAME_BYTES: usize = 640 * 480 * 2;

/// u16 elements per 4 KB page.
const PAGE_ELEMENTS: usize = 4096 / 2;

/// Subscriber buffer (the newest samples are kept: safe overflow).
const BUFFER: usize = 2;

/// The sender spins (rather than sleeps) this long before each scheduled send, at most half the
/// period, so that frames leave on a steady clock, as a camera delivers them.
const SENDER_SPIN_NS: u64 = 1_000_000;

/// spin+block: the send-time prediction uses this many recent send times and intervals.
const PREDICTION_HISTORY: usize = 8;

/// Receivers that pass this CPU share of a core while idle count as not burning a core.
const IDLE_CPU_LIMIT_PCT: f64 = 2.0;

#[derive(Parser, Debug)]
#[command(about = "One hop of a depth frame: iceoryx2 against a Unix socket with bincode")]
struct Args {
    /// Short smoke run: few messages, short idle tests, no files written unless --out-dir.
    #[arg(long)]
    quick: bool,
    /// Where to write transport.json and the plots [default: benches/results].
    #[arg(long)]
    out_dir: Option<PathBuf>,
    /// Messages measured per size and mode, after the warm-up [default: 2000, 200 with --quick;
    /// half of it for 2.4 MB].
    #[arg(long)]
    count: Option<u64>,
    /// Only these payload sizes in bytes (comma separated, even numbers).
    #[arg(long, value_delimiter = ',')]
    sizes: Option<Vec<usize>>,
    /// spin+block: how long before the expected frame the receiver stops sleeping and spins.
    #[arg(long, default_value_t = 300)]
    spin_lead_us: u64,
    /// spin+block: how long after the expected frame it keeps spinning before it blocks.
    #[arg(long, default_value_t = 150)]
    spin_after_us: u64,
    /// Skip the idle-CPU measurement.
    #[arg(long)]
    skip_idle: bool,
    /// Skip the second set of 614 KB runs with the sender pinned to CPU 0 and the receiver to
    /// CPU 1.
    #[arg(long)]
    skip_pinned: bool,
    /// Skip the 614 KB runs with the idle CPUs held awake (PM QoS through /dev/cpu_dma_latency,
    /// as the launcher's `cpu_wakeup_latency_us = 0`; needs write access to it).
    #[arg(long)]
    skip_awake: bool,
    /// Skip the 614 KB runs with the CPUs held awake and both sides under real-time scheduling
    /// (SCHED_FIFO, as the launcher's `realtime_priority`; needs root or CAP_SYS_NICE).
    #[arg(long)]
    skip_realtime: bool,
    /// Internal: `receiver` runs this process as the receiving side.
    #[arg(long, hide = true)]
    role: Option<String>,
    /// Internal: the receiver's job, as JSON.
    #[arg(long, hide = true)]
    spec: Option<String>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
enum Transport {
    Iox,
    Uds,
}

impl Transport {
    fn label(self) -> &'static str {
        match self {
            Transport::Iox => "iceoryx2",
            Transport::Uds => "UDS+bincode",
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
enum Mode {
    /// Busy loop on receive() / a nonblocking read.
    Poll,
    /// Listener::blocking_wait.
    Listener,
    /// WaitSet with the listener attached.
    WaitSet,
    /// Timed sleep until shortly before the expected frame, spin, then block.
    Hybrid,
    /// Blocking read on the socket.
    Blocking,
}

impl Mode {
    fn label(self) -> &'static str {
        match self {
            Mode::Poll => "poll",
            Mode::Listener => "listener",
            Mode::WaitSet => "waitset",
            Mode::Hybrid => "spin+block",
            Mode::Blocking => "blocking read",
        }
    }

    fn sleeps(self) -> bool {
        self != Mode::Poll
    }
}

/// The (transport, receiver mode) pairs measured per size, in this order.
const CASES: [(Transport, Mode); 6] = [
    (Transport::Iox, Mode::Poll),
    (Transport::Uds, Mode::Poll),
    (Transport::Iox, Mode::Listener),
    (Transport::Iox, Mode::WaitSet),
    (Transport::Iox, Mode::Hybrid),
    (Transport::Uds, Mode::Blocking),
];

/// The (transport, receiver mode) pairs measured again at the frame size with the sender pinned
/// to CPU 0 and the receiver to CPU 1.
const PINNED_CASES: [(Transport, Mode); 4] = [
    (Transport::Iox, Mode::Poll),
    (Transport::Iox, Mode::Listener),
    (Transport::Iox, Mode::WaitSet),
    (Transport::Iox, Mode::Hybrid),
];

/// The sleeping receivers measured again at the frame size with the idle CPUs held awake.
const AWAKE_CASES: [(Transport, Mode); 2] = [
    (Transport::Iox, Mode::Listener),
    (Transport::Iox, Mode::WaitSet),
];

/// The (transport, receiver mode) pairs of the idle-CPU measurement.
const IDLE_CASES: [(Transport, Mode); 5] = [
    (Transport::Iox, Mode::Listener),
    (Transport::Iox, Mode::WaitSet),
    (Transport::Iox, Mode::Hybrid),
    (Transport::Uds, Mode::Blocking),
    (Transport::Iox, Mode::Poll),
];

/// User header of the iceoryx2 samples.
#[derive(Debug, Clone, Copy, Default, ZeroCopySend)]
#[type_name("armpose::bench::HopHeader")]
#[repr(C)]
struct HopHeader {
    seq: u64,
    /// CLOCK_MONOTONIC at send, ns.
    t_send_ns: u64,
}

/// The frame as a user would send it over a socket.
#[derive(Debug, Serialize, Deserialize)]
struct Frame {
    seq: u64,
    t_ns: u64,
    data: Vec<u16>,
}

/// What the receiving process is to do.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct ReceiverSpec {
    transport: Transport,
    mode: Mode,
    elements: usize,
    /// Messages the sender sends (sequence numbers 0..total); the receiver ends at the last.
    total: u64,
    service: String,
    socket: String,
    spin_lead_ns: u64,
    spin_after_ns: u64,
    /// Idle test: message 0 ends the idle period, the rest are the active period.
    idle_test: bool,
    /// Pin the receiver to this CPU.
    cpu: Option<usize>,
    /// Run the receiver under SCHED_FIFO at this priority.
    #[serde(default)]
    realtime: Option<i32>,
}

/// What the receiving process reports.
#[derive(Debug, Default, Serialize, Deserialize)]
#[serde(default)]
struct ReceiverReport {
    /// (sequence number, hop latency in ns) of every message received.
    samples: Vec<(u64, u64)>,
    /// Sequence numbers skipped (dropped by the safe overflow).
    lost: u64,
    /// spin+block: messages found while spinning, messages that woke the timed sleep before
    /// the spin (the rest came after the spin, to the blocked listener).
    spin_hits: u64,
    sleep_hits: u64,
    /// |send time - predicted send time|, median and 99th percentile, ns (spin+block).
    pred_err_p50_ns: u64,
    pred_err_p99_ns: u64,
    /// How late the timed sleeps (ppoll) ended, median and 99th percentile, ns (spin+block).
    overshoot_p50_ns: u64,
    overshoot_p99_ns: u64,
    /// Filled in by the sender: time from the scheduled send to the send timestamp (its own
    /// wake-up, the loan and the writing of the frame), median and 99th percentile, ns.
    sender_lag_p50_ns: u64,
    sender_lag_p99_ns: u64,
    /// Keeps the reads of the payload from being optimised away.
    checksum: u64,
    /// Idle test: wall and CPU time of the idle period and of the active period, ns.
    idle_wall_ns: u64,
    idle_cpu_ns: u64,
    active_wall_ns: u64,
    active_cpu_ns: u64,
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    match args.role.as_deref() {
        Some("receiver") => {
            let spec: ReceiverSpec = serde_json::from_str(
                args.spec
                    .as_deref()
                    .ok_or_else(|| anyhow!("--role receiver needs --spec"))?,
            )
            .context("parsing --spec")?;
            receiver_main(&spec)
        }
        Some(other) => bail!("unknown role {other:?}"),
        None => sender_main(&args),
    }
}

/// CLOCK_MONOTONIC in ns (system-wide on Linux, so comparable between processes).
fn now_ns() -> u64 {
    let t = clock_gettime(ClockId::CLOCK_MONOTONIC).expect("CLOCK_MONOTONIC");
    t.tv_sec() as u64 * 1_000_000_000 + t.tv_nsec() as u64
}

/// User + system CPU time of this process, ns.
fn cpu_ns() -> u64 {
    let u = getrusage(UsageWho::RUSAGE_SELF).expect("getrusage");
    let ns =
        |t: nix::sys::time::TimeVal| t.tv_sec() as u64 * 1_000_000_000 + t.tv_usec() as u64 * 1000;
    ns(u.user_time()) + ns(u.system_time())
}

/// A depth-like value (500 ... 3570 mm) for element `i` of message `seq`.
#[inline(always)]
fn depth(i: usize, seq: u64) -> u16 {
    (500 + (i & 2047) + (seq as usize & 1023)) as u16
}

/// Reads one u16 in every 4 KB page, and the last one.
#[inline(never)]
fn touch_pages(data: &[u16]) -> u64 {
    let mut acc = 0u64;
    let mut i = 0;
    while i < data.len() {
        acc = acc.wrapping_add(u64::from(data[i]));
        i += PAGE_ELEMENTS;
    }
    if let Some(&last) = data.last() {
        acc = acc.wrapping_add(u64::from(last));
    }
    black_box(acc)
}

trait IoxResult<T> {
    fn iox(self, what: &str) -> anyhow::Result<T>;
}

impl<T, E: std::fmt::Debug> IoxResult<T> for Result<T, E> {
    fn iox(self, what: &str) -> anyhow::Result<T> {
        self.map_err(|e| anyhow!("{what}: {e:?}"))
    }
}

type PubSub =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, [u16], HopHeader>;
type Event = iceoryx2::service::port_factory::event::PortFactory<ipc::Service>;

fn new_node() -> anyhow::Result<Node<ipc::Service>> {
    set_log_level_from_env_or(LogLevel::Error);
    NodeBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .iox("creating the iceoryx2 node")
}

/// Opens (or creates) the frame service and the event service of the same name.
fn open_services(node: &Node<ipc::Service>, name: &str) -> anyhow::Result<(PubSub, Event)> {
    let service_name = ServiceName::new(name).iox("service name")?;
    let pubsub = node
        .service_builder(&service_name)
        .publish_subscribe::<[u16]>()
        .user_header::<HopHeader>()
        .enable_safe_overflow(true)
        .max_publishers(1)
        .max_subscribers(1)
        .subscriber_max_buffer_size(BUFFER)
        .history_size(0)
        .subscriber_max_borrowed_samples(2)
        .open_or_create()
        .iox("opening the frame service")?;
    let event = node
        .service_builder(&service_name)
        .event()
        .max_notifiers(2)
        .max_listeners(2)
        .open_or_create()
        .iox("opening the event service")?;
    Ok((pubsub, event))
}

// ------------------------------------------------------------------------------------------------
// Receiver process

/// Records the hops as they arrive.
struct Recorder {
    total: u64,
    idle_test: bool,
    report: ReceiverReport,
    last: Option<(u64, u64)>,
    /// The last (sequence number, send time) pairs, newest last.
    sends: Vec<(u64, u64)>,
    /// |send time - predicted send time| of the messages that had a prediction, ns.
    pred_err_ns: Vec<u64>,
    /// How late the timed sleeps ended, ns.
    overshoot_ns: Vec<u64>,
    t_ready: u64,
    cpu_ready: u64,
    t_first: u64,
    cpu_first: u64,
}

impl Recorder {
    fn new(spec: &ReceiverSpec) -> Recorder {
        Recorder {
            total: spec.total,
            idle_test: spec.idle_test,
            report: ReceiverReport {
                samples: Vec::with_capacity(spec.total as usize + 16),
                ..ReceiverReport::default()
            },
            last: None,
            sends: Vec::new(),
            pred_err_ns: Vec::new(),
            overshoot_ns: Vec::new(),
            t_ready: 0,
            cpu_ready: 0,
            t_first: 0,
            cpu_first: 0,
        }
    }

    /// Tells the sender that this receiver is set up.
    fn ready(&mut self) {
        println!("ready");
        let _ = std::io::stdout().flush();
        self.t_ready = now_ns();
        self.cpu_ready = cpu_ns();
    }

    /// Records one message received at `t_recv`; true when it was the last.
    fn record(&mut self, seq: u64, t_send: u64, t_recv: u64, checksum: u64) -> bool {
        self.report
            .samples
            .push((seq, t_recv.saturating_sub(t_send)));
        self.report.checksum = self.report.checksum.wrapping_add(checksum);
        if let Some(p) = self.predicted_ns() {
            self.pred_err_ns.push(t_send.abs_diff(p));
        }
        if let Some((last_seq, last_t)) = self.last {
            if seq > last_seq + 1 {
                self.report.lost += seq - last_seq - 1;
            }
            // A pause (or a new rhythm) starts the history again.
            let gap = t_send.saturating_sub(last_t) / (seq.saturating_sub(last_seq)).max(1);
            if self
                .interval_ns()
                .is_some_and(|iv| gap > 4 * iv || 4 * gap < iv)
            {
                self.sends.clear();
            }
        }
        if self.sends.len() == PREDICTION_HISTORY {
            self.sends.remove(0);
        }
        self.sends.push((seq, t_send));
        self.last = Some((seq, t_send));
        if self.idle_test && seq == 0 {
            self.t_first = now_ns();
            self.cpu_first = cpu_ns();
            self.report.idle_wall_ns = self.t_first - self.t_ready;
            self.report.idle_cpu_ns = self.cpu_first - self.cpu_ready;
        }
        let done = seq + 1 >= self.total;
        if done && self.idle_test {
            self.report.active_wall_ns = now_ns() - self.t_first;
            self.report.active_cpu_ns = cpu_ns() - self.cpu_first;
        }
        done
    }

    /// The mean interval over the recent send times, once there are a few (a mean over the
    /// span rather than a median: a sender that is late every other frame alternates short and
    /// long intervals).
    fn interval_ns(&self) -> Option<u64> {
        let (&(seq0, t0), &(seq1, t1)) = (self.sends.first()?, self.sends.last()?);
        (self.sends.len() >= 4 && seq1 > seq0).then(|| (t1 - t0) / (seq1 - seq0))
    }

    /// When the next message is expected to be sent, assuming a source on a steady clock (such
    /// as a camera): each of the last send times projected forward by the mean interval; the
    /// earliest wins, as a frame can leave late but not before its tick.
    fn predicted_ns(&self) -> Option<u64> {
        let iv = self.interval_ns().filter(|&iv| iv < 1_000_000_000)?;
        let (last_seq, _) = self.last?;
        self.sends
            .iter()
            .map(|&(seq, t)| t + (last_seq + 1 - seq) * iv)
            .min()
    }

    /// The report, with the prediction errors summarised.
    fn finish(mut self) -> ReceiverReport {
        self.pred_err_ns.sort_unstable();
        self.report.pred_err_p50_ns = percentile(&self.pred_err_ns, 50.0);
        self.report.pred_err_p99_ns = percentile(&self.pred_err_ns, 99.0);
        self.overshoot_ns.sort_unstable();
        self.report.overshoot_p50_ns = percentile(&self.overshoot_ns, 50.0);
        self.report.overshoot_p99_ns = percentile(&self.overshoot_ns, 99.0);
        self.report
    }
}

/// Pins the calling thread (and the threads and processes it starts later) to one CPU, or with
/// None lets it run on the first `nproc` CPUs.
fn pin_to(cpu: Option<usize>, nproc: usize) -> anyhow::Result<()> {
    let mut set = CpuSet::new();
    let cpus: Vec<usize> = match cpu {
        Some(c) => vec![c],
        None => (0..nproc).collect(),
    };
    for c in cpus {
        set.set(c).map_err(|e| anyhow!("CPU {c}: {e}"))?;
    }
    sched_setaffinity(Pid::from_raw(0), &set).map_err(|e| anyhow!("setting the CPU affinity: {e}"))
}

fn receiver_main(spec: &ReceiverSpec) -> anyhow::Result<()> {
    if let Some(cpu) = spec.cpu {
        pin_to(Some(cpu), 1)?;
    }
    if let Some(p) = spec.realtime {
        armpose_stage::set_realtime_priority(p).context("the receiver's real-time scheduling")?;
    }
    if spec.mode == Mode::Hybrid {
        // Timed sleeps end when asked, not up to 50 us later (the default timer slack).
        let _ = nix::sys::prctl::set_timerslack(1_000);
    }
    let mut rec = Recorder::new(spec);
    match spec.transport {
        Transport::Iox => iox_receiver(spec, &mut rec)?,
        Transport::Uds => uds_receiver(spec, &mut rec)?,
    }
    println!("{}", serde_json::to_string(&rec.finish())?);
    Ok(())
}

/// Takes every available sample; returns how many and whether the last message was among them.
fn drain(
    sub: &Subscriber<ipc::Service, [u16], HopHeader>,
    elements: usize,
    rec: &mut Recorder,
) -> anyhow::Result<(u64, bool)> {
    let mut n = 0;
    let mut done = false;
    while let Some(sample) = sub.receive().iox("receiving")? {
        let sum = touch_pages(sample.payload());
        let t_recv = now_ns();
        if sample.payload().len() != elements {
            bail!(
                "received {} elements, expected {elements}",
                sample.payload().len()
            );
        }
        let h = *sample.user_header();
        done |= rec.record(h.seq, h.t_send_ns, t_recv, sum);
        n += 1;
    }
    Ok((n, done))
}

fn iox_receiver(spec: &ReceiverSpec, rec: &mut Recorder) -> anyhow::Result<()> {
    let node = new_node()?;
    let (pubsub, event) = open_services(&node, &spec.service)?;
    let sub = pubsub
        .subscriber_builder()
        .buffer_size(BUFFER)
        .create()
        .iox("creating the subscriber")?;
    let listener: Option<Listener<ipc::Service>> = if spec.mode.sleeps() {
        Some(
            event
                .listener_builder()
                .create()
                .iox("creating the listener")?,
        )
    } else {
        None
    };
    let n = spec.elements;
    match (spec.mode, listener.as_ref()) {
        (Mode::Poll, _) => {
            rec.ready();
            loop {
                let (got, done) = drain(&sub, n, rec)?;
                if done {
                    break;
                }
                if got == 0 {
                    std::hint::spin_loop();
                }
            }
        }
        (Mode::Listener, Some(listener)) => {
            rec.ready();
            loop {
                if drain(&sub, n, rec)?.1 {
                    break;
                }
                listener
                    .blocking_wait(|_| {})
                    .iox("waiting on the listener")?;
            }
        }
        (Mode::WaitSet, Some(listener)) => {
            let waitset = WaitSetBuilder::new()
                .signal_handling_mode(SignalHandlingMode::Disabled)
                .create::<ipc::Service>()
                .iox("creating the waitset")?;
            let guard = waitset
                .attach_notification(listener)
                .iox("attaching the listener")?;
            rec.ready();
            let mut done = false;
            let mut error = None;
            while !done {
                waitset
                    .wait_and_process_once(|id| {
                        if id.has_event_from(&guard) {
                            let _ = listener.try_wait(|_| {});
                            match drain(&sub, n, rec) {
                                Ok((_, d)) => done |= d,
                                Err(e) => {
                                    error = Some(e);
                                    return CallbackProgression::Stop;
                                }
                            }
                        }
                        CallbackProgression::Continue
                    })
                    .iox("waiting on the waitset")?;
                if let Some(e) = error.take() {
                    return Err(e);
                }
            }
        }
        (Mode::Hybrid, Some(listener)) => {
            rec.ready();
            hybrid_loop(spec, &sub, listener, rec)?;
        }
        (mode, _) => bail!("mode {mode:?} is not an iceoryx2 receiver mode"),
    }
    Ok(())
}

/// Sleeps on the listener until `spin_lead` before the expected frame, spins on `receive()`
/// until `spin_after` past it, then blocks on the listener.
fn hybrid_loop(
    spec: &ReceiverSpec,
    sub: &Subscriber<ipc::Service, [u16], HopHeader>,
    listener: &Listener<ipc::Service>,
    rec: &mut Recorder,
) -> anyhow::Result<()> {
    let n = spec.elements;
    'frames: loop {
        if drain(sub, n, rec)?.1 {
            return Ok(());
        }
        if let Some(expected) = rec.predicted_ns() {
            // Sleep until shortly before the frame; a frame that comes early wakes us.
            let wake = expected.saturating_sub(spec.spin_lead_ns);
            loop {
                let now = now_ns();
                if now >= wake {
                    break;
                }
                if sleep_on(listener, wake - now)? {
                    let _ = listener.try_wait(|_| {});
                } else {
                    rec.overshoot_ns.push(now_ns().saturating_sub(wake));
                }
                let (got, done) = drain(sub, n, rec)?;
                if done {
                    return Ok(());
                }
                if got > 0 {
                    rec.report.sleep_hits += got;
                    continue 'frames;
                }
            }
            // Spin through the expected arrival.
            let end = expected + spec.spin_after_ns;
            while now_ns() < end {
                let (got, done) = drain(sub, n, rec)?;
                rec.report.spin_hits += got;
                if done {
                    return Ok(());
                }
                if got > 0 {
                    // The notification of what we just took would wake the next sleep at once.
                    let _ = listener.try_wait(|_| {});
                    continue 'frames;
                }
                std::hint::spin_loop();
            }
        }
        listener
            .blocking_wait(|_| {})
            .iox("waiting on the listener")?;
    }
}

/// Waits up to `timeout_ns` for the listener's socket to become readable (a notification);
/// true if it did. `Listener::timed_wait` (a socket timeout) and the WaitSet's timed wait
/// (`epoll_wait`) both round the timeout up to whole milliseconds (or jiffies): too coarse to
/// wake shortly before a frame, hence `ppoll` on the listener's file descriptor.
fn sleep_on(listener: &Listener<ipc::Service>, timeout_ns: u64) -> anyhow::Result<bool> {
    // SAFETY: the listener, and so its file descriptor, outlives this call.
    let fd = unsafe { BorrowedFd::borrow_raw(listener.file_descriptor().native_handle()) };
    let mut fds = [PollFd::new(fd, PollFlags::POLLIN)];
    let timeout = TimeSpec::from_duration(Duration::from_nanos(timeout_ns));
    match ppoll(&mut fds, Some(timeout), None) {
        Ok(k) => Ok(k > 0),
        Err(nix::errno::Errno::EINTR) => Ok(false),
        Err(e) => Err(anyhow!("ppoll on the listener: {e}")),
    }
}

/// Reads exactly `buf.len()` bytes, spinning on WouldBlock if the socket is nonblocking.
fn read_full(stream: &mut UnixStream, buf: &mut [u8]) -> anyhow::Result<()> {
    let mut off = 0;
    while off < buf.len() {
        match stream.read(&mut buf[off..]) {
            Ok(0) => bail!("the sender closed the socket"),
            Ok(k) => off += k,
            Err(e) if e.kind() == ErrorKind::WouldBlock => std::hint::spin_loop(),
            Err(e) if e.kind() == ErrorKind::Interrupted => {}
            Err(e) => return Err(e).context("reading the socket"),
        }
    }
    Ok(())
}

fn uds_receiver(spec: &ReceiverSpec, rec: &mut Recorder) -> anyhow::Result<()> {
    let mut stream = UnixStream::connect(&spec.socket)
        .with_context(|| format!("connecting to {}", spec.socket))?;
    match spec.mode {
        Mode::Poll => stream.set_nonblocking(true)?,
        Mode::Blocking => {}
        mode => bail!("mode {mode:?} is not a socket receiver mode"),
    }
    rec.ready();
    let mut len = [0u8; 4];
    let mut buf = Vec::new();
    loop {
        read_full(&mut stream, &mut len)?;
        buf.resize(u32::from_le_bytes(len) as usize, 0);
        read_full(&mut stream, &mut buf)?;
        let (frame, _): (Frame, usize) =
            bincode::serde::decode_from_slice(&buf, bincode::config::standard())
                .context("decoding a frame")?;
        let t_recv = now_ns();
        if frame.data.len() != spec.elements {
            bail!(
                "received {} elements, expected {}",
                frame.data.len(),
                spec.elements
            );
        }
        let sum = u64::from(frame.data[0]) + u64::from(frame.data[frame.data.len() - 1]);
        if rec.record(frame.seq, frame.t_ns, t_recv, sum) {
            return Ok(());
        }
    }
}

// ------------------------------------------------------------------------------------------------
// Sender process

/// One measurement: a payload size, a transport, a receiver mode and a sending plan.
#[derive(Debug, Clone)]
struct Job {
    bytes: usize,
    transport: Transport,
    mode: Mode,
    warmup: u64,
    count: u64,
    period_ns: u64,
    /// Idle test: this long without messages before message 0.
    idle_ns: Option<u64>,
    /// Sender on CPU 0, receiver on CPU 1 (else both free to run anywhere).
    pinned: bool,
    /// Idle CPUs held awake (PM QoS, wake-up latency 0) while the job runs, as the launcher
    /// does with `cpu_wakeup_latency_us = 0`.
    awake: bool,
    /// Both sides under SCHED_FIFO at [`REALTIME_PRIORITY`], as the launcher runs the stages
    /// with `realtime_priority`.
    realtime: bool,
}

/// The real-time priority of the real-time runs: the default config's `realtime_priority`.
const REALTIME_PRIORITY: i32 = 10;

/// Waits until `t` (CLOCK_MONOTONIC ns): sleeps, then spins the last `spin_ns` so that the
/// frames leave on time (timed sleeps on this kind of machine, a VM, often end 100-300 us late).
fn wait_until(t: u64, spin_ns: u64) {
    loop {
        let now = now_ns();
        if now >= t {
            return;
        }
        let left = t - now;
        if left > spin_ns + 100_000 {
            std::thread::sleep(Duration::from_nanos(left - spin_ns));
        } else {
            std::hint::spin_loop();
        }
    }
}

/// Sends on a steady clock; a late frame leaves at once and the clock keeps its phase, unless the
/// sender fell a whole period behind (then the clock starts again from now).
struct Pacer {
    next: u64,
    period: u64,
}

impl Pacer {
    fn new(period: u64) -> Pacer {
        Pacer {
            next: now_ns() + period,
            period,
        }
    }

    /// Waits for the next tick; returns it.
    fn wait(&mut self) -> u64 {
        let now = now_ns();
        if now > self.next + self.period {
            self.next = now;
        }
        let tick = self.next;
        wait_until(tick, SENDER_SPIN_NS.min(self.period / 2));
        self.next = tick + self.period;
        tick
    }
}

/// The sending side of one job (one at a time: the size of its variants does not matter).
#[expect(clippy::large_enum_variant, reason = "one sender at a time")]
enum Sender {
    Iox {
        publisher: Publisher<ipc::Service, [u16], HopHeader>,
        notifier: Notifier<ipc::Service>,
        pubsub: PubSub,
        /// The next frame, written into its loaned sample.
        ready: Option<SampleMut<ipc::Service, [u16], HopHeader>>,
    },
    Uds {
        listener: UnixListener,
        path: PathBuf,
        stream: Option<UnixStream>,
        frame: Frame,
    },
}

impl Sender {
    /// Makes frame `seq`, as its source would: written straight into a loaned sample (iceoryx2)
    /// or into the sender's own buffer (socket). The sender's cost, not the hop's.
    fn prepare(&mut self, seq: u64, elements: usize) -> anyhow::Result<()> {
        match self {
            Sender::Iox {
                publisher, ready, ..
            } => {
                let sample = publisher.loan_slice_uninit(elements).iox("loaning")?;
                *ready = Some(sample.write_from_fn(|i| depth(i, seq)));
            }
            Sender::Uds { frame, .. } => {
                frame.data.resize(elements, 0);
                frame
                    .data
                    .iter_mut()
                    .enumerate()
                    .for_each(|(i, v)| *v = depth(i, seq));
            }
        }
        Ok(())
    }

    /// Sends the prepared frame as message `seq`; returns its send timestamp.
    fn send(&mut self, seq: u64) -> anyhow::Result<u64> {
        match self {
            Sender::Iox {
                notifier, ready, ..
            } => {
                let mut sample = ready.take().ok_or_else(|| anyhow!("no frame prepared"))?;
                let t = now_ns();
                *sample.user_header_mut() = HopHeader { seq, t_send_ns: t };
                sample.send().iox("sending")?;
                notifier.notify().iox("notifying")?;
                Ok(t)
            }
            Sender::Uds { stream, frame, .. } => {
                let stream = stream.as_mut().ok_or_else(|| anyhow!("not connected"))?;
                frame.seq = seq;
                frame.t_ns = now_ns();
                let bytes = bincode::serde::encode_to_vec(&*frame, bincode::config::standard())
                    .context("encoding a frame")?;
                stream.write_all(&(bytes.len() as u32).to_le_bytes())?;
                stream.write_all(&bytes)?;
                Ok(frame.t_ns)
            }
        }
    }
}

impl Drop for Sender {
    fn drop(&mut self) {
        if let Sender::Uds { path, .. } = self {
            let _ = std::fs::remove_file(path);
        }
    }
}

/// Removes what dead processes (e.g. a killed earlier run) left in shared memory.
fn cleanup_dead_nodes() {
    let _ = Node::<ipc::Service>::list(Config::global_config(), |state| {
        if let NodeState::<ipc::Service>::Dead(view) = state {
            let _ = view.try_remove_stale_resources();
        }
        CallbackProgression::Continue
    });
}

/// The child's stdout, line by line, read by a thread.
fn line_reader(child: &mut Child) -> anyhow::Result<Receiver<std::io::Result<String>>> {
    let stdout = child
        .stdout
        .take()
        .ok_or_else(|| anyhow!("no stdout pipe"))?;
    let (tx, rx) = channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines() {
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    Ok(rx)
}

fn next_line(rx: &Receiver<std::io::Result<String>>, timeout: Duration) -> anyhow::Result<String> {
    match rx.recv_timeout(timeout) {
        Ok(line) => Ok(line?),
        Err(RecvTimeoutError::Timeout) => bail!("the receiver did not answer in {timeout:?}"),
        Err(RecvTimeoutError::Disconnected) => bail!("the receiver exited"),
    }
}

/// A private copy of this executable for the receivers, so that a rebuild of the original
/// during the run (cargo replaces it) does not break the spawns; removed on drop.
struct ExeCopy(PathBuf);

impl ExeCopy {
    fn new() -> anyhow::Result<ExeCopy> {
        let exe = std::env::current_exe().context("locating this executable")?;
        let copy = std::env::temp_dir().join(format!("armpose-transport-{}", std::process::id()));
        std::fs::copy(&exe, &copy)
            .with_context(|| format!("copying {} to {}", exe.display(), copy.display()))?;
        Ok(ExeCopy(copy))
    }
}

impl Drop for ExeCopy {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

struct Runner {
    exe: ExeCopy,
    node: Node<ipc::Service>,
    jobs_run: u64,
    spin_lead_ns: u64,
    spin_after_ns: u64,
    nproc: usize,
}

impl Runner {
    /// Runs one job: sets up the sending side, spawns the receiver, sends, collects its report.
    fn run(&mut self, job: &Job) -> anyhow::Result<ReceiverReport> {
        pin_to(job.pinned.then_some(0), self.nproc)?;
        let _awake = job
            .awake
            .then(|| WakeupHold::request(0))
            .transpose()
            .context("holding the CPUs awake")?;
        // The sender's real-time scheduling for this job only (the receiver sets its own).
        struct Ordinary;
        impl Drop for Ordinary {
            fn drop(&mut self) {
                let _ = armpose_stage::clear_realtime_priority();
            }
        }
        let _ordinary = match job.realtime {
            true => {
                armpose_stage::set_realtime_priority(REALTIME_PRIORITY)
                    .context("the sender's real-time scheduling")?;
                Some(Ordinary)
            }
            false => None,
        };
        let pid = std::process::id();
        self.jobs_run += 1;
        let k = self.jobs_run;
        let elements = job.bytes / 2;
        let total = if job.idle_ns.is_some() {
            1 + job.count
        } else {
            job.warmup + job.count
        };
        let service = format!("armpose-bench/transport/{pid}/{k}");
        let socket = std::env::temp_dir().join(format!("armpose-transport-{pid}-{k}.sock"));
        let mut sender = match job.transport {
            Transport::Iox => {
                let (pubsub, event) = open_services(&self.node, &service)?;
                let publisher = pubsub
                    .publisher_builder()
                    .initial_max_slice_len(elements)
                    .max_loaned_samples(2)
                    .create()
                    .iox("creating the publisher")?;
                let notifier = event
                    .notifier_builder()
                    .create()
                    .iox("creating the notifier")?;
                Sender::Iox {
                    publisher,
                    notifier,
                    pubsub,
                    ready: None,
                }
            }
            Transport::Uds => {
                let _ = std::fs::remove_file(&socket);
                let listener = UnixListener::bind(&socket)
                    .with_context(|| format!("binding {}", socket.display()))?;
                Sender::Uds {
                    listener,
                    path: socket.clone(),
                    stream: None,
                    frame: Frame {
                        seq: 0,
                        t_ns: 0,
                        data: vec![0; elements],
                    },
                }
            }
        };
        let spec = ReceiverSpec {
            transport: job.transport,
            mode: job.mode,
            elements,
            total,
            service,
            socket: socket.to_string_lossy().into_owned(),
            spin_lead_ns: self.spin_lead_ns,
            spin_after_ns: self.spin_after_ns,
            idle_test: job.idle_ns.is_some(),
            cpu: job.pinned.then_some(1),
            realtime: job.realtime.then_some(REALTIME_PRIORITY),
        };
        let mut child = Command::new(&self.exe.0)
            .args([
                "--role",
                "receiver",
                "--spec",
                &serde_json::to_string(&spec)?,
            ])
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .context("spawning the receiver")?;
        let result = self.drive(job, &spec, &mut sender, &mut child);
        if result.is_err() {
            let _ = child.kill();
        }
        let _ = child.wait();
        result
    }

    fn drive(
        &mut self,
        job: &Job,
        spec: &ReceiverSpec,
        sender: &mut Sender,
        child: &mut Child,
    ) -> anyhow::Result<ReceiverReport> {
        let lines = line_reader(child)?;
        let ready = next_line(&lines, Duration::from_secs(20))?;
        if ready != "ready" {
            bail!("the receiver said {ready:?} instead of ready");
        }
        match sender {
            Sender::Iox { pubsub, .. } => {
                let t0 = Instant::now();
                while pubsub.dynamic_config().number_of_subscribers() == 0 {
                    if t0.elapsed() > Duration::from_secs(5) {
                        bail!("the receiver's subscriber did not show up");
                    }
                    std::thread::sleep(Duration::from_millis(1));
                }
            }
            Sender::Uds {
                listener, stream, ..
            } => {
                let (s, _) = listener.accept().context("accepting the receiver")?;
                *stream = Some(s);
            }
        }
        // Let the receiver get to its wait.
        std::thread::sleep(Duration::from_millis(20));
        let elements = spec.elements;
        if let Some(idle) = job.idle_ns {
            std::thread::sleep(Duration::from_nanos(idle));
            sender.prepare(0, elements)?;
            sender.send(0)?;
        }
        let first = u64::from(job.idle_ns.is_some());
        let mut pacer = Pacer::new(job.period_ns);
        let mut lags = Vec::with_capacity(spec.total as usize);
        for seq in first..spec.total {
            // The frame is made, then published on the frame clock (as a camera delivers
            // frames at its frame rate): the receiver can predict the send times.
            sender.prepare(seq, elements)?;
            let tick = pacer.wait();
            let t_send = sender.send(seq)?;
            if seq >= job.warmup {
                lags.push(t_send.saturating_sub(tick));
            }
        }
        lags.sort_unstable();
        // The report; should the last sample have gone missing, send more (never measured).
        let mut extra = spec.total;
        loop {
            match lines.recv_timeout(Duration::from_secs(2)) {
                Ok(line) => {
                    let line = line?;
                    let mut report: ReceiverReport = serde_json::from_str(&line)
                        .with_context(|| format!("parsing the receiver's report {line:?}"))?;
                    report.sender_lag_p50_ns = percentile(&lags, 50.0);
                    report.sender_lag_p99_ns = percentile(&lags, 99.0);
                    return Ok(report);
                }
                Err(RecvTimeoutError::Timeout) if extra < spec.total + 5 => {
                    sender.prepare(extra, elements)?;
                    sender.send(extra)?;
                    extra += 1;
                }
                Err(RecvTimeoutError::Timeout) => bail!("the receiver never finished"),
                Err(RecvTimeoutError::Disconnected) => {
                    bail!("the receiver exited without a report")
                }
            }
        }
    }
}

/// Latency statistics of one job, in microseconds.
#[derive(Debug, Clone, Serialize)]
struct Row {
    bytes: usize,
    size: &'static str,
    transport: &'static str,
    mode: &'static str,
    p50_us: f64,
    p99_us: f64,
    max_us: f64,
    mean_us: f64,
    n: usize,
    lost: u64,
    period_us: f64,
    /// spin+block only: share of messages caught by the spin, and of those that came before
    /// it (waking the timed sleep), %; the rest came after it.
    #[serde(skip_serializing_if = "Option::is_none")]
    spin_hit_pct: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    early_pct: Option<f64>,
    /// spin+block only: |send time - predicted send time|, median and p99, us.
    #[serde(skip_serializing_if = "Option::is_none")]
    pred_err_p50_us: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pred_err_p99_us: Option<f64>,
    /// spin+block only: how late its timed sleeps ended, median and p99, us.
    #[serde(skip_serializing_if = "Option::is_none")]
    timer_late_p50_us: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    timer_late_p99_us: Option<f64>,
    /// Scheduled send -> send timestamp (sender wake-up, loan, writing the frame), us.
    sender_lag_p50_us: f64,
    sender_lag_p99_us: f64,
    /// Sender pinned to CPU 0 and receiver to CPU 1.
    pinned: bool,
    /// Idle CPUs held awake (PM QoS wake-up latency 0 us) during the run.
    cpus_awake: bool,
    /// Both sides under real-time scheduling (SCHED_FIFO 10).
    realtime: bool,
    #[serde(skip)]
    key: (Transport, Mode),
}

/// Nearest-rank percentile of sorted values.
fn percentile(sorted: &[u64], p: f64) -> u64 {
    if sorted.is_empty() {
        return 0;
    }
    let rank = ((p / 100.0) * sorted.len() as f64).ceil() as usize;
    sorted[rank.clamp(1, sorted.len()) - 1]
}

/// Sorted latencies (ns) of the measured messages (sequence numbers from..to).
fn measured(report: &ReceiverReport, from: u64, to: u64) -> Vec<u64> {
    let mut v: Vec<u64> = report
        .samples
        .iter()
        .filter(|(seq, _)| *seq >= from && *seq < to)
        .map(|&(_, lat)| lat)
        .collect();
    v.sort_unstable();
    v
}

fn us(ns: u64) -> f64 {
    ns as f64 / 1000.0
}

fn row(job: &Job, size: &'static str, report: &ReceiverReport) -> Row {
    let lat = measured(report, job.warmup, job.warmup + job.count);
    let mean = if lat.is_empty() {
        0.0
    } else {
        lat.iter().sum::<u64>() as f64 / lat.len() as f64 / 1000.0
    };
    let spin_hit_pct = (job.mode == Mode::Hybrid)
        .then(|| 100.0 * report.spin_hits as f64 / report.samples.len().max(1) as f64);
    Row {
        bytes: job.bytes,
        size,
        transport: job.transport.label(),
        mode: job.mode.label(),
        p50_us: us(percentile(&lat, 50.0)),
        p99_us: us(percentile(&lat, 99.0)),
        max_us: us(lat.last().copied().unwrap_or(0)),
        mean_us: mean,
        n: lat.len(),
        lost: report.lost,
        period_us: us(job.period_ns),
        spin_hit_pct,
        early_pct: (job.mode == Mode::Hybrid)
            .then(|| 100.0 * report.sleep_hits as f64 / report.samples.len().max(1) as f64),
        pred_err_p50_us: (job.mode == Mode::Hybrid).then(|| us(report.pred_err_p50_ns)),
        pred_err_p99_us: (job.mode == Mode::Hybrid).then(|| us(report.pred_err_p99_ns)),
        timer_late_p50_us: (job.mode == Mode::Hybrid).then(|| us(report.overshoot_p50_ns)),
        timer_late_p99_us: (job.mode == Mode::Hybrid).then(|| us(report.overshoot_p99_ns)),
        sender_lag_p50_us: us(report.sender_lag_p50_ns),
        sender_lag_p99_us: us(report.sender_lag_p99_ns),
        pinned: job.pinned,
        cpus_awake: job.awake,
        realtime: job.realtime,
        key: (job.transport, job.mode),
    }
}

/// CPU use of a receiver idle and at 30 Hz.
#[derive(Debug, Clone, Serialize)]
struct IdleRow {
    transport: &'static str,
    mode: &'static str,
    idle_s: f64,
    idle_cpu_pct: f64,
    active_s: f64,
    active_msgs: u64,
    active_cpu_pct: f64,
    /// Hop latency of the 30 Hz messages (614 KB).
    p50_us_30hz: f64,
    p99_us_30hz: f64,
    max_us_30hz: f64,
    /// Idle CPUs held awake (PM QoS wake-up latency 0 us) during the run.
    cpus_awake: bool,
    #[serde(skip)]
    key: (Transport, Mode),
}

fn read_first_line(path: &str, key: &str) -> Option<String> {
    let text = std::fs::read_to_string(path).ok()?;
    text.lines()
        .find(|l| l.starts_with(key))
        .and_then(|l| l.split(':').nth(1))
        .map(|s| s.trim().to_string())
}

fn loadavg() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_default()
}

/// Now as an ISO 8601 UTC date and time.
fn utc_now() -> String {
    let secs = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0) as i64;
    let (days, rem) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    // Civil date from days since 1970-01-01 (H. Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}Z",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    )
}

fn sender_main(args: &Args) -> anyhow::Result<()> {
    let wall = Instant::now();
    set_log_level_from_env_or(LogLevel::Error);
    cleanup_dead_nodes();
    let nproc = std::thread::available_parallelism().map_or(1, |n| n.get());
    let cpu_model = read_first_line("/proc/cpuinfo", "model name").unwrap_or_default();
    let load_start = loadavg();
    println!("transport benchmark: {cpu_model}, {nproc} cores, load average {load_start}");
    if let Some(l1) = load_start
        .split_whitespace()
        .next()
        .and_then(|s| s.parse::<f64>().ok())
        && l1 > 0.5 * nproc as f64
    {
        println!("  warning: the machine is busy (1-min load {l1}); latencies will suffer");
    }

    let quick = args.quick;
    let count = args.count.unwrap_or(if quick { 200 } else { 2000 });
    let warmup = if quick { 20 } else { 100 };
    let sizes: Vec<(usize, &'static str)> = match &args.sizes {
        None => SIZES.to_vec(),
        Some(list) => list
            .iter()
            .map(|&b| {
                let label = SIZES
                    .iter()
                    .find(|(s, _)| *s == b)
                    .map_or("custom", |(_, l)| l);
                (b, label)
            })
            .collect(),
    };
    if let Some((b, _)) = sizes.iter().find(|(b, _)| *b < 2 || b % 2 != 0) {
        bail!("payload size {b} is not an even number of bytes");
    }
    let mut runner = Runner {
        exe: ExeCopy::new()?,
        node: new_node()?,
        jobs_run: 0,
        spin_lead_ns: args.spin_lead_us * 1000,
        spin_after_ns: args.spin_after_us * 1000,
        nproc,
    };

    // Pacing: the polling receivers get 1 kHz, the sleeping ones 500 Hz (they sleep ~2 ms
    // between frames); large socket frames get more room so that none queues behind the last.
    let period_for = |bytes: usize, transport: Transport, mode: Mode| -> u64 {
        let base: u64 = if mode.sleeps() { 2_000_000 } else { 1_000_000 };
        match transport {
            Transport::Iox => base,
            // A socket hop of a large frame takes about a millisecond per MB here: leave room
            // for about three of them between frames.
            Transport::Uds => base.max(bytes as u64 * 3),
        }
    };

    println!(
        "{:>8} {:>12} {:>14} {:>9} {:>9} {:>9} {:>6} {:>5}",
        "size", "transport", "receiver", "p50 us", "p99 us", "max us", "n", "lost"
    );
    // Every size and case unpinned (where the scheduler puts them, as a service runs by
    // default), then the frame size once more with the sender on CPU 0, the receiver on CPU 1.
    // Then, where the machine allows it, the sleeping receivers once more with the idle CPUs
    // held awake (PM QoS), unpinned, as the launcher runs the stages.
    let awake_ok = !args.skip_awake && sizes.iter().any(|(b, _)| *b == FRAME_BYTES) && {
        match WakeupHold::request(0) {
            Ok(_) => true,
            Err(e) => {
                println!("  not measured with the CPUs held awake: {e}");
                false
            }
        }
    };
    // Then, where permitted too, those once more with both sides under real-time scheduling.
    let realtime_ok = awake_ok && !args.skip_realtime && {
        let probe = std::thread::spawn(|| armpose_stage::set_realtime_priority(REALTIME_PRIORITY));
        match probe
            .join()
            .map_err(|_| anyhow!("the real-time probe panicked"))?
        {
            Ok(()) => true,
            Err(e) => {
                println!("  not measured under real-time scheduling: {e}");
                false
            }
        }
    };
    // (bytes, size, transport, mode, pinned, CPUs awake, real time)
    let mut plan: Vec<(usize, &'static str, Transport, Mode, bool, bool, bool)> = Vec::new();
    for &(bytes, size) in &sizes {
        for &(transport, mode) in &CASES {
            plan.push((bytes, size, transport, mode, false, false, false));
        }
    }
    if !args.skip_pinned && nproc >= 2 && sizes.iter().any(|(b, _)| *b == FRAME_BYTES) {
        for &(transport, mode) in &PINNED_CASES {
            plan.push((FRAME_BYTES, "614 KB", transport, mode, true, false, false));
        }
    }
    if awake_ok {
        for &(transport, mode) in &AWAKE_CASES {
            plan.push((FRAME_BYTES, "614 KB", transport, mode, false, true, false));
        }
    }
    if realtime_ok {
        for &(transport, mode) in &AWAKE_CASES {
            plan.push((FRAME_BYTES, "614 KB", transport, mode, false, true, true));
        }
    }
    let mut rows = Vec::new();
    for (i, &(bytes, size, transport, mode, pinned, awake, realtime)) in plan.iter().enumerate() {
        if pinned && (i == 0 || !plan[i - 1].4) {
            println!("  pinned: sender on CPU 0, receiver on CPU 1");
        }
        if awake && !realtime && (i == 0 || !plan[i - 1].5) {
            println!("  idle CPUs held awake (PM QoS, wake-up latency 0 us), unpinned");
        }
        if realtime && (i == 0 || !plan[i - 1].6) {
            println!(
                "  idle CPUs held awake and both sides under SCHED_FIFO {REALTIME_PRIORITY}, \
                 unpinned (the default service set's set-up)"
            );
        }
        let job = Job {
            bytes,
            transport,
            mode,
            warmup,
            count: if bytes > 2_000_000 { count / 2 } else { count },
            period_ns: period_for(bytes, transport, mode),
            idle_ns: None,
            pinned,
            awake,
            realtime,
        };
        let report = runner
            .run(&job)
            .with_context(|| format!("{size} {transport:?} {mode:?}"))?;
        black_box(report.checksum);
        let r = row(&job, size, &report);
        let notes = match r.spin_hit_pct {
            Some(p) => format!(
                "  ({p:.1} % caught spinning, {:.1} % before the spin; prediction error p50/p99 {:.0}/{:.0} us; timed \
                 sleep late by p50/p99 {:.0}/{:.0} us; sender late p50/p99 {:.0}/{:.0} us)",
                r.early_pct.unwrap_or(0.0),
                r.pred_err_p50_us.unwrap_or(0.0),
                r.pred_err_p99_us.unwrap_or(0.0),
                r.timer_late_p50_us.unwrap_or(0.0),
                r.timer_late_p99_us.unwrap_or(0.0),
                r.sender_lag_p50_us,
                r.sender_lag_p99_us,
            ),
            None => String::new(),
        };
        println!(
            "{:>8} {:>12} {:>14} {:>9.1} {:>9.1} {:>9.1} {:>6} {:>5}{notes}",
            r.size, r.transport, r.mode, r.p50_us, r.p99_us, r.max_us, r.n, r.lost
        );
        rows.push(r);
    }

    // Idle CPU of the receivers: no messages for a while, then 30 Hz of 614 KB frames.
    let mut idle_rows = Vec::new();
    if !args.skip_idle {
        let (idle_s, active_s) = if quick { (0.5, 0.5) } else { (3.0, 3.0) };
        println!(
            "\nreceiver CPU (getrusage, user+sys, % of one core): idle {idle_s} s, then 30 Hz \
             for {active_s} s (614 KB frames)"
        );
        println!(
            "{:>12} {:>14} {:>9} {:>10} {:>12} {:>12}",
            "transport", "receiver", "idle %", "30 Hz %", "30Hz p50 us", "30Hz p99 us"
        );
        let awake_idle = AWAKE_CASES
            .iter()
            .filter(|_| awake_ok)
            .map(|&(t, m)| (t, m, true));
        for (transport, mode, awake) in IDLE_CASES
            .iter()
            .map(|&(t, m)| (t, m, false))
            .chain(awake_idle)
        {
            let (idle, active) = if mode == Mode::Poll {
                (idle_s / 2.0, active_s / 2.0)
            } else {
                (idle_s, active_s)
            };
            let period_ns = 1_000_000_000 / 30;
            let active_msgs = ((active * 1e9) / period_ns as f64).round() as u64;
            let job = Job {
                bytes: FRAME_BYTES,
                transport,
                mode,
                warmup: 1,
                count: active_msgs,
                period_ns,
                idle_ns: Some((idle * 1e9) as u64),
                pinned: false,
                awake,
                realtime: false,
            };
            let report = runner
                .run(&job)
                .with_context(|| format!("idle test {transport:?} {mode:?}"))?;
            let lat = measured(&report, 1, 1 + active_msgs);
            let pct = |cpu: u64, wall: u64| 100.0 * cpu as f64 / wall.max(1) as f64;
            let r = IdleRow {
                transport: transport.label(),
                mode: mode.label(),
                idle_s: report.idle_wall_ns as f64 / 1e9,
                idle_cpu_pct: pct(report.idle_cpu_ns, report.idle_wall_ns),
                active_s: report.active_wall_ns as f64 / 1e9,
                active_msgs,
                active_cpu_pct: pct(report.active_cpu_ns, report.active_wall_ns),
                p50_us_30hz: us(percentile(&lat, 50.0)),
                p99_us_30hz: us(percentile(&lat, 99.0)),
                max_us_30hz: us(lat.last().copied().unwrap_or(0)),
                cpus_awake: awake,
                key: (transport, mode),
            };
            println!(
                "{:>12} {:>14} {:>9.2} {:>10.2} {:>12.1} {:>12.1}{}",
                r.transport,
                r.mode,
                r.idle_cpu_pct,
                r.active_cpu_pct,
                r.p50_us_30hz,
                r.p99_us_30hz,
                if awake { "  (CPUs held awake)" } else { "" }
            );
            idle_rows.push(r);
        }
    }

    // The frame-size verdicts.
    let find = |t: Transport, m: Mode, pinned: bool, awake: bool, realtime: bool| {
        rows.iter().find(|r| {
            r.bytes == FRAME_BYTES
                && r.key == (t, m)
                && r.pinned == pinned
                && r.cpus_awake == awake
                && r.realtime == realtime
        })
    };
    let mut verdict = serde_json::Map::new();
    if let (Some(iox), Some(uds)) = (
        find(Transport::Iox, Mode::Poll, false, false, false),
        find(Transport::Uds, Mode::Poll, false, false, false),
    ) {
        let r50 = uds.p50_us / iox.p50_us.max(1e-3);
        let r99 = uds.p99_us / iox.p99_us.max(1e-3);
        println!(
            "\n614 KB frame, polling receiver: iceoryx2 p50 {:.1} us / p99 {:.1} us, UDS p50 {:.1} \
             us / p99 {:.1} us: UDS/iceoryx2 = {r50:.0}x at p50, {r99:.0}x at p99",
            iox.p50_us, iox.p99_us, uds.p50_us, uds.p99_us
        );
        let ok_p99 = iox.p99_us <= 10.0;
        let ok_ratio = r50 >= 20.0 && r99 >= 20.0;
        println!(
            "  bar iceoryx2 p99 <= 10 us: {}; bar >= 20x at p50 and p99: {}",
            pass(ok_p99),
            pass(ok_ratio)
        );
        verdict.insert(
            "poll_614k".into(),
            json!({"iceoryx2_p50_us": iox.p50_us, "iceoryx2_p99_us": iox.p99_us,
                   "uds_p50_us": uds.p50_us, "uds_p99_us": uds.p99_us,
                   "ratio_p50": r50, "ratio_p99": r99,
                   "bar_iceoryx2_p99_le_10us": ok_p99, "bar_ratio_ge_20x": ok_ratio}),
        );
    }
    // The best wake-up strategy that does not burn a core (idle < 2 % of a core), unpinned,
    // pinned, unpinned with the idle CPUs held awake, and that under real-time scheduling.
    let sleeping = [Mode::Listener, Mode::WaitSet, Mode::Hybrid];
    for (pinned, awake, realtime) in [
        (false, false, false),
        (true, false, false),
        (false, true, false),
        (false, true, true),
    ] {
        let mut best: Option<(&Row, Option<&IdleRow>)> = None;
        for mode in sleeping {
            let Some(r) = find(Transport::Iox, mode, pinned, awake, realtime) else {
                continue;
            };
            let idle = idle_rows
                .iter()
                .find(|i| i.key == (Transport::Iox, mode) && i.cpus_awake == awake);
            if idle.is_some_and(|i| i.idle_cpu_pct >= IDLE_CPU_LIMIT_PCT) {
                continue;
            }
            if best.is_none_or(|(b, _)| r.p99_us < b.p99_us) {
                best = Some((r, idle));
            }
        }
        let Some((b, idle)) = best else {
            continue;
        };
        let where_ = match (pinned, awake, realtime) {
            (true, _, _) => "pinned",
            (false, true, true) => "cpus_awake_realtime",
            (false, true, false) => "cpus_awake",
            (false, false, _) => "unpinned",
        };
        let ok = b.p99_us <= 50.0;
        let idle_txt = idle
            .map(|i| {
                format!(
                    "idle {:.2} % / 30 Hz {:.2} % of a core",
                    i.idle_cpu_pct, i.active_cpu_pct
                )
            })
            .unwrap_or_else(|| "idle CPU not measured".into());
        println!(
            "614 KB frame with wake-up, {where_}: best strategy that does not burn a core: {} \
             (p50 {:.1} us, p99 {:.1} us; {idle_txt}); bar p99 <= 50 us: {}",
            b.mode,
            b.p50_us,
            b.p99_us,
            pass(ok)
        );
        verdict.insert(
            format!("wakeup_614k_{where_}"),
            json!({"best_mode": b.mode, "p50_us": b.p50_us, "p99_us": b.p99_us,
                   "idle_cpu_pct": idle.map(|i| i.idle_cpu_pct),
                   "active_30hz_cpu_pct": idle.map(|i| i.active_cpu_pct),
                   "bar_p99_le_50us": ok}),
        );
    }

    let wall_s = wall.elapsed().as_secs_f64();
    let load_end = loadavg();
    println!("wall time {wall_s:.1} s; load average at the end {load_end}");

    let out_dir = match (&args.out_dir, quick) {
        (Some(d), _) => Some(d.clone()),
        (None, false) => Some(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("results")),
        (None, true) => None,
    };
    if let Some(dir) = out_dir {
        std::fs::create_dir_all(&dir)?;
        let args_given: Vec<String> = std::env::args().skip(1).collect();
        let command = if args_given.is_empty() {
            "cargo run --release -p armpose-benches --bin transport".to_string()
        } else {
            format!(
                "cargo run --release -p armpose-benches --bin transport -- {}",
                args_given.join(" ")
            )
        };
        let doc = json!({
            "benchmark": "transport",
            "date_utc": utc_now(),
            "command": command,
            "machine": {
                "cpu_model": cpu_model,
                "nproc": nproc,
                "kernel": std::fs::read_to_string("/proc/sys/kernel/osrelease")
                    .map(|s| s.trim().to_string()).unwrap_or_default(),
                "loadavg_start": load_start,
                "loadavg_end": load_end,
            },
            "settings": {
                "quick": quick,
                "warmup": warmup,
                "count": count,
                "count_note": "half the count for payloads above 2 MB",
                "subscriber_buffer": BUFFER,
                "spin_lead_us": args.spin_lead_us,
                "spin_after_us": args.spin_after_us,
                "bincode_config": "standard (varint integers)",
                "iceoryx2_latency": "before send() (frame already written into the loaned \
                    sample) -> receiver holds the sample and has read one u16 per 4 KB page",
                "uds_latency": "before bincode encoding -> receiver has read and decoded the \
                    whole frame into a Vec<u16>",
                "clock": "CLOCK_MONOTONIC in both processes",
                "pinning": "none, except the rows with pinned = true (sender CPU 0, receiver \
                    CPU 1)",
                "cpus_awake": "rows with cpus_awake = true ran while the sender held \
                    /dev/cpu_dma_latency at 0 us (idle CPUs poll instead of halting)",
                "realtime": "rows with realtime = true ran with sender and receiver under \
                    SCHED_FIFO 10, CPUs held awake too; their receivers' idle CPU is that of \
                    the same receiver with the CPUs held awake",
                "sender": "frame written first, then sent on a steady clock (sleep, then spin \
                    the last 1 ms, at most half the period)",
                "period_us": "1000 polling, 2000 sleeping receivers; UDS at least 3 ns per byte",
            },
            "results": rows,
            "idle_cpu": idle_rows,
            "verdict": verdict,
            "wall_s": wall_s,
        });
        let json_path = dir.join("transport.json");
        std::fs::write(&json_path, serde_json::to_string_pretty(&doc)? + "\n")?;
        for (pct, name) in [(50, "transport_p50.png"), (99, "transport_p99.png")] {
            let series: Vec<(String, Vec<(f64, f64)>)> = CASES
                .iter()
                .map(|&(t, m)| {
                    let pts = rows
                        .iter()
                        .filter(|r| r.key == (t, m) && !r.pinned && !r.cpus_awake)
                        .map(|r| {
                            let y = if pct == 50 { r.p50_us } else { r.p99_us };
                            ((r.bytes as f64 / 1024.0).log2(), y.max(0.01).log10())
                        })
                        .collect();
                    (format!("{} {}", t.label(), m.label()), pts)
                })
                .collect();
            armpose_metrics::plots::line_chart(
                dir.join(name),
                &format!("One hop between two processes, p{pct}"),
                "log2(payload / KiB)   (2 = 4 KB, 9.2 = 614 KB frame, 11.2 = 2.4 MB)",
                &format!("log10(p{pct} latency / us)"),
                &series,
            )
            .map_err(|e| anyhow!("writing {name}: {e}"))?;
        }
        println!("wrote {}", json_path.display());
    }
    Ok(())
}

fn pass(ok: bool) -> &'static str {
    if ok { "PASS" } else { "FAIL" }
}
