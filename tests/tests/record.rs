//! Recording a running system: one channel per topic, schemas named by type name, chunked and
//! indexed; the recording reads back with `homearm latency FILE.mcap`, bad recordings exit 2.

use homearm_e2e::{Scratch, homearm, unique_prefix};
use serde_json::Value;

#[test]
fn record_a_running_system_and_read_it_back() {
    let prefix = unique_prefix("rec");
    let dir = Scratch::new(&prefix);
    let system = dir.0.join("system.toml");
    std::fs::write(
        &system,
        format!(
            "[ipc]\nprefix = \"{prefix}\"\n[supervisor]\nstate_dir = \"state\"\n\
             [[process]]\nname = \"talker\"\nbinary = \"homearm-standin\"\nargs = [\"talk\", \"--rate-hz\", \"200\"]\n"
        ),
    )
    .unwrap();
    let system = system.to_str().unwrap();
    let out = homearm(&["up", "--detach", "--system", system]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let file = dir.0.join("rec.mcap");
    let out = homearm(&[
        "record",
        "--system",
        system,
        "--out",
        file.to_str().unwrap(),
        "--duration",
        "0.5",
        "--json",
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let summary: Value = serde_json::from_slice(&out.stdout).unwrap();
    let ping_topic = format!("{prefix}/tool/ping");
    assert!(
        summary["messages"][&ping_topic].as_u64().unwrap() > 10,
        "{summary}"
    );
    assert!(!dir.0.join("rec.mcap.partial").exists());

    // Standard MCAP structure: summary with chunk indexes, statistics, schema named by type.
    let bytes = std::fs::read(&file).unwrap();
    let s = mcap::Summary::read(&bytes).unwrap().expect("a summary section");
    assert!(!s.chunk_indexes.is_empty(), "chunked and indexed");
    assert!(s.stats.as_ref().unwrap().message_count > 10);
    let ch = s
        .channels
        .values()
        .find(|c| c.topic == ping_topic)
        .expect("a channel per topic");
    assert_eq!(ch.schema.as_ref().unwrap().name, "homearm::Ping::v2");
    for m in mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(Result::unwrap)
        .take(5)
    {
        assert!(
            m.log_time >= m.publish_time,
            "log time is the receive time, publish time the stamp"
        );
    }

    let out = homearm(&["latency", file.to_str().unwrap(), "--json"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    let t = &v["topics"][&ping_topic];
    assert!(t["rate_hz"].as_f64().unwrap() > 50.0, "{v}");
    assert!(
        v["hops"]
            .as_array()
            .unwrap()
            .iter()
            .any(|h| h["to"].as_str().unwrap().contains("tool/ping"))
    );

    // Live latency of the running system names the topics the same way.
    let out = homearm(&[
        "latency",
        "live",
        "--system",
        system,
        "--duration",
        "0.3",
        "--json",
    ]);
    assert!(out.status.success());
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(v["topics"][&ping_topic]["messages"].as_u64().unwrap() > 0, "{v}");

    // A truncated recording: exit 2, nothing replayed.
    let trunc = dir.0.join("trunc.mcap");
    std::fs::write(&trunc, &bytes[..bytes.len() / 2]).unwrap();
    let out = homearm(&["latency", trunc.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    assert!(out.stdout.is_empty());
    let out = homearm(&["replay", trunc.to_str().unwrap(), "--service", "nope", "--check"]);
    assert_eq!(out.status.code(), Some(2));
    let out = homearm(&[
        "record",
        "--system",
        system,
        "--out",
        "/tmp/x.mcap",
        "--topics",
        "no_such_topic",
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("no_such_topic"));

    assert!(homearm(&["down", "--system", system]).status.success());
}

#[test]
fn record_then_replay_a_service_byte_for_byte() {
    const PINGS: u64 = 200;
    const INVALID_EVERY: u64 = 7;
    let prefix = unique_prefix("rr");
    let dir = Scratch::new(&prefix);
    let system = dir.0.join("system.toml");
    std::fs::write(
        &system,
        format!(
            "[ipc]\nprefix = \"{prefix}\"\n[supervisor]\nstate_dir = \"state\"\n\
             [[process]]\nname = \"relay\"\nbinary = \"homearm-standin\"\nargs = [\"relay\"]\n"
        ),
    )
    .unwrap();
    let system = system.to_str().unwrap();
    assert!(homearm(&["up", "--detach", "--system", system]).status.success());
    // The relay heartbeats once its ports exist: only then may pings start.
    homearm_e2e::wait_for(
        "the relay heartbeating",
        std::time::Duration::from_secs(20),
        || {
            let v: Value =
                serde_json::from_slice(&homearm(&["status", "--system", system, "--json"]).stdout).ok()?;
            v["services"][0]["last_heartbeat_ms_ago"].as_u64().map(|_| ())
        },
    );

    // Record from before the first ping to the last pong: the talker starts once the recorder
    // is subscribed, and the recording ends when every valid ping has its pong.
    let file = dir.0.join("rr.mcap");
    let ipc = homearm_runtime::IpcConfig::new(&prefix);
    let expected_pongs = PINGS - PINGS / INVALID_EVERY;
    let mut talker: Option<std::process::Child> = None;
    let mut pongs = 0;
    let t0 = std::time::Instant::now();
    let topics = ["tool/ping".to_string(), "tool/pong".to_string()];
    let summary = homearm_cli::recording::record(&ipc, &file, &topics, None, |m| {
        if talker.is_none() {
            talker = Some(
                std::process::Command::new(homearm_e2e::bin_dir().join("homearm-standin"))
                    .args(["talk", "--rate-hz", "400", "--count", &PINGS.to_string()])
                    .args(["--invalid-every", &INVALID_EVERY.to_string()])
                    .env(homearm_runtime::ENV_PREFIX, &prefix)
                    .spawn()
                    .unwrap(),
            );
        }
        if let Some((topic, _)) = m
            && topic.ends_with("tool/pong")
        {
            pongs += 1;
        }
        if t0.elapsed() > std::time::Duration::from_secs(20) {
            panic!("watchdog: {pongs} pongs");
        }
        pongs >= expected_pongs
    })
    .unwrap();
    talker.unwrap().wait().unwrap();
    assert!(homearm(&["down", "--system", system]).status.success());
    assert_eq!(summary.messages[&format!("{prefix}/tool/ping")], PINGS);
    assert_eq!(
        summary.invalid[&format!("{prefix}/tool/ping")],
        PINGS / INVALID_EVERY
    );

    let rec = homearm_cli::recording::read_recording(&file).unwrap();
    let report = homearm_cli::replay::replay(&mut homearm_e2e::RelayReplay::new(), &rec, true).unwrap();
    assert_eq!(report.inputs, PINGS);
    assert_eq!(report.produced["tool/pong"], expected_pongs);
    assert_eq!(report.differences, Vec::<String>::new(), "byte for byte");
}

/// Recording past the file-size limit (`prlimit --fsize`: EFBIG, as a full disk gives ENOSPC):
/// exit 1 with one line saying so, the summary of what was recorded on stdout, and the file a
/// complete MCAP (summary and all) of the messages that fit, which `homearm latency` reads.
#[test]
fn a_recording_that_runs_out_of_space_keeps_what_fit() {
    let prefix = unique_prefix("recfull");
    let dir = Scratch::new(&prefix);
    let system = dir.0.join("system.toml");
    let config = homearm_test_support::repo().join("config");
    std::fs::write(
        &system,
        format!(
            "[ipc]\nprefix = \"{prefix}\"\n[supervisor]\nstate_dir = \"state\"\n\
             [[process]]\nname = \"sim\"\nbinary = \"homearm-sim\"\nargs = [\"--config\", {:?}]\n",
            config.display().to_string()
        ),
    )
    .unwrap();
    let system = system.to_str().unwrap();
    assert!(homearm(&["up", "--detach", "--system", system]).status.success());
    let file = dir.0.join("full.mcap");
    const LIMIT: u64 = 24 << 20;
    let out = std::process::Command::new("prlimit")
        .arg(format!("--fsize={LIMIT}"))
        .arg("--")
        .arg(homearm_e2e::bin_dir().join("homearm"))
        .args(["record", "--system", system, "--out", file.to_str().unwrap()])
        .args([
            "--topics",
            "sim/depth_frame,sim/joint_state",
            "--duration",
            "60",
            "--json",
        ])
        .output()
        .expect("prlimit (util-linux) runs");
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    let last = err.trim().lines().last().unwrap_or("");
    assert!(
        last.contains("out of space") && last.contains("the file is complete"),
        "{err}"
    );
    let summary: Value = serde_json::from_slice(&out.stdout).expect("the summary as JSON");
    let recorded: u64 = summary["messages"]
        .as_object()
        .unwrap()
        .values()
        .map(|n| n.as_u64().unwrap())
        .sum();
    assert!(recorded > 100, "{summary}");

    let bytes = std::fs::read(&file).unwrap();
    assert!(bytes.len() as u64 <= LIMIT, "{} bytes", bytes.len());
    let s = mcap::Summary::read(&bytes)
        .unwrap()
        .expect("finished with its summary");
    assert_eq!(s.stats.unwrap().message_count, recorded);
    assert!(!dir.0.join("full.mcap.partial").exists());
    let out = homearm(&["latency", file.to_str().unwrap(), "--json"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(homearm(&["down", "--system", system]).status.success());
}
