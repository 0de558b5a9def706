//! `homearm tidy` through the real processes: three objects of a small table end in the bin
//! (the ground truth says so), nothing knocked over, no collision fault; the one the left arm
//! takes (the bin is at the robot's right) is relayed to the middle of the table for the right
//! arm. Bad arguments exit 2.

use homearm_test_support::repo;

use homearm_e2e::{Scratch, homearm, pipeline_system as system, unique_prefix};
use serde_json::Value;

#[test]
fn tidy_puts_three_objects_into_the_bin() {
    let prefix = unique_prefix("tidy");
    let dir = Scratch::new(&prefix);
    let config = repo().join("config");
    let sys = system(&dir.0, &prefix, &repo().join("tests/fixtures/tidy_three.toml"));
    let out = homearm(&[
        "tidy",
        "--json",
        "--system",
        &sys,
        "--config",
        config.to_str().unwrap(),
    ]);
    let v: Value = serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&out.stderr)));
    assert_eq!(out.status.code(), Some(0), "{v}");
    assert_eq!(
        v["in_bin"],
        serde_json::json!([1, 2, 3]),
        "the bin holds all three: {v}"
    );
    assert_eq!(v["stopped"], "nothing_left", "{v}");
    assert_eq!(v["collision_faults"], 0, "{v}");
    assert_eq!(v["knocked_over"], serde_json::json!([]), "{v}");
    assert_eq!(v["placed"], 3, "{v}");
    assert_eq!(v["failed"], 0, "{v}");
    let picks = v["picks"].as_array().unwrap();
    assert_eq!(picks.len(), 3 + v["relayed"].as_u64().unwrap() as usize, "{v}");
    for p in picks {
        assert!(p["stages_ms"]["place"].as_f64().is_some(), "{p}");
        if p["outcome"] == "Success" {
            assert_eq!(p["place"]["in_bin"], true, "{p}");
            assert_eq!(p["arm"], "right", "only the right arm reaches the bin: {p}");
        } else {
            assert_eq!(p["outcome"], "Relayed", "{p}");
            assert_eq!(p["arm"], "left", "{p}");
        }
    }
    assert!(v["objects_per_minute"].as_f64().unwrap() > 0.0, "{v}");
}

#[test]
fn tidy_bad_arguments_exit_2() {
    let config = repo().join("config");
    let no_bin = repo().join("config/scenes/table2.toml");
    for args in [
        &["tidy", "--into", "table"][..],
        &["tidy", "--scene", "/nonexistent/scene.toml"],
        &["tidy", "--scene", no_bin.to_str().unwrap()],
        &["tidy", "--deadline-ms", "x"],
        &["tidy", "--bogus"],
        &["bench", "tidy", "--scenes", "0"],
        &["bench", "tidy", "--objects", "0"],
        &["bench", "tidy", "--objects", "31"],
    ] {
        let mut a = vec!["--config", config.to_str().unwrap()];
        a.extend_from_slice(args);
        let out = homearm(&a);
        assert_eq!(
            out.status.code(),
            Some(2),
            "{args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        assert!(out.stdout.is_empty(), "{args:?}");
    }
    let out = homearm(&["--config", config.to_str().unwrap(), "tidy", "--into", "sofa"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("--into 'sofa'") && err.contains("accepted: bin"),
        "{err}"
    );
}

/// `homearm bench tidy` on one small generated scene: the JSON's shape and its sums (never its
/// rates: they depend on the machine).
#[test]
fn bench_tidy_one_small_scene_json() {
    let prefix = unique_prefix("bench-tidy");
    let dir = Scratch::new(&prefix);
    let config = repo().join("config");
    // A system of the pipeline's processes on its own prefix; the bench puts its scene in.
    let sys = system(&dir.0, &prefix, &repo().join("config/scenes/kitchen_table.toml"));
    let out = homearm(&[
        "--config",
        config.to_str().unwrap(),
        "bench",
        "tidy",
        "--scenes",
        "1",
        "--seed",
        "7",
        "--objects",
        "2",
        "--system",
        &sys,
        "--json",
    ]);
    let v: Value = serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&out.stderr)));
    assert!(out.status.success(), "{v}");
    for k in [
        "scenes",
        "objects",
        "graspable",
        "success_rate",
        "objects_per_minute",
        "collisions",
        "knocked_over",
        "runs",
    ] {
        assert!(!v[k].is_null() || k == "success_rate", "{k} missing: {v}");
    }
    assert_eq!(
        (v["scenes"].as_u64(), v["objects"].as_u64()),
        (Some(1), Some(2)),
        "{v}"
    );
    let run = &v["runs"][0];
    assert_eq!(run["scene_seed"], 7, "{v}");
    let graspable = run["graspable"].as_array().unwrap();
    assert_eq!(v["graspable"].as_u64(), Some(graspable.len() as u64), "{v}");
    let binned = graspable
        .iter()
        .filter(|g| run["in_bin"].as_array().unwrap().contains(g))
        .count();
    if !graspable.is_empty() {
        let rate = v["success_rate"].as_f64().unwrap();
        assert!(
            (rate - binned as f64 / graspable.len() as f64).abs() < 1e-9,
            "{v}"
        );
    }
    assert_eq!(
        run["picks"].as_u64(),
        Some(run["outcomes"].as_array().unwrap().len() as u64),
        "{v}"
    );
}
