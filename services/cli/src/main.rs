//! `homearm`: the command line of the home robot's motion-planning stack. Each command group
//! lives in a module of `cmd/`.

mod cmd;

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

use cmd::Failure;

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
    Robot(cmd::robot::RobotCommand),
    /// Start every process of config/system.toml and supervise them (Ctrl-C stops all).
    Up(cmd::system::Up),
    /// Benchmarks that print JSON.
    #[command(subcommand)]
    Bench(cmd::bench::BenchCommand),
    /// Scene files: check, show, generate.
    #[command(subcommand)]
    Scene(cmd::scene::SceneCommand),
    /// Grasp poses (the paper's heuristic) and ranked IK goals for an object.
    Grasp(cmd::grasp::Grasp),
    /// Plan a grasp motion: grasp goals for the target, then the planner race (the process pool
    /// by default, threads of this process with --in-process). Exit 0 on Success, 1 on any other
    /// outcome, 2 on unusable arguments or files.
    Plan(cmd::plan::Plan),
    /// Problem files for any robot: generate reproducible families.
    #[command(subcommand)]
    Problems(cmd::problems::ProblemsCommand),
    /// TrajOpt seeds learned from generated cluttered scenes.
    #[command(subcommand)]
    Seeds(cmd::seeds::SeedsCommand),
    /// Pick an object through the running system (started, and stopped after, if none runs):
    /// ready pose, perception, grasp/IK, the planner pool, execution, palm-sensor approach, grasp,
    /// 10 cm lift, checked in the sim's ground truth. Exit 0 when lifted, 1 on any other outcome,
    /// 2 on unusable arguments or files.
    Pick(cmd::pick::Pick),
    /// Tidy the table: pick every graspable object (nearest first, each reachable by some arm)
    /// and drop it into the scene's bin, until nothing graspable is left or 3 picks in a row
    /// fail; each object's outcome and stage times, the totals. Exit 0 when no pick failed (a
    /// relay to the other arm is no failure), nothing was knocked over and no collision fault
    /// was raised, 1 otherwise, 2 on unusable arguments or files.
    Tidy(cmd::tidy::Tidy),
    /// Inverse kinematics.
    #[command(subcommand)]
    Ik(cmd::robot::IkCommand),
    /// Transport and live latency measurements.
    #[command(subcommand)]
    Latency(cmd::latency::LatencyCommand),
    /// Record a running system's traffic to MCAP.
    Record(cmd::record::Record),
    /// Feed one service's recorded inputs to it and (with --check) compare its outputs.
    Replay(cmd::record::Replay),
    /// Write a recording again with channels in Foxglove's schemas derived from it (the robot
    /// from its URDF, depth image and points, perceived scene, grasp candidates, plans, logs).
    Export(cmd::record::Export),
    /// Serve the running system's view channels live over the Foxglove WebSocket protocol
    /// (connect the Foxglove app to ws://localhost:PORT).
    View(cmd::record::View),
    /// Stop a running system and remove its IPC residue.
    Down(cmd::system::Down),
    /// The services of a running system: pid, alive, restarts, heartbeat age, invalid messages.
    Status(cmd::system::Status),
    /// Mutation fuzzing of the loaders and decoders of outside data (exit 1 when an input
    /// panics; such inputs are saved under --out).
    Fuzz(cmd::fuzz::Fuzz),
}

fn run(cli: Cli) -> Result<(), Failure> {
    let cfg = cli.config.as_deref();
    match cli.command {
        Command::Robot(c) => c.run(cfg),
        Command::Up(c) => c.run(cfg),
        Command::Bench(c) => c.run(cfg),
        Command::Scene(c) => c.run(cfg),
        Command::Grasp(c) => c.run(cfg),
        Command::Plan(c) => c.run(cfg),
        Command::Pick(c) => c.run(cfg),
        Command::Tidy(c) => c.run(cfg),
        Command::Problems(c) => c.run(cfg),
        Command::Seeds(c) => c.run(cfg),
        Command::Ik(c) => c.run(cfg),
        Command::Latency(c) => c.run(cfg),
        Command::Record(c) => c.run(cfg),
        Command::Replay(c) => c.run(cfg),
        Command::Export(c) => c.run(cfg),
        Command::View(c) => c.run(cfg),
        Command::Down(c) => c.run(cfg),
        Command::Status(c) => c.run(cfg),
        Command::Fuzz(c) => c.run(cfg),
    }
}

/// A command line clap refuses, said in one line (what clap says before its usage and hint);
/// help and version print as clap prints them.
fn parse() -> Result<Cli, ExitCode> {
    use clap::error::ErrorKind;
    match Cli::try_parse() {
        Ok(cli) => Ok(cli),
        Err(e)
            if matches!(
                e.kind(),
                ErrorKind::DisplayHelp
                    | ErrorKind::DisplayVersion
                    | ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand
            ) =>
        {
            e.exit()
        }
        Err(e) => {
            let text = e.render().to_string();
            let said: Vec<&str> = text
                .lines()
                .take_while(|l| !l.starts_with("Usage:") && !l.starts_with("For more information"))
                .map(str::trim)
                .filter(|l| !l.is_empty())
                .collect();
            eprintln!("homearm: {} (see --help)", said.join(" "));
            Err(ExitCode::from(2))
        }
    }
}

fn main() -> ExitCode {
    let cli = match parse() {
        Ok(cli) => cli,
        Err(code) => return code,
    };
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
