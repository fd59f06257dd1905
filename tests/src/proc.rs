//! A process that a test started, its output collected line by line and ended when the test
//! ends, also when an assertion fails.

use std::io::{BufRead, BufReader, Read};
use std::path::Path;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;

use crate::bin;

type Lines = Arc<Mutex<Vec<String>>>;

/// Removes terminal colour sequences (`ESC [ ... letter`).
fn strip_ansi(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    let mut chars = s.chars().peekable();
    while let Some(c) = chars.next() {
        if c == '\u{1b}' {
            if chars.peek() == Some(&'[') {
                chars.next();
                for d in chars.by_ref() {
                    if d.is_ascii_alphabetic() {
                        break;
                    }
                }
            }
            continue;
        }
        out.push(c);
    }
    out
}

/// Reads `stream` line by line into `lines` on a thread of its own.
fn read_lines(stream: impl Read + Send + 'static, lines: Lines) -> JoinHandle<()> {
    std::thread::spawn(move || {
        let mut r = BufReader::new(stream);
        let mut buf = Vec::new();
        loop {
            buf.clear();
            match r.read_until(b'\n', &mut buf) {
                Ok(0) | Err(_) => break,
                Ok(_) => {
                    let s = strip_ansi(String::from_utf8_lossy(&buf).trim_end());
                    lines.lock().unwrap().push(s);
                }
            }
        }
    })
}

/// A process this test started, its stdout and stderr collected by reader threads. Dropping it
/// ends the process (SIGCONT, SIGTERM, then SIGKILL after a grace period) and reaps it.
pub struct Proc {
    what: String,
    child: Child,
    out: Lines,
    err: Lines,
    readers: Vec<JoinHandle<()>>,
    status: Option<ExitStatus>,
}

impl Proc {
    /// Starts `exe ARGS` as `what` (the name in messages).
    pub fn start(what: &str, exe: &Path, args: &[&str]) -> Proc {
        Proc::spawn(what, Command::new(exe).args(args))
    }

    /// Starts `cmd` as `what`, its output collected, without colours.
    pub fn spawn(what: &str, cmd: &mut Command) -> Proc {
        let mut child = cmd
            .env("NO_COLOR", "1")
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap_or_else(|e| panic!("starting {what} ({cmd:?}): {e}"));
        let out = Lines::default();
        let err = Lines::default();
        let readers = vec![
            read_lines(child.stdout.take().unwrap(), out.clone()),
            read_lines(child.stderr.take().unwrap(), err.clone()),
        ];
        Proc {
            what: what.to_string(),
            child,
            out,
            err,
            readers,
            status: None,
        }
    }

    /// `armpose ARGS`.
    pub fn armpose(what: &str, args: &[&str]) -> Proc {
        Proc::start(what, &bin("armpose"), args)
    }

    /// The name given at the start.
    pub fn what(&self) -> &str {
        &self.what
    }

    /// The process id.
    pub fn pid(&self) -> i32 {
        self.child.id() as i32
    }

    /// Its stdout lines so far.
    pub fn out(&self) -> Vec<String> {
        self.out.lock().unwrap().clone()
    }

    /// Its stderr lines so far (colour codes removed).
    pub fn err(&self) -> Vec<String> {
        self.err.lock().unwrap().clone()
    }

    /// The end of what the process wrote, for assertion messages.
    pub fn tail(&self) -> String {
        let last = |v: Vec<String>, n: usize| v[v.len().saturating_sub(n)..].join("\n");
        format!(
            "--- {} (pid {}, {}) stderr, last lines:\n{}\n--- {} stdout, last lines:\n{}\n",
            self.what,
            self.pid(),
            match self.status {
                Some(s) => format!("ended: {s}"),
                None => "running".into(),
            },
            last(self.err(), 60),
            self.what,
            last(self.out(), 15)
        )
    }

    /// Sends `s` unless the process has ended.
    pub fn signal(&self, s: Signal) {
        if self.status.is_none() {
            let _ = kill(Pid::from_raw(self.pid()), s);
        }
    }

    /// The exit status, once the process has ended (reaps it).
    pub fn exited(&mut self) -> Option<ExitStatus> {
        if self.status.is_none() {
            self.status = self.child.try_wait().expect("try_wait");
        }
        self.status
    }

    /// Whether it still runs.
    pub fn running(&mut self) -> bool {
        self.exited().is_none()
    }

    /// Waits up to `timeout` for the process to end; then for its output to be read.
    pub fn wait_exit(&mut self, timeout: Duration) -> Option<ExitStatus> {
        let t0 = Instant::now();
        while self.exited().is_none() && t0.elapsed() < timeout {
            std::thread::sleep(Duration::from_millis(20));
        }
        if self.status.is_some() {
            // Grandchildren may hold the pipes a little longer (e.g. a stage's `sleep`).
            let t1 = Instant::now();
            while self.readers.iter().any(|r| !r.is_finished())
                && t1.elapsed() < Duration::from_secs(5)
            {
                std::thread::sleep(Duration::from_millis(20));
            }
        }
        self.status
    }

    /// Ends the process: SIGCONT (in case it is stopped), SIGTERM, SIGKILL after `grace`.
    pub fn stop(&mut self, grace: Duration) -> ExitStatus {
        self.signal(Signal::SIGCONT);
        self.signal(Signal::SIGTERM);
        if let Some(s) = self.wait_exit(grace) {
            return s;
        }
        let _ = self.child.kill();
        let s = self.child.wait().expect("wait");
        self.status = Some(s);
        s
    }

    /// Waits up to `timeout` until `pred` holds; false on time-out.
    pub fn wait_for(&mut self, timeout: Duration, mut pred: impl FnMut(&Proc) -> bool) -> bool {
        let t0 = Instant::now();
        loop {
            if pred(self) {
                return true;
            }
            if t0.elapsed() >= timeout {
                return false;
            }
            if self.exited().is_some() && self.readers.iter().all(|r| r.is_finished()) {
                // Nothing more will come.
                return pred(self);
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    /// Whether a stderr line holds `needle`.
    pub fn err_has(&self, needle: &str) -> bool {
        self.err.lock().unwrap().iter().any(|l| l.contains(needle))
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if self.exited().is_none() {
            // The launcher needs up to 5 s to end its stages.
            self.stop(Duration::from_secs(15));
        }
    }
}
