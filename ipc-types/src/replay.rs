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

/// A service whose logic can be replayed.
pub trait ReplayService {
    /// The name `homearm replay --service` takes (`sim`, `perception`, ...).
    fn name(&self) -> &'static str;
    /// Topics (without prefix) the service reads.
    fn inputs(&self) -> Vec<&'static str>;
    /// Topics (without prefix) the service writes and replay compares.
    fn outputs(&self) -> Vec<&'static str>;
    /// Handles one input message; returns the messages the service publishes in response.
    fn handle(&mut self, input: &ReplayMessage) -> Result<Vec<ReplayMessage>, String>;
}
