//! Planning for any robot: a URDF (with an SRDF or not) or ours, a chain of it, the other joints
//! held; problem files planned one problem at a time (`homearm plan --urdf`, `homearm bench
//! problems`) and generated families (`homearm problems generate`). Our robot goes the same way:
//! it is a URDF with a settings file.

use std::collections::BTreeMap;
use std::fmt;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use serde::Serialize;

use homearm_collision::CollisionWorld;
use homearm_grasp_ik::ik::{IkOptions, IkSolver, weighted_distance};
use homearm_planner::{Planner, PlannerSettings};
use homearm_problems::{Goal, GoalPose, Problem, ProblemSet};
use homearm_urdf::{AcmOptions, AllowedCollisionMatrix, Chain, Pose, Robot, Srdf};

use crate::InputError;
use crate::plan_cli::{PlanReport, PlannerChoice, RaceRun};
use crate::report::{quantile, sorted};
use crate::robot_cli::{ChainSpec, RobotSource, load_robot, resolve_chain};

/// A robot's planned chain, ready to plan for: the model, its allowed collisions, the chain,
/// the configuration the other joints are held at, and the planner settings for it.
pub struct Arm {
    pub robot: Robot,
    pub acm: AllowedCollisionMatrix,
    /// The group planned (a `BASE->TIP` name for a chain given by its links).
    pub group: String,
    pub chain: Chain,
    /// Model configuration: the other joints held, the chain's at zero clamped.
    pub q_base: Vec<f64>,
    pub settings: PlannerSettings,
}

/// Where an [`Arm`] comes from (the command line's robot flags).
pub struct ArmSpec<'a> {
    pub source: &'a RobotSource,
    pub chain: Option<&'a ChainSpec>,
    /// `NAME=VALUE,...` for joints outside the chain.
    pub hold: Option<&'a str>,
    /// Where `planner.toml` is.
    pub config_dir: &'a Path,
    /// Required clearance from obstacles of every validated state, metres.
    pub clearance_m: f64,
}

/// Loads the robot, its allowed collisions (the SRDF's, else computed by sampling and cached),
/// the chain and the held joints.
pub fn load_arm(spec: &ArmSpec) -> Result<Arm, InputError> {
    let err = |e: &dyn fmt::Display| InputError(e.to_string());
    let mut robot = load_robot(spec.source)?;
    let ours = matches!(spec.source, RobotSource::Settings(_));
    let acm = match spec.source {
        RobotSource::Urdf(_, Some(p)) => Srdf::load(p, &robot.model)
            .map_err(|e| err(&e))?
            .allowed_collisions(&robot.model),
        _ => AllowedCollisionMatrix::load_or_compute(
            &robot.model,
            &AcmOptions::default(),
            &homearm_urdf::cache_dir(),
        )
        .map_err(|e| err(&e))?,
    };
    let (group, chain) = resolve_chain(&robot, spec.chain)?;
    robot.groups.entry(group.clone()).or_insert_with(|| chain.clone());
    let mut q_base = if ours {
        robot.default_configuration().map_err(|e| err(&e))?
    } else {
        robot
            .model
            .variable_limits()
            .iter()
            .map(|l| 0.0f64.clamp(l.lower, l.upper))
            .collect()
    };
    if let Some(h) = spec.hold {
        hold(&robot, &chain, h, &mut q_base)?;
    }
    let mut settings = PlannerSettings::load(&spec.config_dir.join("planner.toml")).map_err(|e| err(&e))?;
    if !(spec.clearance_m.is_finite() && (0.0..=0.5).contains(&spec.clearance_m)) {
        return Err(InputError(format!(
            "--clearance-m {}: accepted 0 ..= 0.5 metres",
            spec.clearance_m
        )));
    }
    settings.validation.clearance_m = spec.clearance_m;
    // Seeds through configurations the chain does not have (named ones of another group, joint
    // values of more joints) are left out.
    settings.seeds.retain(|s| {
        s.via
            .as_ref()
            .is_none_or(|n| robot.named_config(&group, n).is_ok())
            && s.via_q.as_ref().is_none_or(|q| q.len() <= chain.dof())
    });
    if !ours {
        // Our robot's walls and seeds are not this robot's: the straight seed races beside
        // BiRRT.
        settings.barriers.clear();
        settings.seeds.retain(|s| s.via.is_none() && s.via_q.is_none());
        for s in &mut settings.seeds {
            s.race = true;
            s.portfolio = true;
        }
    }
    Ok(Arm {
        robot,
        acm,
        group,
        chain,
        q_base,
        settings,
    })
}

/// Sets `--hold NAME=VALUE,...` joints (outside the chain, within their limits) in `q_base`.
fn hold(robot: &Robot, chain: &Chain, text: &str, q_base: &mut [f64]) -> Result<(), InputError> {
    let model = &robot.model;
    for item in text.split(',').filter(|s| !s.trim().is_empty()) {
        let bad = |why: String| InputError(format!("--hold '{item}': {why}"));
        let (name, value) = item
            .split_once('=')
            .ok_or_else(|| bad("accepted NAME=VALUE (a joint name and radians or metres)".into()))?;
        let (name, value) = (name.trim(), value.trim());
        let v: f64 = value
            .parse()
            .ok()
            .filter(|v: &f64| v.is_finite())
            .ok_or_else(|| bad(format!("'{value}' is not a finite number")))?;
        let j = model
            .joint_index(name)
            .ok_or_else(|| bad(format!("no joint '{name}' in robot '{}'", model.name)))?;
        if chain.joints.contains(&j) {
            return Err(bad(format!("joint '{name}' is planned (in the chain), not held")));
        }
        let var = model.joints[j]
            .variable
            .ok_or_else(|| bad(format!("joint '{name}' is fixed or a mimic joint")))?;
        let l = model.joints[j].limits;
        if v < l.lower || v > l.upper {
            return Err(bad(format!(
                "{v} is outside the joint's limits {} ..= {}",
                l.lower, l.upper
            )));
        }
        q_base[var] = v;
    }
    Ok(())
}

impl Arm {
    /// A planner for the arm among `world`'s obstacles.
    pub fn planner(&self, world: CollisionWorld) -> Result<Planner, InputError> {
        Planner::new(
            &self.robot,
            &self.acm,
            &self.group,
            world,
            &self.q_base,
            self.settings.clone(),
        )
        .map_err(|e| InputError(e.to_string()))
    }

    /// The goal configurations of a goal: its joint values, or the IK solutions of a tool pose
    /// (collision-free, ranked by distance to the planner's natural configuration).
    pub fn goals(&self, planner: &Planner, goal: &Goal) -> Result<Vec<Vec<f64>>, InputError> {
        match goal {
            Goal::Joints(q) => Ok(vec![q.clone()]),
            Goal::Pose(g) => self.ik(planner, g),
        }
    }

    fn ik(&self, planner: &Planner, g: &GoalPose) -> Result<Vec<Vec<f64>>, InputError> {
        let model = &self.robot.model;
        let base = &model.links[self.chain.base].name;
        let mut chain = Chain::with_joints(model, base, &g.link, &self.chain.joint_names)
            .map_err(|e| InputError(format!("goal_pose.link '{}': {e}", g.link)))?;
        chain.set_held(model, &self.q_base);
        let root_from_base = model.link_poses(&self.q_base)[self.chain.base];
        let p = homearm_problems::pose_of(&g.position, &g.quat_xyzw);
        let target =
            root_from_base.inverse() * Pose::from_parts(p.translation, p.rotation.to_rotation_matrix());
        let mut solver = IkSolver::new(chain, IkOptions::default());
        let checker = &planner.checker;
        let mut ws = checker.workspace();
        let clearance = self.settings.validation.clearance_m;
        let mut goals = solver.solve_many(&target, std::slice::from_ref(&planner.nominal), 8, 150, |q| {
            checker.set_configuration(q, &mut ws);
            checker.keeps(&ws, clearance, 0.0)
        });
        let key = |q: &Vec<f64>| weighted_distance(q, &planner.nominal, &planner.weights);
        goals.sort_by(|a, b| key(a).total_cmp(&key(b)));
        Ok(goals)
    }
}

/// One problem planned: the race's report (as `homearm plan --json`) and its wall time.
pub struct ProblemRun {
    pub report: PlanReport,
    /// From the problem's world built to the validated, time-parameterised trajectory, ms.
    pub wall_ms: f64,
    pub joint_path_len: Option<f64>,
}

/// Plans one problem with `choice` in threads of this process.
pub fn plan_problem(
    arm: &Arm,
    problem: &Problem,
    choice: PlannerChoice,
    deadline: Duration,
) -> Result<ProblemRun, InputError> {
    let t0 = Instant::now();
    let planner = arm.planner(problem.world())?;
    let goals = arm.goals(&planner, &problem.goal)?;
    let methods = choice.methods(&planner.settings);
    let r = homearm_planner::race::race(&planner, &methods, &problem.start, &goals, deadline);
    let wall_ms = t0.elapsed().as_secs_f64() * 1e3;
    let mut report = PlanReport::of_race(
        &planner.joint_names,
        goals.len(),
        choice,
        &r,
        RaceRun {
            mode: "in-process",
            kill_losers_ms: r.stop_losers_ms,
            killed_pids: &[],
        },
    );
    if goals.is_empty() && matches!(problem.goal, Goal::Pose(_)) {
        report.detail = "no collision-free IK solution for the goal pose".into();
    }
    let joint_path_len = r.plan.trajectory.as_ref().map(|t| t.joint_path_len());
    Ok(ProblemRun {
        report,
        wall_ms,
        joint_path_len,
    })
}

/// `homearm bench problems`: per family and planner.
#[derive(Debug, Clone, Serialize)]
pub struct BenchProblemsReport {
    pub robot: String,
    pub group: String,
    /// The problem file.
    pub problems: String,
    pub clearance_m: f64,
    pub deadline_ms: f64,
    pub results: Vec<FamilyResult>,
}

/// One family planned by one planner.
#[derive(Debug, Clone, Serialize)]
pub struct FamilyResult {
    pub family: String,
    pub planner: &'static str,
    pub n: usize,
    pub solved: usize,
    /// Outcomes by name, every problem counted once.
    pub outcomes: BTreeMap<&'static str, usize>,
    /// Time to a validated, time-parameterised trajectory over the solved problems, ms.
    pub median_ms: Option<f64>,
    pub p95_ms: Option<f64>,
    pub max_ms: Option<f64>,
    /// Median joint-space path length of the solved problems, rad.
    pub joint_path_len: Option<f64>,
    /// Smallest clearance over every solved trajectory's validated states, m.
    pub min_clearance_m: Option<f64>,
    /// Which member's trajectory was returned, per solved problem.
    pub winners: BTreeMap<String, usize>,
}

impl FamilyResult {
    fn of(family: &str, choice: PlannerChoice, runs: &[ProblemRun]) -> Self {
        let solved: Vec<&ProblemRun> = runs.iter().filter(|r| r.report.succeeded()).collect();
        let ms = sorted(solved.iter().map(|r| r.wall_ms).collect());
        let paths = sorted(solved.iter().filter_map(|r| r.joint_path_len).collect());
        let mut outcomes = BTreeMap::new();
        let mut winners = BTreeMap::new();
        for r in runs {
            *outcomes.entry(r.report.outcome).or_insert(0) += 1;
        }
        for r in &solved {
            let who = format!("{}-{}", r.report.planner, r.report.seed);
            *winners.entry(who.replace("birrt-birrt", "birrt")).or_insert(0) += 1;
        }
        Self {
            family: family.to_string(),
            planner: choice.name(),
            n: runs.len(),
            solved: solved.len(),
            outcomes,
            median_ms: quantile(&ms, 0.5),
            p95_ms: quantile(&ms, 0.95),
            max_ms: ms.last().copied(),
            joint_path_len: quantile(&paths, 0.5),
            min_clearance_m: solved
                .iter()
                .filter_map(|r| r.report.checks.as_ref().map(|c| c.min_clearance_m))
                .reduce(f64::min),
            winners,
        }
    }
}

impl fmt::Display for BenchProblemsReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        use crate::report::or_dash;
        writeln!(
            f,
            "{} ({}) on {}, clearance {} m:",
            self.robot, self.group, self.problems, self.clearance_m
        )?;
        writeln!(
            f,
            "  {:<12} {:<10} {:>8} {:>10} {:>10} {:>10} {:>9} {:>12}",
            "family", "planner", "solved", "median ms", "p95 ms", "max ms", "path rad", "clearance m"
        )?;
        for r in &self.results {
            writeln!(
                f,
                "  {:<12} {:<10} {:>8} {:>10} {:>10} {:>10} {:>9} {:>12}",
                r.family,
                r.planner,
                format!("{}/{}", r.solved, r.n),
                or_dash(r.median_ms, 2, ""),
                or_dash(r.p95_ms, 2, ""),
                or_dash(r.max_ms, 2, ""),
                or_dash(r.joint_path_len, 2, ""),
                or_dash(r.min_clearance_m, 4, ""),
            )?;
        }
        Ok(())
    }
}

/// What `homearm bench problems` runs.
pub struct BenchSpec<'a> {
    pub set: &'a ProblemSet,
    pub choices: &'a [PlannerChoice],
    pub deadline: Duration,
    /// Each trajectory as `DIR/FAMILY-INDEX-PLANNER.json`.
    pub out_dir: Option<&'a Path>,
}

/// Plans every problem of the set with every planner choice; `progress` after each.
pub fn bench(
    arm: &Arm,
    spec: &BenchSpec,
    mut progress: impl FnMut(&str, &Problem, PlannerChoice, &ProblemRun),
) -> Result<BenchProblemsReport, InputError> {
    let mut results = Vec::new();
    for (family, problems) in &spec.set.families {
        for &choice in spec.choices {
            let mut runs = Vec::with_capacity(problems.len());
            for p in problems {
                let run = plan_problem(arm, p, choice, spec.deadline)?;
                if let Some(dir) = spec.out_dir {
                    write_run(dir, family, p.index, choice, &run.report)?;
                }
                progress(family, p, choice, &run);
                runs.push(run);
            }
            results.push(FamilyResult::of(family, choice, &runs));
        }
    }
    Ok(BenchProblemsReport {
        robot: arm.robot.model.name.clone(),
        group: arm.group.clone(),
        problems: spec.set.path.display().to_string(),
        clearance_m: arm.settings.validation.clearance_m,
        deadline_ms: spec.deadline.as_secs_f64() * 1e3,
        results,
    })
}

fn write_run(
    dir: &Path,
    family: &str,
    index: i64,
    choice: PlannerChoice,
    r: &PlanReport,
) -> Result<(), InputError> {
    let path: PathBuf = dir.join(format!("{family}-{index}-{}.json", choice.name()));
    let text = serde_json::to_string_pretty(r).expect("reports serialise");
    homearm_supervisor::os::write_atomic(&path, text.as_bytes())
        .map_err(|e| InputError(format!("--out-dir {}: {e}", path.display())))
}

/// `--planners a,b,...`: each of trajopt, birrt, portfolio, once.
pub fn parse_planners(text: &str) -> Result<Vec<PlannerChoice>, InputError> {
    let mut out: Vec<PlannerChoice> = Vec::new();
    for name in text.split(',').map(str::trim) {
        let c = PlannerChoice::parse(name).map_err(|e| InputError(e.0.replace("--planner", "--planners")))?;
        if out.contains(&c) {
            return Err(InputError(format!("--planners '{text}': '{name}' given twice")));
        }
        out.push(c);
    }
    Ok(out)
}

/// `homearm bench problems --plot`: median time per family (groups) and planner (bars).
pub fn plot(path: &Path, report: &BenchProblemsReport) -> Result<(), crate::plots::PlotError> {
    let mut families: Vec<String> = report.results.iter().map(|r| r.family.clone()).collect();
    families.dedup();
    let mut planners: Vec<&'static str> = report.results.iter().map(|r| r.planner).collect();
    planners.sort_unstable();
    planners.dedup();
    let series: Vec<crate::plots::Series> = planners
        .iter()
        .map(|&p| crate::plots::Series {
            name: p,
            values: families
                .iter()
                .map(|f| {
                    report
                        .results
                        .iter()
                        .find(|r| r.planner == p && &r.family == f)
                        .and_then(|r| r.median_ms)
                        .unwrap_or(0.0)
                })
                .collect(),
        })
        .collect();
    let title = format!(
        "{} ({}): median ms to a validated trajectory",
        report.robot, report.group
    );
    crate::plots::grouped_bars_log(path, &title, "ms", &families, &series)
}

/// Comma-separated finite numbers of a flag.
pub fn parse_values(flag: &str, text: &str) -> Result<Vec<f64>, InputError> {
    text.split(',')
        .map(|v| v.trim().parse::<f64>().ok().filter(|x| x.is_finite()))
        .collect::<Option<Vec<f64>>>()
        .ok_or_else(|| {
            InputError(format!(
                "{flag} '{text}': accepted comma-separated finite numbers"
            ))
        })
}

/// A configuration of the arm's chain given on the command line: a named configuration of its
/// group (ours: hang, wing, natural; an SRDF's group states), or its joint values.
fn parse_configuration(arm: &Arm, flag: &str, text: &str) -> Result<Vec<f64>, InputError> {
    if let Ok(q) = arm.robot.named_config(&arm.group, text.trim()) {
        return Ok(q.to_vec());
    }
    let q = parse_values(flag, text)?;
    match homearm_problems::configuration_problem(&arm.chain, &q) {
        None => Ok(q),
        Some((None, why)) => Err(InputError(format!("{flag}: {why}"))),
        Some((Some(i), why)) => Err(InputError(format!("{flag}: value {}: {why}", i + 1))),
    }
}

/// The problem `homearm plan` flags describe: `--start`, one of `--goal` and `--goal-pose`
/// (the chain's tip link), the obstacles of `--obstacles` (a JSON list; none without it).
pub struct CliProblem<'a> {
    pub start: Option<&'a str>,
    pub goal: Option<&'a str>,
    pub goal_pose: Option<&'a str>,
    pub obstacles: Option<&'a Path>,
}

impl CliProblem<'_> {
    pub fn problem(&self, arm: &Arm) -> Result<Problem, InputError> {
        let start = self
            .start
            .ok_or_else(|| InputError("--start: give the start as comma-separated joint values".into()))?;
        let start = parse_configuration(arm, "--start", start)?;
        let goal = match (self.goal, self.goal_pose) {
            (Some(g), None) => Goal::Joints(parse_configuration(arm, "--goal", g)?),
            (None, Some(p)) => {
                let tip = &arm.robot.model.links[arm.chain.tip].name;
                let v = parse_values("--goal-pose", p)?;
                Goal::Pose(
                    homearm_problems::goal_pose(tip, &v)
                        .map_err(|e| InputError(format!("--goal-pose: {e}")))?,
                )
            }
            _ => {
                return Err(InputError(
                    "give one of --goal q1,... and --goal-pose x,y,z,qx,qy,qz,qw".into(),
                ));
            }
        };
        let obstacles = match self.obstacles {
            Some(path) => homearm_problems::load_obstacles(path).map_err(|e| InputError(e.to_string()))?,
            None => Vec::new(),
        };
        Ok(Problem {
            index: 1,
            start,
            goal,
            obstacles,
        })
    }
}

/// Problem `index` of `family` in a problem file, checked against the arm.
pub fn file_problem(arm: &Arm, file: &Path, family: &str, index: i64) -> Result<Problem, InputError> {
    let err = |e: homearm_problems::ProblemError| InputError(e.to_string());
    let set = ProblemSet::load(file).map_err(err)?;
    let p = set.get(family, index).map_err(err)?.clone();
    let one = ProblemSet {
        path: set.path.clone(),
        families: [(family.to_string(), vec![p.clone()])].into(),
    };
    one.check_for(&arm.robot.model, &arm.chain).map_err(err)?;
    Ok(p)
}
