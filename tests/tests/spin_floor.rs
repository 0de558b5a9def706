//! `homearm latency spin`: the machine's floor under a 1 kHz loop's missed periods. Its JSON shape
//! and consistency (never its numbers, which belong to the machine), and its bad arguments.

use homearm_e2e::homearm;
use serde_json::Value;

#[test]
fn spin_reports_the_gaps_of_a_spinning_thread() {
    let out = homearm(&["latency", "spin", "--duration", "0.3", "--cpu", "0", "--json"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: Value = serde_json::from_slice(&out.stdout).expect("JSON on stdout, nothing else");
    let u = |k: &str| v[k].as_u64().unwrap_or_else(|| panic!("{k} in {v}"));
    let f = |k: &str| v[k].as_f64().unwrap_or_else(|| panic!("{k} in {v}"));
    assert!(v["realtime"].is_boolean());
    assert_eq!(v["cpu"], 0);
    assert!(f("spinning_s") >= 0.3, "{v}");
    assert!(u("clock_reads") > 0);
    assert!(u("gaps_over_500us") <= u("gaps_over_100us"));
    assert!(f("max_gap_us") > 0.0);
    // Gaps over 100 us add up to at least 100 us each, and to no more than the time spun.
    assert!(f("lost_ms") >= u("gaps_over_100us") as f64 * 0.1 - 1e-9);
    assert!(f("lost_ms") <= f("spinning_s") * 1e3);
}

#[test]
fn bad_spin_arguments_exit_2() {
    for args in [
        &["latency", "spin", "--duration", "0"][..],
        &["latency", "spin", "--duration", "nan"],
        &["latency", "spin", "--duration", "7200"],
        &["latency", "spin", "--cpu", "4096"],
        &["latency", "spin", "--cpu", "first"],
    ] {
        let out = homearm(args);
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        assert!(out.stdout.is_empty(), "{args:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            err.contains("--duration") || err.contains("--cpu") || err.contains("first"),
            "{args:?}: {err}"
        );
    }
}
