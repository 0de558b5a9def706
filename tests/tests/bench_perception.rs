//! `homearm bench perception` as a user runs it: the JSON's shape and the found rate on a small
//! run (never its times), and bad arguments.

use homearm_e2e::homearm;
use serde_json::Value;

#[test]
fn bench_perception_small_run_json() {
    let out = homearm(&["bench", "perception", "--scenes", "2", "--frames", "2", "--json"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: Value = serde_json::from_slice(&out.stdout).expect("JSON only on stdout");
    for k in [
        "frames",
        "median_ms",
        "p99_ms",
        "objects",
        "found_rate",
        "center_err_mm_median",
        "radius_err_mm_median",
        "false_positives",
    ] {
        assert!(!v[k].is_null(), "{k} missing: {v}");
    }
    assert_eq!(v["frames"], 4);
    assert!(v["objects"].as_u64().unwrap() > 0);
    assert!(v["found_rate"].as_f64().unwrap() >= 0.9, "{v}");
    assert!(v["center_err_mm_median"].as_f64().unwrap() < 10.0, "{v}");
}

#[test]
fn bench_perception_bad_arguments() {
    for args in [
        &["--scenes", "0"][..],
        &["--frames", "0"],
        &["--objects", "0"],
        &["--seed", "x"],
    ] {
        let mut a = vec!["bench", "perception"];
        a.extend_from_slice(args);
        let out = homearm(&a);
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        assert!(out.stdout.is_empty());
        assert!(!out.stderr.is_empty());
    }
}
