//! `homearm plan`: grasp goals for a target, then the planner race (in threads here, or through
//! the process pool), as JSON.

use std::fmt;
use std::path::{Path, PathBuf};
use std::time::Duration;

use serde::Serialize;

use homearm_collision::CollisionWorld;
use homearm_grasp_ik::request::{GoalChoice, Grasper, Side};
use homearm_planner::race::RaceResult;
use homearm_planner::{Method, Outcome, Plan, Planner, PlannerSettings};
use homearm_scene::Scene;
use homearm_urdf::Robot;

use crate::InputError;

/// Which planners race.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PlannerChoice {
    TrajOpt,
    BiRrt,
    Portfolio,
}

impl PlannerChoice {
    pub fn parse(s: &str) -> Result<Self, InputError> {
        match s {
            "trajopt" => Ok(Self::TrajOpt),
            "birrt" => Ok(Self::BiRrt),
            "portfolio" => Ok(Self::Portfolio),
            o => Err(InputError(format!(
                "--planner '{o}': accepted trajopt, birrt, portfolio"
            ))),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Self::TrajOpt => "trajopt",
            Self::BiRrt => "birrt",
            Self::Portfolio => "portfolio",
        }
    }

    /// The methods racing in one process: one per TrajOpt seed the settings race (`race`), and/or
    /// BiRRT; a portfolio only those seeds that also run in portfolios (`portfolio`).
    pub fn methods(self, settings: &PlannerSettings) -> Vec<Method> {
        let trajopt = settings
            .seeds
            .iter()
            .filter(|s| s.race)
            .map(|s| Method::TrajOpt { seed: s.name.clone() });
        match self {
            Self::TrajOpt => trajopt.collect(),
            Self::BiRrt => vec![Method::BiRrt],
            Self::Portfolio => trajopt
                .chain([Method::BiRrt])
                .filter(|m| homearm_planner::wire::in_portfolio(m, settings))
                .collect(),
        }
    }
}

/// The grasp target.
#[derive(Debug, Clone, PartialEq)]
pub enum Target {
    Object(u32),
    /// A position on a table: a default cylinder is placed there.
    Position([f64; 3]),
}

/// Parses `x,y,z`.
pub fn parse_target(s: &str) -> Result<[f64; 3], InputError> {
    let v: Vec<f64> = s
        .split(',')
        .map(|x| x.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|_| {
            InputError(format!(
                "--target '{s}': three comma-separated numbers x,y,z (metres, base frame)"
            ))
        })?;
    if v.len() != 3 || v.iter().any(|x| !x.is_finite()) {
        return Err(InputError(format!(
            "--target '{s}': three finite comma-separated numbers x,y,z (metres, base frame)"
        )));
    }
    Ok([v[0], v[1], v[2]])
}

/// Everything a plan needs, loaded once: robot, planner, start, ranked goals.
pub struct Prepared {
    pub planner: Planner,
    pub start: Vec<f64>,
    /// Model configuration the planner holds the other joints at.
    pub q_base: Vec<f64>,
    pub goals: Vec<Vec<f64>>,
    /// Object id left out of the collision world.
    pub target_object: Option<u32>,
    /// The scene planned in (with the default cylinder of a position target).
    pub scene: Scene,
    pub scene_file: PathBuf,
    pub grasp_ms: f64,
    /// Why there are no goals, when there are none.
    pub grasp_detail: String,
}

/// The start: a named configuration of the right arm, or 7 comma-separated joint values.
pub fn parse_start(robot: &Robot, group: &str, s: &str) -> Result<Vec<f64>, InputError> {
    if let Ok(q) = robot.named_config(group, s) {
        return Ok(q.to_vec());
    }
    let names: Vec<String> = robot
        .configs
        .get(group)
        .map(|c| c.keys().cloned().collect())
        .unwrap_or_default();
    let dof = robot.group(group).map_err(|e| InputError(e.to_string()))?.dof();
    let bad = || {
        InputError(format!(
            "--start '{s}': accepted {} or {dof} comma-separated joint values (radians)",
            names.join(", ")
        ))
    };
    let v: Vec<f64> = s
        .split(',')
        .map(|x| x.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|_| bad())?;
    if v.len() != dof {
        return Err(bad());
    }
    if let Some(i) = v.iter().position(|x| !x.is_finite()) {
        return Err(InputError(format!(
            "--start '{s}': value {} is not a finite number",
            i + 1
        )));
    }
    Ok(v)
}

/// Robot, planner settings and grasp heuristic, loaded once for many plans.
pub struct Loaded {
    pub robot: Robot,
    pub settings: PlannerSettings,
    pub grasper: Grasper,
}

impl Loaded {
    /// Reads `robot.toml`, `planner.toml` and `grasp.toml` of `config_dir`.
    pub fn new(config_dir: &Path) -> Result<Self, InputError> {
        let robot =
            Robot::from_settings(&config_dir.join("robot.toml")).map_err(|e| InputError(e.to_string()))?;
        let settings =
            PlannerSettings::load(&config_dir.join("planner.toml")).map_err(|e| InputError(e.to_string()))?;
        let mut options = homearm_grasp_ik::settings::load(&config_dir.join("grasp.toml"))?;
        // The paper's protocol: plan to every pre-grasp goal of the heuristic's approach (the
        // service's approach check and tilted second try are for picks).
        options.require_approach = false;
        options.tilted_approach_deg = 0.0;
        let grasper = Grasper::new(robot.clone(), options, &homearm_urdf::cache_dir())?;
        Ok(Self {
            robot,
            settings,
            grasper,
        })
    }

    /// Grasp heuristic and IK for `target` of `scene` (goals ordered by `choice`), and a planner
    /// for the right arm in the scene without the target, from `start`.
    pub fn prepare(
        &self,
        scene: &Scene,
        scene_file: &Path,
        start: &[f64],
        target: &Target,
        choice: GoalChoice,
    ) -> Result<Prepared, InputError> {
        let group = Side::Right.group();
        let robot = &self.robot;
        let mut q_base = robot
            .default_configuration()
            .map_err(|e| InputError(e.to_string()))?;
        robot
            .group(group)
            .map_err(|e| InputError(e.to_string()))?
            .scatter(start, &mut q_base);
        let (scene, object) = match target {
            Target::Object(id) => {
                if scene.object(*id).is_none() {
                    let ids: Vec<String> = scene
                        .objects
                        .iter()
                        .map(|o| format!("{} ({})", o.id, o.label))
                        .collect();
                    return Err(InputError(format!(
                        "--object {id}: not in {}; objects: {}",
                        scene_file.display(),
                        ids.join(", ")
                    )));
                }
                (scene.clone(), *id)
            }
            Target::Position(p) => {
                homearm_grasp_ik::wire::position_target(scene, &nalgebra::Vector3::from(*p))
                    .map_err(|e| InputError(format!("--target {p:?}: {e}")))?
            }
        };
        let t0 = std::time::Instant::now();
        let answer = self.grasper.request(&scene, object, Side::Right, choice, &q_base);
        let grasp_ms = t0.elapsed().as_secs_f64() * 1e3;
        let (goals, grasp_detail) = match answer {
            Ok(a) => (ordered_goals(&a, choice), String::new()),
            Err(homearm_grasp_ik::request::GraspFailure::NoIkSolution) => (
                Vec::new(),
                "no collision-free IK solution for any grasp pose".into(),
            ),
            Err(e) => return Err(InputError(format!("target: {e}"))),
        };
        let world = CollisionWorld::from_scene(&scene, Some(object));
        let planner = Planner::new(
            robot,
            &self.grasper.acm,
            group,
            world,
            &q_base,
            self.settings.clone(),
        )
        .map_err(|e| InputError(e.to_string()))?;
        Ok(Prepared {
            planner,
            start: start.to_vec(),
            q_base,
            goals,
            target_object: Some(object),
            scene,
            scene_file: scene_file.to_path_buf(),
            grasp_ms,
            grasp_detail,
        })
    }
}

/// The goals the planner tries, in order: the paper's ranking by distance to the natural
/// configuration, or (the random-IK experiment) every goal in a seeded random order.
pub fn ordered_goals(a: &homearm_grasp_ik::request::Answer, choice: GoalChoice) -> Vec<Vec<f64>> {
    use rand::SeedableRng;
    use rand::seq::SliceRandom;
    let n = homearm_ipc_types::grasp::MAX_IK_GOALS;
    match choice {
        GoalChoice::Natural => a.ranked_goals(n).into_iter().map(|(_, g)| g.q.clone()).collect(),
        GoalChoice::Random(seed) => {
            let mut all: Vec<Vec<f64>> = a
                .candidates
                .iter()
                .flat_map(|c| c.goals.iter().map(|g| g.q.clone()))
                .collect();
            all.shuffle(&mut rand_chacha::ChaCha8Rng::seed_from_u64(seed));
            all.truncate(n);
            all
        }
    }
}

/// Loads everything and runs the grasp heuristic and IK for the target of `homearm plan`.
pub fn prepare(
    config_dir: &Path,
    scene_file: &Path,
    start: &str,
    target: &Target,
) -> Result<Prepared, InputError> {
    let loaded = Loaded::new(config_dir)?;
    let scene = Scene::load(scene_file).map_err(|e| InputError(e.to_string()))?;
    let start = parse_start(&loaded.robot, Side::Right.group(), start)?;
    loaded.prepare(&scene, scene_file, &start, target, GoalChoice::Natural)
}

/// `homearm plan`: the race's result, its winner's trajectory and every member's answer.
#[derive(Debug, Clone, Serialize)]
pub struct PlanReport {
    pub outcome: &'static str,
    /// The planner of the returned plan (the winner, or the most telling failure).
    pub planner: &'static str,
    pub requested_planner: &'static str,
    pub seed: String,
    /// `in-process` or `pool`.
    pub mode: &'static str,
    pub plan_ms: f64,
    pub kill_losers_ms: f64,
    pub killed_pids: Vec<u32>,
    pub iterations: usize,
    pub goal_index: Option<usize>,
    /// Goals the grasp heuristic and IK gave.
    pub goals: usize,
    pub grasp_ms: f64,
    pub target_object: Option<u32>,
    pub detail: String,
    pub trajectory: Option<TrajectoryReport>,
    pub checks: Option<ChecksReport>,
    /// Where the returned plan's time went.
    pub profile: ProfileReport,
    pub members: Vec<MemberReport>,
}

/// A plan's time per stage, ms (see [`homearm_planner::Profile`]), and `other_ms`: what the
/// stages leave of its planning time.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct ProfileReport {
    #[serde(flatten)]
    pub stages: homearm_planner::Profile,
    pub other_ms: f64,
}

impl ProfileReport {
    pub fn of(plan: &Plan) -> Self {
        Self {
            stages: plan.profile,
            other_ms: plan.profile.other_ms(plan.plan_ms),
        }
    }
}

#[derive(Debug, Clone, Serialize)]
pub struct TrajectoryReport {
    pub joint_names: Vec<String>,
    pub duration_s: f64,
    pub points: Vec<TrajectoryPoint>,
}

#[derive(Debug, Clone, Serialize)]
pub struct TrajectoryPoint {
    pub t: f64,
    pub q: Vec<f64>,
    pub qd: Vec<f64>,
}

#[derive(Debug, Clone, Serialize)]
pub struct ChecksReport {
    pub max_joint_velocity: f64,
    pub min_clearance_m: f64,
    pub valid: bool,
}

#[derive(Debug, Clone, Serialize)]
pub struct MemberReport {
    pub planner: &'static str,
    pub seed: String,
    pub outcome: &'static str,
    pub plan_ms: f64,
    pub iterations: usize,
    pub profile: ProfileReport,
}

/// How a race was run and stopped.
pub struct RaceRun<'a> {
    pub mode: &'static str,
    pub kill_losers_ms: f64,
    pub killed_pids: &'a [u32],
}

impl PlanReport {
    pub fn of(p: &Prepared, choice: PlannerChoice, r: &RaceResult, run: RaceRun) -> Self {
        let mut report = Self::of_race(&p.planner.joint_names, p.goals.len(), choice, r, run);
        if p.goals.is_empty() && !p.grasp_detail.is_empty() {
            report.detail = p.grasp_detail.clone();
        }
        report.grasp_ms = p.grasp_ms;
        report.target_object = p.target_object;
        report
    }

    /// The report of a race to `goals` goals, with no grasp stage (problem files' plans).
    pub fn of_race(
        joint_names: &[String],
        goals: usize,
        choice: PlannerChoice,
        r: &RaceResult,
        run: RaceRun,
    ) -> Self {
        let plan = &r.plan;
        Self {
            outcome: plan.outcome.name(),
            planner: plan.method.planner_name(),
            requested_planner: choice.name(),
            seed: plan.method.seed_name().to_string(),
            mode: run.mode,
            plan_ms: plan.plan_ms,
            kill_losers_ms: run.kill_losers_ms,
            killed_pids: run.killed_pids.to_vec(),
            iterations: plan.iterations,
            goal_index: plan.goal_index,
            goals,
            grasp_ms: 0.0,
            target_object: None,
            detail: plan.detail.clone(),
            trajectory: plan.trajectory.as_ref().map(|t| TrajectoryReport {
                joint_names: joint_names.to_vec(),
                duration_s: t.duration(),
                points: (0..t.t.len())
                    .map(|i| TrajectoryPoint {
                        t: t.t[i],
                        q: t.q[i].clone(),
                        qd: t.qd[i].clone(),
                    })
                    .collect(),
            }),
            checks: plan.checks.as_ref().map(|c| ChecksReport {
                max_joint_velocity: c.max_joint_velocity,
                min_clearance_m: c.min_clearance_m,
                valid: c.valid,
            }),
            profile: ProfileReport::of(plan),
            members: r
                .members
                .iter()
                .map(|m| MemberReport {
                    planner: m.method.planner_name(),
                    seed: m.method.seed_name().to_string(),
                    outcome: m.outcome.name(),
                    plan_ms: m.plan_ms,
                    iterations: m.iterations,
                    profile: ProfileReport::of(m),
                })
                .collect(),
        }
    }

    pub fn succeeded(&self) -> bool {
        self.outcome == Outcome::Success.name()
    }
}

impl fmt::Display for PlanReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let goal = self.goal_index.map_or("-".to_string(), |g| g.to_string());
        write!(
            f,
            "{} by {} seed {} in {:.1} ms (goal {goal}, {} iterations); losers stopped in {:.2} ms",
            self.outcome, self.planner, self.seed, self.plan_ms, self.iterations, self.kill_losers_ms
        )?;
        if !self.detail.is_empty() {
            write!(f, ": {}", self.detail)?;
        }
        writeln!(f)?;
        writeln!(f, "  stages ms: {}", self.profile)
    }
}

impl fmt::Display for ProfileReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} QPs {:.2} (setup {:.2}, formulate {:.2}), evaluation {:.2}, search {:.2}, validation {:.2}, timing {:.2}, other {:.2}",
            self.stages.qps,
            self.stages.qp_ms,
            self.stages.qp_setup_ms,
            self.stages.qp_formulate_ms,
            self.stages.eval_ms,
            self.stages.search_ms,
            self.stages.validate_ms,
            self.stages.timing_ms,
            self.other_ms
        )
    }
}

/// Races in threads of this process.
pub fn plan_in_process(p: &Prepared, choice: PlannerChoice, deadline: Duration) -> RaceResult {
    let methods = choice.methods(&p.planner.settings);
    homearm_planner::race::race(&p.planner, &methods, &p.start, &p.goals, deadline)
}

/// `homearm plan --plot`: the scene planned in, the arm at the start and at the goal (the
/// trajectory's end, else the first IK goal) and the tool path.
pub fn picture(
    p: &Prepared,
    robot: &Robot,
    report: &PlanReport,
    start_name: &str,
) -> Result<crate::picture::Picture, InputError> {
    use crate::picture;
    let chain = robot
        .group(&p.planner.group)
        .map_err(|e| InputError(e.to_string()))?;
    let (statics, mut objects) = picture::scene_items(&p.scene);
    for (item, o) in objects.iter_mut().zip(&p.scene.objects) {
        if p.target_object == Some(o.id) {
            item.label.push_str(" (target)");
        }
    }
    let mut points: Vec<Vec<f64>> = report
        .trajectory
        .as_ref()
        .map(|t| t.points.iter().map(|pt| pt.q.clone()).collect())
        .unwrap_or_default();
    if points.is_empty() {
        points.extend(p.goals.first().cloned());
    }
    let mut pic = picture::Picture {
        title: format!(
            "homearm plan: {} from {start_name}: {} in {:.1} ms",
            report.planner, report.outcome, report.plan_ms
        ),
        statics,
        objects,
        ..Default::default()
    };
    picture::add_motion(&mut pic, &robot.model, chain, &p.q_base, &p.start, &points);
    Ok(pic)
}
