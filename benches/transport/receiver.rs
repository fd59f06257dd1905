//! The receiving process (`--role receiver`): takes the frames as its [`ReceiverSpec`] says
//! (iceoryx2 or the Unix socket, polling or sleeping), records each hop's latency and prints its
//! [`ReceiverReport`] as one line of JSON on stdout.

use std::hint::black_box;
use std::io::{ErrorKind, Read, Write};
use std::os::fd::BorrowedFd;
use std::os::unix::net::UnixStream;
use std::time::Duration;

use anyhow::{Context, anyhow, bail};
use hdrhistogram::Histogram;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use nix::poll::{PollFd, PollFlags, ppoll};
use nix::sys::time::TimeSpec;

use crate::wire::{
    BUFFER, Frame, HopHeader, IoxResult, Mode, PAGE_ELEMENTS, PREDICTION_HISTORY, ReceiverReport,
    ReceiverSpec, Transport, cpu_ns, histogram, new_node, now_ns, open_services,
};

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

/// Records the hops as they arrive.
struct Recorder {
    total: u64,
    idle_test: bool,
    report: ReceiverReport,
    last: Option<(u64, u64)>,
    /// The last (sequence number, send time) pairs, newest last.
    sends: Vec<(u64, u64)>,
    /// |send time - predicted send time| of the messages that had a prediction, ns.
    pred_err_ns: Histogram<u64>,
    /// How late the timed sleeps ended, ns.
    overshoot_ns: Histogram<u64>,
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
            pred_err_ns: histogram(),
            overshoot_ns: histogram(),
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
            self.pred_err_ns.saturating_record(t_send.abs_diff(p));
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
        self.report.pred_err_p50_ns = self.pred_err_ns.value_at_quantile(0.5);
        self.report.pred_err_p99_ns = self.pred_err_ns.value_at_quantile(0.99);
        self.report.overshoot_p50_ns = self.overshoot_ns.value_at_quantile(0.5);
        self.report.overshoot_p99_ns = self.overshoot_ns.value_at_quantile(0.99);
        self.report
    }
}

/// The receiving process: sets itself up as `spec` says, receives, prints its report.
pub fn receiver_main(spec: &ReceiverSpec) -> anyhow::Result<()> {
    if let Some(cpu) = spec.cpu {
        armpose_stage::pin_to_cpus(&[cpu])?;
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
                    rec.overshoot_ns
                        .saturating_record(now_ns().saturating_sub(wake));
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
