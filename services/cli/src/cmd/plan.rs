//! `homearm plan`.

use super::*;

#[derive(Args)]
pub struct Plan {
    #[command(flatten)]
    system: SystemArg,
    /// Scene (default: config/scenes/kitchen_table.toml).
    #[arg(long)]
    scene: Option<PathBuf>,
    /// hang, wing, natural, or 7 comma-separated joint values (radians) of the right arm.
    #[arg(long, allow_hyphen_values = true)]
    start: String,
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
        } = self;
        use homearm_cli::plan_cli;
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
