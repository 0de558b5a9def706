//! `homearm robot info / fk / bench` and `homearm ik bench`.

use super::*;

#[derive(Subcommand)]
pub enum RobotCommand {
    /// Links, joints (with limits and axes), groups and named configurations.
    Info(Info),
    /// The pose of a chain's tip in its base frame.
    Fk(Fk),
    /// Time forward kinematics of every chain link plus the tip Jacobian.
    Bench(RobotBench),
}

impl RobotCommand {
    pub fn run(self, cfg: Option<&Path>) -> Result<(), Failure> {
        match self {
            Self::Info(c) => c.run(cfg),
            Self::Fk(c) => c.run(cfg),
            Self::Bench(c) => c.run(cfg),
        }
    }
}

#[derive(Args)]
pub struct Info {
    #[command(flatten)]
    robot: RobotArg,
    /// JSON on stdout.
    #[arg(long)]
    json: bool,
}

impl Info {
    pub fn run(self, cfg: Option<&Path>) -> Result<(), Failure> {
        let Self { robot, json } = self;
        let r = robot_cli::load_robot(&robot_source(cfg, &robot))?;
        print_report(&robot_cli::RobotInfo::of(&r), json);
        Ok(())
    }
}

#[derive(Args)]
pub struct Fk {
    #[command(flatten)]
    robot: RobotArg,
    #[command(flatten)]
    chain: ChainArgs,
    /// Joint values, comma-separated, in chain order (radians or metres).
    #[arg(long, allow_hyphen_values = true)]
    q: String,
    #[arg(long)]
    json: bool,
}

impl Fk {
    pub fn run(self, cfg: Option<&Path>) -> Result<(), Failure> {
        let Self {
            robot,
            chain,
            q,
            json,
        } = self;
        let r = robot_cli::load_robot(&robot_source(cfg, &robot))?;
        let (_, c) = robot_cli::resolve_chain(&r, chain.spec().as_ref())?;
        let q = robot_cli::parse_q(&q, &c)?;
        print_report(&robot_cli::FkReport::of(&r, &c, &q), json);
        Ok(())
    }
}

#[derive(Args)]
pub struct RobotBench {
    #[command(flatten)]
    robot: RobotArg,
    #[command(flatten)]
    chain: ChainArgs,
    /// Rounds; the median of the per-round means is reported.
    #[arg(long, default_value_t = 300)]
    rounds: usize,
    #[arg(long)]
    json: bool,
}

impl RobotBench {
    pub fn run(self, cfg: Option<&Path>) -> Result<(), Failure> {
        let Self {
            robot,
            chain,
            rounds,
            json,
        } = self;
        if rounds == 0 {
            return Err(InputError("--rounds must be at least 1".into()).into());
        }
        let r = robot_cli::load_robot(&robot_source(cfg, &robot))?;
        let (name, c) = robot_cli::resolve_chain(&r, chain.spec().as_ref())?;
        print_report(
            &robot_cli::bench_fk_jacobian(&r, (&name, &c), rounds, 1000, 1),
            json,
        );
        Ok(())
    }
}

#[derive(Subcommand)]
pub enum IkCommand {
    /// Success rate and time of IK on random reachable poses of a chain.
    Bench(IkBench),
}

impl IkCommand {
    pub fn run(self, cfg: Option<&Path>) -> Result<(), Failure> {
        match self {
            Self::Bench(c) => c.run(cfg),
        }
    }
}

#[derive(Args)]
pub struct IkBench {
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
}

impl IkBench {
    pub fn run(self, cfg: Option<&Path>) -> Result<(), Failure> {
        let Self {
            robot,
            chain,
            n,
            seed,
            json,
        } = self;
        if n == 0 {
            return Err(InputError("--n must be at least 1".into()).into());
        }
        let r = robot_cli::load_robot(&robot_source(cfg, &robot))?;
        let (name, c) = robot_cli::resolve_chain(&r, chain.spec().as_ref())?;
        print_report(&homearm_cli::bench::ik(&r, &name, c, n, seed), json);
        Ok(())
    }
}
