//! The system's own messages: heartbeats, faults, and the latency probe.

use iceoryx2::prelude::ZeroCopySend;

use crate::header::Header;
use crate::wire::{Label, payload};

/// Lifecycle state reported in a heartbeat.
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ServiceState {
    Starting = 0,
    Running = 1,
    Stopping = 2,
}

impl ServiceState {
    pub const MAX: u32 = 2;
}

/// Published by every service at a fixed rate.
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("homearm::Heartbeat::v3")]
pub struct Heartbeat {
    pub header: Header,
    pub uptime_ns: u64,
    /// Received messages that failed `validate()` and were dropped.
    pub dropped_invalid: u64,
    pub messages_in: u64,
    pub messages_out: u64,
    pub pid: u32,
    /// A [`ServiceState`] code.
    pub state: u32,
    /// The plan requests this service answers, one bit per
    /// [`PlannerKind`](crate::plan::PlannerKind) code (see
    /// [`planner_bit`](crate::plan::planner_bit)); 0 for every service outside the planner pool.
    /// How the supervisor's race judge learns which members a race's winner makes losers.
    pub answers_planners: u32,
    pub _pad: u32,
    /// The service's name as the supervisor knows it (`planner-2`, say).
    pub name: Label,
}

payload!(Heartbeat, "homearm::Heartbeat::v3", |s, c| {
    c.code("state", s.state, ServiceState::MAX)?;
    if s.answers_planners >> (crate::plan::PlannerKind::MAX + 1) != 0 {
        return Err(c.err(
            "answers_planners",
            format!("{:#x} has bits beyond the planner kinds", s.answers_planners),
        ));
    }
    c.label("name", &s.name)
});

/// How bad a fault is.
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Severity {
    Info = 0,
    Warning = 1,
    Error = 2,
}

impl Severity {
    pub const MAX: u32 = 2;
}

/// Capacity of a fault's text.
pub const FAULT_TEXT_CAPACITY: usize = 192;

/// Something went wrong, said in words (a rejected trajectory, a watchdog stop, ...).
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("homearm::Fault::v2")]
pub struct Fault {
    pub header: Header,
    /// Service-specific code.
    pub code: u32,
    /// A [`Severity`] code.
    pub severity: u32,
    pub origin: Label,
    pub text: [u8; FAULT_TEXT_CAPACITY],
}

impl Fault {
    /// Sets the text, cut at a character boundary to fit.
    pub fn set_text(&mut self, text: &str) {
        let mut end = text.len().min(FAULT_TEXT_CAPACITY);
        while !text.is_char_boundary(end) {
            end -= 1;
        }
        self.text = [0; FAULT_TEXT_CAPACITY];
        self.text[..end].copy_from_slice(&text.as_bytes()[..end]);
    }

    pub fn text(&self) -> &str {
        let end = self
            .text
            .iter()
            .position(|&b| b == 0)
            .unwrap_or(FAULT_TEXT_CAPACITY);
        core::str::from_utf8(&self.text[..end]).unwrap_or("")
    }
}

payload!(Fault, "homearm::Fault::v2", |s, c| {
    c.code("severity", s.severity, Severity::MAX)?;
    c.label("origin", &s.origin)?;
    let end = s.text.iter().position(|&b| b == 0).unwrap_or(FAULT_TEXT_CAPACITY);
    core::str::from_utf8(&s.text[..end])
        .map(|_| ())
        .map_err(|_| c.err("text", "not UTF-8"))
});

/// A small latency probe message (ping-pong).
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("homearm::Ping::v2")]
pub struct Ping {
    pub header: Header,
    pub payload: [u64; 4],
}

payload!(Ping, "homearm::Ping::v2", |_s, _c| { Ok(()) });
