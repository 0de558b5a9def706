//! `homearm grasp`: the grasp heuristic and ranked IK goals for an object of a scene.

use std::path::Path;

use nalgebra::UnitQuaternion;
use serde_json::{Value, json};

use homearm_grasp_ik::request::{GoalChoice, Grasper, Side};
use homearm_urdf::Robot;

use crate::InputError;

/// The `homearm grasp` JSON.
pub fn grasp_json(
    config_dir: &Path,
    scene: &Path,
    object: u32,
    side: Side,
    random: Option<u64>,
) -> Result<Value, InputError> {
    let robot =
        Robot::from_settings(&config_dir.join("robot.toml")).map_err(|e| InputError(e.to_string()))?;
    let options = homearm_grasp_ik::settings::load(&config_dir.join("grasp.toml"))?;
    let scene = homearm_scene::Scene::load(scene).map_err(|e| InputError(e.to_string()))?;
    let q = robot
        .default_configuration()
        .map_err(|e| InputError(e.to_string()))?;
    let grasper = Grasper::new(robot, options, &homearm_urdf::cache_dir())?;
    let choice = random.map(GoalChoice::Random).unwrap_or(GoalChoice::Natural);
    let t0 = std::time::Instant::now();
    let result = grasper.request(&scene, object, side, choice, &q);
    let elapsed_ms = t0.elapsed().as_secs_f64() * 1e3;
    match result {
        Ok(a) => Ok(json!({
            "outcome": "Success",
            "object": object,
            "arm": side.group(),
            "theta_best_deg": a.theta_best.to_degrees(),
            "request_ms": elapsed_ms,
            "grasps": a.candidates.iter().map(|c| {
                let p = &c.grasp.base_from_tool;
                let r = UnitQuaternion::from_rotation_matrix(&p.rotation);
                json!({
                    "theta_deg": c.grasp.theta_rad.to_degrees(),
                    "pose": {"position": [p.translation.x, p.translation.y, p.translation.z], "quaternion_xyzw": [r.i, r.j, r.k, r.w]},
                    "ik": c.goals.iter().map(|g| json!({"q": g.q, "weighted_distance": g.weighted_distance})).collect::<Vec<_>>(),
                })
            }).collect::<Vec<_>>(),
        })),
        Err(homearm_grasp_ik::request::GraspFailure::NoIkSolution) => Ok(json!({
            "outcome": "NoIkSolution", "object": object, "arm": side.group(), "request_ms": elapsed_ms, "grasps": [],
        })),
        Err(e) => Err(InputError(format!("--object {object}: {e}"))),
    }
}
