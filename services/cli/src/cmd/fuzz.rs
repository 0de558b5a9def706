//! `homearm fuzz TARGET|all --iterations N [--seed S] [--out DIR] [--json]`.

use super::*;
use homearm_cli::fuzz::{FuzzReport, TARGETS};

#[derive(Args)]
pub struct Fuzz {
    /// A target (scene, robot-settings, planner-settings, perception-settings, grasp-settings,
    /// system, urdf, mcap, payloads) or `all`.
    target: String,
    /// Mutated inputs per target.
    #[arg(long, default_value_t = 10_000)]
    iterations: u64,
    /// Seed of the mutations (the same seed gives the same inputs).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Where inputs that panic are saved.
    #[arg(long, default_value = "fuzz-findings")]
    out: PathBuf,
    /// An input taking longer than this is a hang: saved, and the run ends with exit 1.
    #[arg(long, default_value_t = homearm_cli::fuzz::Limits::default().input_ms)]
    input_limit_ms: u64,
    /// Resident memory past this is a finding too (saved, exit 1), MiB.
    #[arg(long, default_value_t = homearm_cli::fuzz::Limits::default().rss_mb)]
    rss_limit_mb: u64,
    #[arg(long)]
    json: bool,
}

/// Every target's report.
#[derive(serde::Serialize)]
struct Reports {
    targets: Vec<FuzzReport>,
}

impl std::fmt::Display for Reports {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        for r in &self.targets {
            writeln!(
                f,
                "{:<20} {:>9} inputs {:>10.0}/s  {} panics{}",
                r.target,
                r.iterations,
                r.inputs_per_s,
                r.panics,
                r.first_panic.as_ref().map_or(String::new(), |m| format!(": {m}"))
            )?;
        }
        Ok(())
    }
}

impl Fuzz {
    pub fn run(self, cfg: Option<&Path>) -> Result<(), Failure> {
        let targets: Vec<&str> = match self.target.as_str() {
            "all" => TARGETS.to_vec(),
            t if TARGETS.contains(&t) => vec![t],
            t => {
                return Err(InputError(format!(
                    "unknown fuzz target '{t}'; accepted: {}, all",
                    TARGETS.join(", ")
                ))
                .into());
            }
        };
        if self.iterations == 0 {
            return Err(InputError("--iterations must be at least 1".into()).into());
        }
        if self.input_limit_ms == 0 || self.rss_limit_mb == 0 {
            return Err(InputError("--input-limit-ms and --rss-limit-mb must be at least 1".into()).into());
        }
        let config = robot_cli::config_dir(cfg);
        let repo = config.parent().unwrap_or(Path::new("."));
        std::fs::create_dir_all(&self.out)
            .map_err(|e| InputError(format!("--out {}: {e}", self.out.display())))?;
        let mut reports = Reports { targets: Vec::new() };
        for t in targets {
            let limits = homearm_cli::fuzz::Limits {
                input_ms: self.input_limit_ms,
                rss_mb: self.rss_limit_mb,
            };
            let r = homearm_cli::fuzz::run(t, self.iterations, self.seed, repo, &self.out, limits)
                .map_err(|e| Failure::Failed(e.to_string()))?;
            reports.targets.push(r);
        }
        print_report(&reports, self.json);
        if reports.targets.iter().any(|r| r.panics > 0) {
            return Err(Failure::Quiet);
        }
        Ok(())
    }
}
