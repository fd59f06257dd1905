//! The service set: its config file, and the supervisor that starts, watches and restarts the
//! stage processes.

pub mod config;
mod owner;
mod supervisor;
pub mod watch;

pub use config::PipelineConfig;
pub use supervisor::Supervisor;

use std::io::Write;
use std::time::{Duration, Instant};

use armpose_messages::{Pose, StageId, Truth, now_ns, topics};
use armpose_stage::{ConfigError, Ports, Shutdown, WakeupHold};

use supervisor::{StageEvent, StageState, log_event};
use watch::{PoseStats, StallWatch, is_stopped};

/// How [`serve`] runs the set.
pub struct ServeOptions {
    /// End after this long (`None`: until Ctrl-C).
    pub duration: Option<Duration>,
    /// Extra environment of the children (e.g. their log level).
    pub child_env: Vec<(String, String)>,
    /// Print a status line every so often.
    pub status: bool,
    /// End once this many poses arrived.
    pub max_poses: Option<u64>,
}

/// What happened while the set ran.
pub struct ServeSummary {
    pub stats: PoseStats,
    /// Stages that stopped with a configuration error.
    pub config_errors: Vec<String>,
    /// Stages that failed too often and were given up.
    pub given_up: Vec<String>,
    /// Restarts per stage.
    pub restarts: Vec<(String, u32)>,
}

impl ServeSummary {
    /// Ok when no stage stopped the set; else the error to end with: a [`ConfigError`] (exit 2)
    /// for a stage's configuration error, a plain error (exit 1) for a stage given up.
    pub fn check(&self) -> anyhow::Result<()> {
        if !self.config_errors.is_empty() {
            return Err(ConfigError::new(format!(
                "stage(s) {} stopped with a configuration error",
                self.config_errors.join(", ")
            )));
        }
        if !self.given_up.is_empty() {
            anyhow::bail!(
                "stage(s) {} failed {} times within {} s and were given up",
                self.given_up.join(", "),
                supervisor::RESTART_BUDGET,
                supervisor::RESTART_WINDOW.as_secs()
            );
        }
        Ok(())
    }
}

/// Starts the service set of `cfg`, watches the pose (and truth) topics while it runs, prints
/// status, restarts crashed stages, and ends everything cleanly on Ctrl-C, SIGTERM or the time
/// limit. `on_pose` and `on_truth` see every message.
pub fn serve(
    cfg: &PipelineConfig,
    opts: &ServeOptions,
    mut on_pose: impl FnMut(&Pose, &Supervisor),
    mut on_truth: impl FnMut(&Truth),
) -> anyhow::Result<ServeSummary> {
    cfg.preflight()
        .map_err(|e| ConfigError::new(format!("the pipeline cannot start: {e:#}")))?;
    let owner = owner::NamespaceOwner::take(&cfg.namespace)?;
    tracing::debug!(
        "namespace {} taken (lock {})",
        cfg.namespace,
        owner.path().display()
    );
    let shutdown = Shutdown::install()?;
    // Held until the set ends; a machine that does not allow it runs the set as it is.
    let _wakeup = cfg
        .cpu_wakeup_latency_us
        .and_then(|us| match WakeupHold::request(us) {
            Ok(h) => {
                tracing::info!("idle CPUs held to a wake-up latency of {us} us while the set runs");
                Some(h)
            }
            Err(e) => {
                tracing::warn!(
                    "{e:#}; the stages run with the machine's own idle states (each hop pays their \
                 wake-up); remove cpu_wakeup_latency_us from the config to skip this"
                );
                None
            }
        });
    // The launcher is the pose consumer of `demo`; the stages set their own (--rt-priority),
    // unless the launcher found that the machine does not permit it (one warning, not five).
    let without_rt;
    let cfg = match cfg
        .realtime_priority
        .map(|p| (p, armpose_stage::set_realtime_priority(p)))
    {
        Some((p, Ok(()))) => {
            tracing::info!("the set runs under real-time scheduling (SCHED_FIFO {p})");
            cfg
        }
        Some((_, Err(e))) => {
            tracing::warn!(
                "{e}; the set runs with ordinary scheduling (a woken stage then waits for the \
                 fair scheduler); remove realtime_priority from the config to skip this"
            );
            without_rt = PipelineConfig {
                realtime_priority: None,
                ..cfg.clone()
            };
            &without_rt
        }
        None => cfg,
    };
    let ports = Ports::new("armpose-launcher", &cfg.namespace)?;
    let pose = ports.input::<Pose>(topics::POSE, |p| p.meta.seq_key())?;
    let truth = ports.input::<Truth>(topics::TRUTH, |t| t.meta.seq_key())?;
    let env: Vec<(&str, &str)> = opts
        .child_env
        .iter()
        .map(|(k, v)| (k.as_str(), v.as_str()))
        .collect();
    let (mut sup, events) = Supervisor::start(cfg, &supervisor::launcher_exe()?, &env)?;
    let (mut config_errors, mut given_up) = (Vec::new(), Vec::new());
    let mut handle = |events: Vec<StageEvent>| {
        for e in events {
            log_event(&e);
            match e {
                StageEvent::ConfigError { stage } => config_errors.push(stage),
                StageEvent::GivenUp { stage, .. } => given_up.push(stage),
                _ => {}
            }
        }
    };
    handle(events);
    let start = Instant::now();
    let mut stats = PoseStats::default();
    let mut stall = StallWatch::new(Duration::from_secs(1));
    let mut last_status = Instant::now();
    let status_every = Duration::from_secs_f64(cfg.status_every.max(0.5));
    let result = ports.run(
        &shutdown,
        &[pose.listener(), truth.listener()],
        Duration::from_millis(50),
        |_| {
            handle(sup.poll());
            // A stage that cannot run stops the set: its poses would never come.
            if sup
                .stages()
                .iter()
                .any(|s| matches!(s.state, StageState::ConfigError | StageState::GivenUp))
            {
                return Ok(false);
            }
            truth.drain(&mut on_truth)?;
            let mut resumed = None;
            pose.drain(|p| {
                stats.add(p, now_ns());
                resumed = resumed.or(stall.arrived());
                on_pose(p, &sup);
            })?;
            if let Some(gap) = resumed {
                tracing::info!("poses again after {:.1} s", gap.as_secs_f64());
            }
            // A finite source that has ended sends no more: no pose is then no stall.
            let source_ended = sup
                .stages()
                .iter()
                .any(|s| s.stage == StageId::Capture.name() && s.state == StageState::Finished);
            if let Some(gap) = stall.stall_began().filter(|_| !source_ended) {
                tracing::warn!("{}", stall_line(&sup, gap));
            }
            if opts.status && cfg.status_every > 0.0 && last_status.elapsed() >= status_every {
                let down: Vec<String> = sup
                    .stages()
                    .iter()
                    .filter(|s| s.state != StageState::Running)
                    .map(|s| format!("{} {:?}", s.stage, s.state))
                    .collect();
                // A status line that cannot be written (stderr gone) is dropped, not a panic.
                let _ = writeln!(
                    std::io::stderr().lock(),
                    "[{:5.1} s] {}{}{}",
                    start.elapsed().as_secs_f64(),
                    stall
                        .stalled_for()
                        .filter(|_| !source_ended)
                        .map_or(String::new(), |gap| format!("{} | ", stall_line(&sup, gap))),
                    stats.line(),
                    if down.is_empty() {
                        String::new()
                    } else {
                        format!(" | not running: {}", down.join(", "))
                    }
                );
                last_status = Instant::now();
            }
            if opts.max_poses.is_some_and(|n| stats.frames >= n) {
                return Ok(false);
            }
            Ok(opts.duration.is_none_or(|d| start.elapsed() < d))
        },
    );
    let restarts = sup
        .stages()
        .iter()
        .map(|s| (s.stage.clone(), s.restarts))
        .collect();
    sup.stop(Duration::from_secs(5));
    result?;
    Ok(ServeSummary {
        stats,
        config_errors,
        given_up,
        restarts,
    })
}

/// "stalled: no pose for 4.8 s", with the stages whose process is stopped.
fn stall_line(sup: &Supervisor, gap: Duration) -> String {
    let stopped: Vec<String> = sup
        .stages()
        .iter()
        .filter_map(|s| {
            let pid = s.pid()?;
            is_stopped(pid).then(|| format!("{} (pid {pid})", s.stage))
        })
        .collect();
    format!(
        "stalled: no pose for {:.1} s{}",
        gap.as_secs_f64(),
        if stopped.is_empty() {
            String::new()
        } else {
            format!(", stopped: {}", stopped.join(", "))
        }
    )
}
