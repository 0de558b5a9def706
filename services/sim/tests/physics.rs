//! The sim with physics (its default): a hand driven through a standing bottle tips it, an arm
//! driven into the table faults and holds, a closed grasp lifts a can and an open hand drops it
//! where it settles, a weak grip lets it slip, and the same commands give the same streams.

use homearm_test_support::repo;

use homearm_ipc_types::Payload;
use homearm_ipc_types::command::{Group, HandMode, JointTrajectory};
use homearm_ipc_types::sim::{Arm, ExecutionState, GroundTruth};
use homearm_scene::Scene;
use homearm_sim::physics::PhysicsParams;
use homearm_sim::{Sim, SimParams, fault};
use homearm_urdf::Robot;
use nalgebra::Vector3;

fn robot() -> Robot {
    Robot::from_settings(&repo().join("config/robot.toml")).unwrap()
}

fn sim_in(scene: Scene, config: &str) -> Sim {
    let r = robot();
    let q = r.both_arms_at(config, homearm_urdf::DEFAULT_NECK_RAD).unwrap();
    Sim::new(r, scene, SimParams::default(), &q, 1).unwrap()
}

/// A scene of one block (a counter) of `size` whose top is at `top`, centred under `xy`, with
/// one object standing on it there.
fn pedestal(xy: [f64; 2], size: f64, top: f64, object: &str) -> Scene {
    stand(xy, size, top, object, "counter")
}

/// [`pedestal`] of another kind of surface (a table: a top on legs).
fn stand(xy: [f64; 2], size: f64, top: f64, object: &str, kind: &str) -> Scene {
    let text = format!(
        r#"name = "pedestal"
[[surface]]
name = "block"
kind = "{kind}"
center = [{x}, {y}]
size = [{size}, {size}]
height = {top}

[[object]]
id = 1
surface = "block"
position = [{x}, {y}]
{object}
"#,
        x = xy[0],
        y = xy[1]
    );
    Scene::parse(&text, "pedestal.toml").unwrap()
}

const BOTTLE: &str = "label = \"bottle\"\nkind = \"cylinder\"\nradius = 0.035\nheight = 0.25";
const CAN: &str = "label = \"can\"\nkind = \"cylinder\"\nradius = 0.033\nheight = 0.12";

fn trajectory(s: &Sim, group: Group, to: &[f64], duration: f64) -> Box<JointTrajectory> {
    s.smooth_move(group, to, duration, 7).unwrap()
}

fn run(s: &mut Sim, ms: usize) {
    for _ in 0..ms {
        s.step_ms();
    }
}

fn tool_at(r: &Robot, q: &[f64]) -> Vector3<f64> {
    let l = r.model.link_index("right_tool_link").unwrap();
    r.model.link_poses(q)[l].translation.vector
}

/// The right tool's x axis (along a can held in a side grasp).
fn tool_up(r: &Robot, q: &[f64]) -> Vector3<f64> {
    let l = r.model.link_index("right_tool_link").unwrap();
    r.model.link_poses(q)[l].rotation * Vector3::x()
}

/// The right arm's configuration `dq` rad from the wing along the joint that lifts the tool the
/// most (for a lift) or moves it the most sideways (for a sweep), and the model configuration.
fn wing_moved(r: &Robot, lift: bool, dq: f64) -> (Vec<f64>, Vec<f64>) {
    let chain = r.group("right_arm").unwrap();
    let q0 = r.both_arms_at("wing", homearm_urdf::DEFAULT_NECK_RAD).unwrap();
    let p0 = tool_at(r, &q0);
    let mut best = (f64::MIN, Vec::new(), Vec::new());
    for k in 0..chain.dof() {
        for sign in [1.0, -1.0] {
            let mut a = chain.gather(&q0);
            a[k] += sign * dq;
            if a[k] < chain.limits[k].lower || a[k] > chain.limits[k].upper {
                continue;
            }
            let mut q = q0.clone();
            chain.scatter(&a, &mut q);
            let d = tool_at(r, &q) - p0;
            // A lift that turns the hand least (a can tilted in hand falls over when let go).
            let turned = tool_up(r, &q).dot(&tool_up(r, &q0)).clamp(-1.0, 1.0).acos();
            let score = if lift {
                d.z - 0.5 * turned
            } else {
                d.xy().norm() - d.z.abs()
            };
            if score > best.0 {
                best = (score, a, q);
            }
        }
    }
    (best.1, best.2)
}

fn truth(s: &Sim) -> Box<GroundTruth> {
    let mut g = GroundTruth::boxed_zeroed();
    s.fill_ground_truth(&mut g);
    g
}

/// The angle between an object's axis and the vertical, from the ground truth, rad.
fn tilt(g: &GroundTruth, k: usize) -> f64 {
    let [x, y, z, w] = g.quats[k];
    let q = nalgebra::UnitQuaternion::new_normalize(nalgebra::Quaternion::new(w, x, y, z));
    (q * Vector3::z()).z.clamp(-1.0, 1.0).acos()
}

/// The hand sweeping sideways through the top of a standing bottle: at its mid point.
fn sweep_scene(r: &Robot) -> (Scene, Vec<f64>) {
    let q0 = r.both_arms_at("wing", homearm_urdf::DEFAULT_NECK_RAD).unwrap();
    let (to, q1) = wing_moved(r, false, 0.9);
    let m = (tool_at(r, &q0) + tool_at(r, &q1)) / 2.0;
    // The bottle's top 5 cm above the tool's path.
    (pedestal([m.x, m.y], 0.1, m.z + 0.05 - 0.25, BOTTLE), to)
}

fn sweep_through_bottle() -> Sim {
    let r = robot();
    let (scene, to) = sweep_scene(&r);
    let mut s = sim_in(scene, "wing");
    run(&mut s, 300);
    assert!(tilt(&truth(&s), 0) < 0.01, "the bottle stands before the sweep");
    let t = trajectory(&s, Group::RightArm, &to, 1.5);
    s.command_trajectory(&t).unwrap();
    run(&mut s, 3000);
    s
}

#[test]
fn a_hand_driven_through_a_standing_bottle_tips_it() {
    let s = sweep_through_bottle();
    let g = truth(&s);
    assert!(
        tilt(&g, 0) > 1.0,
        "the bottle lies after the sweep: tilt {:.2} rad at {:?}",
        tilt(&g, 0),
        g.positions[0]
    );
    // The camera sees it where it is.
    let job = s.render_job(0, 1);
    let shape = job.shapes.iter().find(|w| w.object == Some(1)).unwrap();
    assert_eq!(shape.base_from_shape, s.object_pose(1).unwrap());
}

#[test]
fn the_same_commands_give_the_same_streams() {
    let (a, b) = (sweep_through_bottle(), sweep_through_bottle());
    let (ga, gb) = (truth(&a), truth(&b));
    assert_eq!(ga.positions[0], gb.positions[0]);
    assert_eq!(ga.quats[0], gb.quats[0]);
    assert_eq!(a.q(), b.q());
}

#[test]
fn an_arm_driven_into_the_table_faults_and_holds() {
    let scene = Scene::load(&repo().join("config/scenes/kitchen_table.toml")).unwrap();
    let mut s = sim_in(scene, "hang");
    let wing = s.robot.named_config("right_arm", "wing").unwrap().to_vec();
    // Straight from hang to wing the open fingers sweep through the table's edge.
    let t = trajectory(&s, Group::RightArm, &wing, 3.0);
    s.command_trajectory(&t).unwrap();
    let mut first = None;
    for ms in 0..3500 {
        s.step_ms();
        if first.is_none() {
            let faults = s.take_faults();
            if let Some(f) = faults.iter().find(|f| f.code == fault::COLLISION) {
                first = Some((ms, f.text.clone()));
            }
        }
    }
    let (ms, text) = first.expect("a collision fault");
    assert!(text.contains("with table") && text.contains("depth"), "{text}");
    assert!(ms < 3000, "during the motion: at {ms} ms");
    assert_eq!(s.execution().1, ExecutionState::Aborted);
    assert!(s.collision_faults() >= 1);
    // The arm holds where it stopped.
    let q = s.q();
    run(&mut s, 500);
    let moved = q
        .iter()
        .zip(s.q())
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    assert!(moved < 1e-3, "held: moved {moved} rad");
}

/// A can standing on a block, in the open right hand at the wing.
fn can_in_hand(params: PhysicsParams) -> Sim {
    let r = robot();
    let q0 = r.both_arms_at("wing", homearm_urdf::DEFAULT_NECK_RAD).unwrap();
    let p = tool_at(&r, &q0);
    let mut s = sim_in(pedestal([p.x, p.y], 0.3, p.z - 0.06, CAN), "wing");
    s.set_physics(Some(params), None);
    run(&mut s, 200);
    assert_eq!(s.collision_faults(), 0, "{:?}", s.take_faults());
    s.command_hand(Arm::Right, HandMode::Close, 1.4);
    run(&mut s, 1500);
    s
}

#[test]
fn a_closed_grasp_lifts_a_can_and_an_open_hand_drops_it_where_it_settles() {
    let mut s = can_in_hand(PhysicsParams::default());
    assert_eq!(truth(&s).held[0], 1, "held: fingers {:?}", s.fingers(Arm::Right));
    let z0 = truth(&s).positions[0][2];
    let (to, _) = wing_moved(&s.robot, true, 0.6);
    let t = trajectory(&s, Group::RightArm, &to, 1.5);
    s.command_trajectory(&t).unwrap();
    run(&mut s, 2000);
    let g = truth(&s);
    assert_eq!(g.held[0], 1);
    assert!(
        g.positions[0][2] > z0 + 0.05,
        "lifted: {} -> {}",
        z0,
        g.positions[0][2]
    );
    // Back down to where it was taken, and open: it settles on the block, upright.
    let down = s.robot.named_config("right_arm", "wing").unwrap().to_vec();
    let t = trajectory(&s, Group::RightArm, &down, 1.5);
    s.command_trajectory(&t).unwrap();
    run(&mut s, 2000);
    s.command_hand(Arm::Right, HandMode::Open, -0.5);
    run(&mut s, 2000);
    let a = truth(&s);
    run(&mut s, 100);
    let b = truth(&s);
    assert_eq!(b.held[0], 0);
    let moved = (Vector3::from(a.positions[0]) - Vector3::from(b.positions[0])).norm();
    assert!(moved < 1e-4, "at rest: moved {moved} m in 0.1 s");
    let top = s.scene.boxes[0].1.base_from_box.translation.z + s.scene.boxes[0].1.half_extents.z;
    assert!(
        b.positions[0][2] > top && b.positions[0][2] < z0 + 0.01,
        "on the block: {:?}",
        b.positions[0]
    );
    assert!(tilt(&b, 0) < 0.1, "upright: tilt {}", tilt(&b, 0));
    assert_eq!(s.collision_faults(), 0, "{:?}", s.take_faults());
}

#[test]
fn a_weak_grip_lets_a_lifted_can_slip() {
    let weak = PhysicsParams {
        grip_force_n: 0.5,
        ..PhysicsParams::default()
    };
    let mut s = can_in_hand(weak);
    assert_eq!(
        truth(&s).held[0],
        0,
        "0.5 N per finger cannot hold a can against gravity"
    );
    assert!(s.take_faults().iter().any(|f| f.code == fault::SLIPPED));
}

/// A held object weighs on the arm: lifted the same way, the arm holding the can holds more
/// torque against gravity than the one whose hand left it behind, by the can's weight at its
/// distance from each joint (the sim's gravity load; the joint efforts at rest show it only
/// within the joints' stiction).
#[test]
fn a_held_can_weighs_on_the_arm() {
    let lifted = |close: bool| {
        let r = robot();
        let q0 = r.both_arms_at("wing", homearm_urdf::DEFAULT_NECK_RAD).unwrap();
        let p = tool_at(&r, &q0);
        let mut s = sim_in(pedestal([p.x, p.y], 0.3, p.z - 0.06, CAN), "wing");
        s.set_physics(Some(PhysicsParams::default()), None);
        run(&mut s, 200);
        if close {
            s.command_hand(Arm::Right, HandMode::Close, 1.4);
        }
        run(&mut s, 1500);
        let (to, _) = wing_moved(&s.robot, true, 0.6);
        let t = trajectory(&s, Group::RightArm, &to, 1.5);
        s.command_trajectory(&t).unwrap();
        run(&mut s, 2000);
        s
    };
    let (held, free) = (lifted(true), lifted(false));
    assert_eq!((truth(&held).held[0], truth(&free).held[0]), (1, 0));
    let m = &held.robot.model;
    let poses = m.link_poses(&held.q());
    let hand = m.require_link("right_hand_link").unwrap();
    let centre = Vector3::from(truth(&held).positions[0]);
    let mass = PhysicsParams::default().density("can") * std::f64::consts::PI * 0.033 * 0.033 * 0.12;
    let weight = Vector3::new(0.0, 0.0, -9.81 * mass);
    let load = m.point_load_torques(&poses, hand, &centre, &weight);
    assert!(load.iter().any(|t| t.abs() > 0.5), "{load:?}");
    for (v, t) in load.iter().enumerate() {
        let more = held.gravity_load()[v] - free.gravity_load()[v];
        // The arms stand alike (the fingers apart: the held one closed around the can).
        let finger = m.joints[m.variables[v]].name.contains("finger");
        assert!(
            finger || (more - t).abs() < 0.05,
            "{}: {more} N m more, the can's weight {t}",
            m.joints[m.variables[v]].name
        );
    }
}
