//! `homearm plan`.

use super::*;

#[derive(Args)]
pub struct Plan {
    #[command(flatten)]
    system: SystemArg,
    /// Scene (default: config/scenes/kitchen_table.toml).
    #[arg(long)]
    scene: Option<PathBuf>,
    /// hang, wing, natural, or 7 comma-separated joint values (radians) of the right arm; with
    /// a problem (--urdf, --goal, --goal-pose, --obstacles): the chain's joint values.
    #[arg(long, allow_hyphen_values = true)]
    start: Option<String>,
    /// A position x,y,z on a table (base frame, metres): a default cylinder is grasped there.
    #[arg(long, allow_hyphen_values = true, conflicts_with = "object")]
    target: Option<String>,
    /// An object id of the scene.
    #[arg(long)]
    object: Option<u32>,
    /// trajopt (the seed pool), birrt, or portfolio (both racing).
    #[arg(long, default_value = "trajopt")]
    planner: String,
    /// Planning time allowed (default: config/planner.toml's default_deadline_ms).
    #[arg(long)]
    deadline_ms: Option<u64>,
    /// Race in threads of this process instead of the process pool.
    #[arg(long)]
    in_process: bool,
    #[arg(long)]
    json: bool,
    /// Also write the JSON to this file (complete or not at all).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Draw the scene, the arm at the start and the goal and the tool path (top and side
    /// views) into this PNG.
    #[arg(long)]
    plot: Option<PathBuf>,
    #[command(flatten)]
    problem: ProblemArgs,
}

/// A planning problem instead of a grasp target: any robot, a start, a goal, obstacles.
#[derive(Args)]
pub struct ProblemArgs {
    #[command(flatten)]
    arm: super::problems::ArmArgs,
    /// The goal: joint values of the chain, comma-separated.
    #[arg(long, allow_hyphen_values = true, conflicts_with = "goal_pose")]
    goal: Option<String>,
    /// The goal as the chain tip's pose in the robot's base frame: x,y,z,qx,qy,qz,qw (metres,
    /// unit quaternion), reached by IK ranked by closeness to the natural configuration.
    #[arg(long, allow_hyphen_values = true)]
    goal_pose: Option<String>,
    /// Obstacles: a JSON list as in problem files ([{"id", "kind", "position", "quat_xyzw", "dims"}]).
    #[arg(long)]
    obstacles: Option<PathBuf>,
    /// A problem file; with --family and --index, the problem planned.
    #[arg(long, requires_all = ["family", "index"], conflicts_with_all = ["goal", "goal_pose", "obstacles", "start"])]
    problem: Option<PathBuf>,
    #[arg(long, requires = "problem")]
    family: Option<String>,
    #[arg(long, requires = "problem", allow_hyphen_values = true)]
    index: Option<i64>,
    /// Clearance every validated state keeps from the obstacles, metres (the field's: 0).
    #[arg(long, default_value_t = 0.0)]
    clearance_m: f64,
}

impl ProblemArgs {
    /// Whether the command line describes a problem rather than a grasp target.
    fn given(&self) -> bool {
        self.arm.given()
            || self.goal.is_some()
            || self.goal_pose.is_some()
            || self.obstacles.is_some()
            || self.problem.is_some()
    }
}

impl Plan {
    pub fn run(self, cfg: Option<&Path>) -> Result<(), Failure> {
        let Self {
            system,
            scene,
            start,
            target,
            object,
            planner,
            deadline_ms,
            in_process,
            json,
            out,
            plot,
            problem,
        } = self;
        use homearm_cli::plan_cli;
        if problem.given() {
            if scene.is_some()
                || target.is_some()
                || object.is_some()
                || plot.is_some()
                || system.path.is_some()
            {
                return Err(InputError(
                    "--scene, --target, --object, --plot and --system plan grasps for our robot; a problem (--urdf, --group, --base/--tip, --hold, --goal, --goal-pose, --obstacles, --problem) takes none of them".into(),
                )
                .into());
            }
            let choice = plan_cli::PlannerChoice::parse(&planner)?;
            return plan_problem(
                cfg,
                &problem,
                start.as_deref(),
                choice,
                deadline_ms,
                out.as_deref(),
                json,
            );
        }
        let Some(start) = start else {
            return Err(InputError("--start: give hang, wing, natural or 7 joint values".into()).into());
        };
        let choice = plan_cli::PlannerChoice::parse(&planner)?;
        let target = match (target, object) {
            (Some(t), None) => plan_cli::Target::Position(plan_cli::parse_target(&t)?),
            (None, Some(id)) => plan_cli::Target::Object(id),
            _ => return Err(InputError("give --target x,y,z or --object ID".into()).into()),
        };
        let deadline = deadline_ms.map(deadline_arg).transpose()?;
        homearm_cli::check_output("--out", out.as_deref(), None)?;
        homearm_cli::check_output("--plot", plot.as_deref(), Some("png"))?;
        let dir = robot_cli::config_dir(cfg);
        let scene = scene.unwrap_or_else(|| dir.join("scenes/kitchen_table.toml"));
        let prepared = plan_cli::prepare(&dir, &scene, &start, &target)?;
        let deadline = deadline.unwrap_or(std::time::Duration::from_millis(
            prepared.planner.settings.default_deadline_ms,
        ));
        let (result, mode, kill_ms, killed) = if in_process {
            let r = plan_cli::plan_in_process(&prepared, choice, deadline);
            let k = r.stop_losers_ms;
            (r, "in-process", k, Vec::new())
        } else {
            let sys = system.load(cfg)?;
            let (r, k, killed) =
                homearm_cli::plan_pool::plan_through_pool(&sys, &prepared, choice, deadline)?;
            (r, "pool", k, killed)
        };
        let report = plan_cli::PlanReport::of(
            &prepared,
            choice,
            &result,
            plan_cli::RaceRun {
                mode,
                kill_losers_ms: kill_ms,
                killed_pids: &killed,
            },
        );
        if let Some(path) = &out {
            homearm_supervisor::os::write_atomic(
                path,
                serde_json::to_string_pretty(&report)
                    .expect("reports serialise")
                    .as_bytes(),
            )
            .map_err(|e| InputError(format!("--out {}: {e}", path.display())))?;
        }
        if let Some(path) = &plot {
            let robot = robot_cli::load_robot(&RobotSource::Settings(dir.join("robot.toml")))?;
            let picture = plan_cli::picture(&prepared, &robot, &report, &start)?;
            homearm_cli::picture::draw(path, &picture).map_err(|e| Failure::Failed(e.to_string()))?;
        }
        print_report(&report, json);
        if !report.succeeded() {
            return Err(Failure::Quiet);
        }
        Ok(())
    }
}

/// `homearm plan` for a problem: in threads of this process.
fn plan_problem(
    cfg: Option<&Path>,
    p: &ProblemArgs,
    start: Option<&str>,
    choice: homearm_cli::plan_cli::PlannerChoice,
    deadline_ms: Option<u64>,
    out: Option<&Path>,
    json: bool,
) -> Result<(), Failure> {
    use homearm_cli::problems_cli;
    homearm_cli::check_output("--out", out, None)?;
    let deadline = deadline_ms.map(deadline_arg).transpose()?;
    let arm = p.arm.load(cfg, p.clearance_m)?;
    let problem = match (&p.problem, &p.family, p.index) {
        (Some(file), Some(family), Some(index)) => problems_cli::file_problem(&arm, file, family, index)?,
        _ => problems_cli::CliProblem {
            start,
            goal: p.goal.as_deref(),
            goal_pose: p.goal_pose.as_deref(),
            obstacles: p.obstacles.as_deref(),
        }
        .problem(&arm)?,
    };
    let deadline = deadline.unwrap_or(std::time::Duration::from_millis(arm.settings.default_deadline_ms));
    let run = problems_cli::plan_problem(&arm, &problem, choice, deadline)?;
    if let Some(path) = out {
        homearm_supervisor::os::write_atomic(
            path,
            serde_json::to_string_pretty(&run.report)
                .expect("reports serialise")
                .as_bytes(),
        )
        .map_err(|e| InputError(format!("--out {}: {e}", path.display())))?;
    }
    print_report(&run.report, json);
    if !run.report.succeeded() {
        return Err(Failure::Quiet);
    }
    Ok(())
}
