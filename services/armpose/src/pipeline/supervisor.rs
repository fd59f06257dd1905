//! Starts each stage as a child process, reaps it when it ends, restarts a crashed one with
//! backoff within a budget (not one that exited with a configuration error), and ends them all
//! cleanly.

use std::collections::VecDeque;
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::bail;
use armpose_stage::exit;
use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;

use super::config::PipelineConfig;

/// Makes the child die with the launcher, also when the launcher is killed with SIGKILL: the
/// kernel sends it SIGKILL when the launcher's thread goes (`PR_SET_PDEATHSIG`), and a child whose
/// launcher died between the fork and that request ends at once.
fn die_with_launcher(cmd: &mut Command) {
    use std::os::unix::process::CommandExt;
    let launcher = nix::unistd::getpid().as_raw();
    // SAFETY: only async-signal-safe calls (prctl, getppid, _exit) between fork and exec.
    unsafe {
        cmd.pre_exec(move || {
            if nix::libc::prctl(nix::libc::PR_SET_PDEATHSIG, nix::libc::SIGKILL) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            if nix::libc::getppid() != launcher {
                nix::libc::_exit(1);
            }
            Ok(())
        });
    }
}

/// A stage that fails this many times within [`RESTART_WINDOW`] is given up.
pub const RESTART_BUDGET: usize = 5;

/// The window of [`RESTART_BUDGET`].
pub const RESTART_WINDOW: Duration = Duration::from_secs(30);

/// How many of a stage's last stderr lines a give-up reports.
const TAIL_LINES: usize = 6;

/// What a stage is doing.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum StageState {
    Running,
    /// Crashed; restarts at the given time.
    Restarting,
    /// Exited with a configuration error: not restarted.
    ConfigError,
    /// Failed [`RESTART_BUDGET`] times within [`RESTART_WINDOW`]: not restarted.
    GivenUp,
    /// Ended by itself with success (a finite source).
    Finished,
}

/// The last lines a stage wrote to stderr (which is passed on to the launcher's stderr as it
/// comes).
#[derive(Clone, Default)]
struct StderrTail(Arc<(Mutex<VecDeque<String>>, AtomicBool)>);

impl StderrTail {
    /// Passes the child's stderr on, line by line, keeping the last [`TAIL_LINES`].
    fn follow(&self, child: &mut Child) {
        let Some(stderr) = child.stderr.take() else {
            return;
        };
        let tail = self.clone();
        // The lines of this run only.
        tail.0.0.lock().unwrap_or_else(|e| e.into_inner()).clear();
        tail.0.1.store(false, Ordering::SeqCst);
        std::thread::spawn(move || {
            for line in BufReader::new(stderr).lines() {
                let Ok(line) = line else { break };
                // Not eprintln!, which panics when stderr is gone (a closed pipe): the stage
                // would then block on a full pipe. Its lines are still read and kept.
                let _ = writeln!(std::io::stderr().lock(), "{line}");
                let mut t = tail.0.0.lock().unwrap_or_else(|e| e.into_inner());
                if t.len() == TAIL_LINES {
                    t.pop_front();
                }
                t.push_back(strip_ansi(&line));
            }
            tail.0.1.store(true, Ordering::SeqCst);
        });
    }

    /// The kept lines, oldest first, once the stream ended (or after half a second: a process
    /// the stage started may hold it open).
    fn last_lines(&self) -> Vec<String> {
        let deadline = Instant::now() + Duration::from_millis(500);
        while !self.0.1.load(Ordering::SeqCst) && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(5));
        }
        let t = self.0.0.lock().unwrap_or_else(|e| e.into_inner());
        t.iter().cloned().collect()
    }
}

/// `line` without terminal colour codes (ESC `[` ... letter).
fn strip_ansi(line: &str) -> String {
    let mut out = String::with_capacity(line.len());
    let mut chars = line.chars();
    while let Some(c) = chars.next() {
        if c == '\u{1b}' {
            for d in chars.by_ref() {
                if d.is_ascii_alphabetic() {
                    break;
                }
            }
        } else {
            out.push(c);
        }
    }
    out
}

/// One supervised stage.
pub struct Supervised {
    pub stage: String,
    exe: PathBuf,
    args: Vec<String>,
    child: Option<Child>,
    pub state: StageState,
    pub restarts: u32,
    started: Instant,
    restart_at: Option<Instant>,
    backoff: Duration,
    /// When it failed, within the last [`RESTART_WINDOW`].
    failures: VecDeque<Instant>,
    stderr: StderrTail,
}

/// Something that happened to a stage.
#[derive(Debug, Clone)]
pub enum StageEvent {
    Started {
        stage: String,
        pid: u32,
    },
    Exited {
        stage: String,
        status: String,
        restart_in: Option<Duration>,
    },
    ConfigError {
        stage: String,
    },
    /// Failed too often: not restarted.
    GivenUp {
        stage: String,
        status: String,
        /// Its last stderr lines.
        last_lines: Vec<String>,
    },
    Finished {
        stage: String,
    },
}

/// The running service set.
pub struct Supervisor {
    stages: Vec<Supervised>,
    env: Vec<(String, String)>,
    stopped: bool,
}

/// The running executable (`armpose`), which runs the stages by default (`armpose stage NAME`).
pub fn launcher_exe() -> anyhow::Result<PathBuf> {
    Ok(std::env::current_exe()?)
}

impl Supervisor {
    /// Starts every stage of `cfg`, downstream first so that no frame of the source is missed.
    /// `env` is added to the children's environment.
    pub fn start(
        cfg: &PipelineConfig,
        launcher: &Path,
        env: &[(&str, &str)],
    ) -> anyhow::Result<(Supervisor, Vec<StageEvent>)> {
        let mut stages = Vec::new();
        for (name, exe, args) in cfg.children(launcher) {
            if !exe.is_file() {
                bail!(
                    "stage {name}: executable {} not found (check [stages.{name}] exec)",
                    exe.display()
                );
            }
            stages.push(Supervised {
                stage: name,
                exe,
                args,
                child: None,
                state: StageState::Restarting,
                restarts: 0,
                started: Instant::now(),
                restart_at: Some(Instant::now()),
                backoff: Duration::from_millis(200),
                failures: VecDeque::new(),
                stderr: StderrTail::default(),
            });
        }
        let mut sup = Supervisor {
            stages,
            env: env
                .iter()
                .map(|(k, v)| (k.to_string(), v.to_string()))
                .collect(),
            stopped: false,
        };
        let events = sup.poll();
        Ok((sup, events))
    }

    /// The stages and their states.
    pub fn stages(&self) -> &[Supervised] {
        &self.stages
    }

    /// Reaps stages that ended and starts those due (first start or restart). Never blocks.
    pub fn poll(&mut self) -> Vec<StageEvent> {
        let mut events = Vec::new();
        let env = self.env.clone();
        for s in &mut self.stages {
            if let Some(child) = s.child.as_mut() {
                match child.try_wait() {
                    Ok(Some(status)) => {
                        s.child = None;
                        events.push(s.ended(status));
                        if s.state == StageState::Restarting {
                            armpose_stage::cleanup_dead_nodes();
                        }
                    }
                    Ok(None) => {}
                    Err(e) => tracing::warn!("checking stage {}: {e}", s.stage),
                }
            }
            if s.state == StageState::Restarting
                && s.child.is_none()
                && !self.stopped
                && s.restart_at.is_some_and(|t| Instant::now() >= t)
            {
                let mut cmd = Command::new(&s.exe);
                cmd.args(&s.args).stderr(Stdio::piped());
                die_with_launcher(&mut cmd);
                for (k, v) in &env {
                    cmd.env(k, v);
                }
                match cmd.spawn() {
                    Ok(mut child) => {
                        s.stderr.follow(&mut child);
                        events.push(StageEvent::Started {
                            stage: s.stage.clone(),
                            pid: child.id(),
                        });
                        s.child = Some(child);
                        s.state = StageState::Running;
                        s.started = Instant::now();
                        s.restart_at = None;
                    }
                    Err(e) => {
                        tracing::error!("stage {}: cannot start {}: {e}", s.stage, s.exe.display());
                        s.state = StageState::ConfigError;
                        events.push(StageEvent::ConfigError {
                            stage: s.stage.clone(),
                        });
                    }
                }
            }
        }
        events
    }

    /// Asks every stage to end (SIGTERM), waits up to `grace` for them, kills the rest, and reaps
    /// them all; then cleans up what dead processes left in shared memory.
    pub fn stop(&mut self, grace: Duration) {
        self.stopped = true;
        for s in &self.stages {
            if let Some(c) = &s.child {
                let _ = kill(Pid::from_raw(c.id() as i32), Signal::SIGTERM);
            }
        }
        let deadline = Instant::now() + grace;
        loop {
            let mut running = 0;
            for s in &mut self.stages {
                if let Some(c) = s.child.as_mut() {
                    match c.try_wait() {
                        Ok(Some(_)) | Err(_) => s.child = None,
                        Ok(None) => running += 1,
                    }
                }
            }
            if running == 0 {
                break;
            }
            if Instant::now() >= deadline {
                for s in &mut self.stages {
                    if let Some(mut c) = s.child.take() {
                        tracing::warn!("stage {} did not end within {grace:?}: killed", s.stage);
                        let _ = c.kill();
                        let _ = c.wait();
                    }
                }
                break;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        armpose_stage::cleanup_dead_nodes();
    }
}

impl Drop for Supervisor {
    fn drop(&mut self) {
        if self.stages.iter().any(|s| s.child.is_some()) {
            self.stop(Duration::from_secs(3));
        }
    }
}

impl Supervised {
    /// The running process's id.
    pub fn pid(&self) -> Option<u32> {
        self.child.as_ref().map(Child::id)
    }

    /// Handles the stage's exit: decides whether it restarts.
    fn ended(&mut self, status: ExitStatus) -> StageEvent {
        let text = describe(status);
        match status.code() {
            Some(c) if c == exit::CONFIG as i32 => {
                self.state = StageState::ConfigError;
                StageEvent::ConfigError {
                    stage: self.stage.clone(),
                }
            }
            Some(c) if c == exit::OK as i32 => {
                self.state = StageState::Finished;
                StageEvent::Finished {
                    stage: self.stage.clone(),
                }
            }
            _ => {
                let now = Instant::now();
                self.failures.push_back(now);
                while self
                    .failures
                    .front()
                    .is_some_and(|&t| now.duration_since(t) > RESTART_WINDOW)
                {
                    self.failures.pop_front();
                }
                if self.failures.len() >= RESTART_BUDGET {
                    self.state = StageState::GivenUp;
                    return StageEvent::GivenUp {
                        stage: self.stage.clone(),
                        status: text,
                        last_lines: self.stderr.last_lines(),
                    };
                }
                // Backoff grows while a stage keeps crashing soon after its start.
                if self.started.elapsed() > Duration::from_secs(5) {
                    self.backoff = Duration::from_millis(200);
                }
                let wait = self.backoff;
                self.backoff = (self.backoff * 2).min(Duration::from_secs(5));
                self.restarts += 1;
                self.state = StageState::Restarting;
                self.restart_at = Some(Instant::now() + wait);
                StageEvent::Exited {
                    stage: self.stage.clone(),
                    status: text,
                    restart_in: Some(wait),
                }
            }
        }
    }
}

fn describe(status: ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    match (status.code(), status.signal()) {
        (Some(c), _) => format!("exit code {c}"),
        (None, Some(s)) => format!("killed by signal {s}"),
        _ => "ended".into(),
    }
}

/// Logs a stage event for the user.
pub fn log_event(e: &StageEvent) {
    match e {
        StageEvent::Started { stage, pid } => tracing::info!("started {stage} (pid {pid})"),
        StageEvent::Exited {
            stage,
            status,
            restart_in,
        } => tracing::warn!(
            "{stage} ended ({status}); restarting in {:.1} s",
            restart_in.unwrap_or_default().as_secs_f64()
        ),
        StageEvent::ConfigError { stage } => tracing::error!(
            "{stage} stopped with a configuration error (see its message above); not restarted, \
             the set stops"
        ),
        StageEvent::GivenUp {
            stage,
            status,
            last_lines,
        } => tracing::error!(
            "{stage} ended ({status}) {RESTART_BUDGET} times within {} s: given up, the set \
             stops; its last lines:\n    {}",
            RESTART_WINDOW.as_secs(),
            if last_lines.is_empty() {
                "(none)".to_string()
            } else {
                last_lines.join("\n    ")
            }
        ),
        StageEvent::Finished { stage } => tracing::info!("{stage} finished"),
    }
}
