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
        .scatter(&[0.75], &mut q);
    let sim =
        homearm_sim::Sim::new(robot, scene, homearm_sim::SimParams::default(), &q, 1).map_err(InputError)?;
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
