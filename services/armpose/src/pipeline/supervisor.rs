//! Starts each stage as a child process, reaps it when it ends, restarts a crashed one with
//! backoff (not one that exited with a configuration error), and ends them all cleanly.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus};
use std::time::{Duration, Instant};

use anyhow::bail;
use armpose_stage::exit;
use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;

use super::config::PipelineConfig;
use armpose_messages::StageId;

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

/// What a stage is doing.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum StageState {
    Running,
    /// Crashed; restarts at the given time.
    Restarting,
    /// Exited with a configuration error: not restarted.
    ConfigError,
    /// Ended by itself with success (a finite source).
    Finished,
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
        for &id in StageId::ALL.iter().rev() {
            let name = id.name();
            let (exe, args) = cfg.command(id, launcher);
            if !exe.is_file() {
                bail!(
                    "stage {name}: executable {} not found (check [stages.{name}] exec)",
                    exe.display()
                );
            }
            stages.push(Supervised {
                stage: name.to_string(),
                exe,
                args,
                child: None,
                state: StageState::Restarting,
                restarts: 0,
                started: Instant::now(),
                restart_at: Some(Instant::now()),
                backoff: Duration::from_millis(200),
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
                cmd.args(&s.args);
                die_with_launcher(&mut cmd);
                for (k, v) in &env {
                    cmd.env(k, v);
                }
                match cmd.spawn() {
                    Ok(child) => {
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
             the other stages keep running"
        ),
        StageEvent::Finished { stage } => tracing::info!("{stage} finished"),
    }
}
