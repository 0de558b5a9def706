//! Real-time scheduling of the system's latency-critical threads.

/// The sim control loop's SCHED_FIFO priority; the system's other real-time threads stay below.
pub const SIM_LOOP_PRIORITY: i32 = 50;

/// `sched_setscheduler(2)` on `pid` (0: the calling thread); the error number on failure.
/// Async-signal-safe: one system call, and errno read only on failure.
fn set_scheduler(pid: u32, policy: libc::c_int, priority: i32) -> Result<(), i32> {
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: a plain system call with a valid sched_param.
    match unsafe { libc::sched_setscheduler(pid as libc::pid_t, policy, &param) } {
        0 => Ok(()),
        _ => Err(std::io::Error::last_os_error().raw_os_error().unwrap_or(-1)),
    }
}

/// Runs the calling thread at SCHED_FIFO `priority`; the error number when that is not allowed
/// (without the privilege, say).
pub fn set_fifo_priority(priority: i32) -> Result<(), i32> {
    set_scheduler(0, libc::SCHED_FIFO, priority)
}

/// Puts the calling process back to ordinary scheduling, as a child's first step after a fork
/// from a real-time thread.
pub fn reset_to_ordinary_scheduling() {
    let _ = set_scheduler(0, libc::SCHED_OTHER, 0);
}

/// Runs process `pid`'s main thread at SCHED_FIFO `priority` (a loser about to be killed: its
/// exit then waits for no ordinary work); the error number when not allowed.
pub fn set_process_fifo_priority(pid: u32, priority: i32) -> Result<(), i32> {
    set_scheduler(pid, libc::SCHED_FIFO, priority)
}
