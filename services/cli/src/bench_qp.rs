//! `homearm bench qp`: QP solvers timed on recorded TrajOpt subproblems of the Table II protocol
//! (checked in, so the bench and its cross-check run on a bare clone), each against Clarabel
//! solved tightly. `--record` makes the file again.

use std::collections::BTreeMap;
use std::fmt;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use serde::Serialize;

use homearm_grasp_ik::request::GoalChoice;
use homearm_planner::Termination;
use homearm_planner::subproblem::{Subproblem, Tolerance};
use homearm_scene::Scene;

use crate::InputError;
use crate::bench_plan::{scene_with_target, table2_grid};
use crate::plan_cli::{Loaded, PlannerChoice, Target, parse_start};
use crate::report::{quantile, sorted};

/// The recorded subproblems' file, in the repository beside the planner.
pub fn default_file(config_dir: &Path) -> PathBuf {
    let repo = config_dir.parent().unwrap_or(Path::new(".."));
    repo.join("services/planner/data/table2_subproblems.mcap")
}

const TOPIC: &str = "trajopt/subproblem";
const ENCODING: &str = "homearm-subproblem-v1";

/// Records TrajOpt's subproblems on the Table II protocol (every racing seed planned alone from
/// both starts, `quick`: 40 positions) and keeps `keep` of them, evenly spread.
pub fn record(config_dir: &Path, quick: bool, keep: usize) -> Result<Vec<Subproblem>, InputError> {
    let loaded = Loaded::new(config_dir)?;
    let scene_file = config_dir.join("scenes/table2.toml");
    let base = Scene::load(&scene_file).map_err(|e| InputError(e.to_string()))?;
    let mut all = Vec::new();
    for xy in table2_grid(quick) {
        let scene = scene_with_target(&base, xy)?;
        for start in ["hang", "wing"] {
            let q0 = parse_start(&loaded.robot, "right_arm", start)?;
            let p = loaded.prepare(&scene, &scene_file, &q0, &Target::Object(1), GoalChoice::Natural)?;
            p.planner.record_subproblems(true);
            for m in PlannerChoice::TrajOpt.methods(&p.planner.settings) {
                let term = Termination::after(Duration::from_secs(10));
                let _ = p.planner.plan(&p.start, &p.goals, &m, &term);
            }
            all.extend(p.planner.take_subproblems());
        }
    }
    let step = (all.len() / keep.max(1)).max(1);
    Ok(all.into_iter().step_by(step).take(keep).collect())
}

/// Writes the subproblems as one MCAP file (zstd chunks), complete or not at all.
pub fn write(path: &Path, subproblems: &[Subproblem]) -> Result<(), InputError> {
    let fail = |e: String| InputError(format!("{}: {e}", path.display()));
    let tmp = path.with_extension("mcap.partial");
    let written = (|| -> Result<(), mcap::McapError> {
        let file = std::fs::File::create(&tmp)?;
        let mut w = mcap::WriteOptions::new()
            .profile("homearm")
            .create(BufWriter::new(file))?;
        let schema = "TrajOpt subproblem: min 1/2 y'Py + c'y s.t. Ay <= b; see homearm_planner::subproblem";
        let sid = w.add_schema("homearm::Subproblem::v1", ENCODING, schema.as_bytes())?;
        let ch = w.add_channel(sid, TOPIC, ENCODING, &BTreeMap::new())?;
        for (k, s) in subproblems.iter().enumerate() {
            let header = mcap::records::MessageHeader {
                channel_id: ch,
                sequence: k as u32 + 1,
                log_time: k as u64,
                publish_time: k as u64,
            };
            w.write_to_known_channel(&header, &s.to_bytes())?;
        }
        w.finish()?;
        Ok(())
    })();
    match written {
        Ok(()) => std::fs::rename(&tmp, path).map_err(|e| fail(e.to_string())),
        Err(e) => {
            let _ = std::fs::remove_file(&tmp);
            Err(fail(e.to_string()))
        }
    }
}

/// Reads a file [`write`] made; any fault names the file and the message.
pub fn read(path: &Path) -> Result<Vec<Subproblem>, InputError> {
    let mut out = Vec::new();
    crate::recording::for_each_mcap_message(path, |m| {
        if m.channel.topic != TOPIC || m.channel.message_encoding != ENCODING {
            return Err(format!(
                "channel '{}' ({}): accepted only '{TOPIC}' ({ENCODING}), as `homearm bench qp --record` writes",
                m.channel.topic, m.channel.message_encoding
            ));
        }
        let s = Subproblem::from_bytes(&m.data).map_err(|e| format!("subproblem {}: {e}", out.len() + 1))?;
        out.push(s);
        Ok(())
    })?;
    if out.is_empty() {
        return Err(InputError(format!("{}: holds no subproblem", path.display())));
    }
    Ok(out)
}

/// `homearm bench qp`: per solver, solve times over the subproblems and the agreement with the
/// reference (Clarabel at about 1e-9).
#[derive(Debug, Clone, Serialize)]
pub struct QpBenchReport {
    pub subproblems: usize,
    /// Variables and rows, medians over the subproblems.
    pub median_vars: Option<f64>,
    pub median_rows: Option<f64>,
    pub solvers: Vec<SolverRow>,
}

#[derive(Debug, Clone, Serialize)]
pub struct SolverRow {
    pub solver: &'static str,
    /// Subproblems it solved (of those the reference solved).
    pub n: usize,
    /// Per subproblem the median of the repetitions' solve times (setup included), then over
    /// the subproblems.
    pub median_us: Option<f64>,
    pub p95_us: Option<f64>,
    /// Of which Clarabel's setup, median.
    pub median_setup_us: Option<f64>,
    /// `|f - f_ref| / max(1, |f_ref|)`, the largest over the subproblems.
    pub max_rel_objective_diff: f64,
    /// The largest violation of `A y <= b` of its solutions.
    pub max_violation: f64,
}

impl fmt::Display for QpBenchReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "{} subproblems", self.subproblems)?;
        for s in &self.solvers {
            writeln!(
                f,
                "{:>10}: {} solved, median {} us (setup {}), p95 {} us, objective within {:.1e} of the reference, violation {:.1e}",
                s.solver,
                s.n,
                crate::report::or_dash(s.median_us, 0, ""),
                crate::report::or_dash(s.median_setup_us, 0, ""),
                crate::report::or_dash(s.p95_us, 0, ""),
                s.max_rel_objective_diff,
                s.max_violation
            )?;
        }
        Ok(())
    }
}

/// A solver as the bench runs it: a solve at its operating tolerance, adding its setup to the
/// given ms.
type Solve = fn(&Subproblem, &mut f64) -> Option<Vec<f64>>;

/// The solvers timed: TrajOpt's banded solver and Clarabel as TrajOpt runs each.
const SOLVERS: [(&str, Solve); 2] = [
    ("banded", |s, setup| s.solve_banded(Tolerance::BANDED, setup).ok()),
    ("clarabel", |s, setup| {
        s.solve_clarabel(Tolerance::TRAJOPT, setup).ok()
    }),
];

/// Solves every subproblem with the reference, then times each solver `repeat` times on it.
pub fn bench(subproblems: &[Subproblem], repeat: usize) -> QpBenchReport {
    let reference: Vec<Option<f64>> = subproblems
        .iter()
        .map(|s| {
            s.solve_clarabel(Tolerance::REFERENCE, &mut 0.0)
                .ok()
                .map(|y| s.objective(&y))
        })
        .collect();
    let vars = sorted(subproblems.iter().map(|s| s.n_vars as f64).collect());
    let rows = sorted(subproblems.iter().map(|s| s.b.len() as f64).collect());
    QpBenchReport {
        subproblems: subproblems.len(),
        median_vars: quantile(&vars, 0.5),
        median_rows: quantile(&rows, 0.5),
        solvers: SOLVERS
            .iter()
            .map(|&(name, solve)| solver_row(name, solve, subproblems, &reference, repeat))
            .collect(),
    }
}

/// One solver's times and agreement over the subproblems the reference solved.
fn solver_row(
    solver: &'static str,
    solve: Solve,
    subproblems: &[Subproblem],
    reference: &[Option<f64>],
    repeat: usize,
) -> SolverRow {
    let (mut us, mut setup_us, mut worst, mut violation, mut n) = (Vec::new(), Vec::new(), 0.0f64, 0.0f64, 0);
    for (s, f_ref) in subproblems.iter().zip(reference) {
        let Some(f_ref) = f_ref else { continue };
        let mut times = Vec::with_capacity(repeat);
        let mut setups = Vec::with_capacity(repeat);
        let mut solution = None;
        for _ in 0..repeat.max(1) {
            let mut setup_ms = 0.0;
            let t0 = Instant::now();
            solution = solve(s, &mut setup_ms);
            times.push(t0.elapsed().as_secs_f64() * 1e6);
            setups.push(setup_ms * 1e3);
        }
        let Some(y) = solution else { continue };
        n += 1;
        us.extend(quantile(&sorted(times), 0.5));
        setup_us.extend(quantile(&sorted(setups), 0.5));
        worst = worst.max((s.objective(&y) - f_ref).abs() / f_ref.abs().max(1.0));
        violation = violation.max(s.max_violation(&y));
    }
    let (us, setup_us) = (sorted(us), sorted(setup_us));
    SolverRow {
        solver,
        n,
        median_us: quantile(&us, 0.5),
        p95_us: quantile(&us, 0.95),
        median_setup_us: quantile(&setup_us, 0.5),
        max_rel_objective_diff: worst,
        max_violation: violation,
    }
}
