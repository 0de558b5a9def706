//! The replay contract: a service's logic driven by recorded messages, without processes.
//!
//! A service library implements [`ReplayService`] around its plain `step` functions; the replay
//! engine (`homearm replay`) feeds it the recorded inputs in order and compares what it produces
//! with the recorded outputs, byte for byte where the service is deterministic.

/// A message given to or produced by a replayed service.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ReplayMessage {
    /// Topic name without the system prefix (`sim/joint_state`).
    pub topic: String,
    /// Receive time (inputs) in nanoseconds of the system clock.
    pub time_ns: u64,
    /// The payload bytes.
    pub data: Vec<u8>,
}

/// Why a replay could not go on.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ReplayError {
    /// A recorded message the service cannot take (wrong size, invalid, out of order).
    #[error("{topic}: {why}")]
    Input { topic: String, why: String },
    /// The recording holds a restart of the service that its replay cannot follow.
    #[error("the recording holds a restart of {0}, and its replay cannot follow one")]
    Restart(String),
    /// The recording is not one the service ran in (no heartbeat of it, say).
    #[error("{0}")]
    Recording(String),
    /// The service's logic failed on an input it took.
    #[error("{service}: {why}")]
    Service { service: String, why: String },
}

impl ReplayError {
    /// A recorded message on `topic` the service cannot take.
    pub fn input(topic: &str, why: impl Into<String>) -> Self {
        Self::Input {
            topic: topic.to_string(),
            why: why.into(),
        }
    }
}

/// The rule of a service that answers every message of an input topic with an output naming it
/// by source stamp: the message of `stamp` reached the live instance when an output answered
/// it, or when it came after the newest answered one (work the instance may not have finished,
/// which replay judges on its own). See [`ReplayService::received_live`].
pub fn answered_or_after(stamp: u64, answered: &std::collections::BTreeSet<u64>) -> bool {
    answered.contains(&stamp) || answered.last().is_none_or(|&newest| stamp > newest)
}

/// A service whose logic can be replayed.
pub trait ReplayService {
    /// The name `homearm replay --service` takes (`sim`, `perception`, ...).
    fn name(&self) -> &'static str;
    /// Topics (without prefix) the service reads.
    fn inputs(&self) -> Vec<&'static str>;
    /// Topics (without prefix) the service writes and replay compares.
    fn outputs(&self) -> Vec<&'static str>;
    /// Handles one input message; returns the messages the service publishes in response.
    fn handle(&mut self, input: &ReplayMessage) -> Result<Vec<ReplayMessage>, ReplayError>;
    /// Called once after the last input: the messages the service publishes then (a service
    /// that needs the whole recording before it can run, as the sim does). Default: none.
    fn finish(&mut self) -> Result<Vec<ReplayMessage>, ReplayError> {
        Ok(Vec::new())
    }
    /// The live service was restarted at this point of the recording (a new process, seen by
    /// its heartbeats): take the state a freshly started process has. Default: an error, for a
    /// service whose replay cannot follow a restart.
    fn restart(&mut self) -> Result<(), ReplayError> {
        Err(ReplayError::Restart(self.name().to_string()))
    }
    /// Whether a recorded output message is this service's (several instances may share a
    /// topic, as the planner pool's members do). Default: all are.
    fn owns(&self, _topic: &str, _data: &[u8]) -> bool {
        true
    }
    /// Whether the live instance received `input`, judged from `answered`: the source stamps
    /// of every output of the service the recording holds. A service that answers each message
    /// of an input topic can tell one its live subscriber never got (a full buffer drops the
    /// oldest message) from one it did; replay does not feed the former, as the live process
    /// never saw it. Default: every input was received.
    fn received_live(&self, _input: &ReplayMessage, _answered: &std::collections::BTreeSet<u64>) -> bool {
        true
    }
    /// Clears fields of an output that are not part of the service's output contract (a measured
    /// duration, say) before comparison. Default: none.
    fn normalize(&self, _topic: &str, _data: &mut [u8]) {}
}
