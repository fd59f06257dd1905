//! The sending side: one [`Job`] at a time, run by the [`Runner`], which sets up the sending end,
//! spawns a private copy of this executable as the receiver, sends the frames on a steady clock
//! ([`Pacer`]) and collects the receiver's report.

use std::io::{BufRead, BufReader, Write};
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::mpsc::{Receiver, RecvTimeoutError, channel};
use std::time::{Duration, Instant};

use anyhow::{Context, anyhow, bail};
use armpose_stage::WakeupHold;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::prelude::*;
use iceoryx2::sample_mut::SampleMut;

use crate::wire::{
    Frame, HopHeader, IoxResult, Mode, PubSub, REALTIME_PRIORITY, ReceiverReport, ReceiverSpec,
    SENDER_SPIN_NS, Transport, histogram, new_node, now_ns, open_services,
};

/// A depth-like value (500 ... 3570 mm) for element `i` of message `seq`.
#[inline(always)]
fn depth(i: usize, seq: u64) -> u16 {
    (500 + (i & 2047) + (seq as usize & 1023)) as u16
}

#[derive(Debug, Clone)]
pub struct Job {
    /// Payload size, bytes (even).
    pub bytes: usize,
    /// How the frames travel.
    pub transport: Transport,
    /// How the receiver waits for them.
    pub mode: Mode,
    /// Messages sent first and not measured.
    pub warmup: u64,
    /// Messages measured after the warm-up (the active period's, in an idle test).
    pub count: u64,
    /// The sending clock's period, ns.
    pub period_ns: u64,
    /// Idle test: this long without messages before message 0.
    pub idle_ns: Option<u64>,
    /// Sender on CPU 0, receiver on CPU 1 (else both free to run anywhere).
    pub pinned: bool,
    /// Idle CPUs held awake (PM QoS, wake-up latency 0) while the job runs, as the launcher
    /// does with `cpu_wakeup_latency_us = 0`.
    pub awake: bool,
    /// Both sides under SCHED_FIFO at [`REALTIME_PRIORITY`], as the launcher runs the stages
    /// with `realtime_priority`.
    pub realtime: bool,
}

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

/// Runs the jobs one after the other, each with a fresh receiver process.
pub struct Runner {
    exe: ExeCopy,
    node: Node<ipc::Service>,
    jobs_run: u64,
    spin_lead_ns: u64,
    spin_after_ns: u64,
    nproc: usize,
}

impl Runner {
    /// A runner whose spin+block receivers use these margins; the unpinned jobs run on the first
    /// `nproc` CPUs.
    pub fn new(spin_lead_ns: u64, spin_after_ns: u64, nproc: usize) -> anyhow::Result<Runner> {
        Ok(Runner {
            exe: ExeCopy::new()?,
            node: new_node()?,
            jobs_run: 0,
            spin_lead_ns,
            spin_after_ns,
            nproc,
        })
    }

    /// Runs one job: sets up the sending side, spawns the receiver, sends, collects its report.
    pub fn run(&mut self, job: &Job) -> anyhow::Result<ReceiverReport> {
        if job.pinned {
            armpose_stage::pin_to_cpus(&[0])?;
        } else {
            armpose_stage::pin_to_cpus(&(0..self.nproc).collect::<Vec<_>>())?;
        }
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
        let mut lags = histogram();
        for seq in first..spec.total {
            // The frame is made, then published on the frame clock (as a camera delivers
            // frames at its frame rate): the receiver can predict the send times.
            sender.prepare(seq, elements)?;
            let tick = pacer.wait();
            let t_send = sender.send(seq)?;
            if seq >= job.warmup {
                lags.saturating_record(t_send.saturating_sub(tick));
            }
        }
        // The report; should the last sample have gone missing, send more (never measured).
        let mut extra = spec.total;
        loop {
            match lines.recv_timeout(Duration::from_secs(2)) {
                Ok(line) => {
                    let line = line?;
                    let mut report: ReceiverReport = serde_json::from_str(&line)
                        .with_context(|| format!("parsing the receiver's report {line:?}"))?;
                    report.sender_lag_p50_ns = lags.value_at_quantile(0.5);
                    report.sender_lag_p99_ns = lags.value_at_quantile(0.99);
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
