//! The grasp/IK service as a process: a grasp request answered with ranked goals, bad requests
//! answered with a status or dropped and counted.

use homearm_test_support::repo;
use std::time::Duration;

use homearm_e2e::{Scratch, homearm, unique_prefix, wait_for};
use homearm_ipc_types::Source;
use homearm_ipc_types::grasp::{GoalChoice, GraspRequest, GraspStatus, IkGoals, TargetKind};
use homearm_ipc_types::sim::Arm;
use homearm_runtime::{IpcConfig, Runtime};

const WATCHDOG: Duration = Duration::from_secs(30);

#[test]
fn grasp_service_answers_requests() {
    let prefix = unique_prefix("grasp");
    let dir = Scratch::new(&prefix);
    let system = dir.0.join("system.toml");
    std::fs::write(
        &system,
        format!(
            "[ipc]\nprefix = \"{prefix}\"\n[supervisor]\nstate_dir = \"state\"\n\
             [[process]]\nname = \"grasp-ik\"\nbinary = \"homearm-grasp-ik\"\nargs = [\"--config\", {:?}]\n",
            repo().join("config").display().to_string()
        ),
    )
    .unwrap();
    let system = system.to_str().unwrap();
    assert!(homearm(&["up", "--detach", "--system", system]).status.success());
    let rt = Runtime::new(&IpcConfig::new(&prefix), "grasp-test", Source::Tool, 0).unwrap();
    let requests = rt.publisher::<GraspRequest>(&rt.names.grasp_request()).unwrap();
    let answers = rt.subscriber::<IkGoals>(&rt.names.ik_goals()).unwrap();
    let ask = |id: u64, fill: &dyn Fn(&mut GraspRequest)| -> Box<IkGoals> {
        wait_for("an answer", WATCHDOG, || {
            // The service may still be starting: ask again until it answers this id.
            requests
                .publish(&rt.clock, 0, |r| {
                    r.request_id = id;
                    r.arm = Arm::Right as u32;
                    r.goal_choice = GoalChoice::Natural as u32;
                    r.max_goals = 8;
                    fill(r);
                })
                .unwrap();
            std::thread::sleep(Duration::from_millis(20));
            let mut got = None;
            answers
                .receive(|a| {
                    if a.request_id == id {
                        let mut b: Box<IkGoals> = homearm_ipc_types::Payload::boxed_zeroed();
                        *b = *a;
                        got = Some(b);
                    }
                })
                .unwrap();
            got
        })
    };
    let a = ask(1, &|r| {
        r.target_kind = TargetKind::Object as u32;
        r.object_id = 1;
    });
    assert_eq!(a.status, GraspStatus::Ok as u32);
    assert_eq!(a.n_goals, 8);
    let d: Vec<f64> = a.goals[..8].iter().map(|g| g.weighted_distance).collect();
    assert!(d.windows(2).all(|w| w[0] <= w[1]), "ranked: {d:?}");
    let a = ask(2, &|r| {
        r.target_kind = TargetKind::Object as u32;
        r.object_id = 42;
    });
    assert_eq!(a.status, GraspStatus::UnknownObject as u32);
    let a = ask(3, &|r| {
        r.target_kind = TargetKind::Position as u32;
        r.target_position = [0.6, -0.1, 0.74];
    });
    assert_eq!(a.status, GraspStatus::Ok as u32, "a bare position on the table");
    let a = ask(4, &|r| {
        r.target_kind = TargetKind::Position as u32;
        r.target_position = [0.1, 0.9, 0.2];
    });
    assert_eq!(a.status, GraspStatus::NotOnTable as u32);
    // A pose target: the tool pose of the wing configuration is reachable.
    let robot = homearm_urdf::Robot::from_settings(&repo().join("config/robot.toml")).unwrap();
    let natural = robot.named_config("right_arm", "wing").unwrap();
    let pose = robot.group("right_arm").unwrap().fk(natural);
    let q = nalgebra::UnitQuaternion::from_rotation_matrix(&pose.rotation);
    let a = ask(6, &|r| {
        r.target_kind = TargetKind::Pose as u32;
        r.target_position = [pose.translation.x, pose.translation.y, pose.translation.z];
        r.target_quat = [q.i, q.j, q.k, q.w];
    });
    assert_eq!(a.status, GraspStatus::Ok as u32);
    assert!(a.n_goals >= 1);
    // NaN: dropped at the service's edge and counted.
    requests
        .publish(&rt.clock, 0, |r| {
            r.request_id = 5;
            r.target_kind = TargetKind::Position as u32;
            r.target_position = [f64::NAN, 0.0, 0.8];
        })
        .unwrap();
    wait_for("the invalid request counted", WATCHDOG, || {
        let v: serde_json::Value =
            serde_json::from_slice(&homearm(&["status", "--system", system, "--json"]).stdout).unwrap();
        (v["services"][0]["dropped_invalid"].as_u64() >= Some(1)).then_some(())
    });
    // Record requests and answers, then replay the service's logic on the recording.
    let file = dir.0.join("grasp.mcap");
    let topics = ["grasp_ik/request".to_string(), "grasp_ik/goals".to_string()];
    let mut sent = false;
    let mut answered = 0;
    let t0 = std::time::Instant::now();
    homearm_cli::recording::record(&IpcConfig::new(&prefix), &file, &topics, None, |m| {
        if !sent {
            sent = true;
            for (id, object) in [(10u64, 1u32), (11, 2), (12, 42), (13, 4)] {
                requests
                    .publish(&rt.clock, 0, |r| {
                        r.request_id = id;
                        r.arm = Arm::Right as u32;
                        r.target_kind = TargetKind::Object as u32;
                        r.object_id = object;
                        r.max_goals = 8;
                    })
                    .unwrap();
            }
        }
        if let Some((topic, _)) = m
            && topic.ends_with("grasp_ik/goals")
        {
            answered += 1;
        }
        if t0.elapsed() > WATCHDOG {
            panic!("watchdog: {answered} answers");
        }
        answered == 4
    })
    .unwrap();
    let report = homearm_e2e::replay_matches(&file, "grasp-ik", &repo().join("config"));
    assert_eq!(report["inputs"], 4);
    assert_eq!(report["produced"]["grasp_ik/goals"], 4);
    drop((requests, answers, rt));
    assert!(homearm(&["down", "--system", system]).status.success());
}
