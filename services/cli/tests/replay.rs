//! The replay engine: recorded inputs drive a service's logic, outputs are compared byte for byte;
//! bad recordings are rejected whole.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use homearm_cli::recording::{MESSAGE_ENCODING, read_recording};
use homearm_cli::replay::replay;
use homearm_ipc_types::Payload;
use homearm_ipc_types::replay::{ReplayError, ReplayMessage, ReplayService};
use homearm_ipc_types::system::Ping;

/// A deterministic service for the test: answers each ping with a pong whose payload doubles it.
struct Doubler;

impl ReplayService for Doubler {
    fn name(&self) -> &'static str {
        "doubler"
    }
    fn inputs(&self) -> Vec<&'static str> {
        vec!["tool/ping"]
    }
    fn outputs(&self) -> Vec<&'static str> {
        vec!["tool/pong"]
    }
    fn handle(&mut self, input: &ReplayMessage) -> Result<Vec<ReplayMessage>, ReplayError> {
        let mut p =
            Ping::from_bytes(&input.data).ok_or_else(|| ReplayError::input(&input.topic, "not a ping"))?;
        p.payload[0] *= 2;
        p.header.stamp_ns = input.time_ns;
        Ok(vec![ReplayMessage {
            topic: "tool/pong".into(),
            time_ns: input.time_ns,
            data: p.as_bytes().to_vec(),
        }])
    }
    fn restart(&mut self) -> Result<(), ReplayError> {
        Ok(())
    }
}

fn ping(n: u64, stamp: u64) -> Vec<u8> {
    let mut p = Ping::boxed_zeroed();
    p.header.seq = n;
    p.header.stamp_ns = stamp;
    p.payload[0] = n;
    p.as_bytes().to_vec()
}

fn write_mcap(path: &Path, messages: &[(&str, u64, Vec<u8>)]) {
    let f = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    let mut w = mcap::Writer::new(f).unwrap();
    let mut ids = BTreeMap::new();
    for (topic, t, data) in messages {
        // The payload type by size: what the engine reads besides pings.
        let type_name = [
            homearm_ipc_types::system::Heartbeat::TYPE_NAME,
            homearm_ipc_types::plan::PoolRace::TYPE_NAME,
        ]
        .into_iter()
        .zip([
            std::mem::size_of::<homearm_ipc_types::system::Heartbeat>(),
            std::mem::size_of::<homearm_ipc_types::plan::PoolRace>(),
        ])
        .find(|(_, n)| *n == data.len())
        .map_or(Ping::TYPE_NAME, |(name, _)| name);
        let id = *ids.entry(topic.to_string()).or_insert_with(|| {
            let sid = w.add_schema(type_name, MESSAGE_ENCODING, b"test").unwrap();
            w.add_channel(sid, topic, MESSAGE_ENCODING, &BTreeMap::new())
                .unwrap()
        });
        let h = mcap::records::MessageHeader {
            channel_id: id,
            sequence: 0,
            log_time: *t,
            publish_time: *t,
        };
        w.write_to_known_channel(&h, data).unwrap();
    }
    w.finish().unwrap();
}

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("homearm-replay-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// What the doubler would have answered to ping `n` received at `t`.
fn pong(n: u64, t: u64) -> Vec<u8> {
    let mut p = Ping::from_bytes(&ping(n, t)).unwrap();
    p.payload[0] *= 2;
    p.as_bytes().to_vec()
}

#[test]
fn replay_matches_a_faithful_recording_and_diffs_a_wrong_one() {
    let d = scratch("match");
    let good = d.join("good.mcap");
    write_mcap(
        &good,
        &[
            ("p/tool/ping", 10, ping(1, 10)),
            ("p/tool/pong", 11, pong(1, 10)),
            ("p/tool/ping", 20, ping(2, 20)),
            ("p/tool/pong", 21, pong(2, 20)),
            ("p/system/heartbeat", 22, ping(0, 22)),
        ],
    );
    let rec = read_recording(&good).unwrap();
    let report = replay(&mut Doubler, &rec, true).unwrap();
    assert_eq!(report.inputs, 2);
    assert_eq!(report.differences, Vec::<String>::new());
    assert_eq!(report.produced["tool/pong"], 2);

    let bad = d.join("bad.mcap");
    let mut wrong = pong(2, 20);
    wrong[40] ^= 0xff;
    write_mcap(
        &bad,
        &[
            ("p/tool/ping", 10, ping(1, 10)),
            ("p/tool/ping", 20, ping(2, 20)),
            ("p/tool/pong", 11, pong(1, 10)),
            ("p/tool/pong", 21, wrong),
        ],
    );
    let report = replay(&mut Doubler, &read_recording(&bad).unwrap(), true).unwrap();
    assert_eq!(report.differences.len(), 1, "{:?}", report.differences);
    assert!(
        report.differences[0].contains("tool/pong message #1") && report.differences[0].contains("byte 40")
    );

    let short = d.join("short.mcap");
    write_mcap(&short, &[("p/tool/ping", 10, ping(1, 10))]);
    let report = replay(&mut Doubler, &read_recording(&short).unwrap(), true).unwrap();
    assert!(report.differences[0].contains("produced 1 messages, the recording holds 0"));
    std::fs::remove_dir_all(&d).unwrap();
}

/// A heartbeat of the doubler's instance `pid`, in `state`.
fn heartbeat(pid: u32, state: homearm_ipc_types::system::ServiceState) -> Vec<u8> {
    let mut h = homearm_ipc_types::system::Heartbeat::boxed_zeroed();
    h.header.publisher_pid = pid;
    h.state = state as u32;
    h.name = homearm_ipc_types::Label::new("doubler");
    h.as_bytes().to_vec()
}

/// A pong of instance `pid`.
fn pong_of(n: u64, t: u64, pid: u32) -> Vec<u8> {
    let mut p = Ping::from_bytes(&pong(n, t)).unwrap();
    p.header.publisher_pid = pid;
    p.as_bytes().to_vec()
}

/// A whole-system recording's lives: instance 100 answers ping 1, is killed as a race's loser
/// while working on ping 2, instance 200 starts and answers ping 3. Replay feeds each instance
/// its inputs, restarts the logic between them, and excuses only the killed one's unfinished
/// answer; the same unanswered ping from an instance that did not end is a difference.
#[test]
fn lives_split_inputs_and_excuse_only_an_ended_instances_unfinished_work() {
    use homearm_ipc_types::system::ServiceState::Running;
    let d = scratch("lives");
    let mut race = homearm_ipc_types::plan::PoolRace::boxed_zeroed();
    race.n_killed = 1;
    race.killed_pids[0] = 100;
    let killed = d.join("killed.mcap");
    let mut messages = vec![
        ("p/system/heartbeat", 5, heartbeat(100, Running)),
        ("p/tool/ping", 10, ping(1, 10)),
        ("p/tool/pong", 11, pong_of(1, 10, 100)),
        ("p/tool/ping", 20, ping(2, 20)),
        ("p/supervisor/pool_race", 25, race.as_bytes().to_vec()),
        ("p/system/heartbeat", 30, heartbeat(200, Running)),
        ("p/tool/ping", 40, ping(3, 40)),
        ("p/tool/pong", 41, pong_of(3, 40, 200)),
        ("p/system/heartbeat", 45, heartbeat(200, Running)),
    ];
    write_mcap(&killed, &messages);
    let report = replay(&mut Doubler, &read_recording(&killed).unwrap(), true).unwrap();
    assert_eq!(report.lives, 2);
    assert_eq!(report.inputs, 3);
    assert_eq!(report.differences, Vec::<String>::new());
    assert_eq!(report.excused.len(), 1, "{:?}", report.excused);
    assert!(report.excused[0].contains("pid 100"), "{:?}", report.excused);

    // The next ping may come before the answer to the one before (a busy instance): still
    // unfinished work of the killed instance.
    let busy = d.join("busy.mcap");
    write_mcap(
        &busy,
        &[
            ("p/system/heartbeat", 5, heartbeat(100, Running)),
            ("p/tool/ping", 10, ping(1, 10)),
            ("p/tool/ping", 12, ping(2, 12)),
            ("p/tool/pong", 15, pong_of(1, 10, 100)),
            ("p/supervisor/pool_race", 25, race.as_bytes().to_vec()),
        ],
    );
    let report = replay(&mut Doubler, &read_recording(&busy).unwrap(), true).unwrap();
    assert_eq!(report.differences, Vec::<String>::new());
    assert_eq!(report.excused.len(), 1, "{:?}", report.excused);

    // Without the race report (and heartbeats of 100 later on), instance 100 never ended: its
    // missing answer is a difference.
    messages.retain(|m| m.0 != "p/supervisor/pool_race");
    messages.insert(4, ("p/system/heartbeat", 26, heartbeat(100, Running)));
    messages.push(("p/system/heartbeat", 46, heartbeat(100, Running)));
    let alive = d.join("alive.mcap");
    write_mcap(&alive, &messages);
    let report = replay(&mut Doubler, &read_recording(&alive).unwrap(), true).unwrap();
    assert!(report.excused.is_empty());
    assert!(
        report
            .differences
            .iter()
            .any(|x| x.contains("pid 100: replay produced 2 messages, the recording holds 1")),
        "{:?}",
        report.differences
    );
    // A service without heartbeats in a recording that has some did not run: refused.
    struct Other;
    impl ReplayService for Other {
        fn name(&self) -> &'static str {
            "other"
        }
        fn inputs(&self) -> Vec<&'static str> {
            vec!["tool/ping"]
        }
        fn outputs(&self) -> Vec<&'static str> {
            vec!["tool/pong"]
        }
        fn handle(&mut self, _: &ReplayMessage) -> Result<Vec<ReplayMessage>, ReplayError> {
            Ok(Vec::new())
        }
    }
    let e = replay(&mut Other, &read_recording(&alive).unwrap(), true).unwrap_err();
    assert!(
        matches!(&e, ReplayError::Recording(m) if m.contains("none of other")),
        "{e}"
    );
    std::fs::remove_dir_all(&d).unwrap();
}

/// The recorder may miss a message (a large payload's short buffer while it writes a chunk): the
/// publisher's sequence numbers skip it in the recording. Replay's answer to it is then excused,
/// and said so; a missing last answer (no gap to tell) stays a difference.
/// A clean stop's last input and answer may be logged just after its `Stopping` heartbeat (the
/// recorder drains topic by topic): they are still the instance's.
#[test]
fn what_a_stopping_instance_sent_just_before_its_last_heartbeat_is_still_its() {
    use homearm_ipc_types::system::ServiceState::{Running, Stopping};
    let d = scratch("stopping");
    let file = d.join("stopping.mcap");
    let ms = 1_000_000;
    write_mcap(
        &file,
        &[
            ("p/system/heartbeat", 5 * ms, heartbeat(100, Running)),
            ("p/tool/ping", 10 * ms, ping(1, 10 * ms)),
            ("p/tool/pong", 11 * ms, pong_of(1, 10 * ms, 100)),
            ("p/system/heartbeat", 20 * ms, heartbeat(100, Stopping)),
            ("p/tool/ping", 21 * ms, ping(2, 21 * ms)),
            ("p/tool/pong", 21 * ms + 10, pong_of(2, 21 * ms, 100)),
            // Long after the stop: nobody's.
            ("p/tool/ping", 90 * ms, ping(3, 90 * ms)),
        ],
    );
    let report = replay(&mut Doubler, &read_recording(&file).unwrap(), true).unwrap();
    assert_eq!((report.lives, report.inputs), (1, 2), "{report:?}");
    assert_eq!(report.differences, Vec::<String>::new());
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn outputs_the_recorder_missed_are_excused_by_their_sequence_gap() {
    let d = scratch("gap");
    let gap = d.join("gap.mcap");
    write_mcap(
        &gap,
        &[
            ("p/tool/ping", 10, ping(1, 10)),
            ("p/tool/pong", 11, pong(1, 10)),
            ("p/tool/ping", 20, ping(2, 20)),
            ("p/tool/ping", 30, ping(3, 30)),
            ("p/tool/pong", 31, pong(3, 30)),
        ],
    );
    let report = replay(&mut Doubler, &read_recording(&gap).unwrap(), true).unwrap();
    assert_eq!(report.differences, Vec::<String>::new());
    assert_eq!(report.excused.len(), 1, "{:?}", report.excused);
    assert!(
        report.excused[0].contains("the recorder missed"),
        "{:?}",
        report.excused
    );
    let tail = d.join("tail.mcap");
    write_mcap(
        &tail,
        &[
            ("p/tool/ping", 10, ping(1, 10)),
            ("p/tool/pong", 11, pong(1, 10)),
            ("p/tool/ping", 20, ping(2, 20)),
        ],
    );
    let report = replay(&mut Doubler, &read_recording(&tail).unwrap(), true).unwrap();
    assert!(report.excused.is_empty());
    assert!(report.differences[0].contains("produced 2 messages, the recording holds 1"));
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn corrupt_truncated_and_foreign_recordings_are_rejected_whole() {
    let d = scratch("bad");
    let good = d.join("good.mcap");
    write_mcap(
        &good,
        &[("p/tool/ping", 10, ping(1, 10)), ("p/tool/ping", 20, ping(2, 20))],
    );
    let bytes = std::fs::read(&good).unwrap();
    let trunc = d.join("trunc.mcap");
    std::fs::write(&trunc, &bytes[..bytes.len() / 2]).unwrap();
    let e = read_recording(&trunc).unwrap_err().0;
    assert!(e.contains("trunc.mcap") && e.contains("truncated"), "{e}");
    let garbage = d.join("garbage.mcap");
    std::fs::write(&garbage, b"not an mcap").unwrap();
    assert!(read_recording(&garbage).unwrap_err().0.contains("garbage.mcap"));
    let wrong_size = d.join("size.mcap");
    write_mcap(&wrong_size, &[("p/tool/ping", 10, vec![0u8; 12])]);
    let e = read_recording(&wrong_size).unwrap_err().0;
    assert!(e.contains("has 12 bytes"), "{e}");
    let missing = read_recording(Path::new("/no/such.mcap")).unwrap_err().0;
    assert!(missing.contains("/no/such.mcap"));
    std::fs::remove_dir_all(&d).unwrap();
}

/// A service with state that answers each ping it gets with how many it got so far, naming the
/// ping by its stamp (as perception answers every depth frame).
struct Counter(u64);

impl ReplayService for Counter {
    fn name(&self) -> &'static str {
        "counter"
    }
    fn inputs(&self) -> Vec<&'static str> {
        vec!["tool/ping"]
    }
    fn outputs(&self) -> Vec<&'static str> {
        vec!["tool/pong"]
    }
    fn handle(&mut self, input: &ReplayMessage) -> Result<Vec<ReplayMessage>, ReplayError> {
        let ping =
            Ping::from_bytes(&input.data).ok_or_else(|| ReplayError::input(&input.topic, "not a ping"))?;
        self.0 += 1;
        Ok(vec![ReplayMessage {
            topic: "tool/pong".into(),
            time_ns: input.time_ns,
            data: counted(self.0, ping.header.stamp_ns),
        }])
    }
    fn received_live(&self, input: &ReplayMessage, answered: &std::collections::BTreeSet<u64>) -> bool {
        let stamp = homearm_ipc_types::Header::read_from(&input.data)
            .unwrap()
            .stamp_ns;
        homearm_ipc_types::replay::answered_or_after(stamp, answered)
    }
}

/// The counter's answer: the count, naming the ping of `stamp`.
fn counted(count: u64, stamp: u64) -> Vec<u8> {
    let mut p = Ping::boxed_zeroed();
    p.header.seq = count;
    p.header.source_stamp_ns = stamp;
    p.payload[0] = count;
    p.as_bytes().to_vec()
}

/// A ping the live subscriber never got (its buffer full) is not fed: the live state never saw
/// it, so feeding it would shift every later answer. It is listed as excused.
#[test]
fn inputs_the_live_service_never_received_are_not_fed() {
    let d = scratch("unseen");
    let file = d.join("dropped.mcap");
    // Pings 1-4 recorded; live got 1, 2 and 4 (3 dropped), and ping 5 came after its last
    // answer (fed: whether it got it is for the comparison to say).
    write_mcap(
        &file,
        &[
            ("p/tool/ping", 10, ping(1, 10)),
            ("p/tool/pong", 11, counted(1, 10)),
            ("p/tool/ping", 20, ping(2, 20)),
            ("p/tool/ping", 30, ping(3, 30)),
            ("p/tool/pong", 31, counted(2, 20)),
            ("p/tool/ping", 40, ping(4, 40)),
            ("p/tool/pong", 41, counted(3, 40)),
            ("p/tool/ping", 50, ping(5, 50)),
            ("p/tool/pong", 51, counted(4, 50)),
        ],
    );
    let rec = read_recording(&file).unwrap();
    let report = replay(&mut Counter(0), &rec, true).unwrap();
    assert_eq!(report.differences, Vec::<String>::new());
    assert_eq!(report.inputs, 4);
    assert_eq!(
        report.excused,
        vec!["tool/ping: 1 input(s) not fed: the live instance never received them".to_string()]
    );
    // Without the rule every answer after the dropped ping differs.
    struct Naive(Counter);
    impl ReplayService for Naive {
        fn name(&self) -> &'static str {
            "counter"
        }
        fn inputs(&self) -> Vec<&'static str> {
            self.0.inputs()
        }
        fn outputs(&self) -> Vec<&'static str> {
            self.0.outputs()
        }
        fn handle(&mut self, input: &ReplayMessage) -> Result<Vec<ReplayMessage>, ReplayError> {
            self.0.handle(input)
        }
    }
    let report = replay(&mut Naive(Counter(0)), &rec, true).unwrap();
    assert!(!report.differences.is_empty());
    std::fs::remove_dir_all(&d).unwrap();
}

/// Answers each ping with a pong that names it (source stamp: the ping's), numbered one by one.
struct Answerer {
    seq: u64,
}

impl ReplayService for Answerer {
    fn name(&self) -> &'static str {
        "answerer"
    }
    fn inputs(&self) -> Vec<&'static str> {
        vec!["tool/ping"]
    }
    fn outputs(&self) -> Vec<&'static str> {
        vec!["tool/pong"]
    }
    fn handle(&mut self, input: &ReplayMessage) -> Result<Vec<ReplayMessage>, ReplayError> {
        let p =
            Ping::from_bytes(&input.data).ok_or_else(|| ReplayError::input(&input.topic, "not a ping"))?;
        self.seq += 1;
        Ok(vec![ReplayMessage {
            topic: "tool/pong".into(),
            time_ns: input.time_ns,
            data: answer(self.seq, p.header.stamp_ns, p.payload[0]),
        }])
    }
    fn restart(&mut self) -> Result<(), ReplayError> {
        self.seq = 0;
        Ok(())
    }
}

fn answer(seq: u64, source_stamp: u64, n: u64) -> Vec<u8> {
    let mut p = Ping::boxed_zeroed();
    p.header.seq = seq;
    p.header.source_stamp_ns = source_stamp;
    p.payload[0] = n;
    p.as_bytes().to_vec()
}

#[test]
fn an_answer_to_an_input_the_recorder_missed_is_excused_not_a_difference() {
    let d = scratch("missedinput");
    // Ping 2 was sent and answered live, but the recorder missed the ping.
    let file = d.join("missed.mcap");
    write_mcap(
        &file,
        &[
            ("p/tool/ping", 10, ping(1, 10)),
            ("p/tool/pong", 11, answer(1, 10, 1)),
            ("p/tool/pong", 21, answer(2, 20, 2)),
            ("p/tool/ping", 30, ping(3, 30)),
            ("p/tool/pong", 31, answer(3, 30, 3)),
        ],
    );
    let r = replay(&mut Answerer { seq: 0 }, &read_recording(&file).unwrap(), true).unwrap();
    assert!(r.differences.is_empty(), "{r:?}");
    assert!(
        r.excused
            .iter()
            .any(|e| e.contains("answer inputs the recording lacks")),
        "{r:?}"
    );

    // Without a missed input, an answer to no recorded input is a difference.
    let file = d.join("stray.mcap");
    write_mcap(
        &file,
        &[
            ("p/tool/ping", 10, ping(1, 10)),
            ("p/tool/pong", 11, answer(1, 10, 1)),
            ("p/tool/pong", 21, answer(2, 20, 2)),
            ("p/tool/ping", 30, ping(2, 30)),
            ("p/tool/pong", 31, answer(3, 30, 2)),
        ],
    );
    let r = replay(&mut Answerer { seq: 0 }, &read_recording(&file).unwrap(), true).unwrap();
    assert!(!r.differences.is_empty(), "{r:?}");
    let _ = std::fs::remove_dir_all(&d);
}
