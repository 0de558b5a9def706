//! `homearm bench sim` as a user runs it: the JSON's shape on a one-scene run (never its times:
//! only that each mode timed the same steps and its quantiles are ordered), and bad arguments.

use homearm_e2e::homearm;
use serde_json::Value;

#[test]
fn bench_sim_one_scene_json() {
    let out = homearm(&["bench", "sim", "--scenes", "1", "--seed", "101", "--json"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: Value = serde_json::from_slice(&out.stdout).expect("JSON only on stdout");
    assert_eq!(v["scenes"], 1);
    assert_eq!(v["scenes_without_goal"], 0, "{v}");
    let modes = v["modes"].as_array().expect("modes");
    assert_eq!(modes.len(), 2);
    assert_eq!(modes[0]["physics"], true);
    assert_eq!(modes[1]["physics"], false);
    for m in modes {
        let q = |k: &str| m[k].as_f64().unwrap_or_else(|| panic!("{k} missing: {m}"));
        assert!(q("p50_us") <= q("p99_us") && q("p99_us") <= q("max_us"), "{m}");
        assert!(q("worst_scene_p99_us") >= q("p99_us") - 1e-9, "{m}");
        assert!(!m["held"].is_null() && !m["collision_faults"].is_null(), "{m}");
        // The script: 0.5 s at rest, then moves and waits of 7.4 s in all.
        assert_eq!(m["steps"], 7900, "{m}");
    }
}

#[test]
fn bench_sim_bad_arguments() {
    for args in [&["--scenes", "0"][..], &["--objects", "0"], &["--seed", "x"]] {
        let mut a = vec!["bench", "sim"];
        a.extend_from_slice(args);
        let out = homearm(&a);
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        assert!(out.stdout.is_empty());
        assert!(!out.stderr.is_empty());
    }
}
