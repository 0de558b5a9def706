//! The planner pool through real processes: a plan request raced by the seed processes, the
//! losers killed and gone, the pool refilled; and `homearm plan`'s bad arguments.

use homearm_test_support::repo;
use std::path::Path;
use std::time::Duration;

use homearm_e2e::{Scratch, homearm, unique_prefix, wait_for};
use serde_json::Value;

const WATCHDOG: Duration = Duration::from_secs(60);

fn status(system: &str) -> Value {
    let out = homearm(&["status", "--system", system, "--json"]);
    serde_json::from_slice(&out.stdout).unwrap()
}

/// Whether the pool has its `n` members alive, each with its warm spare waiting (the steady
/// state: no spare loading beside the race).
fn all_alive(system: &str, n: usize) -> bool {
    let s = status(system);
    let services = s["services"].as_array().cloned().unwrap_or_default();
    services.len() == n
        && services
            .iter()
            .all(|v| v["alive"] == true && v["spare_ready"] == true)
}

/// Each service's pid, by name.
fn member_pids(system: &str) -> std::collections::BTreeMap<String, u64> {
    status(system)["services"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| {
            (
                v["name"].as_str().unwrap().to_string(),
                v["pid"].as_u64().unwrap(),
            )
        })
        .collect()
}

fn plan(system: &str, config: &str) -> Value {
    plan_with(system, config, &["--start", "wing"])
}

/// `homearm plan --system S --config C --object 1 ARGS --json` through the pool: its JSON, the
/// exit code checked against the outcome.
fn plan_with(system: &str, config: &str, args: &[&str]) -> Value {
    let mut all = vec![
        "plan", "--system", system, "--config", config, "--object", "1", "--json",
    ];
    all.extend(args);
    let out = homearm(&all);
    let v: Value = serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&out.stderr)));
    assert_eq!(
        out.status.code(),
        Some(if v["outcome"] == "Success" { 0 } else { 1 })
    );
    v
}

#[test]
fn pool_race_kills_losers_and_refills() {
    let prefix = unique_prefix("pool");
    let dir = Scratch::new(&prefix);
    let system = dir.0.join("system.toml");
    let config = repo().join("config").display().to_string();
    std::fs::write(
        &system,
        format!(
            "[ipc]\nprefix = \"{prefix}\"\n[supervisor]\nstate_dir = \"state\"\n\
             [[process]]\nname = \"planner\"\nbinary = \"homearm-planner\"\nargs = [\"--config\", {config:?}]\n\
             seeds = [\"straight\", \"wing\", \"hang\", \"over\", \"birrt\"]\n"
        ),
    )
    .unwrap();
    let system = system.to_str().unwrap();
    assert!(homearm(&["up", "--detach", "--system", system]).status.success());
    wait_for("the pool alive", WATCHDOG, || all_alive(system, 5).then_some(()));
    for round in 0..2 {
        let before = member_pids(system);
        let v = plan(system, &config);
        assert_eq!(v["outcome"], "Success", "round {round}: {v}");
        assert_eq!(v["mode"], "pool");
        assert_eq!(v["planner"], "trajopt");
        assert_eq!(v["checks"]["valid"], true);
        let points = v["trajectory"]["points"].as_array().unwrap();
        assert!(points.len() >= 2);
        // Every TrajOpt member either answered or was killed; only TrajOpt members are killed,
        // never the winner; BiRRT (which does not answer TrajOpt requests) is left alone.
        let killed: Vec<u64> = v["killed_pids"]
            .as_array()
            .unwrap()
            .iter()
            .map(|p| p.as_u64().unwrap())
            .collect();
        let answered: Vec<&str> = v["members"]
            .as_array()
            .unwrap()
            .iter()
            .map(|m| m["seed"].as_str().unwrap())
            .collect();
        for seed in ["straight", "wing", "hang", "over"] {
            let pid = before[&format!("planner-{seed}")];
            assert!(
                answered.contains(&seed) || killed.contains(&pid),
                "round {round}: {seed} (pid {pid}) neither answered nor was killed: {v}"
            );
            if seed == v["seed"] {
                assert!(
                    !killed.contains(&pid),
                    "round {round}: the winner was killed: {v}"
                );
            }
        }
        assert!(
            !killed.contains(&before["planner-birrt"]),
            "round {round}: BiRRT killed: {v}"
        );
        if !killed.is_empty() {
            assert!(v["kill_losers_ms"].as_f64().unwrap() > 0.0, "{v}");
        }
        // Every killed loser is gone; the pool is full again.
        for pid in v["killed_pids"].as_array().unwrap() {
            let pid = pid.as_u64().unwrap();
            wait_for("a killed loser to be gone", WATCHDOG, || {
                (!Path::new(&format!("/proc/{pid}")).exists()).then_some(())
            });
        }
        wait_for("the pool refilled", WATCHDOG, || {
            all_alive(system, 5).then_some(())
        });
        let s = status(system);
        let pids: Vec<u64> = s["services"]
            .as_array()
            .unwrap()
            .iter()
            .filter_map(|v| v["pid"].as_u64())
            .collect();
        for pid in v["killed_pids"].as_array().unwrap() {
            assert!(
                !pids.contains(&pid.as_u64().unwrap()),
                "a killed pid is listed alive"
            );
        }
    }
    assert!(homearm(&["down", "--system", system]).status.success());
}

#[test]
fn portfolio_races_leave_out_the_seeds_the_settings_keep_out() {
    let settings = homearm_planner::PlannerSettings::load(&repo().join("config/planner.toml")).unwrap();
    let out: Vec<String> = settings
        .seeds
        .iter()
        .filter(|s| !s.portfolio)
        .map(|s| s.name.clone())
        .collect();
    assert!(
        !out.is_empty(),
        "the shipped settings keep no seed out of portfolios"
    );
    // A pool of those seeds and BiRRT: a portfolio request runs BiRRT alone, a TrajOpt request
    // those seeds alone.
    let prefix = unique_prefix("portfolio");
    let dir = Scratch::new(&prefix);
    let system = dir.0.join("system.toml");
    let config = repo().join("config").display().to_string();
    let seeds: Vec<String> = out
        .iter()
        .map(|s| format!("{s:?}"))
        .chain(["\"birrt\"".to_string()])
        .collect();
    std::fs::write(
        &system,
        format!(
            "[ipc]\nprefix = \"{prefix}\"\n[supervisor]\nstate_dir = \"state\"\n\
             [[process]]\nname = \"planner\"\nbinary = \"homearm-planner\"\nargs = [\"--config\", {config:?}]\n\
             seeds = [{}]\n",
            seeds.join(", ")
        ),
    )
    .unwrap();
    let system = system.to_str().unwrap();
    assert!(homearm(&["up", "--detach", "--system", system]).status.success());
    wait_for("the pool alive", WATCHDOG, || {
        all_alive(system, seeds.len()).then_some(())
    });
    let pids = || -> Vec<u64> {
        let s = status(system);
        out.iter()
            .map(|seed| {
                s["services"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .find(|v| v["name"] == format!("planner-{seed}"))
                    .and_then(|v| v["pid"].as_u64())
                    .unwrap_or_else(|| panic!("planner-{seed} in {s}"))
            })
            .collect()
    };
    let kept_out = pids();
    for round in 0..2 {
        let v = plan_with(system, &config, &["--start", "hang", "--planner", "portfolio"]);
        assert_eq!(v["outcome"], "Success", "round {round}: {v}");
        assert_eq!(v["requested_planner"], "portfolio");
        assert_eq!(v["seed"], "birrt", "round {round}: {v}");
        // The seeds kept out neither ran nor were killed.
        assert_eq!(v["members"].as_array().unwrap().len(), 1, "{v}");
        assert_eq!(v["killed_pids"].as_array().unwrap().len(), 0, "{v}");
        assert_eq!(pids(), kept_out);
    }
    // A TrajOpt request runs them.
    let v = plan(system, &config);
    assert_eq!(v["outcome"], "Success", "{v}");
    assert_eq!(v["planner"], "trajopt");
    assert!(out.iter().any(|s| v["seed"] == s.as_str()), "{v}");
    assert!(homearm(&["down", "--system", system]).status.success());
}

#[test]
fn plan_rejects_bad_arguments() {
    let config = repo().join("config").display().to_string();
    let cases: [&[&str]; 11] = [
        &[
            "--start",
            "wing",
            "--object",
            "1",
            "--out",
            "/nonexistent-homearm/plan.json",
        ],
        &["--start", "sideways", "--object", "1"],
        &["--start", "0.1,0.2", "--object", "1"],
        &["--start", "wing", "--object", "99"],
        &["--start", "wing", "--target", "0.6,0.1"],
        &["--start", "wing", "--target", "0.6,nan,0.8"],
        &["--start", "wing"],
        &["--start", "wing", "--object", "1", "--planner", "magic"],
        &["--start", "wing", "--object", "1", "--deadline-ms", "0"],
        &[
            "--start",
            "wing",
            "--object",
            "1",
            "--plot",
            "/nonexistent-homearm/plan.png",
        ],
        &["--start", "wing", "--object", "1", "--plot", "/tmp/plan.txt"],
    ];
    for args in cases {
        let mut a = vec!["plan", "--config", &config, "--in-process", "--json"];
        a.extend_from_slice(args);
        let out = homearm(&a);
        assert_eq!(
            out.status.code(),
            Some(2),
            "{args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        assert!(out.stdout.is_empty(), "{args:?}: nothing on stdout");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            err.contains("error:") && err.lines().count() == 1,
            "{args:?}: one clear error: {err}"
        );
    }
}

#[test]
fn plan_in_process_reports_outcomes() {
    let config = repo().join("config").display().to_string();
    let run = |start: &str| {
        let out = homearm(&[
            "plan",
            "--config",
            &config,
            "--in-process",
            "--json",
            "--start",
            start,
            "--object",
            "1",
        ]);
        let v: Value = serde_json::from_slice(&out.stdout).unwrap();
        (out.status.code(), v)
    };
    let (code, v) = run("wing");
    assert_eq!((code, v["outcome"].as_str()), (Some(0), Some("Success")), "{v}");
    // --plot draws the plan (the picture's content is looked at, not tested: see the README).
    let dir = homearm_e2e::Scratch::new(&homearm_e2e::unique_prefix("planplot"));
    let plot = dir.0.join("plan.png");
    let out = homearm(&[
        "plan",
        "--config",
        &config,
        "--in-process",
        "--start",
        "hang",
        "--object",
        "1",
        "--plot",
        plot.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let (w, h) = homearm_e2e::png_size(&plot);
    assert!(w >= 1200 && h >= 600, "{w} x {h}");
    assert_eq!(v["mode"], "in-process");
    for key in [
        "planner",
        "seed",
        "plan_ms",
        "kill_losers_ms",
        "iterations",
        "goal_index",
        "trajectory",
        "checks",
    ] {
        assert!(v.get(key).is_some(), "missing {key}");
    }
    // The stage profile: QPs were solved, every stage is a time, and the stages with what they
    // leave make up the planning time.
    let p = &v["profile"];
    assert!(p["qps"].as_u64().unwrap() >= 1, "{p}");
    let stage = |k: &str| p[k].as_f64().unwrap_or_else(|| panic!("profile.{k}: {p}"));
    let staged: f64 = [
        "qp_ms",
        "eval_ms",
        "search_ms",
        "validate_ms",
        "timing_ms",
        "other_ms",
    ]
    .into_iter()
    .map(stage)
    .sum();
    assert!(
        stage("qp_ms") > 0.0 && stage("eval_ms") > 0.0 && stage("validate_ms") > 0.0,
        "{p}"
    );
    assert!(
        stage("qp_setup_ms") <= stage("qp_ms") && stage("search_ms") == 0.0,
        "{p}"
    );
    assert!((staged - v["plan_ms"].as_f64().unwrap()).abs() < 1e-6, "{p}: {v}");
    for m in v["members"].as_array().unwrap() {
        assert!(m["profile"]["qp_ms"].is_f64(), "{m}");
    }
    let t = &v["trajectory"];
    assert_eq!(t["joint_names"].as_array().unwrap().len(), 7);
    let pts = t["points"].as_array().unwrap();
    let times: Vec<f64> = pts.iter().map(|p| p["t"].as_f64().unwrap()).collect();
    assert!(times.windows(2).all(|w| w[1] > w[0]));
    // A start outside the joint limits is an outcome (exit 1), not a crash.
    let (code, v) = run("9,0,0,0,0,0,0");
    assert_eq!(
        (code, v["outcome"].as_str()),
        (Some(1), Some("StartInCollision")),
        "{v}"
    );
}

/// A pool member's logic replayed on a recording of its requests gives its recorded results byte
/// for byte (but for send stamps, pids and the measured planning time).
#[test]
fn planner_member_replays_byte_for_byte() {
    use homearm_cli::plan_cli::{Target, prepare};
    use homearm_ipc_types::Source;
    use homearm_ipc_types::command::Group;
    use homearm_ipc_types::plan::{PlanRequest, PlannerKind};
    use homearm_runtime::{IpcConfig, Runtime};

    let prefix = unique_prefix("planrep");
    let dir = Scratch::new(&prefix);
    let system = dir.0.join("system.toml");
    let config = repo().join("config");
    std::fs::write(
        &system,
        format!(
            "[ipc]\nprefix = \"{prefix}\"\n[supervisor]\nstate_dir = \"state\"\n\
             [[process]]\nname = \"planner\"\nbinary = \"homearm-planner\"\nargs = [\"--config\", {:?}]\n\
             seeds = [\"straight\"]\n",
            config.display().to_string()
        ),
    )
    .unwrap();
    let system = system.to_str().unwrap();
    assert!(homearm(&["up", "--detach", "--system", system]).status.success());
    let scene = config.join("scenes/kitchen_table.toml");
    // Requests: two reachable targets, no goals at all, a start outside the limits.
    let mut asks = Vec::new();
    for (start, object) in [("wing", 1), ("hang", 1), ("wing", 2)] {
        let p = prepare(&config, &scene, start, &Target::Object(object)).unwrap();
        asks.push((p.start.clone(), p.goals.clone(), object));
    }
    asks.push((asks[0].0.clone(), Vec::new(), 1));
    asks.push((vec![9.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], asks[0].1.clone(), 1));
    // The last request also says where the rest of the robot is: the waist bent forward.
    let robot = homearm_urdf::Robot::from_settings(&config.join("robot.toml")).unwrap();
    let mut around = robot.default_configuration().unwrap();
    robot.group("torso").unwrap().scatter(&[0.5], &mut around);
    asks.push(asks[0].clone());
    let rt = Runtime::new(&IpcConfig::new(&prefix), "plan-replay-test", Source::Tool, 0).unwrap();
    let requests = rt.publisher::<PlanRequest>(&rt.names.plan_request()).unwrap();
    let file = dir.0.join("planner.mcap");
    let topics = ["planner/request".to_string(), "planner/result".to_string()];
    let (mut sent, mut answered) = (false, 0);
    let t0 = std::time::Instant::now();
    homearm_cli::recording::record(&IpcConfig::new(&prefix), &file, &topics, None, |m| {
        if !sent {
            sent = true;
            for (k, (start, goals, object)) in asks.iter().enumerate() {
                requests
                    .publish(&rt.clock, 0, |r| {
                        r.request_id = 100 + k as u64;
                        r.deadline_ns = 20_000_000_000;
                        r.n_joints = 7;
                        r.start[..7].copy_from_slice(start);
                        r.n_goals = goals.len().min(16) as u32;
                        for (i, g) in goals.iter().take(16).enumerate() {
                            r.goals[i][..7].copy_from_slice(g);
                        }
                        r.group = Group::RightArm as u32;
                        r.planner = PlannerKind::TrajOpt as u32;
                        r.target_object_id = *object;
                        if k == asks.len() - 1 {
                            r.n_robot = around.len() as u32;
                            r.robot[..around.len()].copy_from_slice(&around);
                        }
                    })
                    .unwrap();
            }
        }
        if let Some((topic, _)) = m
            && topic.ends_with("planner/result")
        {
            answered += 1;
        }
        if t0.elapsed() > WATCHDOG {
            panic!("watchdog: {answered} results");
        }
        answered == asks.len()
    })
    .unwrap();
    let report = homearm_e2e::replay_matches(&file, "planner-straight", &config);
    assert_eq!(report["inputs"], asks.len());
    assert_eq!(report["produced"]["planner/result"], asks.len());
    drop((requests, rt));
    assert!(homearm(&["down", "--system", system]).status.success());
}

/// Copies a folder tree.
fn copy_tree(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let target = to.join(e.file_name());
        if e.file_type().unwrap().is_dir() {
            copy_tree(&e.path(), &target);
        } else {
            std::fs::copy(e.path(), target).unwrap();
        }
    }
}

/// A member plans in its loop's thread and sends no heartbeat meanwhile: one planning for
/// longer than the supervisor's heartbeat timeout is not taken for hung (its request's deadline
/// covers it), answers, and keeps its pid.
#[test]
fn a_member_planning_past_the_heartbeat_timeout_is_not_killed() {
    let prefix = unique_prefix("busy");
    let dir = Scratch::new(&prefix);
    // BiRRT checking its edges every 0.00005 rad: about a second per plan on this machine, three
    // times the heartbeat timeout (300 ms: idle heartbeats, every 20 ms, keep well inside it
    // even on a loaded machine).
    let config = dir.0.join("config");
    copy_tree(&repo().join("config"), &config);
    // robot.toml names the URDF beside the config folder.
    std::os::unix::fs::symlink(repo().join("urdf"), dir.0.join("urdf")).unwrap();
    let planner = config.join("planner.toml");
    let text = std::fs::read_to_string(&planner).unwrap();
    let slow = text.replace("edge_resolution_rad = 0.0175", "edge_resolution_rad = 0.00005");
    assert_ne!(slow, text, "config/planner.toml's BiRRT edge resolution moved");
    std::fs::write(&planner, slow).unwrap();
    let config = config.display().to_string();
    let system = dir.0.join("system.toml");
    std::fs::write(
        &system,
        format!(
            "[ipc]\nprefix = \"{prefix}\"\n[supervisor]\nstate_dir = \"state\"\nheartbeat_timeout_ms = 300\n\
             [[process]]\nname = \"planner\"\nbinary = \"homearm-planner\"\nargs = [\"--config\", {config:?}]\n\
             seeds = [\"birrt\"]\n"
        ),
    )
    .unwrap();
    let system = system.to_str().unwrap();
    assert!(homearm(&["up", "--detach", "--system", system]).status.success());
    wait_for("the pool alive", WATCHDOG, || all_alive(system, 1).then_some(()));
    let before = member_pids(system)["planner-birrt"];
    let args = ["--start", "hang", "--planner", "birrt", "--deadline-ms", "30000"];
    let v = plan_with(system, &config, &args);
    assert_eq!(v["outcome"], "Success", "{v}");
    let member_ms = v["members"][0]["plan_ms"].as_f64().unwrap();
    assert!(
        member_ms > 300.0,
        "the plan took {member_ms} ms: shorter than the timeout, this proves nothing"
    );
    let s = status(system);
    let birrt = &s["services"].as_array().unwrap()[0];
    assert_eq!(
        (birrt["pid"].as_u64().unwrap(), &birrt["restarts"]),
        (before, &Value::from(0)),
        "{s}"
    );
    assert!(homearm(&["down", "--system", system]).status.success());
}
