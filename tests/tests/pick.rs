//! `homearm pick` through the real processes (sim, perception, grasp-ik, the planner pool): the
//! default pick lifts the bottle in the sim's ground truth; failures (a missing label, an
//! unreachable object) say which, return the arm to ready and leave the system running; bad
//! arguments exit 2.

use homearm_test_support::repo;
use std::time::Duration;

use homearm_e2e::{Scratch, homearm, pipeline_system as system, unique_prefix, wait_for};
use serde_json::Value;

const WATCHDOG: Duration = Duration::from_secs(60);

/// Generated scene `seed` of 10 objects (as `homearm bench pick` makes them), written by
/// `homearm scene generate` into a scratch folder (kept while the first value lives).
fn generated_scene(tag: &str, seed: u64) -> (Scratch, std::path::PathBuf) {
    let dir = Scratch::new(&unique_prefix(tag));
    let scene = dir.0.join(format!("scene{seed}.toml"));
    let out = homearm(&[
        "scene",
        "generate",
        "--seed",
        &seed.to_string(),
        "--objects",
        "10",
        "--bin",
        "false",
        "--out",
        scene.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    (dir, scene)
}

fn pick(args: &[&str]) -> (Option<i32>, Value) {
    let mut a = vec!["pick", "--json"];
    a.extend_from_slice(args);
    let out = homearm(&a);
    let v = serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&out.stderr)));
    (out.status.code(), v)
}

/// `homearm pick ARGS` on `scene` (a path under the repository, or absolute) with no system running: it
/// must succeed and lift the object in the ground truth; its JSON.
fn lifts(tag: &str, scene: &str, args: &[&str]) -> Value {
    let prefix = unique_prefix(tag);
    let dir = Scratch::new(&prefix);
    let config = repo().join("config");
    let sys = system(&dir.0, &prefix, &repo().join(scene));
    let mut a = vec!["--system", &sys, "--config", config.to_str().unwrap()];
    a.extend_from_slice(args);
    let (code, v) = pick(&a);
    assert_eq!((code, v["outcome"].as_str()), (Some(0), Some("Success")), "{v}");
    assert!(
        v["lifted_m"].as_f64().unwrap() >= 0.08,
        "lifted in the ground truth: {v}"
    );
    v
}

#[test]
fn pick_lifts_the_bottle_through_the_processes() {
    let prefix = unique_prefix("pick");
    let dir = Scratch::new(&prefix);
    let config = repo().join("config");
    let sys = system(&dir.0, &prefix, &config.join("scenes/kitchen_table.toml"));
    // No system runs: pick starts it, and stops it after.
    let (code, v) = pick(&["--system", &sys, "--config", config.to_str().unwrap()]);
    assert_eq!(code, Some(0), "{v}");
    assert_eq!(v["outcome"], "Success", "{v}");
    assert_eq!(v["object"]["label"], "bottle", "{v}");
    assert_eq!(v["arm"], "right", "the right arm is tried first: {v}");
    assert_eq!(
        v["torso"], false,
        "the waist stays upright where the arm reaches: {v}"
    );
    let lifted = v["lifted_m"].as_f64().unwrap();
    assert!(lifted >= 0.08, "lifted {lifted} m in the ground truth");
    for s in [
        "perceive",
        "grasp_ik",
        "plan",
        "kill_losers",
        "execute",
        "approach",
        "grasp",
        "lift",
    ] {
        assert!(v["stages_ms"][s].as_f64().is_some(), "{s} missing: {v}");
    }
    let out = homearm(&["status", "--system", &sys, "--json"]);
    let st: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(
        st["services"]
            .as_array()
            .is_none_or(|s| s.iter().all(|x| x["alive"] != true)),
        "stopped after: {st}"
    );
}

/// `--place-at`: the bottle is carried (planned with it in the hand) and set down on a free
/// spot of the kitchen table; the ground truth has it resting there upright, and nothing else
/// moved. The trace replays to the same decisions.
#[test]
fn pick_places_the_bottle_on_a_free_spot() {
    let dir = Scratch::new(&unique_prefix("place-trace"));
    let trace = dir.0.join("place.mcap");
    let v = lifts(
        "place",
        "config/scenes/kitchen_table.toml",
        &[
            "--place-at",
            "0.50,-0.08,0.74",
            "--record",
            trace.to_str().unwrap(),
        ],
    );
    assert_eq!(v["object"]["label"], "bottle", "{v}");
    let place = &v["place"];
    assert!(place["off_m"].as_f64().unwrap() <= 0.02, "rests on the spot: {v}");
    assert!(place["tilt_deg"].as_f64().unwrap() <= 11.0, "upright: {v}");
    assert!(v["stages_ms"]["place"].as_f64().is_some(), "{v}");
    assert_eq!(v["returned_to_ready"], true, "{v}");
    assert_eq!(v["collision_faults"], 0, "{v}");
    assert_eq!(v["disturbed_objects"], serde_json::json!([]), "{v}");
    let config = repo().join("config");
    let out = homearm(&[
        "--config",
        config.to_str().unwrap(),
        "replay",
        trace.to_str().unwrap(),
        "--service",
        "pick",
        "--check",
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
}

/// `--place-on table`: a free spot of the table the camera saw clear, the nearest to where the
/// bottle is carried from; it rests there upright.
#[test]
fn pick_places_the_bottle_on_a_free_spot_of_the_table() {
    let v = lifts(
        "place-on",
        "config/scenes/kitchen_table.toml",
        &["--place-on", "table"],
    );
    let place = &v["place"];
    let spot: Vec<f64> = serde_json::from_value(place["spot"].clone()).unwrap();
    assert!((spot[2] - 0.74).abs() < 1e-9, "on the table's top: {v}");
    assert!(place["off_m"].as_f64().unwrap() <= 0.02, "rests on the spot: {v}");
    assert!(place["tilt_deg"].as_f64().unwrap() <= 11.0, "upright: {v}");
    assert_eq!(v["collision_faults"], 0, "{v}");
    assert_eq!(v["disturbed_objects"], serde_json::json!([]), "{v}");
}

/// `--place-into bin`: the bottle is carried to over the kitchen table's bin and dropped in; the
/// ground truth has it inside the bin's walls, below its rim, and nothing hit or moved.
#[test]
fn pick_drops_the_bottle_into_the_bin() {
    let v = lifts(
        "place-into",
        "config/scenes/kitchen_table.toml",
        &["--place-into", "bin"],
    );
    let place = &v["place"];
    assert_eq!(place["in_bin"], true, "{v}");
    let rest: Vec<f64> = serde_json::from_value(place["rest_position"].clone()).unwrap();
    assert!(rest[2] < 0.6, "below the rim: {v}");
    assert!(
        (0.05..0.31).contains(&rest[0]) && (-0.70..-0.40).contains(&rest[1]),
        "within the bin's footprint: {v}"
    );
    assert_eq!(v["collision_faults"], 0, "{v}");
    assert_eq!(v["disturbed_objects"], serde_json::json!([]), "{v}");
}

/// An object only the left arm reaches is picked with the left arm (the right is tried first),
/// and the right arm's own configuration is what the left arm's plan avoids.
#[test]
fn pick_uses_the_left_arm_where_the_right_reaches_no_grasp() {
    let v = lifts("pickleft", "tests/fixtures/left_cup.toml", &[]);
    assert_eq!(v["arm"], "left", "{v}");
    assert_eq!(v["object"]["label"], "cup", "{v}");
    assert!(
        v["detail"].as_str().unwrap().is_empty(),
        "a success has no failure detail: {v}"
    );
}

/// Picks one after another on a running system: the second starts with the arm up where the
/// first lifted the bottle, fails (a missing label), and takes the arm back to ready from there
/// (backing off the bottle it lets go of, then a planned move); the arm is at ready after it.
#[test]
fn a_failure_away_from_ready_plans_the_arm_back() {
    use homearm_ipc_types::Source;
    use homearm_ipc_types::sim::JointState;
    use homearm_runtime::{IpcConfig, Runtime};
    let prefix = unique_prefix("pickback");
    let dir = Scratch::new(&prefix);
    let config = repo().join("config");
    let cfg = config.to_str().unwrap();
    let sys = system(&dir.0, &prefix, &config.join("scenes/kitchen_table.toml"));
    assert!(
        homearm(&["up", "--detach", "--system", &sys, "--config", cfg])
            .status
            .success()
    );
    let (code, v) = pick(&["--system", &sys, "--config", cfg]);
    assert_eq!((code, v["outcome"].as_str()), (Some(0), Some("Success")), "{v}");
    let robot = homearm_urdf::Robot::from_settings(&config.join("robot.toml")).unwrap();
    let arm = robot.group("right_arm").unwrap();
    let wing = robot.named_config("right_arm", "wing").unwrap();
    let rt = Runtime::new(&IpcConfig::new(&prefix), "pick-test", Source::Tool, 0).unwrap();
    let states = rt.subscriber::<JointState>(&rt.names.joint_state()).unwrap();
    let at_wing = || {
        let s = wait_for("a joint state", WATCHDOG, || states.latest().unwrap());
        let q = arm.gather(&s.position[..s.len as usize]);
        q.iter().zip(wing).all(|(a, b)| (a - b).abs() < 0.02)
    };
    assert!(!at_wing(), "the arm is up where it lifted the bottle");
    let (code, v) = pick(&["--system", &sys, "--config", cfg, "--object", "teapot"]);
    assert_eq!(
        (code, v["outcome"].as_str()),
        (Some(1), Some("ObjectNotFound")),
        "{v}"
    );
    assert_eq!(v["returned_to_ready"], true, "{v}");
    assert!(at_wing(), "back at ready");
    drop((states, rt));
    assert!(homearm(&["down", "--system", &sys]).status.success());
}

/// The kitchen can stands beyond where either arm alone can follow the final approach: the
/// right arm picks it with the waist bending.
#[test]
fn pick_bends_the_waist_to_reach_the_kitchen_can() {
    let v = lifts(
        "picktorso",
        "config/scenes/kitchen_table.toml",
        &["--object", "can"],
    );
    assert_eq!(
        (v["arm"].as_str(), v["torso"].as_bool()),
        (Some("right"), Some(true)),
        "{v}"
    );
}

/// A box picked by its label: grasp-ik's box grasps (toward an end face, the fingers across
/// the narrow side) and the palm approach to the end face lift it.
#[test]
fn pick_lifts_a_box_by_label() {
    let v = lifts("pickbox", "tests/fixtures/tea_box.toml", &["--object", "tea_box"]);
    assert_eq!(v["object"]["kind"], "box", "{v}");
}

/// The kitchen cereal box: 7 cm across (the open fingers' V only just passes its end face, so
/// the grasp stays shallower than for a narrow box), 0.8 m out (the waist bends) and taller than
/// the sensor's minimum range lets perception see.
#[test]
fn pick_lifts_the_wide_cereal_box_with_the_waist() {
    let v = lifts(
        "pickcereal",
        "config/scenes/kitchen_table.toml",
        &["--object", "cereal_box"],
    );
    assert_eq!(
        (
            v["object"]["kind"].as_str(),
            v["arm"].as_str(),
            v["torso"].as_bool()
        ),
        (Some("box"), Some("right"), Some(true)),
        "{v}"
    );
}

/// Generated scene 213: the only cylinder the camera sees is a cup 0.78 m out and 11 cm tall,
/// which no horizontal approach reaches, even with the waist; grasp-ik's second try, the
/// approach tilted down 20 degrees, does, and the tilted palm approach and the lift follow.
#[test]
fn pick_reaches_a_far_low_cup_with_a_tilted_approach() {
    let (_dir, scene) = generated_scene("picktiltscene", 213);
    let v = lifts("picktilt", scene.to_str().unwrap(), &[]);
    assert_eq!(
        (
            v["object"]["label"].as_str(),
            v["arm"].as_str(),
            v["torso"].as_bool()
        ),
        (Some("cup"), Some("right"), Some(true)),
        "{v}"
    );
}

#[test]
fn pick_failures_say_why_and_leave_the_system_running() {
    let prefix = unique_prefix("pickfail");
    let dir = Scratch::new(&prefix);
    let config = repo().join("config");
    let far = repo().join("tests/fixtures/far_bottle.toml");
    let sys = system(&dir.0, &prefix, &far);
    let cfg = config.to_str().unwrap();
    assert!(
        homearm(&["up", "--detach", "--system", &sys, "--config", cfg])
            .status
            .success()
    );
    let alive = || {
        let out = homearm(&["status", "--system", &sys, "--json"]);
        let st: Value = serde_json::from_slice(&out.stdout).ok()?;
        let s = st["services"].as_array()?.clone();
        (s.len() == 5 && s.iter().all(|x| x["alive"] == true)).then_some(())
    };
    wait_for("the system alive", WATCHDOG, alive);
    let (code, v) = pick(&["--system", &sys, "--config", cfg, "--object", "teapot"]);
    assert_eq!(
        (code, v["outcome"].as_str()),
        (Some(1), Some("ObjectNotFound")),
        "{v}"
    );
    assert!(
        v["detail"].as_str().unwrap().contains("bottle"),
        "names what it saw: {v}"
    );
    assert_eq!(v["returned_to_ready"], true);
    let (code, v) = pick(&["--system", &sys, "--config", cfg]);
    assert_eq!(
        (code, v["outcome"].as_str()),
        (Some(1), Some("NoReachableGrasp")),
        "{v}"
    );
    assert_eq!(v["object"]["label"], "bottle");
    assert_eq!(v["returned_to_ready"], true);
    let detail = v["detail"].as_str().unwrap();
    assert!(
        detail.contains("right arm") && detail.contains("left arm"),
        "both arms tried: {v}"
    );
    assert!(
        detail.contains("no collision-free IK solution"),
        "says why in words: {v}"
    );
    // With --arm, only that arm.
    let (code, v) = pick(&["--system", &sys, "--config", cfg, "--arm", "left"]);
    assert_eq!((code, v["arm"].as_str()), (Some(1), Some("left")), "{v}");
    assert!(!v["detail"].as_str().unwrap().contains("right arm"), "{v}");
    wait_for("the system still alive", WATCHDOG, alive);
    // A scene cannot be given to a running system.
    let out = homearm(&[
        "pick",
        "--system",
        &sys,
        "--config",
        cfg,
        "--scene",
        far.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(homearm(&["down", "--system", &sys]).status.success());
}

#[test]
fn pick_bad_arguments_exit_2() {
    for args in [
        &["pick", "--object", ""][..],
        &["pick", "--arm", "middle"],
        &["pick", "--deadline-ms", "0"],
        &["pick", "--scene", "/nonexistent/scene.toml"],
        &["pick", "--bogus"],
        &["pick", "--record", "/nonexistent/trace.mcap"],
        &["pick", "--record", "trace.txt"],
        &["pick", "--place-at", "0.5,-0.1"],
        &["pick", "--place-at", "0.5,x,0.74"],
        &["pick", "--place-at", "0.5,-0.1,0.74,1"],
        &["pick", "--place-at", "0.5,nan,0.74"],
        &["pick", "--place-on", "shelf"],
        &["pick", "--place-on", "table", "--place-at", "0.5,-0.1,0.74"],
        &["pick", "--place-into", "table"],
        &["pick", "--place-into", "bin", "--place-on", "table"],
        &["bench", "pick", "--scenes", "0"],
        &["bench", "pick", "--objects", "0"],
        &["bench", "pick", "--object", "teapot"],
    ] {
        let out = homearm(args);
        assert_eq!(
            out.status.code(),
            Some(2),
            "{args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        assert!(out.stdout.is_empty(), "{args:?}");
    }
    // A recording that is no pick trace is refused for the pick's replay, naming why.
    let config = repo().join("config");
    for (golden, why) in [
        ("sim", "not a pick trace"),
        ("grasp-ik", "did not run while recording"),
    ] {
        let file = repo().join(format!("tests/golden/{golden}.mcap"));
        let out = homearm(&[
            "--config",
            config.to_str().unwrap(),
            "replay",
            file.to_str().unwrap(),
            "--service",
            "pick",
            "--check",
        ]);
        assert_eq!(out.status.code(), Some(2), "{golden}");
        assert!(
            String::from_utf8_lossy(&out.stderr).contains(why),
            "{golden}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
}

/// `bench pick --object LABEL` picks by label and skips the generated scenes without such an
/// object (scene 4 holds no tea box): no system is started for them, and the rate is over none.
#[test]
fn bench_pick_by_label_skips_scenes_without_it() {
    let prefix = unique_prefix("bench-pick-skip");
    let dir = Scratch::new(&prefix);
    let sys = system(&dir.0, &prefix, &repo().join("config/scenes/kitchen_table.toml"));
    let out = homearm(&[
        "bench", "pick", "--system", &sys, "--scenes", "1", "--seed", "4", "--object", "tea_box", "--json",
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    let scene = homearm_scene::generate(4, 10).unwrap();
    assert!(scene.objects.iter().all(|o| o.label != "tea_box"));
    assert_eq!(v["skipped_seeds"], serde_json::json!([4]), "{v}");
    assert_eq!(
        (v["picks"].as_u64(), v["object"].as_str()),
        (Some(0), Some("tea_box")),
        "{v}"
    );
    assert!(
        v["success_rate"].is_null() && v["runs"].as_array().unwrap().is_empty(),
        "{v}"
    );
}

/// Generated scene 7's tea box (6.4 x 5.8 cm, 0.69 m out, 6.5 cm tall) has no reachable grasp
/// through its end faces; through a long face (the fingers across its 6.4 cm side) it has, and
/// the pick lifts it that way.
#[test]
fn pick_lifts_a_tea_box_through_a_long_face() {
    let (_dir, scene) = generated_scene("picktea", 7);
    let truth = homearm_scene::generate(7, 10).unwrap();
    let tea: Vec<_> = truth.objects.iter().filter(|o| o.label == "tea_box").collect();
    assert_eq!(tea.len(), 1);
    let v = lifts("picktea", scene.to_str().unwrap(), &["--object", "tea_box"]);
    assert_eq!(v["object"]["label"].as_str(), Some("tea_box"), "{v}");
    let z: Vec<f64> = serde_json::from_value(v["approach_axis"].clone()).unwrap();
    let horizontal = nalgebra::Vector3::new(z[0], z[1], 0.0).normalize();
    // The long side is the box's x (its size is given long side first).
    let t = tea[0];
    assert!(t.dimensions[0] > t.dimensions[1]);
    let long = t.base_from_object.rotation * nalgebra::Vector3::x();
    assert!(
        horizontal.dot(&long).abs() < 30f64.to_radians().sin(),
        "approach {z:?}, the box's long side {long:?}: {v}"
    );
}

/// Generated scene 223: the graspable cylinder nearest the right shoulder, a 4.6 cm-radius jar,
/// is reachable only with the approach tilted 40 degrees (grasp-ik's second tilted try), and
/// such a steep grasp of it missed; pick asks for the other candidates first and takes the cup
/// with the left arm's horizontal approach.
#[test]
#[ignore = "physics (issue 22): with goals backed off to keep the open hand clear of the target, scene 223's jar has a gentle left-arm grasp, and its palm approach ends in a collision fault"]
fn pick_prefers_a_gentle_grasp_of_another_object_to_a_steep_one() {
    let (_dir, scene) = generated_scene("picksteep", 223);
    let v = lifts("picksteep", scene.to_str().unwrap(), &[]);
    assert_eq!(
        (v["object"]["label"].as_str(), v["arm"].as_str()),
        (Some("cup"), Some("left")),
        "{v}"
    );
    let z: Vec<f64> = serde_json::from_value(v["approach_axis"].clone()).unwrap();
    assert!(z[2].abs() < 0.05, "a horizontal approach: {z:?}");
}

/// `kill -9` of the sim while it executes a pick's move: the supervisor starts a new sim, and
/// the pick ends as HardwareRestarted (seen from the new sim's first message, not at the
/// trajectory's timeout), back at ready on the new sim; the next pick lifts.
#[test]
fn a_sim_killed_mid_trajectory_ends_the_pick_as_hardware_restarted() {
    use homearm_ipc_types::sim::{ExecutionState, TrajectoryStatus};
    use homearm_runtime::{IpcConfig, Runtime};
    let prefix = unique_prefix("pickrestart");
    let dir = Scratch::new(&prefix);
    let config = repo().join("config");
    let sys = system(&dir.0, &prefix, &config.join("scenes/kitchen_table.toml"));
    let cfg = config.to_str().unwrap();
    assert!(
        homearm(&["up", "--detach", "--system", &sys, "--config", cfg])
            .status
            .success()
    );
    let sim_pid = || {
        let out = homearm(&["status", "--system", &sys, "--json"]);
        let st: Value = serde_json::from_slice(&out.stdout).ok()?;
        let s = st["services"].as_array()?.clone();
        let all = s.len() == 5 && s.iter().all(|x| x["alive"] == true);
        let sim = s.iter().find(|x| x["name"] == "sim")?["pid"].as_u64()?;
        all.then_some(sim as i32)
    };
    let before = wait_for("the system alive", WATCHDOG, sim_pid);
    let rt = Runtime::new(
        &IpcConfig::new(&prefix),
        "restart-watch",
        homearm_ipc_types::Source::Tool,
        0,
    )
    .unwrap();
    let status = rt
        .subscriber::<TrajectoryStatus>(&rt.names.trajectory_status())
        .unwrap();
    let picking = std::process::Command::new(homearm_e2e::bin_dir().join("homearm"))
        .args(["pick", "--json", "--system", &sys, "--config", cfg])
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    wait_for("a move executing", WATCHDOG, || {
        let _ = rt.node().wait(Duration::from_millis(5));
        let mut executing = false;
        status
            .receive(|s| executing |= s.state == ExecutionState::Executing as u32)
            .unwrap();
        executing.then_some(())
    });
    // SAFETY: kill(2) of the sim this test's system started.
    assert_eq!(unsafe { libc::kill(before, libc::SIGKILL) }, 0);
    let killed = std::time::Instant::now();
    drop((status, rt));
    let out = picking.wait_with_output().unwrap();
    eprintln!(
        "the pick ended {:.0} ms after the kill",
        killed.elapsed().as_secs_f64() * 1e3
    );
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(
        (out.status.code(), v["outcome"].as_str()),
        (Some(1), Some("HardwareRestarted")),
        "{v}"
    );
    eprintln!("after the kill: {v}");
    assert!(
        v["detail"].as_str().unwrap().starts_with("the sim restarted"),
        "{v}"
    );
    assert_eq!(v["returned_to_ready"], true, "{v}");
    let after = wait_for("a new sim", WATCHDOG, sim_pid);
    assert_ne!(after, before);
    let (code, v) = pick(&["--system", &sys, "--config", cfg]);
    assert_eq!((code, v["outcome"].as_str()), (Some(0), Some("Success")), "{v}");
    assert!(homearm(&["down", "--system", &sys]).status.success());
}
