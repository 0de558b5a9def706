//! Payload-aware motion, in process: the planner times a carry for the can in the hand (its
//! weight slows each joint along the torque-speed line), and the sim, whose arm feels the
//! weight, follows that timing as closely as the unloaded arm follows the unloaded timing.

use std::time::Duration;

use homearm_collision::CollisionWorld;
use homearm_collision::held::{Held, holding};
use homearm_ipc_types::Payload;
use homearm_ipc_types::command::{Group, HandMode, JointTrajectory};
use homearm_ipc_types::sim::{Arm, ExecutionState, GroundTruth};
use homearm_planner::settings::PlannerSettings;
use homearm_planner::timing::Timed;
use homearm_planner::{Method, Outcome, Planner, Termination};
use homearm_scene::Scene;
use homearm_sim::physics::PhysicsParams;
use homearm_sim::{Sim, SimParams};
use homearm_test_support::repo;
use homearm_urdf::{AcmOptions, AllowedCollisionMatrix, Pose, Robot};
use nalgebra::Vector3;

const GROUP: &str = "right_arm";

fn robot() -> Robot {
    Robot::from_settings(&repo().join("config/robot.toml")).unwrap()
}

/// A block under the right tool at wing, with a can of `density` on it between the open fingers
/// (none for `None`); the sim with physics, the hand closed on it when there is one.
fn sim_with_can(density: Option<f64>) -> Sim {
    let r = robot();
    let q = r.both_arms_at("wing", homearm_urdf::DEFAULT_NECK_RAD).unwrap();
    let tool = r.model.link_poses(&q)[r.model.require_link("right_tool_link").unwrap()]
        .translation
        .vector;
    let can = match density {
        Some(_) => format!(
            "[[object]]\nid = 1\nsurface = \"block\"\nposition = [{}, {}]\nlabel = \"can\"\nkind = \"cylinder\"\nradius = 0.033\nheight = 0.12\n",
            tool.x, tool.y
        ),
        None => String::new(),
    };
    let text = format!(
        "name = \"block\"\n[[surface]]\nname = \"block\"\nkind = \"counter\"\ncenter = [{}, {}]\nsize = [0.3, 0.3]\nheight = {}\n{can}",
        tool.x,
        tool.y,
        tool.z - 0.06
    );
    let scene = Scene::parse(&text, "block.toml").unwrap();
    let mut s = Sim::new(r, scene, SimParams::default(), &q, 1).unwrap();
    let mut params = PhysicsParams::default();
    if let Some(d) = density {
        params.density_kg_m3.insert("can".into(), d);
    }
    s.set_physics(Some(params), None);
    for _ in 0..200 {
        s.step_ms();
    }
    if density.is_some() {
        s.command_hand(Arm::Right, HandMode::Close, 1.4);
    }
    for _ in 0..1500 {
        s.step_ms();
    }
    s
}

fn truth(s: &Sim) -> Box<GroundTruth> {
    let mut g = GroundTruth::boxed_zeroed();
    s.fill_ground_truth(&mut g);
    g
}

/// The planner for the right arm holding `held` (`None`: nothing), in `scene` without the can.
fn planner(r: &Robot, scene: &Scene, held: Option<&Held>) -> Planner {
    let cache = std::env::temp_dir().join("homearm-payload-test-cache");
    let acm = AllowedCollisionMatrix::load_or_compute(&r.model, &AcmOptions::default(), &cache).unwrap();
    let q = r.both_arms_at("wing", homearm_urdf::DEFAULT_NECK_RAD).unwrap();
    let (robot, acm) = match held {
        Some(h) => holding(r, &acm, GROUP, h).unwrap(),
        None => (r.clone(), acm),
    };
    let world = CollisionWorld::from_scene(scene, Some(1));
    Planner::new(&robot, &acm, GROUP, world, &q, PlannerSettings::default()).unwrap()
}

/// Executes `t` on `s`; the largest tracking error seen, rad.
fn follow(s: &mut Sim, t: &Timed, id: u64) -> f64 {
    let mut m = JointTrajectory::boxed_zeroed();
    m.trajectory_id = id;
    m.group = Group::RightArm as u32;
    let (n, points) = t.write_points(&mut m.time_s, &mut m.positions, &mut m.velocities);
    m.n_joints = n as u32;
    m.n_points = points as u32;
    s.command_trajectory(&m).unwrap();
    let mut worst = 0.0f64;
    for _ in 0..((t.t.last().unwrap() + 1.0) * 1000.0) as usize {
        s.step_ms();
        worst = worst.max(s.execution().3);
    }
    assert_eq!(
        s.execution().1,
        ExecutionState::Succeeded,
        "{:?}",
        s.take_faults()
    );
    worst
}

#[test]
fn a_loaded_carry_is_followed_as_closely_as_an_unloaded_one() {
    let r = robot();
    let chain = r.group(GROUP).unwrap();
    let mut loaded = sim_with_can(Some(2400.0));
    assert_eq!(truth(&loaded).held[0], 1, "the hand holds the can");
    let q = loaded.q();
    let tool = chain.fk(&chain.gather(&q));
    let can = Vector3::from(truth(&loaded).positions[0]);
    let mass = 2400.0 * std::f64::consts::PI * 0.033 * 0.033 * 0.12;
    let held = Held {
        geometry: homearm_urdf::Geometry::Cylinder {
            radius: 0.033,
            half_length: 0.06,
        },
        tip_from_object: tool.inverse() * Pose::translation(can.x, can.y, can.z),
        object_id: homearm_ipc_types::perception::NO_OBJECT,
        mass_kg: mass,
    };
    let start = chain.gather(&q);
    let mut goal = start.clone();
    goal[2] -= 0.6;
    let term = || Termination::after(Duration::from_secs(5));
    let method = Method::TrajOpt {
        seed: "straight".into(),
    };
    let plan = |p: &Planner| {
        let out = p.plan(&start, std::slice::from_ref(&goal), &method, &term());
        assert_eq!(out.outcome, Outcome::Success, "{}", out.detail);
        out.trajectory.unwrap()
    };
    let scene = loaded.scene.clone();
    let slow = plan(&planner(&r, &scene, Some(&held)));
    let weightless = Held {
        mass_kg: 0.0,
        ..held.clone()
    };
    let fast = plan(&planner(&r, &scene, Some(&weightless)));
    let e_loaded = follow(&mut loaded, &slow, 11);
    let mut empty = sim_with_can(None);
    let bare = plan(&planner(&r, &scene, None));
    let e_bare = follow(&mut empty, &bare, 12);
    let mut rushed = sim_with_can(Some(2400.0));
    let e_rushed = follow(&mut rushed, &fast, 13);
    eprintln!(
        "mass {mass:.2} kg: loaded timing {:.3} s, error {e_loaded:.4}; unloaded timing {:.3} s: on the empty arm {e_bare:.4}, on the loaded arm {e_rushed:.4}",
        slow.t.last().unwrap(),
        fast.t.last().unwrap()
    );
    assert!(slow.t.last() > fast.t.last(), "the can's weight slows the timing");
    assert!(
        e_loaded <= e_bare * 1.25 + 1e-4,
        "followed loaded ({e_loaded} rad) as closely as unloaded ({e_bare} rad)"
    );
}
