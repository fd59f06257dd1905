//! What sender and receiver share: the measured sizes and cases, the transports and receiver
//! modes, what goes over the wire (the iceoryx2 header, the socket frame), the receiver's job
//! and report, the clocks, the latency histograms and the iceoryx2 services.

use hdrhistogram::Histogram;
use iceoryx2::prelude::*;
use nix::sys::resource::{UsageWho, getrusage};
use nix::time::{ClockId, clock_gettime};
use serde::{Deserialize, Serialize};

use anyhow::anyhow;

/// Payload sizes in bytes (all even: they are sent as u16 slices), with their labels.
pub const SIZES: [(usize, &str); 7] = [
    (4096, "4 KB"),
    (16384, "16 KB"),
    (65536, "64 KB"),
    (262144, "256 KB"),
    (614400, "614 KB"),
    (1048576, "1 MB"),
    (2457600, "2.4 MB"),
];

/// One 640 x 480 u16 depth frame.
pub const FRAME_BYTES: usize = 640 * 480 * 2;

/// u16 elements per 4 KB page.
pub const PAGE_ELEMENTS: usize = 4096 / 2;

/// Subscriber buffer (the newest samples are kept: safe overflow).
pub const BUFFER: usize = 2;

/// The sender spins (rather than sleeps) this long before each scheduled send, at most half the
/// period, so that frames leave on a steady clock, as a camera delivers them.
pub const SENDER_SPIN_NS: u64 = 1_000_000;

/// spin+block: the send-time prediction uses this many recent send times and intervals.
pub const PREDICTION_HISTORY: usize = 8;

/// Receivers that pass this CPU share of a core while idle count as not burning a core.
pub const IDLE_CPU_LIMIT_PCT: f64 = 2.0;

/// The real-time priority of the real-time runs: the default config's `realtime_priority`.
pub const REALTIME_PRIORITY: i32 = 10;

/// How the frame travels between the processes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Transport {
    /// iceoryx2 shared memory (publish-subscribe, plus an event service to wake sleepers).
    Iox,
    /// A Unix domain stream socket carrying length-prefixed, bincode-serialized frames.
    Uds,
}

impl Transport {
    /// The name in the tables, plots and JSON.
    pub fn label(self) -> &'static str {
        match self {
            Transport::Iox => "iceoryx2",
            Transport::Uds => "UDS+bincode",
        }
    }
}

/// How the receiver waits for the next frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Mode {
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
    /// The name in the tables, plots and JSON.
    pub fn label(self) -> &'static str {
        match self {
            Mode::Poll => "poll",
            Mode::Listener => "listener",
            Mode::WaitSet => "waitset",
            Mode::Hybrid => "spin+block",
            Mode::Blocking => "blocking read",
        }
    }

    /// Whether the receiver sleeps between frames (and so needs the sender's notification).
    pub fn sleeps(self) -> bool {
        self != Mode::Poll
    }
}

/// The (transport, receiver mode) pairs measured per size, in this order.
pub const CASES: [(Transport, Mode); 6] = [
    (Transport::Iox, Mode::Poll),
    (Transport::Uds, Mode::Poll),
    (Transport::Iox, Mode::Listener),
    (Transport::Iox, Mode::WaitSet),
    (Transport::Iox, Mode::Hybrid),
    (Transport::Uds, Mode::Blocking),
];

/// The (transport, receiver mode) pairs measured again at the frame size with the sender pinned
/// to CPU 0 and the receiver to CPU 1.
pub const PINNED_CASES: [(Transport, Mode); 4] = [
    (Transport::Iox, Mode::Poll),
    (Transport::Iox, Mode::Listener),
    (Transport::Iox, Mode::WaitSet),
    (Transport::Iox, Mode::Hybrid),
];

/// The sleeping receivers measured again at the frame size with the idle CPUs held awake.
pub const AWAKE_CASES: [(Transport, Mode); 2] = [
    (Transport::Iox, Mode::Listener),
    (Transport::Iox, Mode::WaitSet),
];

/// The (transport, receiver mode) pairs of the idle-CPU measurement.
pub const IDLE_CASES: [(Transport, Mode); 5] = [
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
pub struct HopHeader {
    /// The message's sequence number.
    pub seq: u64,
    /// CLOCK_MONOTONIC at send, ns.
    pub t_send_ns: u64,
}

/// The frame as a user would send it over a socket.
#[derive(Debug, Serialize, Deserialize)]
pub struct Frame {
    /// The message's sequence number.
    pub seq: u64,
    /// CLOCK_MONOTONIC just before serialization, ns.
    pub t_ns: u64,
    /// The depth values.
    pub data: Vec<u16>,
}

/// What the receiving process is to do.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ReceiverSpec {
    /// How the frames come.
    pub transport: Transport,
    /// How the receiver waits for them.
    pub mode: Mode,
    /// u16 elements per frame.
    pub elements: usize,
    /// Messages the sender sends (sequence numbers 0..total); the receiver ends at the last.
    pub total: u64,
    /// The iceoryx2 service name (frames and events).
    pub service: String,
    /// The Unix socket's path.
    pub socket: String,
    /// spin+block: stop sleeping this long before the expected frame.
    pub spin_lead_ns: u64,
    /// spin+block: keep spinning this long after the expected frame.
    pub spin_after_ns: u64,
    /// Idle test: message 0 ends the idle period, the rest are the active period.
    pub idle_test: bool,
    /// Pin the receiver to this CPU.
    pub cpu: Option<usize>,
    /// Run the receiver under SCHED_FIFO at this priority.
    #[serde(default)]
    pub realtime: Option<i32>,
}

/// What the receiving process reports.
#[derive(Debug, Default, Serialize, Deserialize)]
#[serde(default)]
pub struct ReceiverReport {
    /// (sequence number, hop latency in ns) of every message received.
    pub samples: Vec<(u64, u64)>,
    /// Sequence numbers skipped (dropped by the safe overflow).
    pub lost: u64,
    /// spin+block: messages found while spinning, messages that woke the timed sleep before
    /// the spin (the rest came after the spin, to the blocked listener).
    pub spin_hits: u64,
    /// See `spin_hits`.
    pub sleep_hits: u64,
    /// |send time - predicted send time|, median and 99th percentile, ns (spin+block).
    pub pred_err_p50_ns: u64,
    /// See `pred_err_p50_ns`.
    pub pred_err_p99_ns: u64,
    /// How late the timed sleeps (ppoll) ended, median and 99th percentile, ns (spin+block).
    pub overshoot_p50_ns: u64,
    /// See `overshoot_p50_ns`.
    pub overshoot_p99_ns: u64,
    /// Filled in by the sender: time from the scheduled send to the send timestamp (its own
    /// wake-up, the loan and the writing of the frame), median and 99th percentile, ns.
    pub sender_lag_p50_ns: u64,
    /// See `sender_lag_p50_ns`.
    pub sender_lag_p99_ns: u64,
    /// Keeps the reads of the payload from being optimised away.
    pub checksum: u64,
    /// Idle test: wall and CPU time of the idle period and of the active period, ns.
    pub idle_wall_ns: u64,
    /// See `idle_wall_ns`.
    pub idle_cpu_ns: u64,
    /// See `idle_wall_ns`.
    pub active_wall_ns: u64,
    /// See `idle_wall_ns`.
    pub active_cpu_ns: u64,
}

/// CLOCK_MONOTONIC in ns (system-wide on Linux, so comparable between processes).
pub fn now_ns() -> u64 {
    let t = clock_gettime(ClockId::CLOCK_MONOTONIC).expect("CLOCK_MONOTONIC");
    t.tv_sec() as u64 * 1_000_000_000 + t.tv_nsec() as u64
}

/// User + system CPU time of this process, ns.
pub fn cpu_ns() -> u64 {
    let u = getrusage(UsageWho::RUSAGE_SELF).expect("getrusage");
    let ns =
        |t: nix::sys::time::TimeVal| t.tv_sec() as u64 * 1_000_000_000 + t.tv_usec() as u64 * 1000;
    ns(u.user_time()) + ns(u.system_time())
}

/// An empty histogram of durations in ns (up to an hour, 3 significant digits), the one place
/// the percentiles of this benchmark come from.
pub fn histogram() -> Histogram<u64> {
    Histogram::new_with_bounds(1, 3_600_000_000_000, 3).expect("histogram bounds")
}

/// A histogram ([`histogram`]) of these durations, ns.
pub fn histogram_of(values: impl IntoIterator<Item = u64>) -> Histogram<u64> {
    let mut h = histogram();
    for v in values {
        h.saturating_record(v);
    }
    h
}

/// iceoryx2's errors (`Debug` only) as `anyhow` errors saying what failed.
pub trait IoxResult<T> {
    /// The error, if any, as "`what`: the error".
    fn iox(self, what: &str) -> anyhow::Result<T>;
}

impl<T, E: std::fmt::Debug> IoxResult<T> for Result<T, E> {
    fn iox(self, what: &str) -> anyhow::Result<T> {
        self.map_err(|e| anyhow!("{what}: {e:?}"))
    }
}

/// The frame service (u16 slices with a [`HopHeader`]).
pub type PubSub =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, [u16], HopHeader>;
/// The event service that wakes the sleeping receivers.
pub type Event = iceoryx2::service::port_factory::event::PortFactory<ipc::Service>;

/// This process's iceoryx2 node (iceoryx2's own log: errors only, unless `IOX2_LOG_LEVEL`).
pub fn new_node() -> anyhow::Result<Node<ipc::Service>> {
    set_log_level_from_env_or(LogLevel::Error);
    NodeBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .iox("creating the iceoryx2 node")
}

/// Opens (or creates) the frame service and the event service of the same name.
pub fn open_services(node: &Node<ipc::Service>, name: &str) -> anyhow::Result<(PubSub, Event)> {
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
