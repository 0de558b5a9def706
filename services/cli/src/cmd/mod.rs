//! The `homearm` commands, one module per command group: each defines its arguments (clap) and
//! runs them on the library's functions, printing JSON with `--json` and text otherwise.

pub mod bench;
pub mod fuzz;
pub mod grasp;
pub mod latency;
pub mod pick;
pub mod plan;
pub mod problems;
pub mod record;
pub mod robot;
pub mod scene;
pub mod seeds;
pub mod system;
pub mod tidy;

pub(crate) use std::path::{Path, PathBuf};

pub(crate) use clap::{Args, Subcommand};
pub(crate) use homearm_cli::InputError;
pub(crate) use homearm_cli::lifecycle::{self, LifecycleError};
pub(crate) use homearm_cli::robot_cli::{self, ChainSpec, RobotSource};
pub(crate) use homearm_cli::system::System;

#[derive(Args)]
pub struct SystemArg {
    /// The system file (default: system.toml in the config folder).
    #[arg(long = "system")]
    path: Option<PathBuf>,
}

impl SystemArg {
    fn load(&self, cfg: Option<&std::path::Path>) -> Result<System, InputError> {
        let path = match &self.path {
            Some(p) => p.clone(),
            None => robot_cli::config_dir(cfg).join("system.toml"),
        };
        homearm_cli::system::build_missing_binaries(&path)?;
        homearm_cli::system::load(&path)
    }
}

/// The generated scenes a benchmark runs on.
#[derive(Args)]
pub struct GeneratedScenes {
    /// Generated scenes.
    #[arg(long, default_value_t = 20)]
    scenes: usize,
    /// Seed of the first scene (scene i uses seed + i).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Objects per scene.
    #[arg(long, default_value_t = 10)]
    objects: usize,
}

#[derive(Args)]
pub struct RobotArg {
    /// A URDF file to use instead of our robot (config/robot.toml).
    #[arg(long)]
    urdf: Option<PathBuf>,
    /// The URDF's SRDF (MoveIt): its groups, group states and disable_collisions pairs
    /// (without one, allowed pairs are computed by sampling and cached).
    #[arg(long, requires = "urdf")]
    srdf: Option<PathBuf>,
}

#[derive(Args)]
pub struct ChainArgs {
    /// A joint group (see `homearm robot info`).
    #[arg(long, conflicts_with_all = ["base", "tip"])]
    group: Option<String>,
    /// Base link of the chain (with --tip).
    #[arg(long, requires = "tip")]
    base: Option<String>,
    /// Tip link of the chain (with --base).
    #[arg(long, requires = "base")]
    tip: Option<String>,
}

impl ChainArgs {
    fn spec(&self) -> Option<ChainSpec> {
        match (&self.group, &self.base, &self.tip) {
            (Some(g), _, _) => Some(ChainSpec::Group(g.clone())),
            (None, Some(b), Some(t)) => Some(ChainSpec::Links {
                base: b.clone(),
                tip: t.clone(),
            }),
            _ => None,
        }
    }
}

pub fn robot_source(cli_config: Option<&std::path::Path>, arg: &RobotArg) -> RobotSource {
    match &arg.urdf {
        Some(p) => RobotSource::Urdf(p.clone(), arg.srdf.clone()),
        None => RobotSource::Settings(robot_cli::config_dir(cli_config).join("robot.toml")),
    }
}

/// A command's typed report: JSON on stdout with `--json`, else its text (ending in a newline).
/// A reader that stopped reading (`| head`) is no error of the command: what it did not take is
/// dropped, and the command ends with its own exit code.
pub fn print_report<R: serde::Serialize + std::fmt::Display>(report: &R, json: bool) {
    use std::io::Write;
    let mut text = if json {
        serde_json::to_string_pretty(report).expect("reports serialise")
    } else {
        report.to_string()
    };
    if !text.ends_with('\n') {
        text.push('\n');
    }
    let mut out = std::io::stdout().lock();
    match out.write_all(text.as_bytes()).and_then(|()| out.flush()) {
        Err(e) if e.kind() != std::io::ErrorKind::BrokenPipe => eprintln!("homearm: stdout: {e}"),
        _ => {}
    }
}

/// `--duration S`: a positive, finite number of seconds.
pub fn duration_arg(seconds: f64) -> Result<std::time::Duration, InputError> {
    if !(seconds.is_finite() && seconds > 0.0) {
        return Err(InputError(format!(
            "--duration {seconds}: a positive number of seconds"
        )));
    }
    Ok(std::time::Duration::from_secs_f64(seconds))
}

/// `--deadline-ms`: a planning time above 0.
pub fn deadline_arg(ms: u64) -> Result<std::time::Duration, InputError> {
    if ms == 0 {
        return Err(InputError("--deadline-ms 0: must be above 0".into()));
    }
    Ok(std::time::Duration::from_millis(ms))
}

/// `--deadline-ms`, or config/planner.toml's default_deadline_ms.
pub fn planning_deadline(
    config_dir: &std::path::Path,
    ms: Option<u64>,
) -> Result<std::time::Duration, InputError> {
    match ms {
        Some(ms) => deadline_arg(ms),
        None => {
            let settings = homearm_planner::PlannerSettings::load(&config_dir.join("planner.toml"))
                .map_err(|e| InputError(e.to_string()))?;
            Ok(std::time::Duration::from_millis(settings.default_deadline_ms))
        }
    }
}

/// A bench of four plans per Table II pose (`bench heuristic`, `bench ik-choice`): a progress
/// bar, then the report.
pub fn grid_bench<R: serde::Serialize + std::fmt::Display>(
    cfg: Option<&std::path::Path>,
    quick: bool,
    deadline_ms: u64,
    json: bool,
    run: impl FnOnce(&std::path::Path, std::time::Duration, &indicatif::ProgressBar) -> Result<R, InputError>,
) -> Result<(), Failure> {
    let deadline = deadline_arg(deadline_ms)?;
    let dir = robot_cli::config_dir(cfg);
    let bar = progress_bar(homearm_cli::bench_plan::table2_grid(quick).len() * 4, "plans");
    let report = run(&dir, deadline, &bar)?;
    bar.finish_and_clear();
    print_report(&report, json);
    Ok(())
}

/// A progress bar on stderr (stdout stays JSON-only) for `total` steps named `unit`.
pub fn progress_bar(total: usize, unit: &str) -> indicatif::ProgressBar {
    let bar =
        indicatif::ProgressBar::with_draw_target(Some(total as u64), indicatif::ProgressDrawTarget::stderr());
    bar.set_style(
        indicatif::ProgressStyle::with_template(&format!(
            "{{bar:40}} {{pos}}/{{len}} {unit} {{elapsed}} {{msg}}"
        ))
        .expect("valid template"),
    );
    bar
}

/// How a command failed: bad input exits 2, anything else 1.
pub enum Failure {
    Input(InputError),
    Failed(String),
    /// Exit 1, the output already says why.
    Quiet,
}

impl From<InputError> for Failure {
    fn from(e: InputError) -> Self {
        Self::Input(e)
    }
}

impl From<LifecycleError> for Failure {
    fn from(e: LifecycleError) -> Self {
        match e {
            LifecycleError::Input(i) => Self::Input(i),
            LifecycleError::Failed(m) => Self::Failed(m),
        }
    }
}
