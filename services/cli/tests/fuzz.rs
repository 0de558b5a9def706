//! `homearm fuzz`: every target takes a few thousand mutated inputs without a panic (CI's share;
//! `homearm fuzz all --iterations 1000000` is the long run), and the findings stay fixed.

use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;

use homearm_cli::fuzz::{Limits, TARGETS, run};

fn repo() -> &'static Path {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../.."))
}

fn scratch(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("homearm-fuzz-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// One test runs the targets in turn: the fuzzer's panic hook is process-wide.
#[test]
fn every_target_takes_thousands_of_mutated_inputs_without_a_panic() {
    let out = scratch("all");
    for target in TARGETS {
        let r = run(target, 2000, 7, repo(), &out, Limits::default()).unwrap();
        assert_eq!(r.iterations, 2000);
        assert_eq!(r.panics, 0, "{target}: {:?} {:?}", r.first_panic, r.findings);
        assert!(r.inputs_per_s > 0.0);
    }
    std::fs::remove_dir_all(&out).unwrap();
}

/// Finding of `homearm fuzz mcap`: a record inside an uncompressed chunk whose length field is
/// huge made mcap's `MessageStream` (no limit on chunk contents) allocate that much: an abort
/// (or a capacity-overflow panic). Now one error naming the file, exit 2.
#[test]
fn a_huge_record_length_inside_a_chunk_is_an_error_not_an_allocation() {
    let d = scratch("chunk");
    let file = d.join("huge.mcap");
    {
        let f = std::io::BufWriter::new(std::fs::File::create(&file).unwrap());
        let mut w = mcap::WriteOptions::new().compression(None).create(f).unwrap();
        let sid = w.add_schema("homearm::Ping::v1", "homearm-repr-c", b"x").unwrap();
        let ch = w
            .add_channel(sid, "p/tool/ping", "homearm-repr-c", &BTreeMap::new())
            .unwrap();
        let h = mcap::records::MessageHeader {
            channel_id: ch,
            sequence: 0,
            log_time: 1,
            publish_time: 1,
        };
        w.write_to_known_channel(&h, &[0u8; 64]).unwrap();
        w.finish().unwrap();
    }
    let mut bytes = std::fs::read(&file).unwrap();
    // The chunk record (opcode 0x06), then its header: start, end, uncompressed size (u64 each),
    // CRC (u32), compression (u32 length + ""), compressed size (u64); its first inner record's
    // length follows the inner opcode.
    let chunk = bytes.iter().position(|&b| b == 0x06).unwrap();
    let inner = chunk + 1 + 8 + 8 + 8 + 8 + 4 + 4 + 8;
    bytes[inner + 1..inner + 9].copy_from_slice(&(1u64 << 60).to_le_bytes());
    std::fs::write(&file, &bytes).unwrap();
    let e = homearm_cli::recording::read_recording(&file).unwrap_err();
    assert!(e.0.contains("length exceeds limit"), "{}", e.0);
    let out = Command::new(env!("CARGO_BIN_EXE_homearm"))
        .args(["replay", "--service", "sim", file.to_str().unwrap()])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.starts_with("homearm: error: ") && err.contains("corrupt or truncated MCAP"),
        "{err}"
    );
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn fuzz_bad_arguments_exit_2() {
    for (args, says) in [
        (
            &["fuzz", "teapot"][..],
            "unknown fuzz target 'teapot'; accepted: scene,",
        ),
        (
            &["fuzz", "scene", "--iterations", "0"],
            "--iterations must be at least 1",
        ),
    ] {
        let out = Command::new(env!("CARGO_BIN_EXE_homearm"))
            .args(args)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(says), "{args:?}: {err}");
    }
}

/// The watchdog: past the memory limit (here 1 MiB, which any process passes at once) the
/// input being fed is saved and the run ends with exit 1, naming it; the same watchdog ends an
/// input past `--input-limit-ms` (a hang).
#[test]
fn an_input_past_the_memory_limit_is_saved_and_ends_the_run() {
    let d = scratch("watchdog");
    let out = Command::new(env!("CARGO_BIN_EXE_homearm"))
        .args([
            "fuzz",
            "scene",
            "--iterations",
            "100000000",
            "--rss-limit-mb",
            "1",
            "--out",
        ])
        .arg(&d)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("fuzz scene: input") && err.contains("(limit 1 MiB)"),
        "{err}"
    );
    let saved: Vec<_> = std::fs::read_dir(&d)
        .unwrap()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().starts_with("scene-"))
        .collect();
    assert_eq!(saved.len(), 1, "the input is saved");
    std::fs::remove_dir_all(&d).unwrap();
}
