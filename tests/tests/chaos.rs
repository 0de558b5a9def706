//! `homearm bench chaos`: picks with a service `kill -9`ed at a stage, on the test's own system;
//! the report's shape, and no hangs, orphaned processes or files left. Bad arguments: exit 2.

use homearm_e2e::{Scratch, homearm, pipeline_system as system, unique_prefix};
use homearm_test_support::repo;
use serde_json::Value;

#[test]
fn chaos_picks_leave_no_hangs_orphans_or_files_and_report_per_victim() {
    let prefix = unique_prefix("chaos");
    let dir = Scratch::new(&prefix);
    let config = repo().join("config");
    let sys = system(&dir.0, &prefix, &config.join("scenes/kitchen_table.toml"));
    let cfg = config.to_str().unwrap();
    let out = homearm(&[
        "bench",
        "chaos",
        "--system",
        &sys,
        "--config",
        cfg,
        "--picks",
        "2",
        "--seed",
        "5",
        "--victims",
        "sim,perception",
        "--json",
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let v: Value = serde_json::from_slice(&out.stdout).expect("--json is JSON on stdout");
    eprintln!("{v:#}");
    assert_eq!(v["picks"], 2);
    assert_eq!((v["hangs"].as_u64(), v["orphans"].as_u64()), (Some(0), Some(0)));
    assert_eq!(v["files_left"].as_u64(), Some(0));
    for k in ["p50", "max"] {
        assert!(v["whole_again_ms"].get(k).is_some(), "{v}");
    }
    let by = v["by_victim"].as_object().unwrap();
    assert!(
        !by.is_empty() && by.keys().all(|k| k == "sim" || k == "perception"),
        "{v}"
    );
    for b in by.values() {
        for k in [
            "kills",
            "outcomes",
            "whole_again_ms",
            "hangs",
            "next_pick_success",
        ] {
            assert!(b.get(k).is_some(), "{k} missing: {b}");
        }
        assert_eq!(b["hangs"], 0);
    }
    for r in v["runs"].as_array().unwrap() {
        // Every kill that came was followed by the system whole again, and the killed
        // process is gone.
        if let Some(pid) = r["killed_pid"].as_u64() {
            assert!(r["whole_again_ms"].as_f64().is_some(), "{r}");
            assert!(
                !std::path::Path::new(&format!("/proc/{pid}")).exists() || is_zombie(pid),
                "{r}"
            );
        }
        assert!(r["next_pick"].is_string(), "{r}");
    }
    assert_eq!(
        std::fs::read_dir("/dev/shm")
            .unwrap()
            .flatten()
            .filter(|e| e.file_name().to_string_lossy().contains(&prefix))
            .count(),
        0
    );
}

fn is_zombie(pid: u64) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/stat")).is_ok_and(|s| s.contains(") Z "))
}

#[test]
fn chaos_bench_refuses_bad_arguments() {
    for (args, says) in [
        (&["--victims", "nobody"][..], "'nobody' is not a victim"),
        (&["--victims", "sim,sim"][..], "given twice"),
        (&["--picks", "0"][..], "must not be 0"),
    ] {
        let mut all = vec!["bench", "chaos", "--system", "/nonexistent/system.toml"];
        all.extend(args);
        let out = homearm(&all);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(
            err.contains(says) && err.trim().lines().count() == 1,
            "{args:?}: {err}"
        );
    }
}
