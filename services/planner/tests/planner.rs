//! The planner on small problems with known answers, the swept-collision regression, and bad input.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use nalgebra::{Isometry3, Vector3};

use homearm_collision::CollisionWorld;
use homearm_planner::settings::PlannerSettings;
use homearm_planner::trajopt::{TrajOpt, TrajOptProblem, TrajOptStatus};
use homearm_planner::{Method, Outcome, Planner, Termination};
use homearm_urdf::{AcmOptions, AllowedCollisionMatrix, Robot};

const GROUP: &str = "right_arm";

fn robot() -> Robot {
    Robot::from_settings(&PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../config/robot.toml")).unwrap()
}

fn acm(r: &Robot) -> AllowedCollisionMatrix {
    let cache = std::env::temp_dir().join("homearm-planner-test-cache");
    AllowedCollisionMatrix::load_or_compute(&r.model, &AcmOptions::default(), &cache).unwrap()
}

/// The rest of the robot: the left arm hanging.
fn q_base(r: &Robot) -> Vec<f64> {
    let mut q = vec![0.0; r.model.dof()];
    r.group("left_arm")
        .unwrap()
        .scatter(r.named_config("left_arm", "hang").unwrap(), &mut q);
    q
}

fn natural(r: &Robot) -> Vec<f64> {
    r.named_config(GROUP, "natural").unwrap().to_vec()
}

/// `natural` with joint 1 moved by `d`.
fn swung(r: &Robot, d: f64) -> Vec<f64> {
    let mut q = natural(r);
    q[0] += d;
    q
}

fn planner(r: &Robot, world: CollisionWorld, settings: PlannerSettings) -> Planner {
    Planner::new(r, &acm(r), GROUP, world, &q_base(r), settings).unwrap()
}

/// Where the right arm's tool is at `q` (robot alone).
fn tool_at(r: &Robot, q: &[f64]) -> Vector3<f64> {
    let probe = planner(r, CollisionWorld::default(), PlannerSettings::default());
    let mut ws = probe.checker.workspace();
    probe.checker.set_configuration(q, &mut ws);
    ws.poses[probe.ee_link].translation.vector
}

/// A joint-goal problem from `seed` with the natural configuration as nominal, no Cartesian
/// terms.
fn joint_problem(r: &Robot, p: &Planner, seed: Vec<Vec<f64>>) -> TrajOptProblem {
    TrajOptProblem {
        seed,
        nominal: natural(r),
        weights: p.weights.clone(),
        cartesian: Vec::new(),
        ee_link: p.ee_link,
        goal_position: None,
    }
}

/// `t_count` waypoints evenly along the joint-space line from `a` to `b`.
fn line(a: &[f64], b: &[f64], t_count: usize) -> Vec<Vec<f64>> {
    (0..t_count)
        .map(|t| {
            let f = t as f64 / (t_count - 1) as f64;
            a.iter().zip(b).map(|(x, y)| x + (y - x) * f).collect()
        })
        .collect()
}

fn straight() -> Method {
    Method::TrajOpt {
        seed: "straight".into(),
    }
}

/// In free space with only the velocity cost, the optimum is the straight line with equal steps:
/// from a bent seed the optimizer must get there.
#[test]
fn free_space_optimum_is_the_straight_line() {
    let r = robot();
    let mut s = PlannerSettings::default();
    s.trajopt.nominal_cost = 0.0;
    s.trajopt.waypoints = 8;
    s.trajopt.improve_ratio = 1e-6;
    let p = planner(&r, CollisionWorld::default(), s.clone());
    let (a, b) = (swung(&r, -0.3), swung(&r, 0.3));
    let t_count = s.trajopt.waypoints;
    let line = line(&a, &b, t_count);
    let mut seed = line.clone();
    for (t, w) in seed.iter_mut().enumerate().take(t_count - 1).skip(1) {
        w[3] += 0.2 * (t as f64).sin();
        w[1] -= 0.1;
    }
    let mut opt = TrajOpt::new(&p.checker, s.trajopt);
    let problem = joint_problem(&r, &p, seed);
    let res = opt.optimize(&problem, &Termination::after(Duration::from_secs(60)));
    assert_eq!(res.status, TrajOptStatus::Converged);
    for (w, l) in res.waypoints.iter().zip(&line) {
        for (x, y) in w.iter().zip(l) {
            assert!((x - y).abs() < 1e-3, "waypoint {w:?} vs line {l:?}");
        }
    }
}

/// Skipping the pairs distance bounds prove irrelevant changes nothing of the optimization:
/// the same waypoints to the bit, in the same iterations, on a problem with a panel across the
/// path and a table under it (many contacts within the horizon).
#[test]
fn skipping_proven_pairs_gives_the_same_optimization() {
    let r = robot();
    let s = PlannerSettings::default();
    let (a, b) = (swung(&r, -0.6), swung(&r, 0.6));
    let (pm, pa) = (tool_at(&r, &natural(&r)), tool_at(&r, &a));
    let mut world = CollisionWorld::default();
    world.add_box(
        "panel".into(),
        &Isometry3::translation(pm.x, pm.y, pm.z),
        Vector3::new(0.005, 0.06, 0.06),
    );
    world.add_box(
        "table".into(),
        &Isometry3::translation(pa.x, pa.y, pa.z - 0.12),
        Vector3::new(0.5, 0.8, 0.02),
    );
    let p = planner(&r, world, s.clone());
    let problem = joint_problem(&r, &p, line(&a, &b, s.trajopt.waypoints));
    let run = |skip: bool| {
        let mut opt = TrajOpt::new(&p.checker, s.trajopt);
        opt.skip_proven_pairs = skip;
        opt.optimize(&problem, &Termination::after(Duration::from_secs(60)))
    };
    let (with, without) = (run(true), run(false));
    assert!(with.iterations > 1, "{with:?}");
    assert_eq!(with.waypoints, without.waypoints);
    assert_eq!(
        (with.iterations, with.status, with.cost),
        (without.iterations, without.status, without.cost)
    );
}

/// A thin panel across the hand's path, exactly between two waypoints of the straight seed: every
/// waypoint is clear, the segment between two of them is not. The swept samples must see it;
/// the plan that comes out is valid, checked here independently at a finer step.
#[test]
fn thin_wall_between_waypoints_is_not_jumped_over() {
    let r = robot();
    let mut s = PlannerSettings::default();
    s.trajopt.waypoints = 4;
    // Few waypoints far apart: the end-effector step limit is not what this test is about.
    s.trajopt.max_ee_step_m = 1.0;
    let (a, b) = (swung(&r, -0.6), swung(&r, 0.6));
    let (pa, pb, pm) = (tool_at(&r, &a), tool_at(&r, &b), tool_at(&r, &natural(&r)));
    let dir = (pb - pa).normalize();
    // 1 cm thick along the motion, 12 cm across: room to go around.
    let rot = nalgebra::UnitQuaternion::rotation_between(&Vector3::x(), &dir).unwrap();
    let mut world = CollisionWorld::default();
    world.add_box(
        "panel".into(),
        &Isometry3::from_parts(pm.into(), rot),
        Vector3::new(0.005, 0.06, 0.06),
    );
    let p = planner(&r, world, s.clone());
    let mut ws = p.checker.workspace();
    let lerp = |f: f64| -> Vec<f64> { a.iter().zip(&b).map(|(x, y)| x + (y - x) * f).collect() };
    let t_count = s.trajopt.waypoints;
    for t in 0..t_count {
        p.checker
            .set_configuration(&lerp(t as f64 / (t_count - 1) as f64), &mut ws);
        let c = p.checker.clearance(&ws, 1.0, f64::NEG_INFINITY);
        assert!(
            c > s.trajopt.self_margin_m,
            "waypoint {t} of the seed is not clear ({c})"
        );
    }
    p.checker.set_configuration(&lerp(0.5), &mut ws);
    assert!(
        p.checker.clearance(&ws, 1.0, f64::NEG_INFINITY) < 0.0,
        "the seed's middle must cross the panel"
    );
    let seed: Vec<Vec<f64>> = (0..t_count)
        .map(|t| lerp(t as f64 / (t_count - 1) as f64))
        .collect();
    let problem = joint_problem(&r, &p, seed);
    let crosses = |w: &[Vec<f64>], ws: &mut homearm_collision::checker::Workspace| {
        w.windows(2).any(|seg| {
            (0..=200).any(|i| {
                let f = i as f64 / 200.0;
                let q: Vec<f64> = seg[0].iter().zip(&seg[1]).map(|(x, y)| x + (y - x) * f).collect();
                p.checker.set_configuration(&q, ws);
                p.checker.clearance(ws, 1.0, f64::NEG_INFINITY) < 0.0
            })
        })
    };
    let long = Termination::after(Duration::from_secs(30));
    // Waypoints only (one sample per segment): the optimizer is blind to the panel.
    let mut blind = s.trajopt;
    blind.swept_step_rad = 100.0;
    let r_blind = TrajOpt::new(&p.checker, blind).optimize(&problem, &long);
    assert_eq!(r_blind.status, TrajOptStatus::Converged);
    assert!(
        crosses(&r_blind.waypoints, &mut ws),
        "the blind optimizer's result should cross"
    );
    // Swept samples: it either routes around or says it cannot; it never converges through.
    let r_swept = TrajOpt::new(&p.checker, s.trajopt).optimize(&problem, &long);
    if r_swept.status == TrajOptStatus::Converged {
        assert!(
            !crosses(&r_swept.waypoints, &mut ws),
            "converged through the panel"
        );
    } else {
        assert_eq!(r_swept.status, TrajOptStatus::Infeasible);
        assert!(r_swept.violation > 0.0);
    }
    // And the planner never reports a crossing plan as a success.
    let plan = p.plan(&a, std::slice::from_ref(&b), &straight(), &long);
    if plan.outcome != Outcome::Success {
        return;
    }
    let tr = plan.trajectory.unwrap();
    let steps = 4000;
    for i in 0..=steps {
        let (q, _) = tr.sample(tr.duration() * i as f64 / steps as f64);
        p.checker.set_configuration(&q, &mut ws);
        let c = p.checker.clearance(&ws, 1.0, f64::NEG_INFINITY);
        assert!(c >= 0.0, "the plan crosses the panel at step {i} (clearance {c})");
    }
}

/// BiRRT finds a valid path around the same kind of obstacle.
#[test]
fn birrt_plans_around_a_box() {
    let r = robot();
    let (a, b) = (swung(&r, -0.5), swung(&r, 0.5));
    let pm = tool_at(&r, &natural(&r));
    let mut world = CollisionWorld::default();
    world.add_box(
        "box".into(),
        &Isometry3::translation(pm.x, pm.y, pm.z),
        Vector3::new(0.05, 0.05, 0.05),
    );
    let p = planner(&r, world, PlannerSettings::default());
    let plan = p.plan(
        &a,
        std::slice::from_ref(&b),
        &Method::BiRrt,
        &Termination::after(Duration::from_secs(30)),
    );
    assert_eq!(plan.outcome, Outcome::Success, "{}", plan.detail);
    let checks = plan.checks.unwrap();
    assert!(checks.valid && checks.min_clearance_m >= 0.0);
    let tr = plan.trajectory.unwrap();
    assert_eq!(tr.q[0], a);
    assert!(
        tr.q.last()
            .unwrap()
            .iter()
            .zip(&b)
            .all(|(x, y)| (x - y).abs() < 1e-9)
    );
}

/// Bad requests give the matching outcome, never a panic.
#[test]
fn bad_requests_give_outcomes() {
    let r = robot();
    let q = natural(&r);
    let pm = tool_at(&r, &q);
    let mut world = CollisionWorld::default();
    world.add_box(
        "block".into(),
        &Isometry3::translation(pm.x, pm.y, pm.z),
        Vector3::new(0.04, 0.04, 0.04),
    );
    let p = planner(&r, world, PlannerSettings::default());
    let free = swung(&r, -0.6);
    let long = Termination::after(Duration::from_secs(30));
    for method in [straight(), Method::BiRrt] {
        let run = |start: &[f64], goals: &[Vec<f64>], term: &Termination| p.plan(start, goals, &method, term);
        assert_eq!(
            run(&q, std::slice::from_ref(&free), &long).outcome,
            Outcome::StartInCollision
        );
        assert_eq!(
            run(&free, std::slice::from_ref(&q), &long).outcome,
            Outcome::GoalInCollision
        );
        assert_eq!(run(&free, &[], &long).outcome, Outcome::NoIkSolution);
        let mut outside = free.clone();
        outside[3] = 10.0;
        let o = run(&outside, std::slice::from_ref(&q), &long);
        assert_eq!(o.outcome, Outcome::StartInCollision);
        assert!(o.detail.contains("outside its limits"), "{}", o.detail);
        let mut nan = free.clone();
        nan[2] = f64::NAN;
        assert_eq!(
            run(&nan, std::slice::from_ref(&free), &long).outcome,
            Outcome::StartInCollision
        );
        assert_eq!(
            run(&free, std::slice::from_ref(&nan), &long).outcome,
            Outcome::GoalInCollision
        );
        assert_eq!(
            run(&free, &[vec![0.0; 3]], &long).outcome,
            Outcome::GoalInCollision
        );
        // An exhausted deadline and a raised cancel flag stop the planner before its first step.
        let other = swung(&r, 0.6);
        assert_eq!(
            run(
                &free,
                std::slice::from_ref(&other),
                &Termination::after(Duration::ZERO)
            )
            .outcome,
            Outcome::Timeout
        );
        let flag = Arc::new(AtomicBool::new(true));
        let cancelled = Termination::after(Duration::from_secs(30)).with_cancel(flag);
        assert_eq!(
            run(&free, std::slice::from_ref(&other), &cancelled).outcome,
            Outcome::Cancelled
        );
    }
}

/// Without a goal configuration: the hand's origin ends within the tolerance of a position.
#[test]
fn position_goal_is_reached() {
    let r = robot();
    let p = planner(&r, CollisionWorld::default(), PlannerSettings::default());
    let start = swung(&r, -0.4);
    let mut ws = p.checker.workspace();
    p.checker.set_configuration(&swung(&r, 0.3), &mut ws);
    let target = ws.poses[p.ee_link].translation.vector + Vector3::new(0.0, 0.0, 0.05);
    let plan = p.plan_to_position(
        &start,
        &target,
        0.01,
        None,
        &straight(),
        &Termination::after(Duration::from_secs(30)),
    );
    assert_eq!(plan.outcome, Outcome::Success, "{}", plan.detail);
    let tr = plan.trajectory.unwrap();
    p.checker.set_configuration(tr.q.last().unwrap(), &mut ws);
    let err = ws.poses[p.ee_link].translation.vector - target;
    assert!(
        err.amax() <= 0.01 + homearm_planner::trajopt::CONSTRAINT_TOL_M,
        "{err:?}"
    );
    assert!(plan.checks.unwrap().valid);
    // BiRRT needs a configuration goal: a value, not a panic.
    let b = p.plan_to_position(
        &start,
        &target,
        0.01,
        None,
        &Method::BiRrt,
        &Termination::after(Duration::from_secs(1)),
    );
    assert_eq!(b.outcome, Outcome::Infeasible);
}

/// Eq. (1)'s Cartesian term: a heavy term on the tool point at a middle waypoint pulls that
/// waypoint's tool 5 cm up, where it ends within millimetres; start and goal stay put.
#[test]
fn a_cartesian_term_pulls_its_link_point_to_the_target() {
    use homearm_planner::trajopt::CartesianTerm;
    let r = robot();
    let mut s = PlannerSettings::default();
    s.trajopt.waypoints = 5;
    s.trajopt.improve_ratio = 1e-6;
    let p = planner(&r, CollisionWorld::default(), s.clone());
    let q = natural(&r);
    let up = tool_at(&r, &q) + Vector3::new(0.0, 0.0, 0.05);
    let problem = TrajOptProblem {
        seed: vec![q.clone(); 5],
        nominal: q.clone(),
        weights: p.weights.clone(),
        cartesian: vec![CartesianTerm {
            waypoint: 2,
            link: p.ee_link,
            point_in_link: Vector3::zeros(),
            relative_to: None,
            target: up,
            weight: 1e4,
        }],
        ee_link: p.ee_link,
        goal_position: None,
    };
    let res =
        TrajOpt::new(&p.checker, s.trajopt).optimize(&problem, &Termination::after(Duration::from_secs(30)));
    assert_eq!(res.status, TrajOptStatus::Converged);
    let err = (tool_at(&r, &res.waypoints[2]) - up).norm();
    assert!(err < 0.005, "the tool ends {err} m from the target");
    assert_eq!(res.waypoints[0], q);
    assert_eq!(res.waypoints[4], q);
    // Without the term nothing moves.
    let still = TrajOptProblem {
        cartesian: Vec::new(),
        ..problem
    };
    let res =
        TrajOpt::new(&p.checker, s.trajopt).optimize(&still, &Termination::after(Duration::from_secs(30)));
    assert!((tool_at(&r, &res.waypoints[2]) - up).norm() > 0.045);
}

/// A position goal with a desired orientation (the Cartesian frame term): the hand ends close to
/// the orientation of a configuration known to reach the position with it; without the term it
/// ends far from it.
#[test]
fn a_position_goal_with_an_orientation_turns_the_hand() {
    let r = robot();
    let p = planner(&r, CollisionWorld::default(), PlannerSettings::default());
    let mut goal = swung(&r, 0.3);
    goal[4] += 0.8;
    goal[5] -= 0.5;
    let mut ws = p.checker.workspace();
    p.checker.set_configuration(&goal, &mut ws);
    let want = ws.poses[p.ee_link];
    let rotation = want.rotation;
    let start = swung(&r, -0.4);
    let term = Termination::after(Duration::from_secs(30));
    let angle = |orientation: Option<&nalgebra::Rotation3<f64>>| -> f64 {
        let plan = p.plan_to_position(
            &start,
            &want.translation.vector,
            0.01,
            orientation,
            &straight(),
            &term,
        );
        assert_eq!(plan.outcome, Outcome::Success, "{}", plan.detail);
        let mut ws = p.checker.workspace();
        p.checker
            .set_configuration(plan.trajectory.unwrap().q.last().unwrap(), &mut ws);
        ws.poses[p.ee_link].rotation.angle_to(&rotation).to_degrees()
    };
    let (with, without) = (angle(Some(&rotation)), angle(None));
    assert!(with < 10.0, "with the term the hand ends {with} degrees off");
    assert!(
        without > 2.0 * with + 10.0,
        "{without} degrees off without the term, {with} with"
    );
}

/// A position goal's last waypoint is free: the optimizer must check it for collisions too. Table
/// II's pose 2 from wing with the hand asked to approach straight from the base: the optimum of
/// the cost puts the forearm into the body at the last waypoint, which an optimizer sampling
/// only up to each segment's end (not the free end itself) called converged; dense validation
/// then refused it.
#[test]
fn a_free_last_waypoint_is_checked_for_collisions() {
    let r = robot();
    let config = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../config");
    let settings = PlannerSettings::load(&config.join("planner.toml")).unwrap();
    let scene = homearm_scene::Scene::load(&config.join("scenes/table2.toml")).unwrap();
    let p = planner(&r, CollisionWorld::from_scene(&scene, Some(1)), settings);
    let z = Vector3::new(0.9269468132231584, -0.37519275773318317, 0.0);
    let x = Vector3::z();
    let rotation =
        nalgebra::Rotation3::from_matrix_unchecked(nalgebra::Matrix3::from_columns(&[x, z.cross(&x), z]));
    let target = Vector3::new(0.3643831912066105, -0.147488434536009, 0.83);
    let start = r.named_config(GROUP, "wing").unwrap().to_vec();
    let plan = p.plan_to_position(
        &start,
        &target,
        0.01,
        Some(&rotation),
        &straight(),
        &Termination::after(Duration::from_secs(30)),
    );
    assert_eq!(plan.outcome, Outcome::Success, "{}", plan.detail);
    assert!(plan.checks.unwrap().valid);
}

/// The arm with the waist (8 joints, the waist first): every seed builds (the `over` seed's
/// 7-value via_q gets the natural waist in front), and each plans a move that bends the waist,
/// validated.
#[test]
fn the_arm_with_the_waist_plans_with_every_seed() {
    let r = robot();
    let group = "right_arm_with_torso";
    let settings =
        PlannerSettings::load(&PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../config/planner.toml"))
            .unwrap();
    let p = Planner::new(
        &r,
        &acm(&r),
        group,
        CollisionWorld::default(),
        &q_base(&r),
        settings.clone(),
    )
    .unwrap();
    let start = r.named_config(group, "wing").unwrap().to_vec();
    let mut goal = start.clone();
    goal[0] = 0.15;
    for s in &settings.seeds {
        let plan = p.plan(
            &start,
            std::slice::from_ref(&goal),
            &Method::TrajOpt { seed: s.name.clone() },
            &Termination::after(Duration::from_secs(30)),
        );
        assert_eq!(plan.outcome, Outcome::Success, "seed {}: {}", s.name, plan.detail);
        assert!(plan.checks.unwrap().valid);
        let tr = plan.trajectory.unwrap();
        assert!(tr.q.iter().all(|q| q.len() == 8));
        assert!(
            (tr.q.last().unwrap()[0] - 0.15).abs() < 1e-6,
            "the waist bent to its goal"
        );
    }
}

/// The smallest clearance from the world over `traj` (each segment in 20 steps) for `p`'s
/// checker.
fn world_clearance_along(p: &Planner, traj: &[Vec<f64>]) -> f64 {
    let mut ws = p.checker.workspace();
    let mut least = f64::INFINITY;
    for w in traj.windows(2) {
        for k in 0..=20 {
            let f = k as f64 / 20.0;
            let q: Vec<f64> = w[0].iter().zip(&w[1]).map(|(a, b)| a + (b - a) * f).collect();
            p.checker.set_configuration(&q, &mut ws);
            least = least.min(p.checker.clearances(&ws, 1.0).world_m);
        }
    }
    least
}

/// A carry whose straight motion would sweep the held bottle (hanging 12 cm under the tool)
/// through a block the arm itself passes over: planned with the bottle in the hand, the path
/// keeps the bottle clear of it; planned without, the same request takes a path on which the
/// bottle hits it.
#[test]
fn a_carry_plans_the_held_object_around_a_second_one() {
    use homearm_collision::held::{HELD_LINK, Held, holding};
    use homearm_urdf::{Geometry, Pose};
    let r = robot();
    // The second joint swings the hand sideways at about 0.85 m: y -0.40 to -0.17 m.
    let turned = |d: f64| {
        let mut q = natural(&r);
        q[1] += d;
        q
    };
    let (start, goal) = (turned(0.45), turned(-0.1));
    let probe = planner(&r, CollisionWorld::default(), PlannerSettings::default());
    let tip = |q: &[f64]| probe.link_pose_at(q, "right_tool_link").unwrap();
    let at_start = tip(&start);
    // Upright in the world, its centre at the tool.
    let upright = Pose::from_parts(at_start.translation, nalgebra::Rotation3::identity());
    let held = Held {
        geometry: Geometry::Cylinder {
            radius: 0.03,
            half_length: 0.12,
        },
        tip_from_object: at_start.inverse() * upright,
        object_id: homearm_ipc_types::perception::NO_OBJECT,
        mass_kg: 0.3,
    };
    // A block under the tool halfway, its top 8 cm below it: in the bottle's way, not the hand's.
    let mid = tip(&turned(0.175)).translation.vector;
    let mut world = CollisionWorld::default();
    world.add_box(
        "block".into(),
        &Isometry3::translation(mid.x, mid.y, mid.z - 0.13),
        Vector3::new(0.04, 0.04, 0.05),
    );
    let (robot_h, acm_h) = holding(&r, &acm(&r), GROUP, &held).unwrap();
    let with = Planner::new(
        &robot_h,
        &acm_h,
        GROUP,
        world.clone(),
        &q_base(&r),
        PlannerSettings::default(),
    )
    .unwrap();
    let without = planner(&r, world, PlannerSettings::default());
    let term = || Termination::after(Duration::from_secs(5));
    let method = Method::TrajOpt {
        seed: "straight".into(),
    };
    let bare = without.plan(&start, std::slice::from_ref(&goal), &method, &term());
    assert_eq!(bare.outcome, Outcome::Success, "{}", bare.detail);
    let bare_q = bare.trajectory.unwrap().q;
    assert!(
        world_clearance_along(&without, &bare_q) > 0.0,
        "the arm alone passes the block"
    );
    assert!(
        world_clearance_along(&with, &bare_q) < 0.0,
        "that path sweeps the bottle through it"
    );
    let carried = with.plan(&start, std::slice::from_ref(&goal), &method, &term());
    assert_eq!(carried.outcome, Outcome::Success, "{}", carried.detail);
    let q = carried.trajectory.unwrap().q;
    assert!(world_clearance_along(&with, &q) > 0.0, "the bottle kept clear");
    // The bottle stays where the hand holds it.
    let bottle = with.link_pose_at(q.last().unwrap(), HELD_LINK).unwrap();
    let expected = tip(q.last().unwrap()) * held.tip_from_object;
    assert!((bottle.translation.vector - expected.translation.vector).norm() < 1e-12);
}

/// A held object's weight slows the planned motion (its torque takes a share of each joint's
/// limit, and the torque-speed line leaves less speed): the same carry with 2 kg in the hand
/// takes longer than with a weightless one, whose timing is the arm's own.
#[test]
fn a_loaded_carry_is_timed_slower() {
    use homearm_collision::held::{Held, holding};
    use homearm_urdf::{Geometry, Pose};
    let r = robot();
    let (start, goal) = (natural(&r), swung(&r, 0.6));
    let held = |mass_kg: f64| Held {
        geometry: Geometry::Cylinder {
            radius: 0.03,
            half_length: 0.05,
        },
        tip_from_object: Pose::translation(0.0, 0.0, 0.02),
        object_id: homearm_ipc_types::perception::NO_OBJECT,
        mass_kg,
    };
    let method = Method::TrajOpt {
        seed: "straight".into(),
    };
    let plan = |mass: f64| {
        let (rh, ah) = holding(&r, &acm(&r), GROUP, &held(mass)).unwrap();
        let p = Planner::new(
            &rh,
            &ah,
            GROUP,
            CollisionWorld::default(),
            &q_base(&r),
            PlannerSettings::default(),
        )
        .unwrap();
        let out = p.plan(
            &start,
            std::slice::from_ref(&goal),
            &method,
            &Termination::after(Duration::from_secs(5)),
        );
        assert_eq!(out.outcome, Outcome::Success, "{}", out.detail);
        let t = out.trajectory.unwrap();
        let (vmax, limits) = p.loaded_limits(&t.q);
        (t, vmax, limits, p.vmax.clone())
    };
    let bare = planner(&r, CollisionWorld::default(), PlannerSettings::default());
    let unloaded = bare.plan(
        &start,
        std::slice::from_ref(&goal),
        &method,
        &Termination::after(Duration::from_secs(5)),
    );
    let (light, v0, l0, own) = plan(0.0);
    assert_eq!(
        (v0, l0),
        (own, PlannerSettings::default().timing),
        "weightless: the arm's own limits"
    );
    assert_eq!(
        light.t.last(),
        unloaded.trajectory.unwrap().t.last(),
        "timed as without it"
    );
    let (heavy, v2, l2, own) = plan(2.0);
    assert!(v2.iter().zip(&own).all(|(a, b)| a <= b) && v2.iter().zip(&own).any(|(a, b)| a < &(b * 0.95)));
    assert!(l2.accel_limit < PlannerSettings::default().timing.accel_limit);
    let (a, b) = (light.t.last().unwrap(), heavy.t.last().unwrap());
    assert!(b > a, "loaded {b} s, unloaded {a} s");
    for qd in &heavy.qd {
        for (v, m) in qd.iter().zip(&v2) {
            assert!(v.abs() <= m * (1.0 + 1e-9), "within the loaded speed limits");
        }
    }
}
