//! `homearm latency transport / live / spin / FILE.mcap`.

use super::*;

#[derive(Subcommand)]
#[command(allow_external_subcommands = true)]
pub enum LatencyCommand {
    /// Per-topic rate and period jitter, per-hop latency of a running system.
    Live(Live),
    /// How often a spinning real-time thread (SCHED_FIFO 50, as the sim's 1 kHz loop) does not
    /// run on this machine: gaps over 100 and 500 us between clock reads. Run it with nothing else
    /// running: no loop can be more punctual than this.
    Spin(Spin),
    /// `homearm latency FILE.mcap [--json]`: the same from a recording.
    #[command(external_subcommand)]
    File(Vec<String>),
    /// Ping-pong between two processes: small payload and depth frame, busy poll and WaitSet.
    Transport(Transport),
    /// The echo side of `transport` (started by it).
    #[command(hide = true)]
    Pong(Pong),
}

impl LatencyCommand {
    pub fn run(self, cfg: Option<&Path>) -> Result<(), Failure> {
        match self {
            Self::Live(c) => c.run(cfg),
            Self::Spin(c) => c.run(cfg),
            Self::File(args) => file(cfg, args),
            Self::Transport(c) => c.run(cfg),
            Self::Pong(c) => c.run(cfg),
        }
    }
}

#[derive(Args)]
pub struct Live {
    #[command(flatten)]
    system: SystemArg,
    /// Seconds to observe.
    #[arg(long, default_value_t = 5.0)]
    duration: f64,
    #[arg(long)]
    json: bool,
}

impl Live {
    pub fn run(self, cfg: Option<&Path>) -> Result<(), Failure> {
        let Self {
            system,
            duration,
            json,
        } = self;
        let sys = system.load(cfg)?;
        let duration = duration_arg(duration)?;
        let obs = homearm_cli::recording::observe(&sys.config.ipc, duration).map_err(Failure::Failed)?;
        print_report(&homearm_cli::traffic::analyze(&obs), json);
        Ok(())
    }
}

#[derive(Args)]
pub struct Spin {
    /// Seconds to spin (in 0.8 s windows with 0.2 s pauses, under the kernel's real-time throttle).
    #[arg(long, default_value_t = 10.0)]
    duration: f64,
    /// Pin the thread to this CPU.
    #[arg(long)]
    cpu: Option<usize>,
    #[arg(long)]
    json: bool,
}

impl Spin {
    pub fn run(self, _cfg: Option<&Path>) -> Result<(), Failure> {
        let Self { duration, cpu, json } = self;
        if !(duration.is_finite() && duration > 0.0 && duration <= 3600.0) {
            return Err(InputError(format!(
                "--duration {duration}: seconds, more than 0 and at most 3600"
            ))
            .into());
        }
        let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
        if let Some(c) = cpu.filter(|&c| c >= cpus) {
            return Err(InputError(format!("--cpu {c}: this machine has CPUs 0 to {}", cpus - 1)).into());
        }
        print_report(
            &homearm_cli::latency::spin_floor(std::time::Duration::from_secs_f64(duration), cpu),
            json,
        );
        Ok(())
    }
}

fn file(_cfg: Option<&Path>, args: Vec<String>) -> Result<(), Failure> {
    let file = PathBuf::from(&args[0]);
    let json = match &args[1..] {
        [] => false,
        [j] if j == "--json" => true,
        other => {
            return Err(InputError(format!(
                "latency FILE.mcap: unexpected arguments {other:?}; accepted: --json"
            ))
            .into());
        }
    };
    let rec = homearm_cli::recording::read_recording(&file)?;
    print_report(
        &homearm_cli::traffic::analyze(&homearm_cli::recording::observations(&rec)),
        json,
    );
    Ok(())
}

#[derive(Args)]
pub struct Transport {
    /// Round trips per small-payload case.
    #[arg(long, default_value_t = 20000)]
    n: usize,
    /// Round trips per depth-frame case.
    #[arg(long, default_value_t = 5000)]
    n_depth: usize,
    /// Measure one case only (small_busy, small_waitset, depth_busy, depth_waitset,
    /// small_waitset_cross_core).
    #[arg(long)]
    case: Option<String>,
    /// Also draw the percentiles per case to this PNG.
    #[arg(long)]
    plot: Option<PathBuf>,
    #[arg(long)]
    json: bool,
}

impl Transport {
    pub fn run(self, _cfg: Option<&Path>) -> Result<(), Failure> {
        let Self {
            n,
            n_depth,
            case,
            plot,
            json,
        } = self;
        if n == 0 || n_depth == 0 {
            return Err(InputError("--n and --n-depth must be at least 1".into()).into());
        }
        if let Some(c) = &case
            && !homearm_cli::latency::CASES.iter().any(|k| k.key == c)
        {
            let keys: Vec<&str> = homearm_cli::latency::CASES.iter().map(|k| k.key).collect();
            return Err(InputError(format!("--case '{c}': accepted {}", keys.join(", "))).into());
        }
        homearm_cli::check_output("--plot", plot.as_deref(), Some("png"))?;
        let report =
            homearm_cli::latency::transport(n, n_depth, case.as_deref(), |k| eprintln!("measuring {k} ..."))
                .map_err(|e| Failure::Failed(e.to_string()))?;
        if let Some(p) = &plot {
            homearm_cli::latency::plot(p, &report.cases).map_err(|e| Failure::Failed(e.to_string()))?;
        }
        print_report(&report, json);
        Ok(())
    }
}

#[derive(Args)]
pub struct Pong {
    #[arg(long)]
    prefix: String,
    #[arg(long)]
    probe: String,
    #[arg(long)]
    mode: String,
    #[arg(long)]
    cpu: usize,
}

impl Pong {
    pub fn run(self, _cfg: Option<&Path>) -> Result<(), Failure> {
        let Self {
            prefix,
            probe,
            mode,
            cpu,
        } = self;
        let probe = homearm_cli::latency::Probe::parse(&probe)
            .ok_or_else(|| InputError(format!("--probe '{probe}': accepted small, depth")))?;
        let mode = homearm_cli::latency::parse_mode(&mode)
            .ok_or_else(|| InputError(format!("--mode '{mode}': accepted busy, waitset")))?;
        homearm_cli::latency::pin_to_cpu(cpu);
        homearm_cli::latency::pong(&homearm_runtime::IpcConfig::new(&prefix), probe, mode)
            .map_err(|e| Failure::Failed(e.to_string()))?;
        Ok(())
    }
}
