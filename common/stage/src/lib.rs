//! What every process of the armpose pipeline shares, written once: the command-line options every
//! stage takes, topics opened with their limits, inputs that keep the newest frame and count what
//! they skipped, outputs that wake their subscribers, a wait loop that sleeps until data arrives,
//! clean shutdown on Ctrl-C and SIGTERM, robot identity checks, exit codes and logs.
//!
//! A stage (or a user's replacement for one) is a binary that parses [`StageArgs`], calls
//! [`StageArgs::start`] (threads, Ctrl-C, its robot), opens a [`Ports`] node, creates its inputs and outputs, and runs [`Ports::run`] with a closure that
//! handles new data; [`main_with`] maps its errors to the [`exit`] codes the launcher reads.

mod alloc;
mod args;
pub mod checks;
mod error;
pub mod frames;
mod ports;
mod realtime;
mod run;
mod skips;
mod stage;
mod status;
pub mod values;
mod wakeup;

pub use alloc::{AllocMeter, CountingAlloc, WARM_UP_FRAMES, allocations};
pub use args::{DefaultRobot, StageArgs, StageStart, load_robot, pin_to_cpus};
pub use error::{ConfigError, exit, main_with};
pub use ports::{Input, Output, Ports, SliceInput, SliceOutput, cleanup_dead_nodes};
pub use realtime::{
    RealtimeError, check_realtime_priority, clear_realtime_priority, max_realtime_priority,
    realtime_priority, set_realtime_priority,
};
pub use run::{Shutdown, Wake};
pub use skips::SkipLog;
pub use stage::{Frame, HasMeta, Outcome, Paced, Runner, Source, Stage, Step};
pub use status::StageStatus;
pub use wakeup::{CPU_DMA_LATENCY, WakeupError, WakeupHold};

pub use iceoryx2;
