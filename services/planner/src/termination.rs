//! When a planner must stop: a deadline, a cancel flag, or both (OMPL's termination condition).

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// Why a planner stopped early.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stop {
    Timeout,
    Cancelled,
}

/// A deadline and an optional cancel flag shared with whoever may cancel (the race's winner).
#[derive(Debug, Clone)]
pub struct Termination {
    pub deadline: Instant,
    pub cancel: Option<Arc<AtomicBool>>,
}

impl Termination {
    /// Stops `budget` from now.
    pub fn after(budget: Duration) -> Self {
        Self {
            deadline: Instant::now() + budget,
            cancel: None,
        }
    }

    /// The same deadline, also stopping when `flag` is set.
    pub fn with_cancel(mut self, flag: Arc<AtomicBool>) -> Self {
        self.cancel = Some(flag);
        self
    }

    /// Whether to stop now, and why.
    pub fn check(&self) -> Option<Stop> {
        if self.cancel.as_ref().is_some_and(|c| c.load(Ordering::Relaxed)) {
            Some(Stop::Cancelled)
        } else if Instant::now() >= self.deadline {
            Some(Stop::Timeout)
        } else {
            None
        }
    }
}
