//! `homearm grasp`: the grasp heuristic and ranked IK goals for an object of a scene.

use std::path::Path;

use std::fmt;

use serde::Serialize;

use homearm_grasp_ik::request::{GoalChoice, Grasper, Side};
use homearm_urdf::Robot;

use crate::InputError;
use crate::report::{PoseReport, or_dash};

/// `homearm grasp`: the heuristic's grasp poses for an object and each pose's ranked IK goals.
#[derive(Debug, Clone, Serialize)]
pub struct GraspReport {
    /// `Success` or `NoIkSolution`.
    pub outcome: &'static str,
    pub object: u32,
    pub arm: &'static str,
    /// The heuristic's best approach angle (only on success).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub theta_best_deg: Option<f64>,
    pub request_ms: f64,
    pub grasps: Vec<GraspCandidate>,
}

#[derive(Debug, Clone, Serialize)]
pub struct GraspCandidate {
    pub theta_deg: f64,
    /// Base from tool.
    pub pose: PoseReport,
    pub ik: Vec<IkGoal>,
}

#[derive(Debug, Clone, Serialize)]
pub struct IkGoal {
    pub q: Vec<f64>,
    pub weighted_distance: f64,
}

impl GraspReport {
    pub fn succeeded(&self) -> bool {
        self.outcome == "Success"
    }
}

impl fmt::Display for GraspReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "{} for object {} ({}): theta_best {} deg, {:.2} ms",
            self.outcome,
            self.object,
            self.arm,
            or_dash(self.theta_best_deg, 1, ""),
            self.request_ms
        )?;
        for g in &self.grasps {
            writeln!(
                f,
                "  theta {:7.1} deg: {} IK solutions, best weighted distance {}",
                g.theta_deg,
                g.ik.len(),
                or_dash(g.ik.first().map(|i| i.weighted_distance), 3, "")
            )?;
        }
        Ok(())
    }
}

/// Runs the grasp heuristic and IK for `object` of `scene`.
pub fn grasp(
    config_dir: &Path,
    scene: &Path,
    object: u32,
    side: Side,
    random: Option<u64>,
) -> Result<GraspReport, InputError> {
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
    let request_ms = t0.elapsed().as_secs_f64() * 1e3;
    let report = |outcome, theta_best_deg, grasps| GraspReport {
        outcome,
        object,
        arm: side.group(),
        theta_best_deg,
        request_ms,
        grasps,
    };
    match result {
        Ok(a) => {
            let grasps = a
                .candidates
                .iter()
                .map(|c| GraspCandidate {
                    theta_deg: c.grasp.theta_rad.to_degrees(),
                    pose: PoseReport::of(&c.grasp.base_from_tool),
                    ik: c
                        .goals
                        .iter()
                        .map(|g| IkGoal {
                            q: g.q.clone(),
                            weighted_distance: g.weighted_distance,
                        })
                        .collect(),
                })
                .collect();
            Ok(report("Success", Some(a.theta_best.to_degrees()), grasps))
        }
        Err(homearm_grasp_ik::request::GraspFailure::NoIkSolution) => {
            Ok(report("NoIkSolution", None, Vec::new()))
        }
        Err(e) => Err(InputError(format!("--object {object}: {e}"))),
    }
}
