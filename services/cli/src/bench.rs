//! `homearm bench ...`: benchmarks that print JSON. Speed is measured here, never asserted in tests.

use std::path::Path;
use std::time::Instant;

use std::fmt;

use serde::Serialize;

use crate::InputError;
use crate::report::{or_dash, quantile};

/// `homearm bench depth`: the depth render's time per frame.
#[derive(Debug, Clone, Serialize)]
pub struct DepthReport {
    pub frames: usize,
    pub width: usize,
    pub height: usize,
    /// Shapes the camera renders.
    pub shapes: usize,
    pub median_ms: f64,
    pub p99_ms: f64,
    pub max_ms: f64,
    /// Pixels with a depth (not 0).
    pub valid_fraction: f64,
    /// The scene, as given (text only).
    #[serde(skip)]
    pub scene: String,
}

impl fmt::Display for DepthReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "depth render {}x{} on {}: median {:.2} ms, p99 {:.2} ms, {:.0}% valid pixels",
            self.width,
            self.height,
            self.scene,
            self.median_ms,
            self.p99_ms,
            self.valid_fraction * 100.0
        )
    }
}

/// `homearm ik bench`: IK success and time on random reachable poses of a chain.
#[derive(Debug, Clone, Serialize)]
pub struct IkBenchReport {
    pub robot: String,
    pub chain: String,
    pub n: usize,
    pub dof: usize,
    pub success_rate: f64,
    /// Time to the first solution of the solved poses (`null` when none was solved).
    pub median_us: Option<f64>,
    pub p99_us: Option<f64>,
    /// Distinct solutions found from 16 starts, median over poses.
    pub solutions_per_pose_median: Option<f64>,
    pub position_tol_m: f64,
    pub orientation_tol_rad: f64,
}

impl fmt::Display for IkBenchReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "IK on {} '{}' ({} poses): success {:.2}%, median {} us, p99 {} us, {} solutions per pose (median)",
            self.robot,
            self.chain,
            self.n,
            self.success_rate * 100.0,
            or_dash(self.median_us, 1, ""),
            or_dash(self.p99_us, 1, ""),
            or_dash(self.solutions_per_pose_median, 0, "")
        )
    }
}

/// Times `frames` renders of the simulator's depth camera in `scene`, from the hang start with
/// the neck looking at the table.
pub fn depth(robot_toml: &Path, scene_file: &Path, frames: usize) -> Result<DepthReport, InputError> {
    use homearm_sim::camera::{CameraParams, render};
    let robot = homearm_urdf::Robot::from_settings(robot_toml).map_err(|e| InputError(e.to_string()))?;
    let scene = homearm_scene::Scene::load(scene_file).map_err(|e| InputError(e.to_string()))?;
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
    let q = |p| quantile(&ms, p).unwrap_or(f64::NAN);
    Ok(DepthReport {
        frames,
        width: cam.width,
        height: cam.height,
        shapes: shapes.len(),
        median_ms: q(0.5),
        p99_ms: q(0.99),
        max_ms: q(1.0),
        valid_fraction: valid,
        scene: crate::shown_path(scene_file),
    })
}

/// `homearm ik bench`: `n` random reachable poses (FK of random configurations within limits),
/// each solved from the chain's mid-range configuration (restarts allowed); times the first
/// solution, then counts distinct solutions from 16 starts.
pub fn ik(
    robot: &homearm_urdf::Robot,
    name: &str,
    chain: homearm_urdf::Chain,
    n: usize,
    seed: u64,
) -> IkBenchReport {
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
    IkBenchReport {
        robot: robot.model.name.clone(),
        chain: name.to_string(),
        n,
        dof: chain.dof(),
        success_rate: ok as f64 / n.max(1) as f64,
        median_us: quantile(&times_us, 0.5),
        p99_us: quantile(&times_us, 0.99),
        solutions_per_pose_median: quantile(&per_pose, 0.5),
        position_tol_m: solver.options.position_tol,
        orientation_tol_rad: solver.options.orientation_tol,
    }
}
