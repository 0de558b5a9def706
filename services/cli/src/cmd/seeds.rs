//! `homearm seeds learn`: TrajOpt seeds learned from generated cluttered scenes.

use super::*;

use homearm_cli::seeds_cli;
use homearm_planner::learn::LearnOptions;

#[derive(Subcommand)]
pub enum SeedsCommand {
    /// Learn seed waypoints from where obstacles usually stand in generated cluttered scenes
    /// (the seed paper's statistically estimated obstacle positions): candidate waypoints
    /// shortlisted by how much obstacle TrajOpt's seed path from hang through them to the grasp
    /// goal meets on average (and its detour), then each planned on every training problem and
    /// the pool chosen by the race emulated on those times; written in config/planner.toml's
    /// [[seed]] format. Compare them with `homearm bench seeds --seeds FILE`.
    Learn(Learn),
}

impl SeedsCommand {
    pub fn run(self, cfg: Option<&Path>) -> Result<(), Failure> {
        match self {
            Self::Learn(c) => c.run(cfg),
        }
    }
}

#[derive(Args)]
pub struct Learn {
    /// Generated scenes to learn from (seeds seed .. seed + scenes).
    #[arg(long, default_value_t = 40)]
    scenes: u64,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Targets per scene: the objects nearest the robot with an IK goal.
    #[arg(long, default_value_t = 3)]
    targets: usize,
    /// Candidate waypoints drawn (half around the arm's named configurations, half uniformly;
    /// the named ones are candidates too).
    #[arg(long, default_value_t = 256)]
    candidates: usize,
    /// Candidates kept by the first stage (obstruction and detour) and planned on every problem.
    #[arg(long, default_value_t = 8)]
    shortlist: usize,
    /// Seeds to keep.
    #[arg(long, default_value_t = 2)]
    keep: usize,
    /// The seeds file to write (TOML, config/planner.toml's [[seed]] format).
    #[arg(long)]
    out: PathBuf,
    #[arg(long)]
    json: bool,
}

impl Learn {
    pub fn run(self, cfg: Option<&Path>) -> Result<(), Failure> {
        let Self {
            scenes,
            seed,
            targets,
            candidates,
            shortlist,
            keep,
            out,
            json,
        } = self;
        if scenes == 0 || targets == 0 || keep == 0 || shortlist == 0 {
            return Err(
                InputError("--scenes, --targets, --shortlist and --keep must be at least 1".into()).into(),
            );
        }
        homearm_cli::check_output("--out", Some(&out), Some("toml"))?;
        let loaded = homearm_cli::plan_cli::Loaded::new(&robot_cli::config_dir(cfg))?;
        let opts = LearnOptions {
            candidates,
            shortlist,
            seed,
            ..Default::default()
        };
        let mut report = seeds_cli::learn(&loaded, scenes, seed, targets, keep, &opts)?;
        report.out = homearm_cli::shown_path(&out);
        seeds_cli::write_seeds(&out, &seeds_cli::seeds_toml(&report))?;
        print_report(&report, json);
        Ok(())
    }
}
