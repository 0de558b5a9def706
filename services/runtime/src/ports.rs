//! Publisher and subscriber: a publish-subscribe service paired with an event service of the same
//! name, so a subscriber can wait in a WaitSet for its publisher's notification.

use std::cell::Cell;
use std::sync::Arc;
use std::sync::atomic::Ordering;

use homearm_ipc_types::{Payload, Source};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::*;

use crate::{Clock, Counters, RuntimeError};

/// Quality of service, one setting per payload size so every process opens a topic the same way.
struct Qos {
    /// A service's subscriber's queue: beyond it the oldest message is overwritten.
    buffer: usize,
    /// A recorder's queue (the service's largest): it must keep up with bursts while the
    /// machine is busy, or a replay misses what the live service saw.
    max_buffer: usize,
    history: usize,
    max_publishers: usize,
    max_subscribers: usize,
}

/// Payloads above this size get short buffers (a depth frame is 600 kB).
const LARGE_PAYLOAD_BYTES: usize = 64 * 1024;
/// Upper bound on nodes of one system (services, pool members, tools).
const MAX_NODES: usize = 48;
/// Bytes one subscriber's recorder queue of a small payload may hold (joint states at 1 kHz:
/// 1024 messages, a second: a test's recorder thread was seen starved for 0.4 s while a pick
/// loaded the pool's spares on two cores).
const RECORDER_QUEUE_BYTES: usize = 2 * 1024 * 1024;

fn qos<T>() -> Qos {
    let size = std::mem::size_of::<T>().max(1);
    if size > LARGE_PAYLOAD_BYTES {
        Qos {
            buffer: 2,
            // 0.4 s of depth frames at 30 Hz.
            max_buffer: 12,
            history: 1,
            max_publishers: 4,
            max_subscribers: 8,
        }
    } else {
        Qos {
            buffer: 64,
            max_buffer: (RECORDER_QUEUE_BYTES / size).clamp(64, 1024),
            history: 1,
            max_publishers: 32,
            max_subscribers: 16,
        }
    }
}

fn service_name(service: &str) -> Result<ServiceName, RuntimeError> {
    ServiceName::new(service).map_err(|e| RuntimeError::Service {
        service: service.into(),
        message: format!("not a valid service name: {e:?}"),
    })
}

fn event_service(
    node: &Node<ipc::Service>,
    service: &str,
) -> Result<iceoryx2::service::port_factory::event::PortFactory<ipc::Service>, RuntimeError> {
    node.service_builder(&service_name(service)?)
        .event()
        .max_nodes(MAX_NODES)
        .max_notifiers(MAX_NODES)
        .max_listeners(MAX_NODES)
        .open_or_create()
        .map_err(|e| RuntimeError::Service {
            service: service.into(),
            message: format!("cannot open or create the event service: {e:?}"),
        })
}

fn pubsub_service<T: Payload>(
    node: &Node<ipc::Service>,
    service: &str,
) -> Result<iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>, RuntimeError>
{
    let q = qos::<T>();
    node.service_builder(&service_name(service)?)
        .publish_subscribe::<T>()
        .enable_safe_overflow(true)
        .subscriber_max_buffer_size(q.max_buffer)
        .history_size(q.history)
        .subscriber_max_borrowed_samples(2)
        .max_publishers(q.max_publishers)
        .max_subscribers(q.max_subscribers)
        .max_nodes(MAX_NODES)
        .open_or_create()
        .map_err(|e| RuntimeError::Service {
            service: service.into(),
            message: format!(
                "cannot open or create it for payload {} (another process may use another version): {e:?}",
                T::TYPE_NAME
            ),
        })
}

/// Publishes `T` on one topic, stamping headers and waking subscribers.
pub struct Publisher<T: Payload> {
    service: String,
    publisher: iceoryx2::port::publisher::Publisher<ipc::Service, T, ()>,
    notifier: Notifier<ipc::Service>,
    source: Source,
    instance: u32,
    seq: Cell<u64>,
    counters: Arc<Counters>,
    notify: Cell<bool>,
}

impl<T: Payload> Publisher<T> {
    /// Whether sends wake WaitSet subscribers (default true). A latency-critical pair whose
    /// subscribers busy-poll can turn it off and save the notification's system call per message.
    pub fn set_notify(&self, on: bool) {
        self.notify.set(on);
    }

    pub(crate) fn new(
        node: &Node<ipc::Service>,
        service: &str,
        source: Source,
        instance: u32,
        counters: Arc<Counters>,
    ) -> Result<Self, RuntimeError> {
        let port_err = |port, e: String| RuntimeError::Port {
            service: service.into(),
            port,
            message: e,
        };
        let publisher = pubsub_service::<T>(node, service)?
            .publisher_builder()
            .max_loaned_samples(2)
            .create()
            .map_err(|e| port_err("publisher", format!("{e:?}")))?;
        let notifier = event_service(node, service)?
            .notifier_builder()
            .create()
            .map_err(|e| port_err("notifier", format!("{e:?}")))?;
        Ok(Self {
            service: service.to_string(),
            publisher,
            notifier,
            source,
            instance,
            seq: Cell::new(0),
            counters,
            notify: Cell::new(true),
        })
    }

    /// The service name.
    pub fn service(&self) -> &str {
        &self.service
    }

    fn err(&self, m: String) -> RuntimeError {
        RuntimeError::Transfer {
            service: self.service.clone(),
            message: m,
        }
    }

    /// Sends a filled sample, counts it and wakes the subscribers.
    fn send(&self, sample: iceoryx2::sample_mut::SampleMut<ipc::Service, T, ()>) -> Result<(), RuntimeError> {
        sample
            .send()
            .map_err(|e| self.err(format!("send failed: {e:?}")))?;
        self.counters.messages_out.fetch_add(1, Ordering::Relaxed);
        if self.notify.get() {
            self.notifier
                .notify()
                .map_err(|e| self.err(format!("notify failed: {e:?}")))?;
        }
        Ok(())
    }

    /// Fills the header, lets `fill` write the payload, sends and wakes the subscribers.
    /// A `source_stamp_ns` of 0 means the message is its own source: the stamp is used.
    fn send_filled(
        &self,
        mut sample: iceoryx2::sample_mut::SampleMut<ipc::Service, T, ()>,
        clock: &Clock,
        source_stamp_ns: u64,
        fill: impl FnOnce(&mut T),
    ) -> Result<(), RuntimeError> {
        let payload = sample.payload_mut();
        let seq = self.seq.get() + 1;
        self.seq.set(seq);
        let h = payload.header_mut();
        h.seq = seq;
        h.source = self.source as u32;
        h.instance = self.instance;
        h.publisher_pid = std::process::id();
        h.epoch = crate::clock::process_epoch();
        fill(payload);
        // Stamped last: the moment of sending, after however long `fill` took (rendering a
        // depth frame, say).
        let h = payload.header_mut();
        h.stamp_ns = clock.now_ns();
        // 0: the message is its own source (sensor data, heartbeats).
        h.source_stamp_ns = if source_stamp_ns == 0 {
            h.stamp_ns
        } else {
            source_stamp_ns
        };
        self.send(sample)
    }

    /// Loans a zeroed sample in shared memory, fills the header (sequence, stamp from `clock`,
    /// `source_stamp_ns`, source), lets `fill` write the payload in place, sends it and wakes the
    /// subscribers. Large payloads are never copied.
    pub fn publish(
        &self,
        clock: &Clock,
        source_stamp_ns: u64,
        fill: impl FnOnce(&mut T),
    ) -> Result<(), RuntimeError> {
        let mut sample = self
            .publisher
            .loan_uninit()
            .map_err(|e| self.err(format!("loan failed: {e:?}")))?;
        let ptr = sample.payload_mut().as_mut_ptr();
        // SAFETY: `T: Payload` guarantees the all-zero bit pattern is a valid `T`; `ptr` points to
        // a loaned, exclusively owned, properly aligned sample of `T`.
        let sample = unsafe {
            core::ptr::write_bytes(ptr, 0, 1);
            sample.assume_init()
        };
        self.send_filled(sample, clock, source_stamp_ns, fill)
    }

    /// Like [`publish`](Self::publish) but without zeroing the loaned sample first: `fill` sees
    /// whatever the chunk held before and must write every field it means to send. For large
    /// payloads whose producer writes everything anyway (a rendered depth frame), this saves a
    /// memset of the whole payload per message. The chunk always holds initialised plain data:
    /// iceoryx2's shared memory is zero-filled by the kernel when created, and `T: Payload` is
    /// valid for any bit pattern of its numbers.
    pub fn publish_reusing(
        &self,
        clock: &Clock,
        source_stamp_ns: u64,
        fill: impl FnOnce(&mut T),
    ) -> Result<(), RuntimeError> {
        let sample = self
            .publisher
            .loan_uninit()
            .map_err(|e| self.err(format!("loan failed: {e:?}")))?;
        // SAFETY: the chunk's bytes are initialised (see above) and any bit pattern is a valid `T`.
        let sample = unsafe { sample.assume_init() };
        self.send_filled(sample, clock, source_stamp_ns, fill)
    }

    /// Publishes a copy of `value` with a fresh header (keeping `value`'s `source_stamp_ns`).
    pub fn publish_copy(&self, clock: &Clock, value: &T) -> Result<(), RuntimeError> {
        let src = value.header().source_stamp_ns;
        self.publish(clock, src, |p| {
            let header = *p.header();
            // SAFETY: both are valid `T`s; a byte copy of plain data.
            unsafe { core::ptr::copy_nonoverlapping(value as *const T, p as *mut T, 1) };
            *p.header_mut() = header;
        })
    }

    /// Publishes recorded payload bytes as they are (header included), for replay.
    pub fn publish_raw(&self, bytes: &[u8]) -> Result<(), RuntimeError> {
        let value = T::from_bytes(bytes).ok_or_else(|| {
            self.err(format!(
                "{} bytes are not a {} ({} bytes)",
                bytes.len(),
                T::TYPE_NAME,
                std::mem::size_of::<T>()
            ))
        })?;
        let mut sample = self
            .publisher
            .loan_uninit()
            .map_err(|e| self.err(format!("loan failed: {e:?}")))?;
        let ptr = sample.payload_mut().as_mut_ptr();
        // SAFETY: `value` is a valid `T` (length checked by `from_bytes`), copied into the loan.
        let sample = unsafe {
            core::ptr::copy_nonoverlapping(&*value as *const T, ptr, 1);
            sample.assume_init()
        };
        self.send(sample)
    }
}

/// Receives `T` from one topic; messages failing `validate()` are dropped and counted.
pub struct Subscriber<T: Payload> {
    service: String,
    subscriber: iceoryx2::port::subscriber::Subscriber<ipc::Service, T, ()>,
    listener: Listener<ipc::Service>,
    counters: Arc<Counters>,
    last_invalid: std::cell::RefCell<Option<homearm_ipc_types::ValidationError>>,
    /// Messages stamped up to this are consumed unseen (see [`Subscriber::skip_stamped_until`]).
    skip_until_ns: Cell<u64>,
}

impl<T: Payload> Subscriber<T> {
    /// A subscriber with the topic's service queue, or (`deep`) a recorder's.
    pub(crate) fn new(
        node: &Node<ipc::Service>,
        service: &str,
        counters: Arc<Counters>,
        deep: bool,
    ) -> Result<Self, RuntimeError> {
        let port_err = |port, e: String| RuntimeError::Port {
            service: service.into(),
            port,
            message: e,
        };
        let q = qos::<T>();
        let subscriber = pubsub_service::<T>(node, service)?
            .subscriber_builder()
            .buffer_size(if deep { q.max_buffer } else { q.buffer })
            .create()
            .map_err(|e| port_err("subscriber", format!("{e:?}")))?;
        let listener = event_service(node, service)?
            .listener_builder()
            .create()
            .map_err(|e| port_err("listener", format!("{e:?}")))?;
        Ok(Self {
            service: service.to_string(),
            subscriber,
            listener,
            counters,
            last_invalid: std::cell::RefCell::new(None),
            skip_until_ns: Cell::new(0),
        })
    }

    /// From now on, messages sent (header stamp) at or before `ns` are consumed without being
    /// handed over: a promoted warm spare leaves what its predecessor handled (see
    /// [`crate::standby`]). 0 skips nothing.
    pub fn skip_stamped_until(&self, ns: u64) {
        self.skip_until_ns.set(ns);
    }

    /// The next queued sample not skipped by [`Subscriber::skip_stamped_until`].
    fn next(&self) -> Result<Option<iceoryx2::sample::Sample<ipc::Service, T, ()>>, RuntimeError> {
        loop {
            let sample = self.subscriber.receive().map_err(|e| RuntimeError::Transfer {
                service: self.service.clone(),
                message: format!("receive failed: {e:?}"),
            })?;
            let Some(sample) = sample else { return Ok(None) };
            self.counters.messages_in.fetch_add(1, Ordering::Relaxed);
            if sample.payload().header().stamp_ns > self.skip_until_ns.get() {
                return Ok(Some(sample));
            }
        }
    }

    pub fn service(&self) -> &str {
        &self.service
    }

    /// The last validation failure seen, for diagnostics.
    pub fn last_invalid(&self) -> Option<homearm_ipc_types::ValidationError> {
        self.last_invalid.borrow().clone()
    }

    /// The listener the WaitSet sleeps on.
    pub fn listener(&self) -> &Listener<ipc::Service> {
        &self.listener
    }

    /// Clears pending wake-up notifications (the samples stay queued).
    pub fn clear_notifications(&self) {
        let _ = self.listener.try_wait(|_| {});
    }

    /// Calls `f` with every valid message queued, oldest first, in shared memory (no copy);
    /// returns how many were valid. Invalid ones are counted and skipped.
    pub fn receive(&self, mut f: impl FnMut(&T)) -> Result<usize, RuntimeError> {
        let mut n = 0;
        while let Some(sample) = self.next()? {
            match sample.payload().validate() {
                Ok(()) => {
                    f(sample.payload());
                    n += 1;
                }
                Err(e) => {
                    self.counters.dropped_invalid.fetch_add(1, Ordering::Relaxed);
                    *self.last_invalid.borrow_mut() = Some(e);
                }
            }
        }
        Ok(n)
    }

    /// Like [`receive`](Self::receive) but also hands over invalid messages' bytes (for recording
    /// traffic as it was), with their validation result. Every message counts in `messages_in`;
    /// none counts as dropped, since the caller gets each one.
    pub fn receive_raw(&self, mut f: impl FnMut(&T, bool)) -> Result<usize, RuntimeError> {
        let mut n = 0;
        while let Some(sample) = self.next()? {
            let ok = sample.payload().validate().is_ok();
            f(sample.payload(), ok);
            n += 1;
        }
        Ok(n)
    }

    /// The newest valid message queued, copied out (older ones are consumed).
    pub fn latest(&self) -> Result<Option<Box<T>>, RuntimeError> {
        let mut out: Option<Box<T>> = None;
        self.receive(|m| {
            let b = out.get_or_insert_with(T::boxed_zeroed);
            // SAFETY: plain-data copy between two valid `T`s.
            unsafe { core::ptr::copy_nonoverlapping(m as *const T, &mut **b as *mut T, 1) };
        })?;
        Ok(out)
    }
}
