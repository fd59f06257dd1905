//! The options every stage takes, so that the launcher can start any stage (or a user's
//! replacement) the same way.

use std::path::PathBuf;

use anyhow::Context;
use armpose_robot::{Robot, RobotError};

use crate::error::ConfigError;
use crate::frames::RobotId;
use crate::realtime::{RealtimeError, set_realtime_priority};
use crate::run::Shutdown;

/// Options common to every stage.
#[derive(Debug, Clone, clap::Args)]
pub struct StageArgs {
    /// Namespace of the pipeline's topics (services are `<namespace>/<topic>`).
    #[arg(long, env = "ARMPOSE_NAMESPACE", default_value = armpose_messages::DEFAULT_NAMESPACE)]
    pub namespace: String,
    /// The robot (URDF, armpose.toml or a directory); default: the project's default robot.
    #[arg(long)]
    pub robot: Option<PathBuf>,
    /// Worker threads of this stage, 1-1024 (default: 1).
    #[arg(long, default_value_t = 1, value_parser = crate::values::count(1, 1024))]
    pub threads: usize,
    /// CPUs to pin this stage's threads to, e.g. `0,1` (default: not pinned).
    #[arg(long, value_delimiter = ',')]
    pub cpus: Vec<usize>,
    /// Seconds between status lines in the log, 0.1-86400 (0: none).
    #[arg(long, default_value_t = 10.0, value_parser = crate::values::status_interval)]
    pub status_every: f64,
    /// Run this stage under real-time scheduling (SCHED_FIFO) at this priority, 1-99, so that it
    /// runs the moment its input arrives (default: the scheduling it was started with). Needs
    /// root or CAP_SYS_NICE; without, the stage warns and runs on.
    #[arg(long)]
    pub rt_priority: Option<i32>,
}

/// What a stage has once it has started: its end signal, its robot and the robot's identity as
/// messages carry it.
pub struct StageStart {
    pub shutdown: Shutdown,
    pub robot: Robot,
    pub robot_id: RobotId,
}

impl StageStart {
    /// The end signal, the robot and its identity, to bind in one line.
    pub fn into_parts(self) -> (Shutdown, Robot, RobotId) {
        (self.shutdown, self.robot, self.robot_id)
    }
}

impl StageArgs {
    /// What every stage does first: pins itself and sets up its worker threads, installs the
    /// Ctrl-C / SIGTERM handler, loads its robot (`default` without `--robot`) and checks that
    /// the messages hold it.
    pub fn start(&self, default: DefaultRobot) -> anyhow::Result<StageStart> {
        self.apply_threads()?;
        let shutdown = Shutdown::install()?;
        let robot = self.load_robot(default)?;
        crate::frames::check_capacity(&robot)?;
        let robot_id = RobotId::of(&robot);
        Ok(StageStart {
            shutdown,
            robot,
            robot_id,
        })
    }

    /// Loads the robot named by `--robot`, or `default`; failures are configuration errors.
    pub fn load_robot(&self, default: DefaultRobot) -> anyhow::Result<Robot> {
        load_robot(self.robot.as_deref(), default)
    }

    /// Pins the process to `--cpus`, sets its `--rt-priority`, and sets up the global worker
    /// pool of `--threads` threads. Call before any other thread is started: threads inherit the
    /// pinning and the scheduling.
    pub fn apply_threads(&self) -> anyhow::Result<()> {
        if !self.cpus.is_empty() {
            pin_to_cpus(&self.cpus)?;
        }
        if let Some(p) = self.rt_priority {
            match set_realtime_priority(p) {
                Ok(()) => tracing::info!("running under real-time scheduling (SCHED_FIFO {p})"),
                Err(e @ RealtimeError::Priority { .. }) => {
                    return Err(ConfigError::new(format!("--rt-priority: {e}")));
                }
                Err(e) => tracing::warn!("{e}; running with ordinary scheduling"),
            }
        }
        rayon::ThreadPoolBuilder::new()
            .num_threads(self.threads.max(1))
            .build_global()
            .context("setting up the worker threads")?;
        Ok(())
    }
}

/// Pins the calling thread (and the threads it starts later) to these CPUs.
pub fn pin_to_cpus(cpus: &[usize]) -> anyhow::Result<()> {
    use nix::sched::{CpuSet, sched_setaffinity};
    let mut set = CpuSet::new();
    for &c in cpus {
        set.set(c)
            .map_err(|e| ConfigError::new(format!("CPU {c} cannot be used for pinning: {e}")))?;
    }
    sched_setaffinity(nix::unistd::Pid::from_raw(0), &set)
        .map_err(|e| ConfigError::new(format!("pinning to CPUs {cpus:?}: {e}")))?;
    Ok(())
}

/// The robot a stage runs without `--robot`: the binary's own default (the project's binaries
/// pass `armpose_models::default_robot`).
pub type DefaultRobot = fn() -> Result<Robot, RobotError>;

/// Loads the robot at `path` (a URDF, an `armpose.toml` or a folder), or `default` without one;
/// failures are configuration errors naming what was loaded.
pub fn load_robot(path: Option<&std::path::Path>, default: DefaultRobot) -> anyhow::Result<Robot> {
    match path {
        Some(p) => Robot::load(p)
            .map_err(|e| ConfigError::new(format!("loading robot from {}: {e}", p.display()))),
        None => default().map_err(|e| ConfigError::new(format!("loading the default robot: {e}"))),
    }
}
