//! `homearm robot ...` through the real binary: JSON interfaces and bad input (exit code 2).

use homearm_test_support::{repo, third_party_robot};
use std::process::{Command, Output};

use serde_json::Value;

fn homearm(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_homearm"))
        .args(args)
        .current_dir(repo())
        .output()
        .expect("homearm runs")
}

fn json_of(out: &Output) -> Value {
    assert!(
        out.status.success(),
        "stderr: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("stdout is exactly one JSON document")
}

fn fails_with_2(out: &Output, needles: &[&str]) {
    assert_eq!(
        out.status.code(),
        Some(2),
        "stderr: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.stdout.is_empty(), "nothing on stdout for an error");
    let err = String::from_utf8_lossy(&out.stderr);
    for n in needles {
        assert!(err.contains(n), "stderr lacks '{n}': {err}");
    }
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn info_json_has_the_interface_fields() {
    let v = json_of(&homearm(&["robot", "info", "--json"]));
    assert_eq!(v["robot"], "homearm");
    assert!(
        v["links"]
            .as_array()
            .unwrap()
            .iter()
            .any(|l| l == "right_tool_link")
    );
    let joints = v["joints"].as_array().unwrap();
    for j in joints {
        for k in [
            "name",
            "type",
            "parent",
            "child",
            "axis",
            "axis_in_base",
            "lower",
            "upper",
            "velocity",
            "effort",
        ] {
            assert!(j.get(k).is_some(), "joint lacks {k}: {j}");
        }
    }
    let j1 = joints.iter().find(|j| j["name"] == "right_j1").unwrap();
    assert_eq!(j1["type"], "revolute");
    let range = j1["upper"].as_f64().unwrap() - j1["lower"].as_f64().unwrap();
    assert!((range.to_degrees() - 330.0).abs() < 1e-3);
    let arm: Vec<&str> = v["groups"]["right_arm"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s.as_str().unwrap())
        .collect();
    assert_eq!(
        arm,
        [
            "right_j1", "right_j2", "right_j3", "right_j4", "right_j5", "right_j6", "right_j7"
        ]
    );
    for c in ["hang", "wing", "natural"] {
        assert_eq!(v["configs"]["right_arm"][c].as_array().unwrap().len(), 7);
    }
}

#[test]
fn info_of_third_party_urdfs() {
    let panda = third_party_robot("panda/panda.urdf");
    let v = json_of(&homearm(&[
        "robot",
        "info",
        "--urdf",
        panda.to_str().unwrap(),
        "--json",
    ]));
    assert_eq!(v["groups"]["arm"].as_array().unwrap().len(), 7);
    let j4 = v["joints"]
        .as_array()
        .unwrap()
        .iter()
        .find(|j| j["name"] == "panda_joint4")
        .unwrap();
    assert_eq!(j4["upper"].as_f64(), Some(0.0));
    let iiwa = third_party_robot("kuka_iiwa/model.urdf");
    let v = json_of(&homearm(&[
        "robot",
        "info",
        "--urdf",
        iiwa.to_str().unwrap(),
        "--json",
    ]));
    assert_eq!(v["links"][0], "lbr_iiwa_link_0");
}

#[test]
fn fk_prints_the_tip_pose() {
    let panda = third_party_robot("panda/panda.urdf");
    let v = json_of(&homearm(&[
        "robot",
        "fk",
        "--urdf",
        panda.to_str().unwrap(),
        "--base",
        "panda_link0",
        "--tip",
        "panda_link8",
        "--q",
        "0,0,0,0,0,0,0",
        "--json",
    ]));
    let p: Vec<f64> = v["position"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    assert!(
        (p[0] - 0.088).abs() < 1e-9 && p[1].abs() < 1e-9 && (p[2] - 0.926).abs() < 1e-9,
        "{p:?}"
    );
    let q: Vec<f64> = v["quaternion_xyzw"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    let norm: f64 = q.iter().map(|x| x * x).sum();
    assert!((norm - 1.0).abs() < 1e-9);
    let v = json_of(&homearm(&[
        "robot",
        "fk",
        "--group",
        "right_arm",
        "--q",
        "-0.1,0.38,-0.3,2.0,-0.1,-0.22,0",
        "--json",
    ]));
    assert!(
        v["position"][2].as_f64().unwrap() > 0.84,
        "wing holds the hand above the table"
    );
}

#[test]
fn bench_prints_the_median() {
    let v = json_of(&homearm(&["robot", "bench", "--rounds", "3", "--json"]));
    assert!(v["fk_jacobian_ns"].as_f64().unwrap() > 0.0);
    assert_eq!(v["dof"], 7);
}

#[test]
fn bad_input_exits_2_with_one_clear_error() {
    fails_with_2(
        &homearm(&["robot", "info", "--urdf", "/no/such.urdf"]),
        &["/no/such.urdf", "cannot read"],
    );
    fails_with_2(
        &homearm(&["robot", "fk", "--group", "elbow", "--q", "0"]),
        &["unknown group 'elbow'", "right_arm"],
    );
    fails_with_2(
        &homearm(&["robot", "fk", "--group", "right_arm", "--q", "0,0,0"]),
        &["--q has 3 values", "7 joints"],
    );
    fails_with_2(
        &homearm(&["robot", "fk", "--group", "right_arm", "--q", "0,a,0"]),
        &["--q", "comma-separated"],
    );
    fails_with_2(
        &homearm(&["robot", "fk", "--group", "right_arm", "--q", "0,0,0,0,0,0,NaN"]),
        &["finite"],
    );
    fails_with_2(
        &homearm(&[
            "robot",
            "fk",
            "--base",
            "base_link",
            "--tip",
            "nowhere",
            "--q",
            "0",
        ]),
        &["no link 'nowhere'"],
    );
    fails_with_2(&homearm(&["robot", "bench", "--rounds", "0"]), &["--rounds"]);
    fails_with_2(
        &homearm(&["robot", "info", "--config", "/no/such/dir"]),
        &["robot.toml"],
    );
    fails_with_2(&homearm(&["robot", "frobnicate"]), &["frobnicate"]);
}
