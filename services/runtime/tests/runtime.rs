//! The runtime in one process: config validation, publish/subscribe with headers, invalid messages
//! dropped and counted, the WaitSet loop waking on data, the sim clock.

use std::time::Duration;

use homearm_ipc_types::system::Ping;
use homearm_ipc_types::{Payload, Source};
use homearm_runtime::{Clock, Control, IpcConfig, LoopMode, Runtime, StopReason, run_loop};

/// A unique iceoryx2 prefix for one test; its files (iceoryx2's global management segment
/// outlives the nodes) are removed when the test ends.
struct TestIpc(IpcConfig);

impl TestIpc {
    fn new(tag: &str) -> Self {
        Self(IpcConfig::new(&format!("rt{tag}{}", std::process::id())))
    }
}

impl Drop for TestIpc {
    fn drop(&mut self) {
        fn remove(dir: &std::path::Path, prefix: &str) {
            let Ok(rd) = std::fs::read_dir(dir) else { return };
            for e in rd.flatten() {
                let p = e.path();
                if p.is_dir() {
                    remove(&p, prefix);
                } else if e.file_name().to_str().is_some_and(|n| n.starts_with(prefix)) {
                    let _ = std::fs::remove_file(&p);
                }
            }
        }
        let prefix = self.0.file_prefix();
        remove(std::path::Path::new("/dev/shm"), &prefix);
        remove(&self.0.effective_root(), &prefix);
    }
}

#[test]
fn ipc_config_validation() {
    assert!(IpcConfig::new("ok_1-2").validate().is_ok());
    for bad in ["", "a/b", "sp ace", &"x".repeat(41)] {
        let e = IpcConfig::new(bad).validate().unwrap_err().to_string();
        assert!(e.contains("prefix"), "{e}");
    }
    let mut c = IpcConfig::new("ok");
    c.root_path = Some("relative/dir".into());
    assert!(c.validate().unwrap_err().to_string().contains("absolute"));
}

#[test]
fn publish_subscribe_stamps_headers_and_drops_invalid() {
    let ipc = TestIpc::new("ps");
    let rt = Runtime::new(&ipc.0, "pubsub-test", Source::Tool, 3).unwrap();
    let topic = rt.names.ping();
    let sub = rt.subscriber::<Ping>(&topic).unwrap();
    let publ = rt.publisher::<Ping>(&topic).unwrap();
    publ.publish(&rt.clock, 0, |p| p.payload[0] = 7).unwrap();
    publ.publish(&rt.clock, 0, |p| p.header.source = 99).unwrap();
    publ.publish(&rt.clock, 1234, |p| p.payload[0] = 9).unwrap();
    let mut got = Vec::new();
    assert_eq!(sub.receive(|p| got.push(*p)).unwrap(), 2);
    assert_eq!(rt.dropped_invalid(), 1);
    assert_eq!(sub.last_invalid().unwrap().field, "header.source");
    assert_eq!(got[0].payload[0], 7);
    assert_eq!(got[0].header.seq, 1);
    assert_eq!(got[0].header.instance, 3);
    assert_eq!(got[0].header.publisher_pid, std::process::id());
    assert_eq!(
        got[0].header.source_stamp_ns, got[0].header.stamp_ns,
        "0 means self-sourced"
    );
    assert_eq!(got[1].header.seq, 3);
    assert_eq!(got[1].header.source_stamp_ns, 1234);
    // Raw bytes round trip for replay.
    let bytes = got[1].as_bytes().to_vec();
    publ.publish_raw(&bytes).unwrap();
    let back = sub.latest().unwrap().unwrap();
    assert_eq!(back.as_bytes(), &bytes[..]);
    assert!(publ.publish_raw(&bytes[1..]).is_err());
}

#[test]
fn raw_receives_count_every_message_in() {
    use std::sync::atomic::Ordering;
    let ipc = TestIpc::new("raw");
    let rt = Runtime::new(&ipc.0, "raw-test", Source::Tool, 0).unwrap();
    let topic = rt.names.ping();
    let sub = rt.subscriber::<Ping>(&topic).unwrap();
    let publ = rt.publisher::<Ping>(&topic).unwrap();
    publ.publish(&rt.clock, 0, |p| p.payload[0] = 1).unwrap();
    publ.publish(&rt.clock, 0, |p| p.header.source = 99).unwrap();
    let mut seen = Vec::new();
    assert_eq!(sub.receive_raw(|p, ok| seen.push((p.payload[0], ok))).unwrap(), 2);
    assert_eq!(seen, vec![(1, true), (0, false)]);
    assert_eq!(rt.counters().messages_in.load(Ordering::Relaxed), 2);
    assert_eq!(rt.dropped_invalid(), 0, "the caller got the invalid one");
}

#[test]
fn waitset_loop_wakes_on_data_and_ticks() {
    let ipc = TestIpc::new("ws");
    let rt = Runtime::new(&ipc.0, "loop-test", Source::Tool, 0).unwrap();
    let topic = rt.names.ping();
    let sub = rt.subscriber::<Ping>(&topic).unwrap();
    let publ = rt.publisher::<Ping>(&topic).unwrap();
    let mut ticks = 0;
    let mut received = 0;
    let r = run_loop(
        &rt,
        &[&sub],
        Some(Duration::from_millis(1)),
        LoopMode::WaitSet,
        |ticked| {
            if ticked {
                ticks += 1;
                publ.publish(&rt.clock, 0, |p| p.payload[0] = ticks)?;
            }
            received += sub.receive(|_| {})?;
            Ok(if received >= 5 {
                Control::Stop
            } else {
                Control::Continue
            })
        },
    )
    .unwrap();
    assert_eq!(r, StopReason::Requested);
    assert!(received >= 5 && ticks >= 5);
    let mut spins = 0;
    let r = run_loop(&rt, &[&sub], None, LoopMode::BusyPoll, |_| {
        spins += 1;
        Ok(if spins == 100 {
            Control::Stop
        } else {
            Control::Continue
        })
    })
    .unwrap();
    assert_eq!(r, StopReason::Requested);
}

#[test]
fn sim_clock_only_moves_forward() {
    let c = Clock::sim(100);
    assert_eq!(c.now_ns(), 100);
    c.advance_to(250);
    c.advance_to(200);
    assert_eq!(c.now_ns(), 250);
    let w = Clock::wall();
    let a = w.now_ns();
    assert!(w.now_ns() >= a);
}

#[test]
fn a_promoted_spare_skips_what_was_sent_before_its_predecessor_was_last_heard() {
    let ipc = TestIpc::new("skip");
    let clock = Clock::sim(100);
    let rt = Runtime::new(&ipc.0, "skip-test", Source::Tool, 0).unwrap();
    let topic = rt.names.ping();
    let sub = rt.subscriber::<Ping>(&topic).unwrap();
    let publ = rt.publisher::<Ping>(&topic).unwrap();
    for (t, v) in [(100, 1), (200, 2), (300, 3)] {
        clock.advance_to(t);
        publ.publish(&clock, 0, |p| p.payload[0] = v).unwrap();
    }
    // The predecessor was last heard at 200: the messages sent up to then were its to handle.
    sub.skip_stamped_until(200);
    let mut got = Vec::new();
    sub.receive(|p| got.push(p.payload[0])).unwrap();
    assert_eq!(got, [3]);
    clock.advance_to(400);
    publ.publish(&clock, 0, |p| p.payload[0] = 4).unwrap();
    sub.receive_raw(|p, _| got.push(p.payload[0])).unwrap();
    assert_eq!(got, [3, 4]);
    // 0 skips nothing.
    sub.skip_stamped_until(0);
    publ.publish(&clock, 0, |p| p.payload[0] = 5).unwrap();
    assert_eq!(sub.latest().unwrap().unwrap().payload[0], 5);
}
