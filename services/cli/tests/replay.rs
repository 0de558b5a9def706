//! The replay engine: recorded inputs drive a service's logic, outputs are compared byte for byte;
//! bad recordings are rejected whole.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use homearm_cli::recording::{MESSAGE_ENCODING, read_recording, replay};
use homearm_ipc_types::Payload;
use homearm_ipc_types::replay::{ReplayMessage, ReplayService};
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
    fn handle(&mut self, input: &ReplayMessage) -> Result<Vec<ReplayMessage>, String> {
        let mut p = Ping::from_bytes(&input.data).ok_or("not a ping")?;
        p.payload[0] *= 2;
        p.header.stamp_ns = input.time_ns;
        Ok(vec![ReplayMessage {
            topic: "tool/pong".into(),
            time_ns: input.time_ns,
            data: p.as_bytes().to_vec(),
        }])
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
    let sid = w.add_schema(Ping::TYPE_NAME, MESSAGE_ENCODING, b"test").unwrap();
    let mut ids = BTreeMap::new();
    for (topic, t, data) in messages {
        let id = *ids.entry(topic.to_string()).or_insert_with(|| {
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
