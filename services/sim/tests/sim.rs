//! The simulator: the joint model (step response, speed limit under load, clutch), holding against
//! gravity, executing and rejecting trajectories, the hand grasping and carrying, range sensors,
//! the depth camera and detections, and determinism.

use homearm_test_support::repo;

use homearm_ipc_types::Payload;
use homearm_ipc_types::command::{Group, HandMode, JointTrajectory};
use homearm_ipc_types::sim::{Arm, ExecutionState, JointState as JointStateMsg};
use homearm_scene::Scene;
use homearm_sim::checkpoint::{self, CheckpointWriter, Start, start_from};
use homearm_sim::joint::{self, JointParams, JointState};
use homearm_sim::{Sim, SimParams, camera, fault};
use homearm_urdf::Robot;

fn robot() -> Robot {
    Robot::from_settings(&repo().join("config/robot.toml")).unwrap()
}

/// Both arms at `config`, the neck looking down at the table.
fn start(robot: &Robot, config: &str) -> Vec<f64> {
    robot
        .both_arms_at(config, homearm_urdf::DEFAULT_NECK_RAD)
        .unwrap()
}

/// A sim with kinematic objects (physics off, as `--physics false`): these tests put objects
/// into the hand by hand and sweep the arm through the table; tests/physics.rs has the physics.
fn sim(config: &str) -> Sim {
    let r = robot();
    let q = start(&r, config);
    let scene = Scene::load(&repo().join("config/scenes/kitchen_table.toml")).unwrap();
    let mut s = Sim::new(r, scene, SimParams::default(), &q, 1).unwrap();
    s.set_physics(None, None);
    s
}

const DT: f64 = 25e-6;

/// The largest joint motion over `steps` milliseconds.
fn drift_over(s: &mut Sim, steps: usize) -> f64 {
    let q0 = s.q();
    for _ in 0..steps {
        s.step_ms();
    }
    q0.iter()
        .zip(s.q())
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max)
}

#[test]
fn joint_step_response_reaches_the_commanded_speed() {
    let p = JointParams::from_limits(33.33, 2.0944, -3.0, 3.0);
    let mut s = JointState {
        q: 0.0,
        qd: 0.0,
        tau: 0.0,
        slipping: false,
    };
    // Full torque, no load: accelerates and settles at the no-load speed, never above.
    let mut t_90 = None;
    for i in 0..40_000 {
        joint::step(&p, &mut s, p.torque_limit_nm, 0.0, DT);
        if t_90.is_none() && s.qd > 0.9 * p.speed_unloaded * 0.9 {
            t_90 = Some(i as f64 * DT);
        }
        assert!(s.qd <= p.speed_unloaded + 1e-9);
        if s.q >= 2.9 {
            break;
        }
    }
    assert!(t_90.is_some(), "reached 81% of the no-load speed");
    assert!(s.qd > 0.8 * p.speed_unloaded, "{}", s.qd);
}

#[test]
fn speed_falls_to_30_deg_s_at_full_load() {
    let p = JointParams::from_limits(46.32, 120f64.to_radians(), -1e6, 1e6);
    // A load of 95% of the torque limit against the motion: the steady speed is near the
    // full-load point of the torque-speed line (between 30 and 120 deg/s, close to 30).
    let mut s = JointState {
        q: 0.0,
        qd: 0.0,
        tau: 0.0,
        slipping: false,
    };
    for _ in 0..200_000 {
        joint::step(&p, &mut s, p.torque_limit_nm, -0.95 * p.torque_limit_nm, DT);
    }
    let deg_s = s.qd.to_degrees();
    assert!(deg_s > 25.0 && deg_s < 40.0, "{deg_s} deg/s");
    // Unloaded: 120 deg/s less friction.
    let mut s = JointState {
        q: 0.0,
        qd: 0.0,
        tau: 0.0,
        slipping: false,
    };
    for _ in 0..200_000 {
        joint::step(&p, &mut s, p.torque_limit_nm, 0.0, DT);
    }
    assert!(s.qd.to_degrees() > 100.0 && s.qd.to_degrees() <= 120.0 + 1e-9);
}

#[test]
fn clutch_slips_under_overload_and_limits_are_hard_stops() {
    let p = JointParams::from_limits(9.04, 2.0944, -1.0, 1.0);
    let mut s = JointState {
        q: 0.0,
        qd: 0.0,
        tau: 0.0,
        slipping: false,
    };
    // The motor pushes with all it has; the load exceeds the slip torque: the joint gives way.
    for _ in 0..4000 {
        joint::step(&p, &mut s, p.torque_limit_nm, -1.6 * p.torque_limit_nm, DT);
    }
    assert!(s.slipping && s.q < -0.01, "q {} slipping {}", s.q, s.slipping);
    // Below the slip torque the motor holds its own against a smaller load.
    let mut s = JointState {
        q: 0.0,
        qd: 0.0,
        tau: 0.0,
        slipping: false,
    };
    for _ in 0..4000 {
        joint::step(&p, &mut s, 0.9 * p.torque_limit_nm, -0.8 * p.torque_limit_nm, DT);
    }
    assert!(!s.slipping && s.q > 0.0);
    // Driven into the limit, the joint stops there.
    for _ in 0..400_000 {
        joint::step(&p, &mut s, p.torque_limit_nm, 0.0, DT);
    }
    assert_eq!(s.q, p.upper);
}

#[test]
fn holds_position_against_gravity() {
    let mut s = sim("wing");
    let drift = drift_over(&mut s, 500);
    assert!(drift < 5e-3, "drift {drift} rad");
    assert!(s.take_faults().is_empty());
}

fn trajectory(s: &Sim, group: Group, to: &[f64], duration: f64) -> Box<JointTrajectory> {
    s.smooth_move(group, to, duration, 7).unwrap()
}

#[test]
fn executes_a_trajectory_from_hang_to_wing() {
    let mut s = sim("hang");
    let wing = s.robot.named_config("right_arm", "wing").unwrap().to_vec();
    let t = trajectory(&s, Group::RightArm, &wing, 3.0);
    s.command_trajectory(&t).unwrap();
    for _ in 0..3600 {
        s.step_ms();
    }
    let (id, state, progress, _) = s.execution();
    assert_eq!((id, state), (7, ExecutionState::Succeeded));
    assert_eq!(progress, 1.0);
    let got = s.robot.group("right_arm").unwrap().gather(&s.q());
    let err = got
        .iter()
        .zip(&wing)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    assert!(err < 0.01, "final error {err} rad");
    assert!(s.take_faults().is_empty());
}

#[test]
fn rejects_bad_trajectories_with_a_fault_and_holds() {
    let mut s = sim("hang");
    let wing = s.robot.named_config("right_arm", "wing").unwrap().to_vec();
    let too_fast = trajectory(&s, Group::RightArm, &wing, 0.3);
    let e = s.command_trajectory(&too_fast).unwrap_err();
    assert_eq!(e.code, fault::REJECTED_TRAJECTORY);
    assert!(e.text.contains("rad/s"), "{}", e.text);
    let mut beyond = trajectory(&s, Group::RightArm, &wing, 3.0);
    beyond.positions[30][3] = 9.0;
    assert!(
        s.command_trajectory(&beyond)
            .unwrap_err()
            .text
            .contains("outside its limits")
    );
    let mut backwards = trajectory(&s, Group::RightArm, &wing, 3.0);
    backwards.time_s[10] = backwards.time_s[9];
    assert!(
        s.command_trajectory(&backwards)
            .unwrap_err()
            .text
            .contains("not increasing")
    );
    let mut nan = trajectory(&s, Group::RightArm, &wing, 3.0);
    nan.velocities[4][2] = f64::NAN;
    assert!(
        s.command_trajectory(&nan)
            .unwrap_err()
            .text
            .contains("non-finite")
    );
    let mut group = trajectory(&s, Group::RightArm, &wing, 3.0);
    group.group = 42;
    assert!(s.command_trajectory(&group).unwrap_err().text.contains("unknown"));
    let mut far = trajectory(&s, Group::RightArm, &wing, 3.0);
    far.positions[0][0] += 0.3;
    assert!(
        s.command_trajectory(&far)
            .unwrap_err()
            .text
            .contains("away from the current position")
    );
    assert_eq!(s.execution().1, ExecutionState::Rejected);
    let drift = drift_over(&mut s, 200);
    assert!(drift < 5e-3);
    assert_eq!(s.take_faults().len(), 6);
}

#[test]
fn watchdog_holds_when_commands_stop_while_moving() {
    let mut s = sim("hang");
    let wing = s.robot.named_config("right_arm", "wing").unwrap().to_vec();
    let mut t = trajectory(&s, Group::RightArm, &wing, 3.0);
    // Cut the trajectory at half way: its last point still moves.
    t.n_points = 25;
    s.command_trajectory(&t).unwrap();
    for _ in 0..2500 {
        s.step_ms();
    }
    let faults = s.take_faults();
    assert!(faults.iter().any(|f| f.code == fault::WATCHDOG), "{faults:?}");
    assert_eq!(s.execution().1, ExecutionState::Aborted);
    let drift = drift_over(&mut s, 300);
    assert!(drift < 0.02, "holds after the watchdog: drift {drift}");
}

#[test]
fn depth_camera_sees_the_table_and_the_bottle() {
    let s = sim("hang");
    let p = camera::CameraParams::default();
    let (fx, fy, _, _) = p.intrinsics();
    assert!((fx - 565.6).abs() < 1.0 && (fy - 565.4).abs() < 1.0, "{fx} {fy}");
    let mut depth = vec![0u16; p.width * p.height];
    let mut ids = vec![0u8; p.width * p.height];
    let shapes = s.world_shapes();
    camera::render(&p, &s.camera_pose(), &shapes, 3, &mut depth, &mut ids);
    let valid = depth.iter().filter(|&&d| d > 0).count();
    assert!(valid > depth.len() / 2, "{valid} valid pixels");
    assert!(depth.iter().all(|&d| d == 0 || (500..=4000).contains(&d)));
    let bottle = shapes.iter().position(|w| w.object == Some(1)).unwrap();
    let bottle_px = ids.iter().filter(|&&i| i as usize == bottle + 1).count();
    assert!(bottle_px > 500, "bottle pixels {bottle_px}");
    let dets = camera::detect(
        &camera::DetectorParams {
            miss_rate: 0.0,
            false_positive_rate: 0.0,
            min_pixels: 60,
        },
        p.width,
        &ids,
        &|i| format!("obj{i}"),
        &[],
        1,
    );
    assert_eq!(dets.len(), 4, "all four objects visible: {dets:?}");
    // Determinism: the same seed renders the same frame.
    let mut again = vec![0u16; depth.len()];
    camera::render(&p, &s.camera_pose(), &shapes, 3, &mut again, &mut ids);
    assert_eq!(again, depth);
}

#[test]
fn hand_closes_on_contact_and_carries_the_object() {
    let mut s = sim("hang");
    grasp_bottle(&mut s);
    let (closure, holding) = s.hand_state(Arm::Right);
    assert_eq!(holding, Some(1), "fingers {:?}", s.fingers(Arm::Right));
    assert!(closure < 1.3, "fingers stopped on the bottle: {closure}");
    // Moving the arm carries the bottle.
    let before = s.object_pose(1).unwrap().translation.vector;
    let chain = s.robot.group("right_arm").unwrap().clone();
    let mut to = chain.gather(&s.q());
    to[0] += 0.3;
    let t = trajectory(&s, Group::RightArm, &to, 1.5);
    s.command_trajectory(&t).unwrap();
    for _ in 0..2000 {
        s.step_ms();
    }
    let after = s.object_pose(1).unwrap().translation.vector;
    assert!(
        (after - before).norm() > 0.05,
        "carried {:.3} m",
        (after - before).norm()
    );
    // Opening drops it.
    s.command_hand(Arm::Right, HandMode::Open, -0.5);
    s.step_ms();
    assert_eq!(s.hand_state(Arm::Right).1, None);
}

/// Closes the right hand on the bottle, moved into the open hand.
fn grasp_bottle(s: &mut Sim) {
    // Put the right hand around the bottle: move the bottle into the open hand instead of
    // planning a reach (the planner is another issue), then close.
    let tool = s.robot.model.link_index("right_tool_link").unwrap();
    let p = s.link_poses()[tool];
    // The bottle's axis along the hand's x (its "up" in a side grasp), centred between the fingers.
    let tool_rot = nalgebra::UnitQuaternion::from_rotation_matrix(&p.rotation);
    let bottle = s.objects.iter_mut().find(|o| o.id == 1).unwrap();
    bottle.base_from_object = nalgebra::Isometry3::from_parts(
        p.translation,
        tool_rot
            * nalgebra::UnitQuaternion::from_axis_angle(
                &nalgebra::Vector3::y_axis(),
                std::f64::consts::FRAC_PI_2,
            ),
    );
    s.command_hand(Arm::Right, HandMode::Close, 1.4);
    for _ in 0..2000 {
        s.step_ms();
    }
}

/// A sim killed mid-move and resumed from its checkpoint goes on where it was: the joints there
/// (holding, not jumping back to the start), the bottle still held and where it was; through
/// the checkpoint file and back. A state of another scene is refused and changes nothing.
#[test]
fn a_resumed_sim_goes_on_where_its_checkpoint_was_taken() {
    let mut s = sim("hang");
    grasp_bottle(&mut s);
    let chain = s.robot.group("right_arm").unwrap().clone();
    let mut to = chain.gather(&s.q());
    to[0] += 0.4;
    let t = trajectory(&s, Group::RightArm, &to, 2.0);
    s.command_trajectory(&t).unwrap();
    for _ in 0..700 {
        s.step_ms();
    }
    let dir = std::env::temp_dir().join(format!("homearm-sim-resume-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("sim.checkpoint");
    let w = CheckpointWriter::open(&path, 1).unwrap();
    w.finish(s.snapshot()).unwrap();
    let saved = checkpoint::read(&path).unwrap().unwrap().state;
    assert_eq!(saved, s.snapshot());
    // --fresh: from the scene though the checkpoint is there.
    let mut f = sim("hang");
    let (how, seq) = start_from(&mut f, &path, true);
    assert_eq!((how, seq), (Start::FreshAsAsked, 2));
    assert_eq!(f.q(), sim("hang").q());
    let (how, _) = start_from(&mut f, &path, false);
    assert_eq!(how, Start::Resumed { time_ns: s.time_ns() });
    assert_eq!(f.snapshot().q, saved.q);
    // A damaged file: said, and the sim starts from the scene.
    std::fs::write(&path, b"garbage garbage garbage garbage garbage").unwrap();
    let mut g = sim("hang");
    let (how, seq) = start_from(&mut g, &path, false);
    assert!(
        matches!(&how, Start::Refused(why) if why.contains("not a checkpoint")),
        "{how}"
    );
    assert_eq!((seq, g.q()), (1, sim("hang").q()));
    std::fs::remove_dir_all(&dir).unwrap();
    let (how, _) = start_from(&mut g, &path, false);
    assert_eq!(how, Start::Fresh);

    let mut other = Sim::new(
        robot(),
        Scene::load(&repo().join("config/scenes/shelf_counter.toml")).unwrap(),
        SimParams::default(),
        &start(&robot(), "hang"),
        1,
    )
    .unwrap();
    let before = other.snapshot();
    let e = other.resume(&saved).unwrap_err().to_string();
    assert!(e.contains("another scene"), "{e}");
    assert_eq!(other.snapshot(), before);

    let mut r = sim("hang");
    r.resume(&saved).unwrap();
    let gap = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max);
    assert!(gap(&r.q(), &s.q()) < 1e-12, "resumed where it was");
    assert!(gap(&r.q(), &start(&robot(), "hang")) > 0.1, "not back at hang");
    assert_eq!(r.hand_state(Arm::Right), s.hand_state(Arm::Right));
    let held = r.object_pose(1).unwrap();
    assert!((held.translation.vector - s.object_pose(1).unwrap().translation.vector).norm() < 1e-12);
    // It holds there (no trajectory runs on), and the bottle stays in the hand.
    let q = r.q();
    for _ in 0..500 {
        r.step_ms();
    }
    assert!(gap(&r.q(), &q) < 0.01, "holds: moved {:.4} rad", gap(&r.q(), &q));
    assert_eq!(r.hand_state(Arm::Right).1, Some(1));
    assert_eq!(r.execution().1, ExecutionState::Idle);
}

#[test]
fn range_sensors_and_joint_state() {
    let mut s = sim("wing");
    let (palm, _bottom) = s.range_readings(Arm::Right);
    // In wing the palm faces forward over the table; something is within reach or not, but a
    // reading is never negative or beyond the reach.
    if let Some(d) = palm {
        assert!((0.0..=0.7).contains(&d));
    }
    let mut m = JointStateMsg::boxed_zeroed();
    s.fill_joint_state(&mut m);
    assert_eq!(m.len as usize, s.robot.model.dof());
    assert!(m.validate().is_ok());
}

#[test]
fn deterministic_stream() {
    let run = || {
        let mut s = sim("hang");
        let wing = s.robot.named_config("right_arm", "wing").unwrap().to_vec();
        let t = trajectory(&s, Group::RightArm, &wing, 2.0);
        s.command_trajectory(&t).unwrap();
        let mut out = Vec::new();
        let mut m = JointStateMsg::boxed_zeroed();
        for _ in 0..500 {
            s.step_ms();
            s.fill_joint_state(&mut m);
            out.extend_from_slice(m.as_bytes());
        }
        out
    };
    assert_eq!(run(), run());
}

/// The sim clock is the step count: two seconds of steps are two seconds of sim time, whatever
/// the steps cost (their cost is measured by `homearm latency live`, never asserted here), and
/// an arm at rest stays at rest.
#[test]
fn each_step_advances_the_sim_clock_by_one_millisecond() {
    let mut s = sim("wing");
    let t0 = s.time_ns();
    let drift = drift_over(&mut s, 2000);
    assert_eq!(s.time_ns() - t0, 2000 * 1_000_000);
    assert!(drift < 5e-3, "an arm holding wing drifted {drift} rad in 2 s");
}
