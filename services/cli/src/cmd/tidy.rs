//! `homearm tidy`.

use super::*;

#[derive(Args)]
pub struct Tidy {
    #[command(flatten)]
    system: SystemArg,
    /// Scene the system runs on when this command starts it (default: the system file's).
    #[arg(long)]
    scene: Option<PathBuf>,
    /// The bin of the scene everything goes into (default: its first bin).
    #[arg(long, value_name = "BIN")]
    into: Option<String>,
    /// Planning time allowed per plan (default: config/planner.toml's default_deadline_ms).
    #[arg(long)]
    deadline_ms: Option<u64>,
    #[arg(long)]
    json: bool,
}

impl Tidy {
    pub fn run(self, cfg: Option<&Path>) -> Result<(), Failure> {
        let Self {
            system,
            scene,
            into,
            deadline_ms,
            json,
        } = self;
        let dir = robot_cli::config_dir(cfg);
        let deadline = planning_deadline(&dir, deadline_ms)?;
        let sys = system.load(cfg)?;
        let scene_file = scene
            .clone()
            .or_else(|| homearm_cli::pick::system_scene(&sys))
            .ok_or_else(|| InputError("the system runs no scene to find a bin in".into()))?;
        let (bin, relay_on) = homearm_cli::tidy::choose_bin(&scene_file, into.as_deref())?;
        let o = homearm_cli::tidy::TidyOptions {
            bin,
            relay_on,
            deadline,
        };
        let report = homearm_cli::pick::on_system(&sys, scene.as_deref(), |s| {
            homearm_cli::tidy::tidy(s, &dir, &o, |r| {
                if !json {
                    eprintln!(
                        "{}: {}",
                        r.object.map_or("-".to_string(), |o| format!(
                            "{} ({})",
                            o.id,
                            o.label.as_str().unwrap_or("")
                        )),
                        r.outcome.name()
                    );
                }
            })
            .map_err(|e| LifecycleError::Failed(e.to_string()))
        })?;
        print_report(&report, json);
        if report.failed > 0 || !report.knocked_over.is_empty() || report.collision_faults > 0 {
            return Err(Failure::Quiet);
        }
        Ok(())
    }
}
