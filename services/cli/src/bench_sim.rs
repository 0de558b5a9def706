//! `homearm bench sim`: the simulator's step cost (`SimLoop::step`, what `homearm-sim` times and
//! reports at its exit) in this process, with no IPC and no other service competing for the
//! cores, physics on and off. On each generated scene the right arm makes a pick from the wing
//! (the straight move from hang sweeps through the table: a pick plans it): straight to
//! grasp-ik's best goal for the nearest object with one, the approach along the tool axis by the
//! standoff, the close, back to the wing carrying what it holds, open. What the live system adds on
//! top (the VM's stolen time, interrupts) is in `homearm pick --json`'s `sim_step_us`.

use std::fmt;
use std::path::Path;
use std::time::Instant;

use nalgebra::Vector3;
use serde::Serialize;

use homearm_grasp_ik::ik::{IkOptions, IkSolver};
use homearm_grasp_ik::request::{GoalChoice, Grasper, Side};
use homearm_ipc_types::command::{Group, HandMode};
use homearm_ipc_types::sim::Arm;
use homearm_scene::Scene;
use homearm_sim::service::SimLoop;
use homearm_sim::{Sim, SimParams};
use homearm_urdf::Robot;

use crate::InputError;
use crate::report::quantile;

/// The step cost of one mode (physics on or off) over every scene's scripted pick.
#[derive(Debug, Clone, Serialize)]
pub struct StepCost {
    pub physics: bool,
    pub steps: usize,
    pub p50_us: f64,
    pub p99_us: f64,
    pub max_us: f64,
    /// The largest of the scenes' own p99s.
    pub worst_scene_p99_us: f64,
    /// Scenes whose scripted pick held an object at the end of the carry (physics grips by
    /// contact, so the two modes may differ).
    pub held: usize,
    pub collision_faults: u64,
}

#[derive(Debug, Clone, Serialize)]
pub struct SimBenchReport {
    pub scenes: usize,
    pub seed: u64,
    pub objects_per_scene: usize,
    /// Scenes where grasp-ik found no goal for any object (only hang to wing and back timed).
    pub scenes_without_goal: usize,
    pub modes: Vec<StepCost>,
}

impl fmt::Display for SimBenchReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "sim step cost, {} scenes (seed {}), a scripted pick each, in-process:",
            self.scenes, self.seed
        )?;
        for m in &self.modes {
            writeln!(
                f,
                "  physics {:5}: p50 {:.0} us, p99 {:.0} us, max {:.0} us over {} steps (worst scene p99 {:.0} us); held {} of {}, {} collision faults",
                m.physics,
                m.p50_us,
                m.p99_us,
                m.max_us,
                m.steps,
                m.worst_scene_p99_us,
                m.held,
                self.scenes,
                m.collision_faults
            )?;
        }
        Ok(())
    }
}

/// Joint values of the right arm's pick: wing, the grasp goal and the approach's end.
struct Script {
    wing: Vec<f64>,
    reach: Option<(Vec<f64>, Vec<f64>)>,
}

/// The object nearest the base (horizontally) with a right-arm grasp goal: its best goal and
/// where the approach along the tool's axis by the standoff ends.
fn script(robot: &Robot, grasper: &Grasper, scene: &Scene) -> Result<Script, InputError> {
    let err = |e: homearm_urdf::ModelError| InputError(e.to_string());
    let wing = robot.named_config("right_arm", "wing").map_err(err)?.to_vec();
    let q = robot
        .both_arms_at("wing", homearm_urdf::DEFAULT_NECK_RAD)
        .map_err(err)?;
    let mut objects: Vec<_> = scene.objects.iter().collect();
    objects.sort_by(|a, b| {
        let d = |o: &&homearm_scene::PlacedObject| o.base_from_object.translation.vector.xy().norm();
        d(a).total_cmp(&d(b))
    });
    let chain = robot.group("right_arm").map_err(err)?.clone();
    let standoff = grasper.options.grasp.standoff_m;
    for o in objects {
        let Ok(answer) = grasper.request(scene, o.id, Side::Right, GoalChoice::Natural, &q) else {
            continue;
        };
        let Some((_, goal)) = answer.ranked_goals(1).first().copied() else {
            continue;
        };
        let mut target = chain.fk(&goal.q);
        target.translation.vector += target.rotation * Vector3::z() * standoff;
        let mut ik = IkSolver::new(chain.clone(), IkOptions::default());
        if let Some(end) = ik.descend(&target, goal.q.clone()) {
            return Ok(Script {
                wing,
                reach: Some((goal.q.clone(), end)),
            });
        }
    }
    Ok(Script { wing, reach: None })
}

/// Runs `ms` steps, pushing each step's cost (us) into `costs`.
fn run(lp: &mut SimLoop, ms: usize, costs: &mut Vec<f64>) {
    let mut out = Vec::new();
    for _ in 0..ms {
        out.clear();
        let t0 = Instant::now();
        lp.step(&mut out);
        costs.push(t0.elapsed().as_secs_f64() * 1e6);
    }
}

/// Moves the right arm to `to` in `secs` and waits a further 0.3 s.
fn move_arm(lp: &mut SimLoop, to: &[f64], secs: f64, id: u64, costs: &mut Vec<f64>) {
    if let Some(t) = lp.sim.smooth_move(Group::RightArm, to, secs, id) {
        lp.apply_trajectory(&t);
    }
    run(lp, ((secs + 0.3) * 1000.0).round() as usize, costs);
}

/// One scene's scripted pick in one mode; its step costs, whether it held at the end of the
/// carry, its collision faults.
fn scripted_pick(sim: Sim, s: &Script, costs: &mut Vec<f64>) -> (bool, u64) {
    let mut lp = SimLoop::new(sim, 1000.0);
    run(&mut lp, 500, costs);
    let mut held = false;
    if let Some((goal, end)) = &s.reach {
        move_arm(&mut lp, goal, 2.0, 2, costs);
        move_arm(&mut lp, end, 0.6, 3, costs);
        lp.sim
            .command_hand(Arm::Right, HandMode::Close, homearm_sim::FINGER_CLOSED);
        run(&mut lp, 500, costs);
        move_arm(&mut lp, goal, 0.6, 4, costs);
        move_arm(&mut lp, &s.wing, 2.0, 5, costs);
        held = lp.sim.hand_state(Arm::Right).1.is_some();
        lp.sim.command_hand(Arm::Right, HandMode::Open, 0.0);
        run(&mut lp, 500, costs);
    }
    (held, lp.sim.collision_faults())
}

fn percentile(sorted: &[f64], q: f64) -> f64 {
    quantile(sorted, q).unwrap_or(f64::NAN)
}

/// `scenes` generated scenes from `seed`, each picked by the script with physics on and off.
pub fn sim_steps(
    config_dir: &Path,
    scenes: usize,
    seed: u64,
    objects: usize,
) -> Result<SimBenchReport, InputError> {
    let robot =
        Robot::from_settings(&config_dir.join("robot.toml")).map_err(|e| InputError(e.to_string()))?;
    let options = homearm_grasp_ik::settings::load(&config_dir.join("grasp.toml"))?;
    let grasper = Grasper::new(robot.clone(), options, &homearm_urdf::cache_dir())?;
    let start = robot
        .both_arms_at("wing", homearm_urdf::DEFAULT_NECK_RAD)
        .map_err(|e| InputError(e.to_string()))?;
    let mut modes = Vec::new();
    let scripts: Vec<(Scene, Script)> = (0..scenes as u64)
        .map(|i| {
            let scene = homearm_scene::generate(seed + i, objects).map_err(|e| InputError(e.to_string()))?;
            let s = script(&robot, &grasper, &scene)?;
            Ok((scene, s))
        })
        .collect::<Result<_, InputError>>()?;
    let without_goal = scripts.iter().filter(|(_, s)| s.reach.is_none()).count();
    for physics in [true, false] {
        let (mut all, mut worst, mut held, mut faults) = (Vec::new(), 0.0f64, 0, 0);
        for (scene, s) in &scripts {
            let mut sim = Sim::new(robot.clone(), scene.clone(), SimParams::default(), &start, 1)?;
            homearm_sim::settings::configure(&mut sim, config_dir, Some(physics))
                .map_err(|e| InputError(e.to_string()))?;
            let mut costs = Vec::new();
            let (h, f) = scripted_pick(sim, s, &mut costs);
            held += usize::from(h);
            faults += f;
            costs.sort_by(f64::total_cmp);
            worst = worst.max(percentile(&costs, 0.99));
            all.extend(costs);
        }
        all.sort_by(f64::total_cmp);
        modes.push(StepCost {
            physics,
            steps: all.len(),
            p50_us: percentile(&all, 0.5),
            p99_us: percentile(&all, 0.99),
            max_us: percentile(&all, 1.0),
            worst_scene_p99_us: worst,
            held,
            collision_faults: faults,
        });
    }
    Ok(SimBenchReport {
        scenes,
        seed,
        objects_per_scene: objects,
        scenes_without_goal: without_goal,
        modes,
    })
}
