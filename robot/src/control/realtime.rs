//! Real-time scheduling for the live loop. A cycle costs about 0.1 ms and at most ~2 ms of
//! computation (`robot replay` times each one again), so a cycle that overruns its 25 ms
//! period was the machine, not the step: the thread was preempted or waited on a page fault.
//! `SCHED_FIFO` makes the loop (and the laser thread it spawns, which inherits the policy)
//! run ahead of everything at normal priority, and locking the memory it already has keeps
//! its pages resident.
//!
//! Only the pages present at the call are locked (`MCL_CURRENT`): with `MCL_FUTURE` an
//! unprivileged process whose lock limit is reached gets its later allocations refused, which
//! would be a worse failure than a page fault. The loop allocates nothing after start-up, so
//! its working set is what is there when the tour starts.

use std::io;

/// Below the kernel's threaded interrupt handlers (50), above everything at normal priority.
pub const DEFAULT_PRIORITY: u8 = 40;

#[derive(Debug, thiserror::Error)]
pub enum RealtimeError {
    #[error("priority {0} is outside SCHED_FIFO's range {1}..={2}")]
    Priority(i32, i32, i32),
    #[error(
        "cannot switch to SCHED_FIFO ({0}); the service needs CAP_SYS_NICE or an rtprio limit \
         (`LimitRTPRIO=` in its systemd unit)"
    )]
    Scheduler(io::Error),
    #[error("cannot lock the loop's memory ({0}); raise its memlock limit (`LimitMEMLOCK=`)")]
    Lock(io::Error),
}

/// Puts the calling thread under `SCHED_FIFO` at `priority` and locks the process's present
/// pages. The scheduler is switched first: a failed lock leaves the priority in place.
pub fn enter(priority: i32) -> Result<(), RealtimeError> {
    // SAFETY: plain queries of the policy's range; no memory is passed.
    let (lo, hi) = unsafe {
        (
            libc::sched_get_priority_min(libc::SCHED_FIFO),
            libc::sched_get_priority_max(libc::SCHED_FIFO),
        )
    };
    if !(lo..=hi).contains(&priority) {
        return Err(RealtimeError::Priority(priority, lo, hi));
    }
    set_policy(libc::SCHED_FIFO, priority).map_err(RealtimeError::Scheduler)?;
    // SAFETY: mlockall takes only flags.
    if unsafe { libc::mlockall(libc::MCL_CURRENT) } != 0 {
        return Err(RealtimeError::Lock(io::Error::last_os_error()));
    }
    Ok(())
}

/// Returns the calling thread to normal scheduling and unlocks memory (after the tour, before
/// the upload, which has no deadline). Undoing what was never done is harmless.
pub fn leave() {
    // Failure leaves the thread as it was: nothing to handle after the tour.
    let _ = set_policy(libc::SCHED_OTHER, 0);
    // SAFETY: munlockall takes nothing.
    unsafe {
        libc::munlockall();
    }
}

/// The calling thread's policy (pid 0 is the caller's thread on Linux).
fn set_policy(policy: i32, priority: i32) -> io::Result<()> {
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: `param` lives across the call, which only reads it.
    if unsafe { libc::sched_setscheduler(0, policy, &param) } == 0 {
        Ok(())
    } else {
        Err(io::Error::last_os_error())
    }
}

/// The calling thread's scheduling policy, for tests.
#[cfg(test)]
fn policy() -> i32 {
    // SAFETY: takes only a pid.
    unsafe { libc::sched_getscheduler(0) }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_priority_outside_the_range_is_refused_before_anything_changes() {
        let before = std::thread::spawn(|| (enter(0).err().map(|e| e.to_string()), policy()))
            .join()
            .expect("thread");
        assert!(before.0.is_some_and(|e| e.contains("outside")));
        assert_eq!(before.1, libc::SCHED_OTHER);
    }

    #[test]
    fn entering_either_succeeds_under_fifo_or_says_what_the_service_lacks() {
        // Whether this machine grants SCHED_FIFO depends on who runs the tests: both
        // outcomes are checked for what they must be.
        let (result, during, after) = std::thread::spawn(|| {
            let r = enter(10).map_err(|e| e.to_string());
            let during = policy();
            leave();
            (r, during, policy())
        })
        .join()
        .expect("thread");
        match result {
            Ok(()) => assert_eq!(during, libc::SCHED_FIFO),
            Err(e) => {
                assert!(e.contains("CAP_SYS_NICE") || e.contains("memlock"), "{e}");
                assert!(e.contains("memlock") || during == libc::SCHED_OTHER);
            }
        }
        assert_eq!(after, libc::SCHED_OTHER);
    }
}
