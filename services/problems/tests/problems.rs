//! Problem files: reading, every bad-input case named by family, index and field, the world
//! built from the obstacles, and generated families that are reproducible and valid.

use std::path::Path;

use homearm_collision::CollisionChecker;
use homearm_problems::generate::{self, Arm, Family, MARGIN_M};
use homearm_problems::{Goal, Kind, ProblemError, ProblemSet};
use homearm_test_support::third_party_robot;
use homearm_urdf::{LoadOptions, Robot, Srdf};

const GOOD: &str = r#"{"shelf": [{"index": 3, "start": [0, 0, 0, -1.5, 0, 1.5, 0], "goal": [0.5, 0, 0, -1.5, 0, 1.5, 0],
  "obstacles": [{"id": "board", "kind": "box", "position": [0.6, 0, 0.4], "quat_xyzw": [0, 0, 0, 1], "dims": [0.3, 0.8, 0.02]},
                {"id": "can", "kind": "cylinder", "position": [0.5, 0.2, 0.5], "dims": [0.2, 0.04]},
                {"id": "ball", "kind": "sphere", "position": [0.4, -0.3, 0.6], "dims": [0.05]}]}],
  "poses": [{"index": 1, "start": [0, 0, 0, -1.5, 0, 1.5, 0],
             "goal_pose": {"link": "panda_hand", "position": [0.5, 0, 0.4], "quat_xyzw": [1, 0, 0, 0]}}]}"#;

fn panda() -> (Robot, Srdf) {
    let mut robot = Robot::from_urdf(&third_party_robot("panda/panda.urdf"), &LoadOptions::default())
        .expect("panda loads");
    let srdf = Srdf::load(&third_party_robot("panda/panda.srdf"), &robot.model).expect("srdf");
    robot.add_srdf(&srdf);
    (robot, srdf)
}

#[test]
fn a_good_file_reads_and_builds_its_world() {
    let set = ProblemSet::from_text(GOOD, Path::new("p.json")).expect("reads");
    let p = set.get("shelf", 3).expect("shelf 3");
    assert_eq!(p.obstacles.len(), 3);
    assert_eq!(p.obstacles[1].kind, Kind::Cylinder);
    assert_eq!(
        p.obstacles[1].quat_xyzw,
        [0.0, 0.0, 0.0, 1.0],
        "identity by default"
    );
    let w = p.world();
    assert_eq!(w.obstacles.len(), 3);
    // The cylinder stands along z: 0.2 long, radius 0.04.
    let c = &w.obstacles[1];
    assert!((c.aabb_max.z - c.aabb_min.z - 0.2).abs() < 1e-9, "{c:?}");
    assert!((c.aabb_max.x - c.aabb_min.x - 0.08).abs() < 1e-9, "{c:?}");
    assert!(matches!(&set.get("poses", 1).unwrap().goal, Goal::Pose(g) if g.link == "panda_hand"));
    let (robot, _) = panda();
    set.check_for(&robot.model, robot.group("arm").unwrap())
        .expect("fits the panda arm");
    // Written and read back, the same problems.
    let again = ProblemSet::from_text(&set.to_json(), Path::new("p.json")).unwrap();
    assert_eq!(again.families, set.families);
    let e = set.get("shelf", 4).unwrap_err().to_string();
    assert!(e.contains("no index 4"), "{e}");
    let e = set.get("cage", 1).unwrap_err().to_string();
    assert!(
        e.contains("no family 'cage'") && e.contains("poses, shelf"),
        "{e}"
    );
}

#[test]
fn bad_files_name_the_family_index_and_field() {
    let cases = [
        (
            r#"{"f": [{"index": 1, "start": [0], "goal": [0], "obstacles": [{"id": "a", "kind": "cone", "position": [0,0,0], "dims": [1]}]}]}"#,
            "family 'f' index 1: obstacles[0].kind: 'cone'; accepted box, cylinder, sphere",
        ),
        (
            r#"{"f": [{"index": 2, "start": [0], "goal": [0], "obstacles": [{"id": "a", "kind": "box", "position": [0,0,0], "dims": [1, 1]}]}]}"#,
            "index 2: obstacles[0].dims: 2 values; a box takes 3",
        ),
        (
            r#"{"f": [{"index": 1, "start": [0], "goal": [0], "obstacles": [{"id": "a", "kind": "sphere", "position": [0,0,0], "dims": [-1]}]}]}"#,
            "obstacles[0].dims[0]: must be positive",
        ),
        (
            r#"{"f": [{"index": 1, "start": [0], "goal": [0], "obstacles": [{"id": "a", "kind": "sphere", "position": [0,0,0], "quat_xyzw": [0,0,0,2], "dims": [1]}]}]}"#,
            "obstacles[0].quat_xyzw: norm 2.000000",
        ),
        (
            r#"{"f": [{"index": 1, "start": [0], "goal": [0], "obstacles": [{"id": "a", "kind": "sphere", "position": [0,0], "dims": [1]}]}]}"#,
            "obstacles[0].position: 2 values",
        ),
        (
            r#"{"f": [{"index": 1, "start": [0]}]}"#,
            "index 1: goal: give exactly one of",
        ),
        (
            r#"{"f": [{"index": 1, "start": [0], "goal": [0]}, {"index": 1, "start": [0], "goal": [0]}]}"#,
            "index 1: index: used twice",
        ),
        (
            r#"{"f": [{"index": 1, "start": "x", "goal": [0]}]}"#,
            "family 'f' index 1: problem: invalid type",
        ),
        (
            r#"{"f": [{"index": 1, "start": [0], "goal_pose": {"link": "l", "position": [0,0,0], "quat_xyzw": [0,0,0]}}]}"#,
            "goal_pose.quat_xyzw: 3 values",
        ),
        ("[1, 2]", "not a problem file"),
        ("{}", "not a problem file: no families"),
    ];
    for (text, want) in cases {
        let e = ProblemSet::from_text(text, Path::new("bad.json")).unwrap_err();
        let m = e.to_string();
        assert!(
            m.starts_with("bad.json: ") && m.contains(want),
            "{m}\n  wanted: {want}"
        );
    }
    // Against the robot: lengths, limits and links.
    let (robot, _) = panda();
    let arm = robot.group("arm").unwrap();
    let against = [
        (
            r#"{"f": [{"index": 5, "start": [0, 0], "goal": [0]}]}"#,
            "family 'f' index 5: start: 2 values; the planned chain has 7 joints",
        ),
        (
            r#"{"f": [{"index": 1, "start": [0, 0, 0, 0.5, 0, 1, 0], "goal": [0, 0, 0, -1, 0, 1, 0]}]}"#,
            "start[3]: 0.5 rad is outside the limits of joint 'panda_joint4'",
        ),
        (
            r#"{"f": [{"index": 1, "start": [0, 0, 0, -1, 0, 1, 0], "goal_pose": {"link": "nope", "position": [0,0,0], "quat_xyzw": [0,0,0,1]}}]}"#,
            "goal_pose.link: no link 'nope'",
        ),
    ];
    for (text, want) in against {
        let set = ProblemSet::from_text(text, Path::new("bad.json")).unwrap();
        let e = set.check_for(&robot.model, arm).unwrap_err();
        assert!(matches!(e, ProblemError::Field { .. }));
        assert!(e.to_string().contains(want), "{e}\n  wanted: {want}");
    }
    let e = ProblemSet::load(Path::new("/nonexistent/p.json")).unwrap_err();
    assert!(matches!(e, ProblemError::Input(_)), "{e}");
}

#[test]
fn generated_families_are_reproducible_and_collision_free() {
    let (robot, srdf) = panda();
    let acm = srdf.allowed_collisions(&robot.model);
    let chain = robot.group("arm").unwrap();
    let q_base = vec![0.0; robot.model.dof()];
    let arm = Arm {
        model: &robot.model,
        acm: &acm,
        chain,
        q_base: &q_base,
        barriers: &[],
    };
    for family in Family::ALL {
        let a = generate::generate(&arm, family, 3, 11).unwrap_or_else(|e| panic!("{e}"));
        let b = generate::generate(&arm, family, 3, 11).unwrap();
        assert_eq!(a, b, "{}: same seed, same problems", family.name());
        assert_ne!(
            a,
            generate::generate(&arm, family, 3, 12).unwrap(),
            "another seed, other problems"
        );
        for p in &a {
            assert!(!p.obstacles.is_empty());
            let checker = CollisionChecker::new(&robot.model, &acm, chain, p.world(), &q_base);
            let mut ws = checker.workspace();
            let Goal::Joints(goal) = &p.goal else {
                panic!("joint goals")
            };
            for q in [&p.start, goal] {
                checker.set_configuration(q, &mut ws);
                assert!(
                    checker.keeps(&ws, MARGIN_M * 0.99, MARGIN_M * 0.99),
                    "{} {}",
                    family.name(),
                    p.index
                );
            }
        }
        let set = ProblemSet {
            path: "gen.json".into(),
            families: [(family.name().to_string(), a)].into(),
        };
        set.check_for(&robot.model, chain)
            .expect("generated problems fit the arm");
    }
}
