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
        if json {
            print_json(&robot_cli::info_json(&r));
        } else {
            print!("{}", robot_cli::info_text(&r));
        }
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
        let v = robot_cli::fk_json(&r, &c, &q);
        if json {
            print_json(&v);
        } else {
            println!(
                "{} in {}: position {} quaternion_xyzw {}",
                v["tip"], v["base"], v["position"], v["quaternion_xyzw"]
            );
        }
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
        let mut v = homearm_cli::bench::ik(c, n, seed);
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
        Ok(())
    }
}
