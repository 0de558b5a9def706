//! `homearm record` and `homearm replay`.

use super::*;

#[derive(Args)]
pub struct Record {
    #[command(flatten)]
    system: SystemArg,
    /// The MCAP file to write (written complete or not at all).
    #[arg(long)]
    out: PathBuf,
    /// Seconds to record, counted once every topic is open (default: until Ctrl-C).
    #[arg(long)]
    duration: Option<f64>,
    /// Topics to record, by name without the prefix (default: all), e.g. sim/joint_state,heartbeat.
    #[arg(long, value_delimiter = ',')]
    topics: Vec<String>,
    /// Also write channels in Foxglove's schemas (as `homearm export` derives them), live.
    #[arg(long)]
    view: bool,
    #[arg(long)]
    json: bool,
}

impl Record {
    pub fn run(self, cfg: Option<&Path>) -> Result<(), Failure> {
        let Self {
            system,
            out,
            duration,
            topics,
            view,
            json,
        } = self;
        let sys = system.load(cfg)?;
        let mut deriver = if view { Some(deriver(cfg)?) } else { None };
        let duration = duration.map(duration_arg).transpose()?;
        homearm_cli::check_output("--out", Some(&out), None)?;
        let all = homearm_ipc_types::ServiceNames::new(&sys.config.ipc.prefix).all();
        homearm_cli::recording::select_topics(all, &topics)?;
        // `--duration` counts from the moment every topic is tapped (the first call), not from
        // the start of the command: opening the ports of a large system takes a while.
        let mut deadline = None;
        let summary = homearm_cli::recording::record(&sys.config.ipc, &out, &topics, deriver.as_mut(), |m| {
            let now = std::time::Instant::now();
            if deadline.is_none() && m.is_none() {
                eprintln!("recording to {} (Ctrl-C ends it)", out.display());
                deadline = Some(duration.map(|d| now + d));
            }
            deadline.flatten().is_some_and(|d| now >= d)
        })
        .map_err(|e| match e {
            homearm_cli::recording::RecordingError::Input(i) => Failure::Input(i),
            homearm_cli::recording::RecordingError::Full { ref summary, .. } => {
                // What was recorded is in the file: said as on success, then the error.
                print_report(summary.as_ref(), json);
                Failure::Failed(e.to_string())
            }
            e => Failure::Failed(e.to_string()),
        })?;
        print_report(&summary, json);
        Ok(())
    }
}

#[derive(Args)]
pub struct Replay {
    /// The MCAP recording.
    file: PathBuf,
    /// The service to replay.
    #[arg(long)]
    service: String,
    /// Compare the outputs with the recorded ones; exit 1 with a diff on mismatch.
    #[arg(long)]
    check: bool,
    #[arg(long)]
    json: bool,
}

impl Replay {
    pub fn run(self, cfg: Option<&Path>) -> Result<(), Failure> {
        let Self {
            file,
            service,
            check,
            json,
        } = self;
        let mut registry = homearm_cli::recording::registry(&robot_cli::config_dir(cfg))?;
        let names: Vec<&str> = registry.iter().map(|s| s.name()).collect();
        let names = if names.is_empty() {
            "none yet".to_string()
        } else {
            names.join(", ")
        };
        let Some(svc) = registry.iter_mut().find(|s| s.name() == service) else {
            return Err(InputError(format!("--service '{service}': services with a replay: {names}")).into());
        };
        let rec = homearm_cli::recording::read_recording(&file)?;
        let report = homearm_cli::replay::replay(svc.as_mut(), &rec, check)
            .map_err(|e| InputError(format!("{}: {e}", file.display())))?;
        print_report(&report, json);
        if check && !report.differences.is_empty() {
            return Err(Failure::Failed(format!(
                "{} differences between replayed and recorded outputs",
                report.differences.len()
            )));
        }
        Ok(())
    }
}

/// The view deriver for the configured robot (config/robot.toml and its URDF).
fn deriver(cfg: Option<&Path>) -> Result<homearm_cli::view::Deriver, InputError> {
    let settings = robot_cli::config_dir(cfg).join("robot.toml");
    let robot = robot_cli::load_robot(&RobotSource::Settings(settings))?;
    let urdf = &robot.model.source;
    let text = std::fs::read_to_string(urdf).map_err(|e| InputError(format!("{}: {e}", urdf.display())))?;
    Ok(homearm_cli::view::Deriver::new(robot, text))
}

#[derive(Args)]
pub struct Export {
    /// The recording (an MCAP written by `homearm record`).
    input: PathBuf,
    /// The MCAP to write: the recording's channels and the derived ones (complete or not at all).
    #[arg(long)]
    out: PathBuf,
    #[arg(long)]
    json: bool,
}

impl Export {
    pub fn run(self, cfg: Option<&Path>) -> Result<(), Failure> {
        homearm_cli::check_output("--out", Some(&self.out), Some("mcap"))?;
        let same = match (self.input.canonicalize(), self.out.canonicalize()) {
            (Ok(a), Ok(b)) => a == b,
            _ => false,
        };
        if same {
            return Err(InputError(format!(
                "--out {}: is the input; give another file",
                self.out.display()
            ))
            .into());
        }
        let mut d = deriver(cfg)?;
        let summary = homearm_cli::export::export(&self.input, &self.out, &mut d).map_err(|e| match e {
            homearm_cli::export::ExportError::Input(i) => Failure::Input(i),
            e => Failure::Failed(e.to_string()),
        })?;
        print_report(&summary, self.json);
        Ok(())
    }
}

#[derive(Args)]
pub struct View {
    #[command(flatten)]
    system: SystemArg,
    /// The local port to listen on (127.0.0.1 only; 0: any free port, said on stderr).
    #[arg(long, default_value_t = 8765)]
    port: u16,
    /// Seconds to serve (default: until Ctrl-C).
    #[arg(long)]
    duration: Option<f64>,
    #[arg(long)]
    json: bool,
}

impl View {
    pub fn run(self, cfg: Option<&Path>) -> Result<(), Failure> {
        let sys = self.system.load(cfg)?;
        let duration = self.duration.map(duration_arg).transpose()?;
        let d = deriver(cfg)?;
        let end = duration.map(|d| std::time::Instant::now() + d);
        let ready = |port| {
            eprintln!(
                "serving the view on ws://127.0.0.1:{port} (in Foxglove: Open connection; Ctrl-C ends it)"
            )
        };
        let stop = || end.is_some_and(|e| std::time::Instant::now() >= e);
        let summary = homearm_cli::live_view::serve(&sys.config.ipc, d, self.port, ready, stop).map_err(
            |e| match e {
                homearm_cli::live_view::ServeError::Port { .. } => Failure::Input(InputError(e.to_string())),
                e => Failure::Failed(e.to_string()),
            },
        )?;
        print_report(&ViewReport(summary), self.json);
        Ok(())
    }
}

/// `homearm view --json`'s report.
#[derive(serde::Serialize)]
#[serde(transparent)]
struct ViewReport(homearm_cli::live_view::ServeSummary);

impl std::fmt::Display for ViewReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            f,
            "served {} messages on port {}",
            self.0.sent.values().sum::<u64>(),
            self.0.port
        )
    }
}
