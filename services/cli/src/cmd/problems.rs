//! `homearm problems generate` and the robot flags planning for any robot shares.

use super::*;

use homearm_cli::problems_cli::{self, Arm, ArmSpec};

/// The robot, chain and held joints a problem command plans for.
#[derive(Args)]
pub struct ArmArgs {
    #[command(flatten)]
    robot: RobotArg,
    #[command(flatten)]
    chain: ChainArgs,
    /// Joints outside the planned chain held at these values: NAME=VALUE,... (default: ours as
    /// it starts; another robot's at 0 clamped into the limits).
    #[arg(long, allow_hyphen_values = true)]
    hold: Option<String>,
}

impl ArmArgs {
    /// Whether any of the flags was given (a robot, a chain or held joints).
    pub fn given(&self) -> bool {
        self.robot.urdf.is_some() || self.chain.spec().is_some() || self.hold.is_some()
    }

    pub fn load(&self, cfg: Option<&Path>, clearance_m: f64) -> Result<Arm, InputError> {
        let source = robot_source(cfg, &self.robot);
        let config_dir = robot_cli::config_dir(cfg);
        problems_cli::load_arm(&ArmSpec {
            source: &source,
            chain: self.chain.spec().as_ref(),
            hold: self.hold.as_deref(),
            config_dir: &config_dir,
            clearance_m,
        })
    }
}

#[derive(Subcommand)]
pub enum ProblemsCommand {
    /// Reproducible problem families for any arm: obstacle layouts scaled to its reach, start and
    /// goal collision-free, goals in the clutter (between the objects on a table or under it, in
    /// a shelf slot, inside a cage, in an open box, on a counter under a cabinet).
    Generate(Generate),
}

impl ProblemsCommand {
    pub fn run(self, cfg: Option<&Path>) -> Result<(), Failure> {
        match self {
            Self::Generate(c) => c.run(cfg),
        }
    }
}

#[derive(Args)]
pub struct Generate {
    #[command(flatten)]
    arm: ArmArgs,
    /// Families, comma-separated: table, shelf, cage, box, counter.
    #[arg(long, value_delimiter = ',')]
    family: Vec<String>,
    /// Problems per family.
    #[arg(long, default_value_t = 10)]
    n: usize,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// The problem file to write (JSON; complete or not at all).
    #[arg(long)]
    out: PathBuf,
    #[arg(long)]
    json: bool,
}

/// What `homearm problems generate` wrote.
#[derive(serde::Serialize)]
struct GenerateReport {
    out: String,
    robot: String,
    group: String,
    seed: u64,
    families: std::collections::BTreeMap<String, usize>,
    generate_ms: f64,
}

impl std::fmt::Display for GenerateReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{}: {:?} for {} ({}), seed {}, in {:.0} ms",
            self.out, self.families, self.robot, self.group, self.seed, self.generate_ms
        )
    }
}

impl Generate {
    pub fn run(self, cfg: Option<&Path>) -> Result<(), Failure> {
        use homearm_problems::generate::{self, Family};
        let t0 = std::time::Instant::now();
        if self.family.is_empty() {
            return Err(
                InputError("--family: give one or more of table, shelf, cage, box, counter".into()).into(),
            );
        }
        let families: Vec<Family> = self
            .family
            .iter()
            .map(|f| {
                Family::parse(f.trim()).ok_or_else(|| {
                    InputError(format!(
                        "--family '{f}': accepted table, shelf, cage, box, counter"
                    ))
                })
            })
            .collect::<Result<_, _>>()?;
        if !(1..=10_000).contains(&self.n) {
            return Err(InputError(format!("--n {}: accepted 1 ..= 10000", self.n)).into());
        }
        homearm_cli::check_output("--out", Some(&self.out), Some("json"))?;
        let arm = self.arm.load(cfg, 0.0)?;
        let target = generate::Arm {
            model: &arm.robot.model,
            acm: &arm.acm,
            chain: &arm.chain,
            q_base: &arm.q_base,
            barriers: &arm.settings.barriers,
        };
        let mut set = homearm_problems::ProblemSet {
            path: self.out.clone(),
            families: Default::default(),
        };
        for (k, f) in families.iter().enumerate() {
            let problems = generate::generate(&target, *f, self.n, self.seed.wrapping_add(k as u64))
                .map_err(|e| Failure::Failed(e.to_string()))?;
            set.families.insert(f.name().to_string(), problems);
        }
        homearm_supervisor::os::write_atomic(&self.out, set.to_json().as_bytes())
            .map_err(|e| InputError(format!("--out {}: {e}", self.out.display())))?;
        let report = GenerateReport {
            out: self.out.display().to_string(),
            robot: arm.robot.model.name.clone(),
            group: arm.group.clone(),
            seed: self.seed,
            families: set.families.iter().map(|(k, v)| (k.clone(), v.len())).collect(),
            generate_ms: t0.elapsed().as_secs_f64() * 1e3,
        };
        print_report(&report, self.json);
        Ok(())
    }
}
