//! The replay contract on a real whole-system recording, as the README shows it: every topic
//! recorded while the system starts, picks the bottle and stops; then each service that ran
//! (sim, perception, grasp-ik, both planner seeds) replays clean with `homearm replay --check`:
//! what its live instances saw, dropped, or were killed before finishing is part of the contract.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, mpsc};
use std::time::Duration;

use homearm_e2e::{Scratch, homearm, pipeline_system, repo, unique_prefix};
use serde_json::Value;

#[test]
fn a_recorded_pick_replays_clean_for_every_service() {
    let prefix = unique_prefix("wholereplay");
    let dir = Scratch::new(&prefix);
    let config = repo().join("config");
    let sys = pipeline_system(&dir.0, &prefix, &config.join("scenes/kitchen_table.toml"));
    let file = dir.0.join("pick.mcap");

    // The recorder subscribes to every topic before the system starts, and stops after it did.
    let stop = Arc::new(AtomicBool::new(false));
    let (ready_tx, ready_rx) = mpsc::channel();
    let recorder = {
        let (stop, file) = (stop.clone(), file.clone());
        let ipc = homearm_runtime::IpcConfig::new(&prefix);
        std::thread::spawn(move || {
            let mut told = false;
            homearm_cli::recording::record(&ipc, &file, &[], |_| {
                if !told {
                    told = ready_tx.send(()).is_ok();
                }
                stop.load(Ordering::Relaxed)
            })
        })
    };
    ready_rx
        .recv_timeout(Duration::from_secs(60))
        .expect("watchdog: the recorder started");
    let cfg = config.to_str().unwrap();
    assert!(homearm(&["up", "--detach", "--system", &sys]).status.success());
    let out = homearm(&["pick", "--system", &sys, "--config", cfg, "--json"]);
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["outcome"], "Success", "{v}");
    assert!(homearm(&["down", "--system", &sys]).status.success());
    stop.store(true, Ordering::Relaxed);
    recorder.join().unwrap().expect("the recording is written");

    let file = file.to_str().unwrap();
    let mut lives_of_members = 0;
    for service in [
        "sim",
        "perception",
        "grasp-ik",
        "planner-straight",
        "planner-wing",
    ] {
        let out = homearm(&[
            "--config",
            cfg,
            "replay",
            file,
            "--service",
            service,
            "--check",
            "--json",
        ]);
        let r: Value = serde_json::from_slice(&out.stdout)
            .unwrap_or_else(|e| panic!("{service}: {e}: {}", String::from_utf8_lossy(&out.stderr)));
        assert_eq!(out.status.code(), Some(0), "{service}: {r}");
        assert_eq!(r["differences"], serde_json::json!([]), "{service}");
        let produced: u64 = r["produced"]
            .as_object()
            .unwrap()
            .values()
            .map(|n| n.as_u64().unwrap())
            .sum();
        assert!(produced > 0, "{service} replayed to nothing: {r}");
        if service.starts_with("planner") {
            lives_of_members += r["lives"].as_u64().unwrap();
        }
    }
    // Each member lived at least once (twice when it lost the race while still working: killed,
    // then restarted).
    assert!(lives_of_members >= 2, "{lives_of_members}");
    // A service that did not run while recording is refused, not compared.
    let out = homearm(&[
        "--config",
        cfg,
        "replay",
        file,
        "--service",
        "planner-birrt",
        "--check",
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("did not run while recording"));
}
