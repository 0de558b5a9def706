//! Planning for any robot from the command line: generated problem families for the Panda (with
//! its SRDF), the KUKA iiwa (allowed pairs computed) and our own arm, planned by every planner
//! and checked solved and valid (never timed); the same problem twice gives the same
//! trajectory; starts in collision are outcomes; every bad input is refused with exit 2.

use std::path::{Path, PathBuf};

use homearm_e2e::{Scratch, homearm, unique_prefix};
use homearm_test_support::third_party_robot;
use serde_json::Value;

fn panda_args() -> Vec<String> {
    vec![
        "--urdf".into(),
        third_party_robot("panda/panda.urdf").display().to_string(),
        "--srdf".into(),
        third_party_robot("panda/panda.srdf").display().to_string(),
        "--group".into(),
        "arm".into(),
    ]
}

fn kuka_args() -> Vec<String> {
    vec![
        "--urdf".into(),
        third_party_robot("kuka_iiwa/model.urdf").display().to_string(),
    ]
}

fn ours_args() -> Vec<String> {
    vec!["--group".into(), "right_arm".into()]
}

fn run(args: &[String]) -> std::process::Output {
    homearm(&args.iter().map(String::as_str).collect::<Vec<_>>())
}

fn generate(robot: &[String], families: &str, n: usize, seed: u64, out: &Path) {
    let mut a = vec!["problems".to_string(), "generate".into()];
    a.extend(robot.iter().cloned());
    for x in [
        "--family",
        families,
        "--n",
        &n.to_string(),
        "--seed",
        &seed.to_string(),
        "--json",
        "--out",
    ] {
        a.push(x.to_string());
    }
    a.push(out.display().to_string());
    let o = run(&a);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: Value = serde_json::from_slice(&o.stdout).expect("JSON on stdout");
    for f in families.split(',') {
        assert_eq!(v["families"][f], n as u64, "{v}");
    }
}

fn bench(robot: &[String], file: &Path, planners: &str, extra: &[&str]) -> Value {
    let mut a = vec!["bench".to_string(), "problems".into(), file.display().to_string()];
    a.extend(robot.iter().cloned());
    a.extend(["--planners", planners, "--deadline-ms", "20000", "--json"].map(String::from));
    a.extend(extra.iter().map(|s| s.to_string()));
    let o = run(&a);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_slice(&o.stdout).expect("JSON on stdout")
}

/// Every result of `planners` solved all its problems with valid trajectories clear of the
/// obstacles (of `results` results in all).
fn assert_all_solved(v: &Value, results: usize, planners: &[&str]) {
    let all = v["results"].as_array().unwrap();
    assert_eq!(all.len(), results, "{v}");
    for r in all {
        if !planners.contains(&r["planner"].as_str().unwrap()) {
            continue;
        }
        assert_eq!(r["solved"], r["n"], "{r}");
        assert!(r["min_clearance_m"].as_f64().unwrap() >= 0.0, "{r}");
        assert!(r["joint_path_len"].as_f64().unwrap() > 0.0, "{r}");
        assert!(
            r["median_ms"].as_f64().is_some() && r["max_ms"].as_f64().is_some(),
            "{r}"
        );
    }
}

#[test]
fn panda_families_are_planned_by_every_planner_and_written_as_plans() {
    let dir = Scratch::new(&unique_prefix("problems_panda"));
    let file = dir.0.join("panda.json");
    generate(&panda_args(), "table,box", 3, 7, &file);
    let out_dir = dir.0.join("plans");
    let plot = dir.0.join("bench.png");
    let v = bench(
        &panda_args(),
        &file,
        "birrt,trajopt,portfolio",
        &[
            "--out-dir",
            out_dir.to_str().unwrap(),
            "--plot",
            plot.to_str().unwrap(),
        ],
    );
    assert_eq!(v["robot"], "panda");
    assert_eq!(v["problems"], file.display().to_string());
    // BiRRT and the portfolio solve every problem; TrajOpt alone may call a problem infeasible,
    // but what it returns is valid.
    assert_all_solved(&v, 6, &["birrt", "portfolio"]);
    for r in v["results"].as_array().unwrap() {
        let solved = r["solved"].as_u64().unwrap();
        let outcomes: u64 = r["outcomes"]
            .as_object()
            .unwrap()
            .values()
            .map(|n| n.as_u64().unwrap())
            .sum();
        assert_eq!(outcomes, r["n"].as_u64().unwrap(), "{r}");
        assert_eq!(r["outcomes"]["Success"].as_u64().unwrap_or(0), solved, "{r}");
    }
    // Each plan as `homearm plan --json` writes it.
    let plan: Value =
        serde_json::from_str(&std::fs::read_to_string(out_dir.join("box-2-portfolio.json")).unwrap())
            .unwrap();
    assert_eq!(plan["outcome"], "Success");
    assert!(plan["plan_ms"].as_f64().unwrap() > 0.0);
    assert_eq!(plan["trajectory"]["joint_names"][0], "panda_joint1");
    assert!(plan["trajectory"]["points"].as_array().unwrap().len() >= 2);
    assert_eq!(plan["checks"]["valid"], true);
    assert!(std::fs::metadata(&plot).unwrap().len() > 1000);
}

#[test]
fn kuka_and_our_arm_plan_generated_families() {
    let dir = Scratch::new(&unique_prefix("problems_others"));
    for (name, robot) in [("kuka", kuka_args()), ("ours", ours_args())] {
        let file = dir.0.join(format!("{name}.json"));
        generate(&robot, "shelf,counter", 2, 3, &file);
        let v = bench(&robot, &file, "birrt", &[]);
        assert_all_solved(&v, 2, &["birrt"]);
    }
}

#[test]
fn a_problem_set_nobody_here_generated_loads_and_plans() {
    // MotionBenchMaker's Panda problems (services/problems/data/mbm_panda.json): their pick
    // goals hold the gripper open.
    let file = homearm_test_support::repo().join("services/problems/data/mbm_panda.json");
    for (family, index) in [
        ("box", "1"),
        ("bookshelf_tall", "2"),
        ("bookshelf_thin", "1"),
        ("table_under_pick", "1"),
    ] {
        let mut args = panda_args();
        args.extend(
            [
                "--hold",
                "panda_finger_joint1=0.04",
                "--problem",
                file.to_str().unwrap(),
                "--family",
                family,
                "--index",
                index,
                "--planner",
                "birrt",
                "--deadline-ms",
                "20000",
            ]
            .map(String::from),
        );
        let (code, v) = plan_json(&args);
        assert_eq!(code, Some(0), "{family} {index}: {v}");
        assert_eq!(v["checks"]["valid"], true);
    }
}

fn plan_json(args: &[String]) -> (Option<i32>, Value) {
    let mut a = vec!["plan".to_string()];
    a.extend(args.iter().cloned());
    a.push("--json".into());
    let o = run(&a);
    let v = serde_json::from_slice(&o.stdout).unwrap_or(Value::Null);
    (o.status.code(), v)
}

#[test]
fn the_same_problem_twice_gives_the_same_trajectory_and_collisions_are_outcomes() {
    let dir = Scratch::new(&unique_prefix("problems_plan"));
    let file = dir.0.join("p.json");
    generate(&panda_args(), "table", 2, 5, &file);
    let mut args = panda_args();
    args.extend(
        [
            "--problem",
            file.to_str().unwrap(),
            "--family",
            "table",
            "--index",
            "2",
            "--planner",
            "birrt",
        ]
        .map(String::from),
    );
    let (code, a) = plan_json(&args);
    assert_eq!(code, Some(0), "{a}");
    let (_, b) = plan_json(&args);
    assert_eq!(a["trajectory"], b["trajectory"], "seeded: the same path");

    // A start inside an obstacle: StartInCollision, exit 1.
    let obstacles = dir.0.join("obstacles.json");
    std::fs::write(
        &obstacles,
        r#"[{"id": "ball", "kind": "sphere", "position": [0.0, 0.0, 0.6], "dims": [0.15]}]"#,
    )
    .unwrap();
    let mut args = panda_args();
    args.extend(
        [
            "--start",
            "0,0,0,-1.5,0,1.5,0.7",
            "--goal",
            "1,0.3,0,-1.5,0,1.5,0.7",
            "--obstacles",
            obstacles.to_str().unwrap(),
        ]
        .map(String::from),
    );
    let (code, v) = plan_json(&args);
    assert_eq!(code, Some(1), "{v}");
    assert_eq!(v["outcome"], "StartInCollision", "{v}");

    // A goal pose: reached by IK, the trajectory ends there.
    let mut args = panda_args();
    args.extend(
        [
            "--start",
            "0,0,0,-1.5,0,1.5,0.7",
            "--goal-pose",
            "0.5,0.2,0.4,1,0,0,0",
        ]
        .map(String::from),
    );
    let (code, v) = plan_json(&args);
    assert_eq!(code, Some(0), "{v}");
    assert!(v["goals"].as_u64().unwrap() >= 1, "{v}");
}

fn refused(args: &[&str], want: &str) {
    let o = homearm(args);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
    assert!(err.contains(want), "{args:?}: {err}\n  wanted: {want}");
    assert_eq!(err.trim_end().lines().count(), 1, "one line: {err}");
    assert!(o.stdout.is_empty(), "nothing on stdout");
}

#[test]
fn bad_robot_problem_and_bench_inputs_are_refused() {
    let dir = Scratch::new(&unique_prefix("problems_bad"));
    let d = |name: &str| -> PathBuf { dir.0.join(name) };
    let urdf = third_party_robot("panda/panda.urdf");
    let srdf = third_party_robot("panda/panda.srdf");
    let (u, s) = (urdf.to_str().unwrap(), srdf.to_str().unwrap());
    let start = "0,0,0,-1.5,0,1.5,0.7";
    let plan = |extra: &[&str]| -> Vec<String> {
        let mut a: Vec<String> = ["plan", "--urdf", u, "--srdf", s, "--group", "arm"]
            .map(String::from)
            .to_vec();
        a.extend(extra.iter().map(|x| x.to_string()));
        a
    };
    let check = |a: Vec<String>, want: &str| refused(&a.iter().map(String::as_str).collect::<Vec<_>>(), want);
    check(
        plan(&["--start", "0,0", "--goal", start]),
        "--start: 2 values; the planned chain has 7 joints",
    );
    check(
        plan(&["--start", "0,0,0,0.5,0,1.5,0.7", "--goal", start]),
        "--start: value 4: 0.5 rad is outside the limits",
    );
    check(
        plan(&["--start", start, "--goal", "a,b"]),
        "--goal 'a,b': accepted comma-separated finite numbers",
    );
    check(
        plan(&["--start", start, "--goal-pose", "0.5,0,0.4,0,0,0,2"]),
        "--goal-pose: quaternion: norm 2",
    );
    check(plan(&["--start", start]), "give one of --goal");
    check(
        plan(&["--start", start, "--goal", start, "--hold", "nope=1"]),
        "--hold 'nope=1': no joint 'nope'",
    );
    check(
        plan(&["--start", start, "--goal", start, "--hold", "panda_joint1=0"]),
        "is planned (in the chain)",
    );
    check(
        plan(&["--start", start, "--goal", start, "--clearance-m", "2"]),
        "--clearance-m 2: accepted 0 ..= 0.5",
    );
    check(
        plan(&["--start", start, "--goal", start, "--target", "0.5,0,0.7"]),
        "take",
    );
    let obstacles = d("obstacles.json");
    std::fs::write(
        &obstacles,
        r#"[{"id": "x", "kind": "cone", "position": [0, 0, 0], "dims": [1]}]"#,
    )
    .unwrap();
    check(
        plan(&[
            "--start",
            start,
            "--goal",
            start,
            "--obstacles",
            obstacles.to_str().unwrap(),
        ]),
        "obstacles[0].kind: 'cone'; accepted box, cylinder, sphere",
    );
    let problems = d("p.json");
    std::fs::write(
        &problems,
        r#"{"table": [{"index": 1, "start": [0, 0], "goal": [0, 0]}]}"#,
    )
    .unwrap();
    let p = problems.to_str().unwrap();
    check(
        plan(&["--problem", p, "--family", "shelf", "--index", "1"]),
        "no family 'shelf'; families: table",
    );
    check(
        plan(&["--problem", p, "--family", "table", "--index", "1"]),
        "family 'table' index 1: start: 2 values",
    );
    refused(
        &["plan", "--srdf", s, "--start", start, "--goal", start],
        "--urdf",
    );
    let other_srdf = d("bad.srdf");
    std::fs::write(
        &other_srdf,
        r#"<robot name="x"><disable_collisions link1="a" link2="b"/></robot>"#,
    )
    .unwrap();
    refused(
        &[
            "robot",
            "info",
            "--urdf",
            u,
            "--srdf",
            other_srdf.to_str().unwrap(),
        ],
        "no link 'a' in the URDF",
    );

    // bench problems
    let bench = |extra: &[&str]| -> Vec<String> {
        let mut a: Vec<String> = ["bench", "problems", p, "--urdf", u, "--srdf", s, "--group", "arm"]
            .map(String::from)
            .to_vec();
        a.extend(extra.iter().map(|x| x.to_string()));
        a
    };
    check(bench(&[]), "family 'table' index 1: start: 2 values");
    check(
        bench(&["--planners", "birrt,rrt"]),
        "--planners 'rrt': accepted trajopt, birrt, portfolio",
    );
    check(bench(&["--family", "cage"]), "--family 'cage'");
    check(bench(&["--plot", "x.txt"]), "--plot");
    std::fs::write(&problems, "{").unwrap();
    check(bench(&[]), "not a problem file");
    refused(
        &["bench", "problems", d("missing.json").to_str().unwrap()],
        "missing.json",
    );

    // problems generate
    let out = d("gen.json");
    let o = out.to_str().unwrap();
    let gen_args = |extra: &[&str]| -> Vec<String> {
        let mut a: Vec<String> = ["problems", "generate", "--urdf", u, "--srdf", s, "--group", "arm"]
            .map(String::from)
            .to_vec();
        a.extend(extra.iter().map(|x| x.to_string()));
        a
    };
    check(
        gen_args(&["--family", "kitchen", "--out", o]),
        "--family 'kitchen': accepted table, shelf, cage, box, counter",
    );
    check(
        gen_args(&["--family", "table", "--n", "0", "--out", o]),
        "--n 0: accepted 1 ..= 10000",
    );
    check(
        gen_args(&["--family", "table", "--out", d("gen.txt").to_str().unwrap()]),
        "--out",
    );
    refused(
        &[
            "problems",
            "generate",
            "--urdf",
            u,
            "--srdf",
            s,
            "--group",
            "arm_and_hand",
            "--family",
            "table",
            "--out",
            o,
        ],
        "group 'arm_and_hand' cannot be planned for",
    );
    assert!(!out.exists(), "nothing written on bad input");
}
