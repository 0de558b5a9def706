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
    /// Write the pick's trace to this MCAP file (its inputs as the policy took them, and what it
    /// published): `homearm replay FILE --service pick --check` replays it.
    #[arg(long, value_name = "FILE")]
    record: Option<PathBuf>,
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
            record,
            json,
        } = self;
        use homearm_cli::pick;
        let target = pick::TargetChoice::parse(object.as_deref()).map_err(InputError::from)?;
        let arm = pick::parse_arm(arm.as_deref()).map_err(InputError::from)?;
        let dir = robot_cli::config_dir(cfg);
        let deadline = planning_deadline(&dir, deadline_ms)?;
        let sys = system.load(cfg)?;
        homearm_cli::check_output("--record", record.as_deref(), Some("mcap"))?;
        let o = pick::PickOptions {
            target,
            deadline,
            arm,
            trace: record,
            stages: None,
        };
        let r = pick::pick_with_system(&sys, &dir, scene.as_deref(), &o)?;
        print_report(&r, json);
        if r.outcome != pick::PickOutcome::Success {
            return Err(Failure::Quiet);
        }
        Ok(())
    }
}
