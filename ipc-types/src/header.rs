//! The header every message carries.

use iceoryx2::prelude::ZeroCopySend;

/// Which process produced a message.
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Source {
    Unknown = 0,
    Sim = 1,
    Perception = 2,
    GraspIk = 3,
    Planner = 4,
    Supervisor = 5,
    /// A tool (recorder, replay, latency probe, test stand-in).
    Tool = 6,
}

impl Source {
    pub const MAX: u32 = 6;

    pub fn from_code(code: u32) -> Option<Self> {
        Some(match code {
            0 => Self::Unknown,
            1 => Self::Sim,
            2 => Self::Perception,
            3 => Self::GraspIk,
            4 => Self::Planner,
            5 => Self::Supervisor,
            6 => Self::Tool,
            _ => return None,
        })
    }
}

/// First field of every payload.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("homearm::Header::v2")]
pub struct Header {
    /// Per-publisher sequence number, starting at 1.
    pub seq: u64,
    /// When the message was produced, nanoseconds of the system clock (sim clock in simulation).
    pub stamp_ns: u64,
    /// Stamp of the sensor data this message derives from (its own stamp for sensor data), so a
    /// chain of hops gives the end-to-end latency.
    pub source_stamp_ns: u64,
    /// A [`Source`] code.
    pub source: u32,
    /// Which instance of the source (the planner seed index, say).
    pub instance: u32,
    /// Process id of the publisher, so streams of one topic from several publishers separate.
    pub publisher_pid: u32,
    /// The publisher process's start epoch (its start time in wall-clock milliseconds, modulo
    /// 2^32, never 0): with the pid, which instance of a process sent the message, so a
    /// consumer sees a restart from the new process's first message ([`RestartWatch`]). 0 in
    /// recordings made before it existed (the field was padding; the layout is unchanged).
    pub epoch: u32,
}

/// Which process instance published a message: a restarted process has another pid and
/// another start epoch.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PublisherId {
    pub pid: u32,
    pub epoch: u32,
}

impl std::fmt::Display for PublisherId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "pid {} (epoch {})", self.pid, self.epoch)
    }
}

/// Watches who publishes one stream (one service's messages): the first message fixes the
/// publisher; a message from another instance is a restart, and its publisher current.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RestartWatch {
    current: Option<PublisherId>,
}

impl RestartWatch {
    /// The publisher before, when `h` comes from a new instance (the first message: none).
    pub fn observe(&mut self, h: &Header) -> Option<PublisherId> {
        let now = h.publisher();
        match self.current.replace(now) {
            Some(before) if before != now => Some(before),
            _ => None,
        }
    }
}

impl Header {
    pub fn new(source: Source, instance: u32) -> Self {
        Self {
            source: source as u32,
            instance,
            ..Self::default()
        }
    }

    /// The header at the start of a payload's bytes (every payload begins with one).
    pub fn read_from(bytes: &[u8]) -> Option<Self> {
        let b = bytes.get(..std::mem::size_of::<Self>())?;
        let u64_at = |o: usize| u64::from_le_bytes(b[o..o + 8].try_into().expect("8 bytes"));
        let u32_at = |o: usize| u32::from_le_bytes(b[o..o + 4].try_into().expect("4 bytes"));
        Some(Self {
            seq: u64_at(0),
            stamp_ns: u64_at(8),
            source_stamp_ns: u64_at(16),
            source: u32_at(24),
            instance: u32_at(28),
            publisher_pid: u32_at(32),
            epoch: u32_at(36),
        })
    }

    /// Which process instance sent the message.
    pub fn publisher(&self) -> PublisherId {
        PublisherId {
            pid: self.publisher_pid,
            epoch: self.epoch,
        }
    }

    /// The header a service gives its `seq`-th answer to a message stamped `source_stamp_ns`
    /// (the publisher pid is filled at send).
    pub fn answer(source: Source, instance: u32, seq: u64, stamp_ns: u64, source_stamp_ns: u64) -> Self {
        Self {
            seq,
            stamp_ns,
            source_stamp_ns,
            ..Self::new(source, instance)
        }
    }
}
