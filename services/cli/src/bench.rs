//! `homearm bench ...`: benchmarks that print JSON. Speed is measured here, never asserted in tests.

use std::path::Path;
use std::time::Instant;

use serde_json::{Value, json};

use crate::InputError;

fn percentile(sorted: &[f64], q: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

/// Times `frames` renders of the simulator's depth camera in `scene`, from the hang start with
/// the neck looking at the table.
pub fn depth(robot_toml: &Path, scene: &Path, frames: usize) -> Result<Value, InputError> {
    use homearm_sim::camera::{CameraParams, render};
    let robot = homearm_urdf::Robot::from_settings(robot_toml).map_err(|e| InputError(e.to_string()))?;
    let scene = homearm_scene::Scene::load(scene).map_err(|e| InputError(e.to_string()))?;
    let mut q = vec![0.0; robot.model.dof()];
    robot
        .group("neck")
        .map_err(|e| InputError(e.to_string()))?
        .scatter(&[homearm_urdf::DEFAULT_NECK_RAD], &mut q);
    let sim = homearm_sim::Sim::new(robot, scene, homearm_sim::SimParams::default(), &q, 1)?;
    let cam = CameraParams::default();
    let shapes = sim.world_shapes();
    let pose = sim.camera_pose();
    let mut depth = vec![0u16; cam.width * cam.height];
    let mut ids = vec![0u8; cam.width * cam.height];
    let mut ms = Vec::with_capacity(frames);
    for k in 0..frames {
        let t0 = Instant::now();
        render(&cam, &pose, &shapes, k as u64, &mut depth, &mut ids);
        ms.push(t0.elapsed().as_secs_f64() * 1e3);
    }
    let valid = depth.iter().filter(|&&d| d > 0).count() as f64 / depth.len() as f64;
    ms.sort_by(f64::total_cmp);
    Ok(json!({
        "frames": frames,
        "width": cam.width,
        "height": cam.height,
        "shapes": shapes.len(),
        "median_ms": percentile(&ms, 0.5),
        "p99_ms": percentile(&ms, 0.99),
        "max_ms": ms[ms.len() - 1],
        "valid_fraction": valid,
    }))
}

/// `homearm ik bench`: `n` random reachable poses (FK of random configurations within limits),
/// each solved from the chain's mid-range configuration (restarts allowed); times the first
/// solution, then counts distinct solutions from 16 starts.
pub fn ik(chain: homearm_urdf::Chain, n: usize, seed: u64) -> Value {
    use homearm_grasp_ik::ik::{IkOptions, IkSolver};
    let mut solver = IkSolver::new(
        chain.clone(),
        IkOptions {
            seed,
            ..IkOptions::default()
        },
    );
    let targets: Vec<homearm_urdf::Pose> = (0..n).map(|_| chain.fk(&solver.random_config())).collect();
    let mid: Vec<f64> = chain
        .limits
        .iter()
        .map(|l| {
            if l.lower.is_finite() {
                (l.lower + l.upper) / 2.0
            } else {
                0.0
            }
        })
        .collect();
    let mut times_us = Vec::with_capacity(n);
    let mut ok = 0;
    let mut per_pose = Vec::with_capacity(n);
    for t in &targets {
        let t0 = Instant::now();
        let sol = solver.solve(t, &mid);
        let dt = t0.elapsed().as_secs_f64() * 1e6;
        if sol.is_some() {
            ok += 1;
            times_us.push(dt);
        }
        per_pose.push(
            solver
                .solve_many(t, std::slice::from_ref(&mid), 8, 16, |_| true)
                .len() as f64,
        );
    }
    times_us.sort_by(f64::total_cmp);
    per_pose.sort_by(f64::total_cmp);
    let q = |v: &[f64], p: f64| if v.is_empty() { f64::NAN } else { percentile(v, p) };
    json!({
        "n": n,
        "dof": chain.dof(),
        "success_rate": ok as f64 / n.max(1) as f64,
        "median_us": q(&times_us, 0.5),
        "p99_us": q(&times_us, 0.99),
        "solutions_per_pose_median": q(&per_pose, 0.5),
        "position_tol_m": solver.options.position_tol,
        "orientation_tol_rad": solver.options.orientation_tol,
    })
}
