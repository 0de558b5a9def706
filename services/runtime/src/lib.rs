//! The runtime every homearm service shares, around iceoryx2.
//!
//! A [`Runtime`] owns the service's node (under the system's prefix and root path), a [`Clock`],
//! the count of invalid messages dropped, and its heartbeat. [`Publisher`] and [`Subscriber`] pair
//! a publish-subscribe service with an event service of the same name, so subscribers can sleep in
//! a WaitSet until data arrives ([`run_loop`]); [`LoopMode::BusyPoll`] spins instead, for
//! latency-critical paths. SIGTERM and SIGINT end the loop; dropping the runtime and its ports
//! releases every iceoryx2 resource. Algorithms never see this crate: services call plain library
//! functions from inside the loop.

mod clock;
mod config;
mod error;
mod ports;
mod runloop;
mod scheduling;
pub mod standby;

pub use clock::{Clock, monotonic_ns};
pub use config::{
    ENV_CHECKPOINT_DIR, ENV_CONFIG, ENV_IPC_ROOT, ENV_PREFIX, ENV_SERVICE_NAME, IpcConfig, config_dir,
    config_file,
};
pub use error::RuntimeError;
pub use ports::{Publisher, Subscriber};
pub use runloop::{Control, LoopMode, StopReason, run_loop};
pub use scheduling::{
    SIM_LOOP_PRIORITY, reset_to_ordinary_scheduling, set_fifo_priority, set_process_fifo_priority,
};

use std::sync::Arc;
use std::sync::atomic::{AtomicU32, AtomicU64, Ordering};
use std::time::Duration;

use homearm_ipc_types::system::{Heartbeat, ServiceState};
use homearm_ipc_types::{Label, ServiceNames, Source};
use iceoryx2::prelude::*;

/// What a service process's `run` returns: any error ends the process ([`service_exit`]).
pub type ServiceResult = Result<(), Box<dyn std::error::Error>>;

/// A service process's exit code: 0, else its error on stderr after `program` and 2 (its
/// configuration or arguments are unusable, or its ports cannot be created).
pub fn service_exit(program: &str, result: ServiceResult) -> std::process::ExitCode {
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("{program}: {e}");
            std::process::ExitCode::from(2)
        }
    }
}

/// Limits iceoryx2's own log to errors in this process, unless `IOX2_LOG_LEVEL` says otherwise.
/// For tools that watch a system which may go down beneath them (the recorder): `homearm down`
/// removes the system's shared memory while they still hold it, and iceoryx2 warns about each
/// piece it finds gone when they drop their ports.
pub fn log_only_iceoryx2_errors() {
    set_log_level_from_env_or(LogLevel::Error);
}

/// Removes the resources of dead nodes (processes killed with -9) of this system: creating a node
/// cleans them up, and so does the explicit call for any left over.
pub fn cleanup_dead_nodes(ipc: &IpcConfig) -> Result<(), RuntimeError> {
    let config = ipc.iceoryx2_config()?;
    let node = NodeBuilder::new()
        .config(&config)
        .create::<ipc::Service>()
        .map_err(|e| RuntimeError::Node(format!("{e:?}")))?;
    let _ = node.try_cleanup_dead_nodes();
    Ok(())
}

/// How often every service publishes its heartbeat.
pub const HEARTBEAT_PERIOD: Duration = Duration::from_millis(20);

/// Counters shared by a runtime's ports.
#[derive(Debug, Default)]
pub struct Counters {
    pub dropped_invalid: AtomicU64,
    pub messages_in: AtomicU64,
    pub messages_out: AtomicU64,
}

/// One service's connection to the system.
pub struct Runtime {
    node: Node<ipc::Service>,
    pub names: ServiceNames,
    pub clock: Clock,
    pub source: Source,
    pub instance: u32,
    /// The service's name as the supervisor knows it.
    pub service_name: String,
    counters: Arc<Counters>,
    heartbeat: Publisher<Heartbeat>,
    /// When this process started to serve (its node was created, or it was promoted).
    started_ns: u64,
    last_heartbeat_ns: AtomicU64,
    answers_planners: AtomicU32,
    /// A warm spare dismissed before it served: it ends without a word (no last heartbeat).
    dismissed: bool,
}

impl Runtime {
    /// Creates the node `service_name` under `ipc`'s prefix and root path, and its heartbeat port.
    pub fn new(
        ipc: &IpcConfig,
        service_name: &str,
        source: Source,
        instance: u32,
    ) -> Result<Self, RuntimeError> {
        let config = ipc.iceoryx2_config()?;
        let node_name = NodeName::new(service_name).map_err(|e| RuntimeError::Config {
            field: "service name".into(),
            message: format!("'{service_name}' cannot name a node: {e:?}"),
        })?;
        let node = NodeBuilder::new()
            .name(&node_name)
            .config(&config)
            .create::<ipc::Service>()
            .map_err(|e| RuntimeError::Node(format!("{e:?}")))?;
        ipc.restrict_global_segment();
        let names = ServiceNames::new(&ipc.prefix);
        let counters = Arc::new(Counters::default());
        let heartbeat = Publisher::new(&node, &names.heartbeat(), source, instance, counters.clone())?;
        let clock = Clock::wall();
        let started_ns = clock.now_ns();
        Ok(Self {
            node,
            names,
            clock,
            source,
            instance,
            service_name: service_name.to_string(),
            counters,
            heartbeat,
            started_ns,
            last_heartbeat_ns: AtomicU64::new(0),
            answers_planners: AtomicU32::new(0),
            dismissed: false,
        })
    }

    pub fn node(&self) -> &Node<ipc::Service> {
        &self.node
    }

    /// In a warm spare of the supervisor's, waits (node and ports ready, no heartbeat sent) until
    /// promoted or dismissed (then end quietly); see [`standby`]. Returns at once in a process
    /// started to run. The uptime in heartbeats counts from the promotion.
    pub fn await_promotion(&mut self) -> Result<standby::Standby, RuntimeError> {
        let s = standby::await_promotion()?;
        self.started_ns = self.clock.now_ns();
        self.dismissed = s == standby::Standby::Dismissed;
        Ok(s)
    }

    /// A publisher of `T` on `service` (a name from [`Runtime::names`]).
    pub fn publisher<T: homearm_ipc_types::Payload>(
        &self,
        service: &str,
    ) -> Result<Publisher<T>, RuntimeError> {
        Publisher::new(
            &self.node,
            service,
            self.source,
            self.instance,
            self.counters.clone(),
        )
    }

    /// A subscriber of `T` on `service`; invalid messages are dropped and counted.
    pub fn subscriber<T: homearm_ipc_types::Payload>(
        &self,
        service: &str,
    ) -> Result<Subscriber<T>, RuntimeError> {
        Subscriber::new(&self.node, service, self.counters.clone(), false)
    }

    /// A subscriber of `T` on `service` with the longest queue the topic allows: for recorders,
    /// which must not miss what a busy machine delays them on.
    pub fn recording_subscriber<T: homearm_ipc_types::Payload>(
        &self,
        service: &str,
    ) -> Result<Subscriber<T>, RuntimeError> {
        Subscriber::new(&self.node, service, self.counters.clone(), true)
    }

    /// Messages dropped so far because they failed `validate()`.
    pub fn dropped_invalid(&self) -> u64 {
        self.counters.dropped_invalid.load(Ordering::Relaxed)
    }

    pub fn counters(&self) -> &Counters {
        &self.counters
    }

    /// Announces, from now on in every heartbeat, the plan requests this service answers (a
    /// planner pool member: bits of [`homearm_ipc_types::plan::planner_bit`]), and sends a
    /// heartbeat at once so the supervisor knows before any request reaches the member.
    pub fn announce_answers_planners(&self, mask: u32) -> Result<(), RuntimeError> {
        self.answers_planners.store(mask, Ordering::Relaxed);
        self.send_heartbeat(ServiceState::Running)
    }

    /// Publishes a heartbeat now.
    pub fn send_heartbeat(&self, state: ServiceState) -> Result<(), RuntimeError> {
        let now = self.clock.now_ns();
        self.last_heartbeat_ns.store(now, Ordering::Relaxed);
        let c = &self.counters;
        let uptime = now.saturating_sub(self.started_ns);
        let (dropped, inn, out) = (
            c.dropped_invalid.load(Ordering::Relaxed),
            c.messages_in.load(Ordering::Relaxed),
            c.messages_out.load(Ordering::Relaxed),
        );
        let name = Label::new(&self.service_name);
        let answers_planners = self.answers_planners.load(Ordering::Relaxed);
        self.heartbeat.publish(&self.clock, 0, |h| {
            h.answers_planners = answers_planners;
            h.uptime_ns = uptime;
            h.dropped_invalid = dropped;
            h.messages_in = inn;
            h.messages_out = out;
            h.pid = std::process::id();
            h.state = state as u32;
            h.name = name;
        })
    }

    /// Publishes a heartbeat if [`HEARTBEAT_PERIOD`] has passed since the last one.
    pub fn heartbeat_if_due(&self) -> Result<(), RuntimeError> {
        let now = self.clock.now_ns();
        // 90%: the WaitSet interval that calls this fires at about the period, never exactly.
        if now.saturating_sub(self.last_heartbeat_ns.load(Ordering::Relaxed))
            >= HEARTBEAT_PERIOD.as_nanos() as u64 * 9 / 10
        {
            self.send_heartbeat(ServiceState::Running)?;
        }
        Ok(())
    }

    /// Whether SIGTERM or SIGINT has been received.
    pub fn termination_requested(&self) -> bool {
        self.node.wait(Duration::ZERO).is_err()
    }
}

impl Drop for Runtime {
    /// A service that ends cleanly (returning, or on SIGTERM) says so in a last heartbeat, so the
    /// supervisor and recordings see the end of this instance's life at once. A dismissed spare,
    /// which never served, says nothing.
    fn drop(&mut self) {
        if self.dismissed {
            return;
        }
        let _ = self.send_heartbeat(ServiceState::Stopping);
    }
}
