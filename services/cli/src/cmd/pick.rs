//! `homearm pick`.

use super::*;

#[derive(Args)]
pub struct Pick {
    #[command(flatten)]
    system: SystemArg,
    /// Scene the system runs on when this command starts it (default: the system file's).
    #[arg(long)]
    scene: Option<PathBuf>,
    /// A detection label (bottle, can, ...) or a perception track id (default: the nearest
    /// graspable cylinder).
    #[arg(long)]
    object: Option<String>,
    /// right or left (default: the right, else the left when the right reaches no grasp).
    #[arg(long)]
    arm: Option<String>,
    /// Planning time allowed (default: config/planner.toml's default_deadline_ms).
    #[arg(long)]
    deadline_ms: Option<u64>,
    /// After the lift, set the object down upright with its bottom centre on this spot (x,y,z
    /// in the robot's base frame, metres: z the surface's height) and check it rests there.
    #[arg(long, value_name = "X,Y,Z", allow_hyphen_values = true)]
    place_at: Option<String>,
    /// After the lift, set the object down on a free spot of this table or counter of the
    /// scene (one the camera saw clear, nearest the object first).
    #[arg(long, value_name = "SURFACE", conflicts_with = "place_at")]
    place_on: Option<String>,
    /// After the lift, drop the object into this bin of the scene (released just over its rim)
    /// and check it rests inside; where the arm holding it does not reach the bin, it is set
    /// down on the scene's table nearer the middle instead (outcome Relayed).
    #[arg(long, value_name = "BIN", conflicts_with_all = ["place_at", "place_on"])]
    place_into: Option<String>,
    /// Write the pick's trace to this MCAP file (its inputs as the policy took them, and what it
    /// published): `homearm replay FILE --service pick --check` replays it.
    #[arg(long, value_name = "FILE")]
    record: Option<PathBuf>,
    /// Draw the scene (true and perceived objects), the arm at the plan's start and goal, the
    /// tool path, the grasp pose and the stage timeline into this PNG.
    #[arg(long)]
    plot: Option<PathBuf>,
    #[arg(long)]
    json: bool,
}

impl Pick {
    pub fn run(self, cfg: Option<&Path>) -> Result<(), Failure> {
        let Self {
            system,
            scene,
            object,
            arm,
            deadline_ms,
            place_at,
            place_on,
            place_into,
            record,
            plot,
            json,
        } = self;
        use homearm_cli::pick;
        let target = pick::TargetChoice::parse(object.as_deref()).map_err(InputError::from)?;
        let arm = pick::parse_arm(arm.as_deref()).map_err(InputError::from)?;
        let place_at = place_at.as_deref().map(pick::parse_place_at).transpose()?;
        let dir = robot_cli::config_dir(cfg);
        let deadline = planning_deadline(&dir, deadline_ms)?;
        let sys = system.load(cfg)?;
        let scene_file = |flag: &str| {
            scene.clone().or_else(|| pick::system_scene(&sys)).ok_or_else(|| {
                InputError(format!(
                    "{flag}: the system runs no scene to look the surface up in"
                ))
            })
        };
        let place_on = match &place_on {
            Some(name) => Some(pick::parse_place_on(name, &scene_file("--place-on")?)?),
            None => None,
        };
        // Into a bin the arm holding the object does not reach: set down on the scene's table
        // nearer the middle, for the other arm (outcome Relayed).
        let (place_into, relay_on) = match &place_into {
            Some(name) => homearm_cli::tidy::choose_bin(&scene_file("--place-into")?, Some(name))
                .map_err(|e| InputError(e.0.replace("--into", "--place-into")))
                .map(|(b, t)| (Some(b), t))?,
            None => (None, None),
        };
        homearm_cli::check_output("--record", record.as_deref(), Some("mcap"))?;
        homearm_cli::check_output("--plot", plot.as_deref(), Some("png"))?;
        // The picture is drawn from the pick's trace: a scratch one when none is asked for.
        let scratch = std::env::temp_dir().join(format!("homearm-pick-trace-{}.mcap", std::process::id()));
        let trace = record.clone().or_else(|| plot.as_ref().map(|_| scratch.clone()));
        let o = pick::PickOptions {
            target,
            deadline,
            arm,
            trace: trace.clone(),
            stages: None,
            place_at,
            place_on,
            place_into,
            bin_taken: Vec::new(),
            relay_on,
        };
        let r = pick::pick_with_system(&sys, &dir, scene.as_deref(), &o)?;
        if let (Some(path), Some(trace)) = (&plot, &trace) {
            let drawn = draw_pick(path, trace, &dir, scene.or_else(|| pick::system_scene(&sys)), &r);
            let _ = std::fs::remove_file(&scratch);
            drawn?;
        }
        print_report(&r, json);
        if r.outcome != pick::PickOutcome::Success {
            return Err(Failure::Quiet);
        }
        Ok(())
    }
}

/// `homearm pick --plot`: the picture of a finished pick from its trace.
fn draw_pick(
    path: &Path,
    trace: &Path,
    config_dir: &Path,
    scene: Option<PathBuf>,
    report: &homearm_cli::pick::PickReport,
) -> Result<(), Failure> {
    let robot = robot_cli::load_robot(&RobotSource::Settings(config_dir.join("robot.toml")))?;
    let scene = scene
        .map(|s| homearm_scene::Scene::load(&s).map_err(|e| InputError(e.to_string())))
        .transpose()?;
    let messages = homearm_cli::recording::read_recording(trace)?;
    let picture = homearm_cli::pick::picture(&messages, &robot, scene.as_ref(), report);
    homearm_cli::picture::draw(path, &picture).map_err(|e| Failure::Failed(e.to_string()))
}
