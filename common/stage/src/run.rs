//! The wait loop: sleep until an input has data (iceoryx2 WaitSet), handle it, end cleanly on
//! Ctrl-C or SIGTERM.

use std::sync::Arc;
use std::sync::OnceLock;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use anyhow::anyhow;
use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;

use crate::ports::Ports;

/// Set when the process was asked to end (Ctrl-C, SIGTERM, SIGHUP) or ends itself.
#[derive(Debug, Clone)]
pub struct Shutdown {
    flag: Arc<AtomicBool>,
}

static FLAG: OnceLock<Arc<AtomicBool>> = OnceLock::new();

impl Shutdown {
    /// Installs the process's Ctrl-C / SIGTERM handler (once) and returns its flag.
    pub fn install() -> anyhow::Result<Shutdown> {
        let mut err = None;
        let flag = FLAG
            .get_or_init(|| {
                let flag = Arc::new(AtomicBool::new(false));
                let f = flag.clone();
                if let Err(e) = ctrlc::set_handler(move || {
                    f.store(true, Ordering::SeqCst);
                }) {
                    err = Some(e);
                }
                flag
            })
            .clone();
        if let Some(e) = err {
            return Err(anyhow!("installing the Ctrl-C / SIGTERM handler: {e}"));
        }
        Ok(Shutdown { flag })
    }

    /// True once an end was asked for.
    pub fn requested(&self) -> bool {
        self.flag.load(Ordering::SeqCst)
    }

    /// Asks the wait loop to end.
    pub fn request(&self) {
        self.flag.store(true, Ordering::SeqCst);
    }
}

/// Why the wait loop woke.
#[derive(Debug, Clone, Copy, Default)]
pub struct Wake {
    inputs: u64,
    /// The periodic tick passed (status, time-outs).
    pub tick: bool,
}

impl Wake {
    /// True when listener `i` (in the order given to [`Ports::run`]) had new data.
    pub fn input(&self, i: usize) -> bool {
        self.inputs & (1 << i) != 0
    }
}

impl Ports {
    /// Sleeps until one of `listeners` is notified or the `tick` passes, drains the notifications
    /// and calls `on_wake`; ends when `on_wake` returns `false`, or on Ctrl-C / SIGTERM (within a
    /// tick). No spinning: between events the process sleeps in the kernel.
    pub fn run(
        &self,
        shutdown: &Shutdown,
        listeners: &[&Listener<ipc::Service>],
        tick: Duration,
        mut on_wake: impl FnMut(&Wake) -> anyhow::Result<bool>,
    ) -> anyhow::Result<()> {
        let ws = WaitSetBuilder::new()
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(|e| anyhow!("creating the wait set: {e:?}"))?;
        let guards = listeners
            .iter()
            .map(|l| ws.attach_notification(*l))
            .collect::<Result<Vec<_>, _>>()
            .map_err(|e| anyhow!("attaching a listener to the wait set: {e:?}"))?;
        let tick_guard = ws
            .attach_interval(tick)
            .map_err(|e| anyhow!("attaching the tick to the wait set: {e:?}"))?;
        while !shutdown.requested() {
            let mut wake = Wake::default();
            let r = ws.wait_and_process_once(|id| {
                for (i, g) in guards.iter().enumerate() {
                    if id.has_event_from(g) {
                        wake.inputs |= 1 << i;
                    }
                }
                if id.has_event_from(&tick_guard) {
                    wake.tick = true;
                }
                CallbackProgression::Continue
            });
            match r {
                Ok(WaitSetRunResult::TerminationRequest) | Ok(WaitSetRunResult::StopRequest) => {
                    break;
                }
                Ok(_) => {}
                Err(e) => return Err(anyhow!("waiting for data: {e:?}")),
            }
            for (i, l) in listeners.iter().enumerate() {
                if wake.input(i) {
                    let _ = l.try_wait(|_| {});
                }
            }
            if shutdown.requested() || !on_wake(&wake)? {
                break;
            }
        }
        Ok(())
    }
}
