//! The service loop: sleep in a WaitSet until a subscriber's data or a tick arrives (default), or
//! spin (busy poll) for latency-critical paths. Either way the heartbeat goes out on time and
//! SIGTERM/SIGINT end the loop.

use std::time::Duration;

use homearm_ipc_types::Payload;
use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;

use crate::{HEARTBEAT_PERIOD, Runtime, RuntimeError, Subscriber};

/// How the loop waits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum LoopMode {
    /// Sleep in an iceoryx2 WaitSet (no CPU while idle).
    #[default]
    WaitSet,
    /// Spin, checking for data continuously (lowest latency, one core busy).
    BusyPoll,
}

/// What the loop body asks next.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Control {
    Continue,
    Stop,
}

/// Why the loop ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StopReason {
    /// SIGTERM or SIGINT.
    Signal,
    /// The body returned [`Control::Stop`].
    Requested,
}

/// Something the loop can wait on: a [`Subscriber`] of any payload.
pub trait Wakeable {
    fn listener(&self) -> &iceoryx2::port::listener::Listener<ipc::Service>;
    fn clear(&self);
}

impl<T: Payload> Wakeable for Subscriber<T> {
    fn listener(&self) -> &iceoryx2::port::listener::Listener<ipc::Service> {
        Subscriber::listener(self)
    }
    fn clear(&self) {
        self.clear_notifications();
    }
}

/// Runs `body` whenever one of `inputs` has data, and every `tick` (if given); `body` receives
/// whether the tick has fired. Publishes the runtime's heartbeat every [`HEARTBEAT_PERIOD`].
///
/// The body drains its own subscribers (they are borrowed only to wait on). Returns when a
/// termination signal arrives or the body says [`Control::Stop`].
pub fn run_loop(
    rt: &Runtime,
    inputs: &[&dyn Wakeable],
    tick: Option<Duration>,
    mode: LoopMode,
    mut body: impl FnMut(bool) -> Result<Control, RuntimeError>,
) -> Result<StopReason, RuntimeError> {
    rt.send_heartbeat(homearm_ipc_types::system::ServiceState::Running)?;
    match mode {
        LoopMode::WaitSet => {
            let ws = WaitSetBuilder::new()
                .create::<ipc::Service>()
                .map_err(|e| RuntimeError::WaitSet(format!("{e:?}")))?;
            let mut guards = Vec::new();
            for i in inputs {
                guards.push(
                    ws.attach_notification(i.listener())
                        .map_err(|e| RuntimeError::WaitSet(format!("attach: {e:?}")))?,
                );
            }
            let hb = ws
                .attach_interval(HEARTBEAT_PERIOD)
                .map_err(|e| RuntimeError::WaitSet(format!("attach interval: {e:?}")))?;
            let tick_guard = match tick {
                Some(t) => Some(
                    ws.attach_interval(t)
                        .map_err(|e| RuntimeError::WaitSet(format!("attach interval: {e:?}")))?,
                ),
                None => None,
            };
            let mut failure: Option<RuntimeError> = None;
            let mut stop = false;
            let on_event = |id: WaitSetAttachmentId<ipc::Service>| {
                if id.has_event_from(&hb) {
                    if let Err(e) = rt.heartbeat_if_due() {
                        failure = Some(e);
                        return CallbackProgression::Stop;
                    }
                    return CallbackProgression::Continue;
                }
                let ticked = tick_guard.as_ref().is_some_and(|g| id.has_event_from(g));
                for i in inputs {
                    i.clear();
                }
                match body(ticked) {
                    Ok(Control::Continue) => CallbackProgression::Continue,
                    Ok(Control::Stop) => {
                        stop = true;
                        CallbackProgression::Stop
                    }
                    Err(e) => {
                        failure = Some(e);
                        CallbackProgression::Stop
                    }
                }
            };
            let r = ws
                .wait_and_process(on_event)
                .map_err(|e| RuntimeError::WaitSet(format!("{e:?}")))?;
            if let Some(e) = failure {
                return Err(e);
            }
            if stop {
                return Ok(StopReason::Requested);
            }
            match r {
                WaitSetRunResult::TerminationRequest | WaitSetRunResult::Interrupt => Ok(StopReason::Signal),
                _ => Ok(StopReason::Requested),
            }
        }
        LoopMode::BusyPoll => {
            let mut next_tick = tick.map(|t| rt.clock.now_ns() + t.as_nanos() as u64);
            let mut spins = 0u32;
            loop {
                spins = spins.wrapping_add(1);
                // A syscall per spin would dominate a 2 us round trip: check signals every 4096.
                if spins.is_multiple_of(4096) {
                    if rt.termination_requested() {
                        return Ok(StopReason::Signal);
                    }
                    rt.heartbeat_if_due()?;
                }
                let mut ticked = false;
                if let (Some(t), Some(n)) = (tick, next_tick.as_mut()) {
                    let now = rt.clock.now_ns();
                    if now >= *n {
                        ticked = true;
                        *n = now + t.as_nanos() as u64;
                    }
                }
                if body(ticked)? == Control::Stop {
                    return Ok(StopReason::Requested);
                }
                std::hint::spin_loop();
            }
        }
    }
}
