//! `homearm`: the supervisor CLI.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Args, Parser, Subcommand};

use homearm_supervisor::InputError;
use homearm_supervisor::lifecycle::{self, LifecycleError};
use homearm_supervisor::robot_cli::{self, ChainSpec, RobotSource};
use homearm_supervisor::system_config::System;

#[derive(Parser)]
#[command(
    name = "homearm",
    version,
    about = "Motion planning for a low-cost home robot"
)]
struct Cli {
    /// Configuration folder (default: $HOMEARM_CONFIG, else ./config or a parent's, else the source tree's).
    #[arg(long, global = true)]
    config: Option<PathBuf>,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Describe the robot model, forward kinematics, kinematics benchmark.
    #[command(subcommand)]
    Robot(RobotCommand),
    /// Start every process of config/system.toml and supervise them (Ctrl-C stops all).
    Up {
        #[command(flatten)]
        system: SystemArg,
        /// Run the supervisor in the background and return once every service is alive.
        #[arg(long)]
        detach: bool,
        /// With --detach: how long to wait for every service to be alive, ms.
        #[arg(long, default_value_t = 15000)]
        wait_ms: u64,
        #[arg(long)]
        json: bool,
    },
    /// Benchmarks that print JSON.
    #[command(subcommand)]
    Bench(BenchCommand),
    /// Scene files: check, show, generate.
    #[command(subcommand)]
    Scene(SceneCommand),
    /// Grasp poses (the paper's heuristic) and ranked IK goals for an object.
    Grasp {
        /// Scene (default: config/scenes/kitchen_table.toml).
        #[arg(long)]
        scene: Option<PathBuf>,
        /// Object id in the scene.
        #[arg(long)]
        object: u32,
        /// right or left.
        #[arg(long, default_value = "right")]
        arm: String,
        /// Order goals randomly (seeded) instead of by distance to the natural configuration.
        #[arg(long)]
        random_seed: Option<u64>,
        #[arg(long)]
        json: bool,
    },
    /// Plan a grasp motion: grasp goals for the target, then the planner race (the process pool
    /// by default, threads of this process with --in-process). Exit 0 on Success, 1 on any other
    /// outcome, 2 on unusable arguments or files.
    Plan {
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
    },
    /// Pick an object through the running system (started, and stopped after, if none runs):
    /// ready pose, perception, grasp/IK, the planner pool, execution, palm-sensor approach, grasp,
    /// 10 cm lift, checked in the sim's ground truth. Exit 0 when lifted, 1 on any other outcome,
    /// 2 on unusable arguments or files.
    Pick {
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
        #[arg(long)]
        json: bool,
    },
    /// Inverse kinematics.
    #[command(subcommand)]
    Ik(IkCommand),
    /// Transport and live latency measurements.
    #[command(subcommand)]
    Latency(LatencyCommand),
    /// Record a running system's traffic to MCAP.
    Record {
        #[command(flatten)]
        system: SystemArg,
        /// The MCAP file to write (written complete or not at all).
        #[arg(long)]
        out: PathBuf,
        /// Seconds to record (default: until Ctrl-C).
        #[arg(long)]
        duration: Option<f64>,
        /// Topics to record, by name without the prefix (default: all), e.g. sim/joint_state,heartbeat.
        #[arg(long, value_delimiter = ',')]
        topics: Vec<String>,
        #[arg(long)]
        json: bool,
    },
    /// Feed one service's recorded inputs to it and (with --check) compare its outputs.
    Replay {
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
    },
    /// Stop a running system and remove its IPC residue.
    Down {
        #[command(flatten)]
        system: SystemArg,
        /// How long the supervisor may take to stop before it is killed, ms.
        #[arg(long, default_value_t = 10000)]
        timeout_ms: u64,
        #[arg(long)]
        json: bool,
    },
    /// The services of a running system: pid, alive, restarts, heartbeat age, invalid messages.
    Status {
        #[command(flatten)]
        system: SystemArg,
        #[arg(long)]
        json: bool,
    },
}

#[derive(Subcommand)]
enum BenchCommand {
    /// With the grasp heuristic (ranked IK goals) against without it (the grasp position as a
    /// Cartesian constraint, the natural configuration as a cost) on the Table II protocol.
    Heuristic {
        #[arg(long)]
        quick: bool,
        #[arg(long, default_value_t = 10000)]
        deadline_ms: u64,
        #[arg(long)]
        json: bool,
    },
    /// Natural-IK goals against randomly ordered IK goals on the Table II protocol (TrajOpt
    /// pool): planning times and path quality.
    IkChoice {
        #[arg(long)]
        quick: bool,
        #[arg(long, default_value_t = 10000)]
        deadline_ms: u64,
        /// Seed of the random goal order.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        #[arg(long)]
        json: bool,
    },
    /// Planning time against the obstacle mesh's triangle count (the paper's Fig. 11): the table2
    /// surfaces as one mesh of about 1k to 200k triangles, from the hang start.
    Triangles {
        /// Positions of the Table II grid planned per mesh size.
        #[arg(long, default_value_t = 10)]
        poses: usize,
        /// Triangle counts (approximate), comma-separated.
        #[arg(
            long,
            value_delimiter = ',',
            default_value = "1000,5000,20000,50000,100000,200000"
        )]
        triangles: Vec<usize>,
        /// Planners, comma-separated: birrt, trajopt, portfolio.
        #[arg(long, value_delimiter = ',', default_value = "birrt,trajopt")]
        planners: Vec<String>,
        #[arg(long, default_value_t = 10000)]
        deadline_ms: u64,
        /// How the planner sees the mesh: `pieces` (convex pieces per cell, the planner's way)
        /// or `exact` (parry's triangle mesh, for comparison).
        #[arg(long, default_value = "pieces")]
        mesh: String,
        /// Cell size of the convex pieces, metres.
        #[arg(long, default_value_t = 0.1)]
        cell_m: f64,
        /// Also draw median planning time per mesh size to this PNG.
        #[arg(long)]
        plot: Option<PathBuf>,
        #[arg(long)]
        json: bool,
    },
    /// The paper's Table II: 198 positions of a cylinder on config/scenes/table2.toml, each
    /// planned from the hang and the wing start by BiRRT, the TrajOpt pool and the portfolio
    /// (in threads of this process). --quick: 40 of the positions.
    Table2 {
        #[arg(long)]
        quick: bool,
        /// Planning time allowed per plan, ms (the paper's bins go to 10 s).
        #[arg(long, default_value_t = 10000)]
        deadline_ms: u64,
        /// Planners to run, comma-separated: birrt, trajopt, portfolio.
        #[arg(long, value_delimiter = ',', default_value = "birrt,trajopt,portfolio")]
        planners: Vec<String>,
        /// Also write one CSV row per plan to this file.
        #[arg(long)]
        csv: Option<PathBuf>,
        /// Also draw the planning-time histograms (Figs. 9 and 10) to this PNG.
        #[arg(long)]
        plot: Option<PathBuf>,
        #[arg(long)]
        json: bool,
    },
    /// The perception pipeline on sim-rendered frames of generated cluttered scenes: time per
    /// frame on one core, objects found, centre/radius/height errors against ground truth.
    Perception {
        #[command(flatten)]
        generated: GeneratedScenes,
        /// Frames per scene.
        #[arg(long, default_value_t = 10)]
        frames: usize,
        #[arg(long)]
        json: bool,
    },
    /// `homearm pick` (the nearest graspable cylinder, or `--object LABEL`) on generated cluttered
    /// scenes, each on a freshly started system: success rate, failure reasons, stage latencies,
    /// and the time from a depth frame's capture to a plan ready.
    Pick {
        #[command(flatten)]
        system: SystemArg,
        #[command(flatten)]
        generated: GeneratedScenes,
        /// Pick an object with this detection label (bottle, can, cup, glass, jar, tea_box,
        /// cereal_box) instead of the nearest graspable cylinder; scenes without one are skipped.
        #[arg(long)]
        object: Option<String>,
        /// Planning time allowed per pick (default: config/planner.toml's default_deadline_ms).
        #[arg(long)]
        deadline_ms: Option<u64>,
        #[arg(long)]
        json: bool,
    },
    /// Time the simulator's 640x480 depth render (one core) on a scene.
    Depth {
        /// Scene (default: config/scenes/kitchen_table.toml).
        #[arg(long)]
        scene: Option<PathBuf>,
        #[arg(long, default_value_t = 60)]
        frames: usize,
        #[arg(long)]
        json: bool,
    },
}

#[derive(Subcommand)]
enum IkCommand {
    /// Success rate and time of IK on random reachable poses of a chain.
    Bench {
        #[command(flatten)]
        robot: RobotArg,
        #[command(flatten)]
        chain: ChainArgs,
        /// Number of poses.
        #[arg(long, default_value_t = 1000)]
        n: usize,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        #[arg(long)]
        json: bool,
    },
}

#[derive(Subcommand)]
enum SceneCommand {
    /// Validate a scene file (exit 0, or the error and exit 2).
    Check { file: PathBuf },
    /// Objects, surfaces and the base pose in the robot's base frame.
    Show {
        file: PathBuf,
        #[arg(long)]
        json: bool,
    },
    /// A random cluttered tabletop scene, reproducible from the seed.
    Generate {
        #[arg(long)]
        seed: u64,
        #[arg(long, default_value_t = 8)]
        objects: usize,
        /// Write it here (default: stdout).
        #[arg(long)]
        out: Option<PathBuf>,
    },
}

#[derive(Subcommand)]
#[command(allow_external_subcommands = true)]
enum LatencyCommand {
    /// Per-topic rate and period jitter, per-hop latency of a running system.
    Live {
        #[command(flatten)]
        system: SystemArg,
        /// Seconds to observe.
        #[arg(long, default_value_t = 5.0)]
        duration: f64,
        #[arg(long)]
        json: bool,
    },
    /// How often a spinning real-time thread (SCHED_FIFO 50, as the sim's 1 kHz loop) does not
    /// run on this machine: gaps over 100 and 500 us between clock reads. Run it with nothing else
    /// running: no loop can be more punctual than this.
    Spin {
        /// Seconds to spin (in 0.8 s windows with 0.2 s pauses, under the kernel's real-time throttle).
        #[arg(long, default_value_t = 10.0)]
        duration: f64,
        /// Pin the thread to this CPU.
        #[arg(long)]
        cpu: Option<usize>,
        #[arg(long)]
        json: bool,
    },
    /// `homearm latency FILE.mcap [--json]`: the same from a recording.
    #[command(external_subcommand)]
    File(Vec<String>),
    /// Ping-pong between two processes: small payload and depth frame, busy poll and WaitSet.
    Transport {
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
    },
    /// The echo side of `transport` (started by it).
    #[command(hide = true)]
    Pong {
        #[arg(long)]
        prefix: String,
        #[arg(long)]
        probe: String,
        #[arg(long)]
        mode: String,
        #[arg(long)]
        cpu: usize,
    },
}

#[derive(Args)]
struct SystemArg {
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
        homearm_supervisor::system_config::build_missing_binaries(&path)?;
        System::load(&path)
    }
}

/// The generated scenes a benchmark runs on.
#[derive(Args)]
struct GeneratedScenes {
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
struct RobotArg {
    /// A URDF file to use instead of our robot (config/robot.toml).
    #[arg(long)]
    urdf: Option<PathBuf>,
}

#[derive(Args)]
struct ChainArgs {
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

#[derive(Subcommand)]
enum RobotCommand {
    /// Links, joints (with limits and axes), groups and named configurations.
    Info {
        #[command(flatten)]
        robot: RobotArg,
        /// JSON on stdout.
        #[arg(long)]
        json: bool,
    },
    /// The pose of a chain's tip in its base frame.
    Fk {
        #[command(flatten)]
        robot: RobotArg,
        #[command(flatten)]
        chain: ChainArgs,
        /// Joint values, comma-separated, in chain order (radians or metres).
        #[arg(long, allow_hyphen_values = true)]
        q: String,
        #[arg(long)]
        json: bool,
    },
    /// Time forward kinematics of every chain link plus the tip Jacobian.
    Bench {
        #[command(flatten)]
        robot: RobotArg,
        #[command(flatten)]
        chain: ChainArgs,
        /// Rounds; the median of the per-round means is reported.
        #[arg(long, default_value_t = 300)]
        rounds: usize,
        #[arg(long)]
        json: bool,
    },
}

fn robot_source(cli_config: Option<&std::path::Path>, arg: &RobotArg) -> RobotSource {
    match &arg.urdf {
        Some(p) => RobotSource::Urdf(p.clone()),
        None => RobotSource::Settings(robot_cli::config_dir(cli_config).join("robot.toml")),
    }
}

fn print_json(v: &serde_json::Value) {
    println!(
        "{}",
        serde_json::to_string_pretty(v).expect("JSON values serialise")
    );
}

/// `--deadline-ms`: a planning time above 0.
fn deadline_arg(ms: u64) -> Result<std::time::Duration, InputError> {
    if ms == 0 {
        return Err(InputError("--deadline-ms 0: must be above 0".into()));
    }
    Ok(std::time::Duration::from_millis(ms))
}

/// `--deadline-ms`, or config/planner.toml's default_deadline_ms.
fn planning_deadline(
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

/// A progress bar on stderr (stdout stays JSON-only) for `total` steps named `unit`.
/// A bench of four plans per Table II pose (`bench heuristic`, `bench ik-choice`): a progress
/// bar, then the JSON, or a line per result.
fn grid_bench(
    cfg: Option<&std::path::Path>,
    quick: bool,
    deadline_ms: u64,
    json: bool,
    run: impl FnOnce(
        &std::path::Path,
        std::time::Duration,
        &indicatif::ProgressBar,
    ) -> Result<serde_json::Value, InputError>,
    line: impl Fn(&serde_json::Value) -> String,
) -> Result<(), Failure> {
    let deadline = deadline_arg(deadline_ms)?;
    let dir = robot_cli::config_dir(cfg);
    let bar = progress_bar(
        homearm_supervisor::bench_plan::table2_grid(quick).len() * 4,
        "plans",
    );
    let v = run(&dir, deadline, &bar)?;
    bar.finish_and_clear();
    if json {
        print_json(&v);
    } else {
        for r in v["results"].as_array().into_iter().flatten() {
            println!("{}", line(r));
        }
    }
    Ok(())
}

fn progress_bar(total: usize, unit: &str) -> indicatif::ProgressBar {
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
enum Failure {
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

fn run(cli: Cli) -> Result<(), Failure> {
    let cfg = cli.config.as_deref();
    match cli.command {
        Command::Up {
            system,
            detach,
            wait_ms,
            json,
        } => {
            let sys = system.load(cfg)?;
            if detach {
                let dir = robot_cli::config_dir(cfg);
                let v = lifecycle::up_detached(&sys, &dir, std::time::Duration::from_millis(wait_ms))?;
                if json {
                    print_json(&v);
                } else {
                    print!("{}", lifecycle::status_text(&v));
                }
            } else {
                lifecycle::up_foreground(sys)?;
            }
        }
        Command::Latency(LatencyCommand::Transport {
            n,
            n_depth,
            case,
            plot,
            json,
        }) => {
            if n == 0 || n_depth == 0 {
                return Err(InputError("--n and --n-depth must be at least 1".into()).into());
            }
            if let Some(c) = &case
                && !homearm_supervisor::latency::CASES.iter().any(|k| k.key == c)
            {
                let keys: Vec<&str> = homearm_supervisor::latency::CASES.iter().map(|k| k.key).collect();
                return Err(InputError(format!("--case '{c}': accepted {}", keys.join(", "))).into());
            }
            homearm_supervisor::check_output("--plot", plot.as_deref(), Some("png"))?;
            let (v, rows) = homearm_supervisor::latency::transport(n, n_depth, case.as_deref(), |k| {
                eprintln!("measuring {k} ...")
            })
            .map_err(Failure::Failed)?;
            if let Some(p) = &plot {
                homearm_supervisor::latency::plot(p, &rows).map_err(Failure::Failed)?;
            }
            if json {
                print_json(&v);
            } else {
                println!(
                    "{:26} {:>9} {:>9} {:>9} {:>9}",
                    "round trip (us)", "p50", "p90", "p99", "max"
                );
                for (k, s) in rows {
                    println!(
                        "{k:26} {:9.2} {:9.2} {:9.2} {:9.2}",
                        s.p50_us, s.p90_us, s.p99_us, s.max_us
                    );
                }
            }
        }
        Command::Latency(LatencyCommand::Pong {
            prefix,
            probe,
            mode,
            cpu,
        }) => {
            let probe = homearm_supervisor::latency::Probe::parse(&probe)
                .ok_or_else(|| InputError(format!("--probe '{probe}': accepted small, depth")))?;
            let mode = homearm_supervisor::latency::parse_mode(&mode)
                .ok_or_else(|| InputError(format!("--mode '{mode}': accepted busy, waitset")))?;
            homearm_supervisor::latency::pin_to_cpu(cpu);
            homearm_supervisor::latency::pong(&homearm_runtime::IpcConfig::new(&prefix), probe, mode)
                .map_err(Failure::Failed)?;
        }
        Command::Latency(LatencyCommand::Live {
            system,
            duration,
            json,
        }) => {
            let sys = system.load(cfg)?;
            if !(duration.is_finite() && duration > 0.0) {
                return Err(
                    InputError(format!("--duration {duration}: a positive number of seconds")).into(),
                );
            }
            let obs = homearm_supervisor::recording::observe(
                &sys.config.ipc,
                std::time::Duration::from_secs_f64(duration),
            )
            .map_err(Failure::Failed)?;
            let v = homearm_supervisor::traffic::analyze(&obs);
            if json {
                print_json(&v);
            } else {
                print!("{}", homearm_supervisor::traffic::text(&v));
            }
        }
        Command::Latency(LatencyCommand::Spin { duration, cpu, json }) => {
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
            let f =
                homearm_supervisor::latency::spin_floor(std::time::Duration::from_secs_f64(duration), cpu);
            if json {
                print_json(&f.json());
            } else {
                println!(
                    "spun {:.1} s{} ({}): {} gaps over 100 us, {} over 500 us (half a 1 kHz period), longest {:.0} us, {:.1} ms lost",
                    f.spinning_s,
                    cpu.map(|c| format!(" on CPU {c}")).unwrap_or_default(),
                    if f.realtime {
                        "SCHED_FIFO 50"
                    } else {
                        "normal priority: no real-time privilege"
                    },
                    f.gaps_over_100us,
                    f.gaps_over_500us,
                    f.max_gap_us,
                    f.lost_ms
                );
            }
        }
        Command::Latency(LatencyCommand::File(args)) => {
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
            let rec = homearm_supervisor::recording::read_recording(&file)?;
            let v = homearm_supervisor::traffic::analyze(&homearm_supervisor::recording::observations(&rec));
            if json {
                print_json(&v);
            } else {
                print!("{}", homearm_supervisor::traffic::text(&v));
            }
        }
        Command::Record {
            system,
            out,
            duration,
            topics,
            json,
        } => {
            let sys = system.load(cfg)?;
            if let Some(d) = duration
                && !(d.is_finite() && d > 0.0)
            {
                return Err(InputError(format!("--duration {d}: a positive number of seconds")).into());
            }
            homearm_supervisor::check_output("--out", Some(&out), None)?;
            let all = homearm_ipc_types::ServiceNames::new(&sys.config.ipc.prefix).all();
            homearm_supervisor::recording::select_topics(all, &topics)?;
            let deadline =
                duration.map(|d| std::time::Instant::now() + std::time::Duration::from_secs_f64(d));
            let mut announced = false;
            let summary = homearm_supervisor::recording::record(&sys.config.ipc, &out, &topics, |m| {
                if !announced && m.is_none() {
                    eprintln!("recording to {} (Ctrl-C ends it)", out.display());
                    announced = true;
                }
                deadline.is_some_and(|d| std::time::Instant::now() >= d)
            })
            .map_err(Failure::Failed)?;
            if json {
                print_json(&serde_json::to_value(&summary).expect("serialisable"));
            } else {
                let total: u64 = summary.messages.values().sum();
                println!(
                    "recorded {total} messages on {} topics to {}",
                    summary.messages.len(),
                    out.display()
                );
            }
        }
        Command::Replay {
            file,
            service,
            check,
            json,
        } => {
            let mut registry = homearm_supervisor::recording::registry(&robot_cli::config_dir(cfg))?;
            let names: Vec<&str> = registry.iter().map(|s| s.name()).collect();
            let names = if names.is_empty() {
                "none yet".to_string()
            } else {
                names.join(", ")
            };
            let Some(svc) = registry.iter_mut().find(|s| s.name() == service) else {
                return Err(
                    InputError(format!("--service '{service}': services with a replay: {names}")).into(),
                );
            };
            let rec = homearm_supervisor::recording::read_recording(&file)?;
            let report = homearm_supervisor::recording::replay(svc.as_mut(), &rec, check)
                .map_err(|e| InputError(format!("{}: {e}", file.display())))?;
            if json {
                print_json(&serde_json::to_value(&report).expect("serialisable"));
            } else {
                println!(
                    "replayed {} inputs to {}: produced {:?}",
                    report.inputs, report.service, report.produced
                );
                for d in &report.differences {
                    println!("  {d}");
                }
            }
            if check && !report.differences.is_empty() {
                return Err(Failure::Failed(format!(
                    "{} differences between replayed and recorded outputs",
                    report.differences.len()
                )));
            }
        }
        Command::Scene(SceneCommand::Check { file }) => {
            let scene = homearm_scene::Scene::load(&file).map_err(|e| InputError(e.to_string()))?;
            println!(
                "{}: ok ({} surfaces, {} objects)",
                file.display(),
                scene.file.surfaces.len(),
                scene.objects.len()
            );
        }
        Command::Scene(SceneCommand::Show { file, json }) => {
            let scene = homearm_scene::Scene::load(&file).map_err(|e| InputError(e.to_string()))?;
            let v = scene.show_json();
            if json {
                print_json(&v);
            } else {
                for o in &scene.objects {
                    let t = o.base_from_object.translation.vector;
                    println!(
                        "{:3} {:12} {:?} at ({:.3}, {:.3}, {:.3}) dims {:?} on {}",
                        o.id, o.label, o.kind, t.x, t.y, t.z, o.dimensions, o.surface
                    );
                }
            }
        }
        Command::Scene(SceneCommand::Generate { seed, objects, out }) => {
            if objects == 0 || objects > 30 {
                return Err(InputError(format!("--objects {objects}: accepted 1..=30")).into());
            }
            let scene = homearm_scene::generate(seed, objects).map_err(|e| Failure::Failed(e.to_string()))?;
            let text = format!(
                "# homearm scene generate --seed {seed} --objects {objects}\n{}",
                scene.to_toml()
            );
            match out {
                Some(p) => {
                    homearm_supervisor::supervise::write_atomic(&p, text.as_bytes())
                        .map_err(|e| Failure::Failed(format!("{}: {e}", p.display())))?;
                    eprintln!("wrote {}", p.display());
                }
                None => print!("{text}"),
            }
        }
        Command::Bench(BenchCommand::Heuristic {
            quick,
            deadline_ms,
            json,
        }) => grid_bench(
            cfg,
            quick,
            deadline_ms,
            json,
            |dir, deadline, bar| {
                homearm_supervisor::bench_plan::heuristic(dir, quick, deadline, |_| bar.inc(1))
            },
            |r| {
                format!(
                    "{:>17} from {:<4}: {}/{} succeeded, median {:.1} ms, p95 {:.1} ms",
                    r["variant"].as_str().unwrap_or(""),
                    r["start"].as_str().unwrap_or(""),
                    r["success"],
                    r["n"],
                    r["median_ms"].as_f64().unwrap_or(f64::NAN),
                    r["p95_ms"].as_f64().unwrap_or(f64::NAN)
                )
            },
        )?,
        Command::Bench(BenchCommand::IkChoice {
            quick,
            deadline_ms,
            seed,
            json,
        }) => grid_bench(
            cfg,
            quick,
            deadline_ms,
            json,
            |dir, deadline, bar| {
                homearm_supervisor::bench_plan::ik_choice(dir, quick, deadline, seed, |_| bar.inc(1))
            },
            |r| {
                format!(
                    "{:>7} IK from {:<4}: {}/{} succeeded, median {:.1} ms, joint path {:.2} rad, natural deviation {:.2}",
                    r["ik_choice"].as_str().unwrap_or(""),
                    r["start"].as_str().unwrap_or(""),
                    r["success"],
                    r["n"],
                    r["median_ms"].as_f64().unwrap_or(f64::NAN),
                    r["quality"]["joint_path_len"].as_f64().unwrap_or(f64::NAN),
                    r["quality"]["max_natural_dev"].as_f64().unwrap_or(f64::NAN)
                )
            },
        )?,
        Command::Bench(BenchCommand::Triangles {
            poses,
            triangles,
            planners,
            deadline_ms,
            mesh,
            cell_m,
            plot,
            json,
        }) => {
            use homearm_supervisor::bench_plan;
            let piece_cell_m = match mesh.as_str() {
                "pieces" if cell_m.is_finite() && cell_m > 0.0 => Some(cell_m),
                "pieces" => return Err(InputError(format!("--cell-m {cell_m}: must be above 0")).into()),
                "exact" => None,
                o => return Err(InputError(format!("--mesh '{o}': accepted pieces, exact")).into()),
            };
            let deadline = deadline_arg(deadline_ms)?;
            if poses == 0 || triangles.iter().any(|t| !(12..=1_000_000).contains(t)) {
                return Err(
                    InputError("--poses must be above 0; --triangles between 12 and 1000000".into()).into(),
                );
            }
            let planners = planners
                .iter()
                .map(|p| homearm_supervisor::plan_cli::PlannerChoice::parse(p))
                .collect::<Result<Vec<_>, _>>()?;
            homearm_supervisor::check_output("--plot", plot.as_deref(), Some("png"))?;
            let dir = robot_cli::config_dir(cfg);
            let bar = progress_bar(poses * triangles.len() * planners.len(), "plans");
            let v = bench_plan::triangles(&dir, &triangles, poses, &planners, deadline, piece_cell_m, |m| {
                bar.set_message(m.to_string());
                bar.inc(1);
            })?;
            bar.finish_and_clear();
            if let Some(path) = &plot {
                let pts = v["points"].as_array().cloned().unwrap_or_default();
                let mut cats: Vec<String> = Vec::new();
                for p in &pts {
                    let c = format!("{}", p["triangles"]);
                    if !cats.contains(&c) {
                        cats.push(c);
                    }
                }
                let names: Vec<String> = planners.iter().map(|p| p.name().to_string()).collect();
                let series: Vec<homearm_supervisor::plots::Series> = names
                    .iter()
                    .map(|n| homearm_supervisor::plots::Series {
                        name: n,
                        values: pts
                            .iter()
                            .filter(|p| p["planner"] == n.as_str())
                            .map(|p| p["median_ms"].as_f64().unwrap_or(0.0))
                            .collect(),
                    })
                    .collect();
                homearm_supervisor::plots::grouped_bars_log(
                    path,
                    "Planning time against obstacle mesh triangles (hang start)",
                    "median planning time, ms",
                    &cats,
                    &series,
                )
                .map_err(Failure::Failed)?;
            }
            if json {
                print_json(&v);
            } else {
                for p in v["points"].as_array().into_iter().flatten() {
                    println!(
                        "{:>7} triangles {:>9}: {}/{} succeeded, median {:.1} ms",
                        p["triangles"],
                        p["planner"].as_str().unwrap_or(""),
                        p["success"],
                        p["n"],
                        p["median_ms"].as_f64().unwrap_or(f64::NAN)
                    );
                }
            }
        }
        Command::Bench(BenchCommand::Table2 {
            quick,
            deadline_ms,
            planners,
            csv,
            plot,
            json,
        }) => {
            use homearm_supervisor::bench_plan;
            let deadline = deadline_arg(deadline_ms)?;
            let planners = planners
                .iter()
                .map(|p| homearm_supervisor::plan_cli::PlannerChoice::parse(p))
                .collect::<Result<Vec<_>, _>>()?;
            homearm_supervisor::check_output("--csv", csv.as_deref(), None)?;
            homearm_supervisor::check_output("--plot", plot.as_deref(), Some("png"))?;
            let dir = robot_cli::config_dir(cfg);
            let o = bench_plan::Table2Options {
                quick,
                goal_choice: homearm_grasp_ik::request::GoalChoice::Natural,
                deadline,
                planners: planners.clone(),
                starts: vec!["hang".into(), "wing".into()],
            };
            let total = bench_plan::table2_grid(quick).len() * o.starts.len() * planners.len();
            let bar = progress_bar(total, "plans");
            let (v, runs) = bench_plan::table2(&dir, &o, |r| {
                bar.set_message(format!(
                    "{} from {}: {} {:.0} ms",
                    r.planner,
                    r.start,
                    r.outcome.name(),
                    r.plan_ms
                ));
                bar.inc(1);
            })?;
            bar.finish_and_clear();
            if let Some(path) = &csv {
                homearm_supervisor::supervise::write_atomic(path, bench_plan::runs_csv(&runs).as_bytes())
                    .map_err(|e| InputError(format!("--csv {}: {e}", path.display())))?;
            }
            if let Some(path) = &plot {
                bench_plan::plot_histogram(path, "Table II: planning times", &runs, &planners, &o.starts)
                    .map_err(Failure::Failed)?;
            }
            if json {
                print_json(&v);
            } else {
                for r in v["results"].as_array().into_iter().flatten() {
                    println!(
                        "{:>9} from {:<4}: {}/{} succeeded, median {:.1} ms, p95 {:.1} ms, max {:.1} ms",
                        r["planner"].as_str().unwrap_or(""),
                        r["start"].as_str().unwrap_or(""),
                        r["success"],
                        r["n"],
                        r["median_ms"].as_f64().unwrap_or(f64::NAN),
                        r["p95_ms"].as_f64().unwrap_or(f64::NAN),
                        r["max_ms"].as_f64().unwrap_or(f64::NAN)
                    );
                }
            }
        }
        Command::Bench(BenchCommand::Perception {
            generated:
                GeneratedScenes {
                    scenes,
                    seed,
                    objects,
                },
            frames,
            json,
        }) => {
            let dir = robot_cli::config_dir(cfg);
            let o = homearm_supervisor::bench_perception::Options {
                scenes,
                seed,
                objects,
                frames,
            };
            let bar = progress_bar(scenes, "scenes");
            let v = homearm_supervisor::bench_perception::perception(&dir, &o, || bar.inc(1))?;
            bar.finish_and_clear();
            if json {
                print_json(&v);
            } else {
                let f = |k: &str| v[k].as_f64().unwrap_or(f64::NAN);
                println!(
                    "{} frames: median {:.2} ms, p99 {:.2} ms per frame; found {:.1}% of {} visible objects; \
                     centre error median {:.1} mm ({:.1} mm fully seen), radius {:.1} mm, height {:.1} mm; \
                     {} false positives",
                    v["frames"],
                    f("median_ms"),
                    f("p99_ms"),
                    f("found_rate") * 100.0,
                    v["objects"],
                    f("center_err_mm_median"),
                    f("center_err_mm_median_fully_seen"),
                    f("radius_err_mm_median"),
                    f("height_err_mm_median_fully_seen"),
                    v["false_positives"]
                );
            }
        }
        Command::Bench(BenchCommand::Pick {
            system,
            generated:
                GeneratedScenes {
                    scenes,
                    seed,
                    objects,
                },
            object,
            deadline_ms,
            json,
        }) => {
            let dir = robot_cli::config_dir(cfg);
            let deadline = planning_deadline(&dir, deadline_ms)?;
            let sys = system.load(cfg)?;
            let o = homearm_supervisor::bench_pick::Options {
                scenes,
                seed,
                objects,
                deadline,
                label: object,
            };
            let bar = progress_bar(scenes, "picks");
            let v = homearm_supervisor::bench_pick::bench_pick(&sys, &dir, &o, |r| {
                bar.set_message(r.map_or("skipped", |r| r.name()));
                bar.inc(1)
            })?;
            bar.finish_and_clear();
            if json {
                print_json(&v);
            } else {
                let ms = |x: &serde_json::Value| x.as_f64().map_or("-".to_string(), |m| format!("{m:.1} ms"));
                println!(
                    "{} scenes: {} picks, {} skipped (no such object); success {}, failures {}; sensor to plan p50 {}, p95 {}",
                    v["scenes"],
                    v["picks"],
                    v["skipped_seeds"].as_array().map_or(0, Vec::len),
                    v["success_rate"]
                        .as_f64()
                        .map_or("-".to_string(), |r| format!("{:.0}%", r * 100.0)),
                    v["failures"],
                    ms(&v["sensor_to_plan_ms"]["p50"]),
                    ms(&v["sensor_to_plan_ms"]["p95"])
                );
            }
        }
        Command::Bench(BenchCommand::Depth { scene, frames, json }) => {
            if frames == 0 {
                return Err(InputError("--frames must be at least 1".into()).into());
            }
            let dir = robot_cli::config_dir(cfg);
            let scene = scene.unwrap_or_else(|| dir.join("scenes/kitchen_table.toml"));
            let v = homearm_supervisor::bench::depth(&dir.join("robot.toml"), &scene, frames)?;
            if json {
                print_json(&v);
            } else {
                println!(
                    "depth render 640x480 on {}: median {:.2} ms, p99 {:.2} ms, {:.0}% valid pixels",
                    scene.display(),
                    v["median_ms"].as_f64().unwrap_or(0.0),
                    v["p99_ms"].as_f64().unwrap_or(0.0),
                    v["valid_fraction"].as_f64().unwrap_or(0.0) * 100.0
                );
            }
        }
        Command::Ik(IkCommand::Bench {
            robot,
            chain,
            n,
            seed,
            json,
        }) => {
            if n == 0 {
                return Err(InputError("--n must be at least 1".into()).into());
            }
            let r = robot_cli::load_robot(&robot_source(cfg, &robot))?;
            let (name, c) = robot_cli::resolve_chain(&r, chain.spec().as_ref())?;
            let mut v = homearm_supervisor::bench::ik(c, n, seed);
            v["chain"] = serde_json::json!(name);
            v["robot"] = serde_json::json!(r.model.name);
            if json {
                print_json(&v);
            } else {
                println!(
                    "IK on {} '{}' ({} poses): success {:.2}%, median {:.1} us, p99 {:.1} us, {} solutions per pose (median)",
                    r.model.name,
                    name,
                    n,
                    v["success_rate"].as_f64().unwrap_or(0.0) * 100.0,
                    v["median_us"].as_f64().unwrap_or(f64::NAN),
                    v["p99_us"].as_f64().unwrap_or(f64::NAN),
                    v["solutions_per_pose_median"]
                );
            }
        }
        Command::Plan {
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
        } => {
            use homearm_supervisor::plan_cli;
            let choice = plan_cli::PlannerChoice::parse(&planner)?;
            let target = match (target, object) {
                (Some(t), None) => plan_cli::Target::Position(plan_cli::parse_target(&t)?),
                (None, Some(id)) => plan_cli::Target::Object(id),
                _ => return Err(InputError("give --target x,y,z or --object ID".into()).into()),
            };
            let deadline = deadline_ms.map(deadline_arg).transpose()?;
            homearm_supervisor::check_output("--out", out.as_deref(), None)?;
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
                    homearm_supervisor::plan_pool::plan_through_pool(&sys, &prepared, choice, deadline)?;
                (r, "pool", k, killed)
            };
            let v = plan_cli::plan_json(&prepared, choice, &result, mode, kill_ms, &killed);
            if let Some(path) = &out {
                homearm_supervisor::supervise::write_atomic(
                    path,
                    serde_json::to_string_pretty(&v).expect("JSON").as_bytes(),
                )
                .map_err(|e| InputError(format!("--out {}: {e}", path.display())))?;
            }
            if json {
                print_json(&v);
            } else {
                println!(
                    "{} by {} seed {} in {:.1} ms (goal {}, {} iterations); losers stopped in {:.2} ms{}",
                    v["outcome"].as_str().unwrap_or(""),
                    v["planner"].as_str().unwrap_or(""),
                    v["seed"].as_str().unwrap_or(""),
                    v["plan_ms"].as_f64().unwrap_or(0.0),
                    v["goal_index"],
                    v["iterations"],
                    kill_ms,
                    match v["detail"].as_str() {
                        Some(d) if !d.is_empty() => format!(": {d}"),
                        _ => String::new(),
                    }
                );
            }
            if !plan_cli::succeeded(&result) {
                return Err(Failure::Quiet);
            }
        }
        Command::Pick {
            system,
            scene,
            object,
            arm,
            deadline_ms,
            json,
        } => {
            use homearm_supervisor::pick;
            let target = pick::TargetChoice::parse(object.as_deref())?;
            let arm = pick::parse_arm(arm.as_deref())?;
            let dir = robot_cli::config_dir(cfg);
            let deadline = planning_deadline(&dir, deadline_ms)?;
            let sys = system.load(cfg)?;
            let o = pick::PickOptions {
                target,
                deadline,
                arm,
            };
            let r = pick::pick_with_system(&sys, &dir, scene.as_deref(), &o)?;
            let v = r.json();
            if json {
                print_json(&v);
            } else {
                let stages: Vec<String> = pick::STAGES
                    .iter()
                    .filter_map(|s| r.stages_ms.get(s).map(|ms| format!("{s} {ms:.0}")))
                    .collect();
                println!(
                    "{}{}: lifted {:.3} m; stages ms: {}{}",
                    r.outcome.name(),
                    r.object
                        .map(|o| format!(" ({} {})", o.label.as_str().unwrap_or(""), o.id))
                        .unwrap_or_default(),
                    r.lifted_m,
                    stages.join(", "),
                    if r.detail.is_empty() {
                        String::new()
                    } else {
                        format!("; {}", r.detail)
                    }
                );
            }
            if r.outcome != pick::PickOutcome::Success {
                return Err(Failure::Quiet);
            }
        }
        Command::Grasp {
            scene,
            object,
            arm,
            random_seed,
            json,
        } => {
            let side = match arm.as_str() {
                "right" => homearm_grasp_ik::request::Side::Right,
                "left" => homearm_grasp_ik::request::Side::Left,
                other => return Err(InputError(format!("--arm '{other}': accepted right, left")).into()),
            };
            let dir = robot_cli::config_dir(cfg);
            let scene = scene.unwrap_or_else(|| dir.join("scenes/kitchen_table.toml"));
            let v = homearm_supervisor::grasp_cli::grasp_json(&dir, &scene, object, side, random_seed)?;
            if json {
                print_json(&v);
            } else {
                println!(
                    "{} for object {object} ({} arm): theta_best {:.1} deg, {:.2} ms",
                    v["outcome"],
                    arm,
                    v["theta_best_deg"].as_f64().unwrap_or(f64::NAN),
                    v["request_ms"].as_f64().unwrap_or(0.0)
                );
                for g in v["grasps"].as_array().into_iter().flatten() {
                    println!(
                        "  theta {:7.1} deg: {} IK solutions, best weighted distance {}",
                        g["theta_deg"].as_f64().unwrap_or(0.0),
                        g["ik"].as_array().map(|a| a.len()).unwrap_or(0),
                        g["ik"][0]["weighted_distance"]
                    );
                }
            }
            if v["outcome"] != "Success" {
                return Err(Failure::Failed(format!(
                    "no collision-free IK solution for object {object}"
                )));
            }
        }
        Command::Down {
            system,
            timeout_ms,
            json,
        } => {
            let sys = system.load(cfg)?;
            let v = lifecycle::down(&sys, std::time::Duration::from_millis(timeout_ms))?;
            if json {
                print_json(&v);
            } else if v["was_running"] == serde_json::json!(true) {
                println!("stopped; removed {} iceoryx2 files", v["removed_files"]);
            } else {
                println!("not running; removed {} iceoryx2 files", v["removed_files"]);
            }
        }
        Command::Status { system, json } => {
            let sys = system.load(cfg)?;
            let v = lifecycle::status_json(&sys);
            if json {
                print_json(&v);
            } else {
                print!("{}", lifecycle::status_text(&v));
            }
        }
        Command::Robot(RobotCommand::Info { robot, json }) => {
            let r = robot_cli::load_robot(&robot_source(cfg, &robot))?;
            if json {
                print_json(&robot_cli::info_json(&r));
            } else {
                print!("{}", robot_cli::info_text(&r));
            }
        }
        Command::Robot(RobotCommand::Fk {
            robot,
            chain,
            q,
            json,
        }) => {
            let r = robot_cli::load_robot(&robot_source(cfg, &robot))?;
            let (_, c) = robot_cli::resolve_chain(&r, chain.spec().as_ref())?;
            let q = robot_cli::parse_q(&q, &c)?;
            let v = robot_cli::fk_json(&r, &c, &q);
            if json {
                print_json(&v);
            } else {
                println!(
                    "{} in {}: position {} quaternion_xyzw {}",
                    v["tip"], v["base"], v["position"], v["quaternion_xyzw"]
                );
            }
        }
        Command::Robot(RobotCommand::Bench {
            robot,
            chain,
            rounds,
            json,
        }) => {
            if rounds == 0 {
                return Err(InputError("--rounds must be at least 1".into()).into());
            }
            let r = robot_cli::load_robot(&robot_source(cfg, &robot))?;
            let (name, c) = robot_cli::resolve_chain(&r, chain.spec().as_ref())?;
            let (median, p99) = robot_cli::bench_fk_jacobian(&c, rounds, 1000, 1);
            let v = serde_json::json!({
                "robot": r.model.name,
                "chain": name,
                "dof": c.dof(),
                "moving_links": c.moving_links(),
                "rounds": rounds,
                "evaluations_per_round": 1000,
                "fk_jacobian_ns": median,
                "fk_jacobian_ns_p99_round": p99,
            });
            if json {
                print_json(&v);
            } else {
                println!(
                    "{} chain '{}' ({} dof): FK of {} links + tip Jacobian: median {:.0} ns (p99 round {:.0} ns)",
                    r.model.name,
                    name,
                    c.dof(),
                    c.moving_links(),
                    median,
                    p99
                );
            }
        }
    }
    Ok(())
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(Failure::Input(e)) => {
            eprintln!("homearm: error: {e}");
            ExitCode::from(2)
        }
        Err(Failure::Failed(e)) => {
            eprintln!("homearm: {e}");
            ExitCode::from(1)
        }
        Err(Failure::Quiet) => ExitCode::from(1),
    }
}
