//! The planning benchmarks as smoke tests: the Table II grid is reachable, `bench table2 --quick`
//! and `bench triangles` run and print the documented JSON. Times are never asserted.

use std::path::Path;

use homearm_cli::bench_plan::{scene_with_target, table2_grid};
use homearm_cli::plan_cli::{Loaded, Target, parse_start};
use homearm_e2e::homearm;
use homearm_grasp_ik::request::GoalChoice;
use serde_json::Value;

fn config() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../config")
}

#[test]
fn table2_grid_is_documented_and_reachable() {
    let grid = table2_grid(false);
    assert_eq!(grid.len(), 198);
    assert_eq!(table2_grid(true).len(), 40);
    let loaded = Loaded::new(&config()).unwrap();
    let file = config().join("scenes/table2.toml");
    let base = homearm_scene::Scene::load(&file).unwrap();
    let q0 = parse_start(&loaded.robot, "right_arm", "wing").unwrap();
    for (i, xy) in grid.iter().enumerate() {
        let scene = scene_with_target(&base, *xy).unwrap();
        let p = loaded
            .prepare(&scene, &file, &q0, &Target::Object(1), GoalChoice::Natural)
            .unwrap();
        assert!(!p.goals.is_empty(), "pose {i} at {xy:?}: no IK goal");
    }
}

#[test]
fn bench_table2_quick_json() {
    let cfg = config().display().to_string();
    let out = homearm(&["bench", "table2", "--quick", "--json", "--config", &cfg]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["protocol"]["poses"], 40);
    assert_eq!(v["protocol"]["quick"], true);
    let results = v["results"].as_array().unwrap();
    assert_eq!(results.len(), 6, "3 planners x 2 starts");
    for r in results {
        for key in [
            "planner",
            "start",
            "n",
            "success",
            "bins_s",
            "bins_ms",
            "mean_ms",
            "median_ms",
            "p95_ms",
            "max_ms",
            "quality",
        ] {
            assert!(r.get(key).is_some(), "{key} missing in {r}");
        }
        for bin in ["0-1", "1-2", "2-3", "3-5", "5-10"] {
            assert!(r["bins_s"][bin].is_u64(), "bins_s.{bin}");
        }
        for bin in ["10", "25", "50", "100", "250", "1000"] {
            assert!(r["bins_ms"][bin].is_u64(), "bins_ms.{bin}");
        }
        for q in [
            "joint_path_len",
            "ee_path_ratio",
            "max_natural_dev",
            "smoothness",
            "min_clearance_m",
        ] {
            assert!(r["quality"].get(q).is_some(), "quality.{q}");
        }
        // The stage medians: TrajOpt solves QPs, BiRRT searches; both validate.
        let p = &r["profile"];
        for k in [
            "qps",
            "qp_ms",
            "qp_setup_ms",
            "eval_ms",
            "search_ms",
            "validate_ms",
            "timing_ms",
            "other_ms",
        ] {
            assert!(p[k].is_f64(), "profile.{k} in {r}");
        }
        // Every success names the member whose plan came back.
        let winners: u64 = r["winners"]
            .as_object()
            .unwrap()
            .values()
            .map(|v| v.as_u64().unwrap())
            .sum();
        assert_eq!(Some(winners), r["success"].as_u64(), "{r}");
        if r["planner"] == "birrt" {
            assert_eq!(
                r["winners"].as_object().unwrap().keys().collect::<Vec<_>>(),
                ["birrt"],
                "{r}"
            );
        }
        // (A portfolio's stages are those of the member that won each race: either.)
        match r["planner"].as_str().unwrap() {
            "trajopt" => assert!(p["qps"].as_f64().unwrap() >= 1.0, "{p}"),
            "birrt" => assert_eq!(p["qps"].as_f64(), Some(0.0), "{p}"),
            _ => {}
        }
        assert!(p["validate_ms"].as_f64().unwrap() > 0.0, "{p}");
        assert_eq!(r["n"], 40);
        let success = r["success"].as_u64().unwrap();
        match r["planner"].as_str().unwrap() {
            // The optimizer pool and the portfolio plan every pose of the protocol.
            "trajopt" | "portfolio" => assert_eq!(success, 40, "{r}"),
            _ => assert!(success >= 36, "{r}"),
        }
    }
}

#[test]
fn bench_triangles_json() {
    let cfg = config().display().to_string();
    let out = homearm(&[
        "bench",
        "triangles",
        "--poses",
        "2",
        "--triangles",
        "1000,20000",
        "--json",
        "--config",
        &cfg,
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    let points = v["points"].as_array().unwrap();
    assert_eq!(points.len(), 4, "2 sizes x 2 planners");
    for p in points {
        for key in ["triangles", "planner", "median_ms", "success"] {
            assert!(p.get(key).is_some(), "{key} missing in {p}");
        }
        assert_eq!(p["success"], 2, "{p}");
    }
    let bad = homearm(&["bench", "triangles", "--mesh", "voxels", "--config", &cfg]);
    assert_eq!(bad.status.code(), Some(2));
}

#[test]
fn bench_heuristic_quick_json() {
    let cfg = config().display().to_string();
    let out = homearm(&["bench", "heuristic", "--quick", "--json", "--config", &cfg]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    let results = v["results"].as_array().unwrap();
    assert_eq!(results.len(), 4, "2 variants x 2 starts");
    for r in results {
        for key in ["variant", "start", "n", "success", "median_ms"] {
            assert!(r.get(key).is_some(), "{key} missing in {r}");
        }
        if r["variant"] == "with_heuristic" {
            assert_eq!(r["success"], 40, "{r}");
        } else {
            // The asked hand orientation is a cost: how far the plans end from it.
            let e = &r["approach_error_deg"];
            let (median, max) = (e["median"].as_f64().unwrap(), e["max"].as_f64().unwrap());
            assert!((0.0..=180.0).contains(&median) && median <= max, "{r}");
        }
    }
}

/// Output files the benchmarks cannot write are refused before any planning (exit 2, one line,
/// nothing on stdout), not after a long run whose result would be lost.
#[test]
fn unwritable_outputs_are_refused_before_the_run() {
    let cfg = config().display().to_string();
    let dir = std::env::temp_dir().display().to_string();
    for (args, needle) in [
        (
            &[
                "bench",
                "table2",
                "--quick",
                "--plot",
                "/nonexistent-homearm/t.png",
            ][..],
            "does not exist",
        ),
        (
            &["bench", "table2", "--quick", "--plot", "t.jpg"],
            "accepted: a .png file",
        ),
        (&["bench", "table2", "--quick", "--csv", &dir], "is a folder"),
        (
            &["bench", "triangles", "--plot", "/nonexistent-homearm/t.png"],
            "does not exist",
        ),
        (
            &["latency", "transport", "--plot", "/nonexistent-homearm/l.png"],
            "does not exist",
        ),
    ] {
        let mut a = args.to_vec();
        a.extend_from_slice(&["--json", "--config", &cfg]);
        let out = homearm(&a);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(out.stdout.is_empty(), "{args:?}");
        assert!(
            err.contains(needle) && err.trim().lines().count() == 1,
            "{args:?}: {err}"
        );
    }
}

/// `bench table2 --scene`: the grid is in the robot's base frame wherever the scene puts the
/// base; the target stands where asked on whatever surface is under it, or the position is
/// skipped with why; a scene that cannot be read is an error (exit 2).
#[test]
fn table2_on_another_scene_places_the_target_in_the_base_frame() {
    use homearm_cli::bench_plan::scene_with_target_added;
    let text = r#"
name = "moved"
[base_pose]
position = [1.0, 2.0, 0.0]
yaw_deg = 90.0
[[surface]]
name = "table"
kind = "table"
center = [0.4, 2.6]
size = [0.6, 0.8]
height = 0.7
[[object]]
id = 4
label = "can"
kind = "cylinder"
surface = "table"
position = [0.6, 2.55]
radius = 0.033
height = 0.12
"#;
    let file: homearm_scene::SceneFile = toml::from_str(text).unwrap();
    let scene = homearm_scene::Scene::from_file(file, "moved").unwrap();
    let table2 = homearm_scene::Scene::load(&config().join("scenes/table2.toml")).unwrap();
    let template = table2.file.objects.iter().find(|o| o.id == 1).unwrap();
    // The table's centre is 0.6 m ahead of the base (which looks along the scene's +y) and 0.6 m
    // to its left; (0.5, 0.55) of the base frame is (0.45, 2.5) of the scene's.
    let (placed, id) = scene_with_target_added(&scene, template, [0.5, 0.55]).unwrap();
    assert_eq!(id, 5, "the next free id");
    let t = placed.object(id).unwrap();
    let c = t.base_from_object.translation.vector;
    assert!((c.x - 0.5).abs() < 1e-9 && (c.y - 0.55).abs() < 1e-9, "{c:?}");
    assert!((c.z - (0.7 + 0.1)).abs() < 1e-9, "on the table: {c:?}");
    assert_eq!(placed.objects.len(), 2, "the scene's own objects stay");
    let no_table = scene_with_target_added(&scene, template, [0.5, -1.0]).unwrap_err();
    assert!(no_table.contains("position"), "{no_table}");
    let on_the_can = scene_with_target_added(&scene, template, [0.55, 0.4]).unwrap_err();
    assert!(on_the_can.contains("overlaps object 4"), "{on_the_can}");

    let cfg = config().display().to_string();
    let bad = homearm(&[
        "bench",
        "table2",
        "--quick",
        "--scene",
        "/nonexistent/scene.toml",
        "--config",
        &cfg,
    ]);
    assert_eq!(bad.status.code(), Some(2));
    assert!(bad.stdout.is_empty());
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(err.contains("--scene") && err.lines().count() == 1, "{err}");
}

/// `bench qp` on the checked-in subproblems: at least 200, every one solved by Clarabel as
/// TrajOpt runs it, in agreement with Clarabel solved tightly; a file that is not one exits 2.
#[test]
fn bench_qp_on_the_recorded_subproblems() {
    let cfg = config().display().to_string();
    let out = homearm(&["bench", "qp", "--json", "--repeat", "1", "--config", &cfg]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    let n = v["subproblems"].as_u64().unwrap();
    assert!(n >= 200, "{v}");
    let solver = |name: &str| {
        v["solvers"]
            .as_array()
            .unwrap()
            .iter()
            .find(|s| s["solver"] == name)
            .unwrap_or_else(|| panic!("no {name}: {v}"))
            .clone()
    };
    // The cross-check: each solver at its TrajOpt tolerance against Clarabel at 1e-9 on every
    // recorded subproblem; the banded solver within 1e-6 of the objective, its solutions
    // feasible within its tolerance (1e-7 relative to max(1, |b|)).
    let (banded, clarabel) = (solver("banded"), solver("clarabel"));
    for (s, objective) in [(&banded, 1e-6), (&clarabel, 1e-5)] {
        assert_eq!(s["n"].as_u64(), Some(n), "{v}");
        assert!(s["max_rel_objective_diff"].as_f64().unwrap() <= objective, "{v}");
        assert!(s["max_violation"].as_f64().unwrap() < 1e-6, "{v}");
        for k in ["median_us", "p95_us"] {
            assert!(s[k].as_f64().unwrap() > 0.0, "{k}: {v}");
        }
    }
    let not_qps = config().join("scenes/table2.toml");
    let bad = homearm(&[
        "bench",
        "qp",
        "--file",
        not_qps.to_str().unwrap(),
        "--config",
        &cfg,
    ]);
    assert_eq!(bad.status.code(), Some(2));
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(err.contains("table2.toml") && err.lines().count() == 1, "{err}");
    let misuse = homearm(&["bench", "qp", "--quick", "--config", &cfg]);
    assert_eq!(misuse.status.code(), Some(2));
}
