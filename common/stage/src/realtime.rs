//! Real-time scheduling for a stage (Linux `SCHED_FIFO`): a stage that was woken by its input
//! runs at once, ahead of the machine's ordinary processes, instead of waiting for the fair
//! scheduler to give it a turn. Robot set-ups run their control and perception processes the
//! same way. The stages block between frames, so they do not keep the CPUs from others; the
//! kernel keeps 5 % of each second for ordinary processes in any case
//! (`/proc/sys/kernel/sched_rt_runtime_us`).

/// Why real-time scheduling could not be set.
#[derive(Debug, thiserror::Error)]
pub enum RealtimeError {
    /// The priority is outside what `SCHED_FIFO` takes.
    #[error("real-time priority {priority} is outside 1..={max}")]
    Priority { priority: i32, max: i32 },
    /// The process may not (it needs root, `CAP_SYS_NICE`, or an `rtprio` limit in
    /// /etc/security/limits.conf).
    #[error(
        "real-time priority {priority} (SCHED_FIFO) is not permitted: it needs root, CAP_SYS_NICE \
         or an rtprio limit of at least {priority} (/etc/security/limits.conf, `ulimit -r`)"
    )]
    NotPermitted { priority: i32 },
    /// Any other failure of `sched_setscheduler`.
    #[error("setting real-time priority {priority} (SCHED_FIFO): {source}")]
    Other {
        priority: i32,
        #[source]
        source: std::io::Error,
    },
}

/// The highest `SCHED_FIFO` priority.
pub fn max_realtime_priority() -> i32 {
    // SAFETY: a plain query without pointers.
    unsafe { libc::sched_get_priority_max(libc::SCHED_FIFO) }
}

/// Whether `SCHED_FIFO` takes `priority` (1 to [`max_realtime_priority`]).
pub fn check_realtime_priority(priority: i32) -> Result<(), RealtimeError> {
    let max = max_realtime_priority();
    if (1..=max).contains(&priority) {
        Ok(())
    } else {
        Err(RealtimeError::Priority { priority, max })
    }
}

/// Runs the calling thread, and the threads and processes it starts afterwards, under
/// `SCHED_FIFO` at `priority` (1 = lowest real-time priority).
pub fn set_realtime_priority(priority: i32) -> Result<(), RealtimeError> {
    check_realtime_priority(priority)?;
    set_policy(libc::SCHED_FIFO, priority).map_err(|source| {
        if source.raw_os_error() == Some(libc::EPERM) {
            RealtimeError::NotPermitted { priority }
        } else {
            RealtimeError::Other { priority, source }
        }
    })
}

/// The calling thread's `SCHED_FIFO` priority, or `None` when it is not scheduled as real time.
pub fn realtime_priority() -> Option<i32> {
    // SAFETY: queries of the calling thread; `param` is a valid out-pointer.
    unsafe {
        if libc::sched_getscheduler(0) != libc::SCHED_FIFO {
            return None;
        }
        let mut param = libc::sched_param { sched_priority: 0 };
        (libc::sched_getparam(0, &mut param) == 0).then_some(param.sched_priority)
    }
}

/// Returns the calling thread to the ordinary (fair) scheduler.
pub fn clear_realtime_priority() -> std::io::Result<()> {
    set_policy(libc::SCHED_OTHER, 0)
}

fn set_policy(policy: libc::c_int, priority: i32) -> std::io::Result<()> {
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: `param` lives for the call; pid 0 is the calling thread.
    if unsafe { libc::sched_setscheduler(0, policy, &param) } == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn priorities_outside_the_range_are_refused_by_name() {
        let e = set_realtime_priority(0).unwrap_err();
        assert!(
            matches!(e, RealtimeError::Priority { priority: 0, .. }),
            "{e}"
        );
        let e = set_realtime_priority(1000).unwrap_err();
        assert!(e.to_string().contains("1000"), "{e}");
        assert_eq!(realtime_priority(), None);
    }

    #[test]
    fn a_thread_runs_real_time_when_permitted_and_comes_back() {
        // In a thread of its own, so that the test harness keeps its scheduling.
        std::thread::spawn(|| match set_realtime_priority(3) {
            Ok(()) => {
                assert_eq!(realtime_priority(), Some(3));
                // Threads started now inherit it.
                let inner = std::thread::spawn(realtime_priority).join().unwrap();
                assert_eq!(inner, Some(3));
                clear_realtime_priority().unwrap();
                assert_eq!(realtime_priority(), None);
            }
            Err(RealtimeError::NotPermitted { priority }) => {
                assert_eq!(priority, 3);
                assert_eq!(realtime_priority(), None);
            }
            Err(e) => panic!("unexpected: {e}"),
        })
        .join()
        .unwrap();
    }
}
