//! The system clock: wall time, or simulated time driven by the simulator's stamps.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

/// Nanoseconds on a clock shared by all processes of a system.
///
/// `Wall` reads `CLOCK_MONOTONIC` (one clock for every process on the machine, so stamps from
/// different processes compare). `Sim` reads a value the service sets from the simulator's
/// messages ([`Clock::advance_to`]), so replayed and faster-than-real-time runs keep sim time.
#[derive(Debug, Clone)]
pub enum Clock {
    Wall,
    Sim(Arc<AtomicU64>),
}

impl Clock {
    pub fn wall() -> Self {
        Clock::Wall
    }

    pub fn sim(start_ns: u64) -> Self {
        Clock::Sim(Arc::new(AtomicU64::new(start_ns)))
    }

    /// The current time in nanoseconds.
    pub fn now_ns(&self) -> u64 {
        match self {
            Clock::Wall => monotonic_ns(),
            Clock::Sim(t) => t.load(Ordering::Acquire),
        }
    }

    /// Moves simulated time forward to `ns` (never backwards); no effect on wall time.
    pub fn advance_to(&self, ns: u64) {
        if let Clock::Sim(t) = self {
            t.fetch_max(ns, Ordering::AcqRel);
        }
    }
}

/// This process's start epoch for message headers ([`homearm_ipc_types::Header::epoch`]): the
/// wall-clock millisecond of its first use, modulo 2^32, never 0. Fixed for the process's life.
pub fn process_epoch() -> u32 {
    static EPOCH: std::sync::OnceLock<u32> = std::sync::OnceLock::new();
    *EPOCH.get_or_init(|| {
        let ms = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(1, |d| d.as_millis() as u64);
        (ms as u32).max(1)
    })
}

/// `CLOCK_MONOTONIC` in nanoseconds.
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid timespec to write into; CLOCK_MONOTONIC is always available on Linux.
    unsafe {
        libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts);
    }
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}
