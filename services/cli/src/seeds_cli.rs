//! `homearm seeds learn` (TrajOpt seeds learned from where obstacles stand in generated cluttered
//! scenes, [`homearm_planner::learn`]) and `homearm bench seeds` (the TrajOpt race with and
//! without them, on other scenes).

use std::collections::BTreeMap;
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::time::Duration;

use serde::Serialize;

use homearm_grasp_ik::request::GoalChoice;
use homearm_planner::learn::{LearnOptions, Problem};
use homearm_planner::settings::SeedSettings;
use homearm_planner::{Method, Outcome};

use crate::InputError;
use crate::plan_cli::{Loaded, Prepared, Target};
use crate::report::{quantile, sorted};

/// Objects per generated scene (`homearm scene generate`'s default).
pub const SCENE_OBJECTS: usize = 10;
/// The start every problem plans from (the paper's harder one).
pub const START: &str = "hang";

/// A problem of a generated scene: its seed, the target object, everything planned with.
pub struct SceneProblem {
    pub scene_seed: u64,
    pub object: u32,
    pub prepared: Prepared,
}

/// Problems from the generated scenes of `seeds`: in each, up to `per_scene` objects the hand
/// can grasp with an IK goal, nearest the robot first, planned from [`START`] by the right arm.
pub fn scene_problems(
    loaded: &Loaded,
    seeds: Range<u64>,
    per_scene: usize,
) -> Result<Vec<SceneProblem>, InputError> {
    let group = homearm_grasp_ik::request::Side::Right.group();
    let start = crate::plan_cli::parse_start(&loaded.robot, group, START)?;
    let mut out = Vec::new();
    for seed in seeds {
        let scene = homearm_scene::generate(seed, SCENE_OBJECTS)
            .map_err(|e| InputError(format!("scene {seed}: {e}")))?;
        let mut objects: Vec<(f64, u32)> = scene
            .objects
            .iter()
            .map(|o| (o.base_from_object.translation.vector.xy().norm(), o.id))
            .collect();
        objects.sort_by(|a, b| a.0.total_cmp(&b.0));
        let file = PathBuf::from(format!("generated scene {seed}"));
        let mut taken = 0;
        for (_, id) in objects {
            if taken == per_scene {
                break;
            }
            // Objects the hand cannot take (too wide, too low) are no problems.
            let Ok(prepared) =
                loaded.prepare(&scene, &file, &start, &Target::Object(id), GoalChoice::Natural)
            else {
                continue;
            };
            if !prepared.goals.is_empty() {
                taken += 1;
                out.push(SceneProblem {
                    scene_seed: seed,
                    object: id,
                    prepared,
                });
            }
        }
    }
    Ok(out)
}

/// A seed as the learning measured it on the training problems.
#[derive(Debug, Clone, Serialize)]
pub struct SeedReport {
    pub name: String,
    /// Its waypoint (None: the straight seed).
    pub via_q: Option<Vec<f64>>,
    /// The first stage's estimate (shortlisted candidates): problems whose seed path is clear,
    /// mean obstruction (m summed over a path's states), mean detour (rad).
    pub clear: Option<usize>,
    pub mean_obstruction_m: Option<f64>,
    pub mean_detour_rad: Option<f64>,
    /// Planning every problem alone: successes, median QPs and ms.
    pub success: usize,
    pub median_qps: Option<f64>,
    pub median_ms: Option<f64>,
}

/// A pool's race emulated on the measured plans (each problem's member with the fewest QPs,
/// and apart, its fastest).
#[derive(Debug, Clone, Serialize)]
pub struct EmulatedPool {
    pub seeds: Vec<String>,
    pub failures: usize,
    pub median_qps: Option<f64>,
    pub median_ms: Option<f64>,
}

/// `homearm seeds learn --json`.
#[derive(Debug, Clone, Serialize)]
pub struct LearnReport {
    pub scenes: u64,
    pub seed: u64,
    pub problems: usize,
    pub candidates: usize,
    /// The settings' racing seeds, then the shortlisted candidates.
    pub seeds: Vec<SeedReport>,
    /// The settings' racing pool, and the pool of as many seeds chosen from all of them.
    pub existing_pool: EmulatedPool,
    pub chosen_pool: EmulatedPool,
    /// The learned seeds written: the chosen pool's candidates, then the best others alone.
    pub learned: Vec<String>,
    pub out: String,
}

/// The problems as the learning takes them.
fn training(problems: &[SceneProblem]) -> Vec<Problem<'_>> {
    problems
        .iter()
        .map(|p| Problem {
            planner: &p.prepared.planner,
            start: p.prepared.start.clone(),
            goals: p.prepared.goals.clone(),
        })
        .collect()
}

/// Candidates are planned within this (a failure counts the QPs allowed, plus one).
pub const MEASURE_DEADLINE: Duration = Duration::from_millis(1000);

/// Learns seeds from generated scenes `seed .. seed + scenes` (two stages, see
/// [`homearm_planner::learn`]); writes `keep` of them (`learned1`, ...).
pub fn learn(
    loaded: &Loaded,
    scenes: u64,
    seed: u64,
    per_scene: usize,
    keep: usize,
    opts: &LearnOptions,
) -> Result<LearnReport, InputError> {
    use homearm_planner::learn;
    let mut problems = scene_problems(loaded, seed..seed + scenes, per_scene)?;
    let group = homearm_grasp_ik::request::Side::Right.group();
    let named: Vec<Vec<f64>> = loaded
        .robot
        .configs
        .get(group)
        .map(|c| c.values().cloned().collect())
        .unwrap_or_default();
    let shortlist =
        learn::shortlist(&training(&problems), &named, opts).map_err(|e| InputError(e.to_string()))?;
    let existing = loaded.settings.racing_seeds();
    let mut names = existing.clone();
    for (k, c) in shortlist.iter().enumerate() {
        let name = format!("candidate{}", k + 1);
        problems
            .iter_mut()
            .for_each(|p| p.prepared.planner.add_seed(&name, Some(c.via_q.clone())));
        names.push(name);
    }
    let measured = learn::measure(&training(&problems), &names, MEASURE_DEADLINE);
    let table = |f: &dyn Fn(&learn::Measured) -> f64| -> Vec<Vec<Option<f64>>> {
        measured
            .iter()
            .map(|row| row.iter().map(|m| m.as_ref().map(f)).collect())
            .collect()
    };
    let (qps, times) = (table(&|m| m.qps as f64), table(&|m| m.ms));
    let penalty = (loaded.settings.trajopt.max_iterations + 1) as f64;
    let chosen = learn::select(&qps, existing.len(), penalty);
    let emulated = |pool: &[usize]| EmulatedPool {
        seeds: pool.iter().map(|&s| names[s].clone()).collect(),
        failures: learn::emulate(&qps, pool, penalty).0,
        median_qps: quantile(&sorted(learn::cheapest(&qps, pool).flatten().collect()), 0.5),
        median_ms: quantile(&sorted(learn::cheapest(&times, pool).flatten().collect()), 0.5),
    };
    let existing_pool: Vec<usize> = (0..existing.len()).collect();
    let planner = &problems[0].prepared.planner;
    let seeds = names
        .iter()
        .enumerate()
        .map(|(s, name)| {
            let c = s.checked_sub(existing.len()).map(|k| &shortlist[k]);
            let ok = sorted(times[s].iter().flatten().copied().collect());
            Ok(SeedReport {
                name: name.clone(),
                via_q: planner.seed_via(name).map_err(InputError)?,
                clear: c.map(|c| c.clear),
                mean_obstruction_m: c.map(|c| c.mean_obstruction),
                mean_detour_rad: c.map(|c| c.mean_detour_rad),
                success: ok.len(),
                median_qps: quantile(&sorted(qps[s].iter().flatten().copied().collect()), 0.5),
                median_ms: quantile(&ok, 0.5),
            })
        })
        .collect::<Result<Vec<_>, InputError>>()?;
    // The chosen pool's candidates first, then the others by their own emulated race.
    let mut order: Vec<usize> = chosen.iter().copied().filter(|&s| s >= existing.len()).collect();
    let mut rest: Vec<usize> = (existing.len()..names.len())
        .filter(|s| !order.contains(s))
        .collect();
    rest.sort_by(|&a, &b| {
        let (fa, ta) = learn::emulate(&qps, &[a], penalty);
        let (fb, tb) = learn::emulate(&qps, &[b], penalty);
        fa.cmp(&fb).then(ta.total_cmp(&tb))
    });
    order.extend(rest);
    order.truncate(keep);
    Ok(LearnReport {
        scenes,
        seed,
        problems: problems.len(),
        candidates: named.len() + opts.candidates,
        existing_pool: emulated(&existing_pool),
        chosen_pool: emulated(&chosen),
        learned: order.iter().map(|&s| names[s].clone()).collect(),
        seeds,
        out: String::new(),
    })
}

/// The learned seeds in `config/planner.toml`'s `[[seed]]` format (named `learned1`, ...), with
/// how they were learned.
pub fn seeds_toml(r: &LearnReport) -> String {
    let pool = |p: &EmulatedPool| {
        format!(
            "{}: {} failures, median {} QPs",
            p.seeds.join(" + "),
            p.failures,
            p.median_qps.map_or("-".into(), |m| format!("{m:.1}"))
        )
    };
    let mut s = format!(
        "# TrajOpt seeds learned by `homearm seeds learn --scenes {} --seed {}`: {} problems (the\n\
         # nearest graspable objects of each generated scene, from {START}), {} candidate waypoints,\n\
         # {} shortlisted by obstruction and detour, each planned on every problem alone.\n\
         # Races emulated by each problem's member with the fewest QPs: {};\n\
         # chosen {}.\n\
         # Copy entries into config/planner.toml's seeds (`race = true` to race them); `homearm\n\
         # bench seeds --seeds THIS_FILE` measures real races on other scenes.\n",
        r.scenes,
        r.seed,
        r.problems,
        r.candidates,
        r.seeds.iter().filter(|s| s.clear.is_some()).count(),
        pool(&r.existing_pool),
        pool(&r.chosen_pool),
    );
    for (i, name) in r.learned.iter().enumerate() {
        let Some(sr) = r.seeds.iter().find(|s| &s.name == name) else {
            continue;
        };
        let q: Vec<String> = sr.via_q.iter().flatten().map(|v| format!("{v:.4}")).collect();
        s += &format!(
            "\n# {name}: alone {} of {} planned, median {} QPs; seed path clear in {} problems.\n\
             [[seed]]\nname = \"learned{}\"\nvia_q = [{}]\nrace = false\n",
            sr.success,
            r.problems,
            sr.median_qps.map_or("-".into(), |m| format!("{m:.1}")),
            sr.clear.unwrap_or(0),
            i + 1,
            q.join(", ")
        );
    }
    s
}

/// The file's `[[seed]]` entries (a `homearm seeds learn` output, or any file in that format),
/// checked against the settings and the robot: names new and distinct, each through a named
/// configuration or `via_q` with one value per joint of the right arm, within its limits.
pub fn load_seed_file(path: &Path, loaded: &Loaded) -> Result<Vec<SeedSettings>, InputError> {
    #[derive(serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    struct File {
        seed: Vec<SeedSettings>,
    }
    let name = path.display();
    let text = std::fs::read_to_string(path).map_err(|e| InputError(format!("{name}: {e}")))?;
    let file: File = toml::from_str(&text).map_err(|e| {
        InputError(format!(
            "{name}: {}; expected [[seed]] entries with name and via or via_q",
            e.message()
        ))
    })?;
    let group = homearm_grasp_ik::request::Side::Right.group();
    let chain = loaded.robot.group(group).map_err(|e| InputError(e.to_string()))?;
    let mut seen: Vec<&str> = loaded.settings.seeds.iter().map(|s| s.name.as_str()).collect();
    for (i, s) in file.seed.iter().enumerate() {
        let at = format!("{name}: seed {} ('{}')", i + 1, s.name);
        if s.name.is_empty() || s.name == "birrt" || seen.contains(&s.name.as_str()) {
            return Err(InputError(format!(
                "{at}: name empty, 'birrt' or already a seed ({})",
                seen.join(", ")
            )));
        }
        seen.push(&s.name);
        match (&s.via, &s.via_q) {
            (Some(v), None) => {
                loaded
                    .robot
                    .named_config(group, v)
                    .map_err(|e| InputError(format!("{at}: via: {e}")))?;
            }
            (None, Some(q)) => check_via_q(&at, q, &chain.limits)?,
            _ => return Err(InputError(format!("{at}: give exactly one of via and via_q"))),
        }
    }
    if file.seed.is_empty() {
        return Err(InputError(format!("{name}: no [[seed]] entries")));
    }
    Ok(file.seed)
}

fn check_via_q(at: &str, q: &[f64], limits: &[homearm_urdf::Limits]) -> Result<(), InputError> {
    if q.len() != limits.len() {
        return Err(InputError(format!(
            "{at}: via_q has {} values; the right arm has {} joints",
            q.len(),
            limits.len()
        )));
    }
    for (k, (v, l)) in q.iter().zip(limits).enumerate() {
        if !v.is_finite() || *v < l.lower || *v > l.upper {
            return Err(InputError(format!(
                "{at}: via_q[{k}] = {v} outside joint {k}'s limits [{:.4}, {:.4}]",
                l.lower, l.upper
            )));
        }
    }
    Ok(())
}

/// One pool of racing seeds over the benchmark's problems.
#[derive(Debug, Clone, Serialize)]
pub struct PoolResult {
    pub pool: String,
    pub seeds: Vec<String>,
    pub n: usize,
    pub success: usize,
    pub success_rate: f64,
    pub median_ms: Option<f64>,
    pub mean_ms: Option<f64>,
    pub p95_ms: Option<f64>,
    /// Whose plan came back, by seed.
    pub winners: BTreeMap<String, usize>,
    pub failures: BTreeMap<String, usize>,
}

/// `homearm bench seeds --json`.
#[derive(Debug, Clone, Serialize)]
pub struct SeedsBench {
    pub scenes: u64,
    pub seed: u64,
    pub problems: usize,
    pub deadline_ms: u64,
    pub start: &'static str,
    pub pools: Vec<PoolResult>,
}

/// The pools compared: the settings' racing seeds; those plus each learned seed; each learned
/// seed in place of each racing one (as many members as before); the learned seeds alone.
pub fn pools(loaded: &Loaded, learned: &[SeedSettings]) -> Vec<(String, Vec<String>)> {
    let default = loaded.settings.racing_seeds();
    let mut pools = vec![default.clone()];
    for l in learned {
        pools.push(default.iter().chain([&l.name]).cloned().collect());
        for d in &default {
            pools.push(
                default
                    .iter()
                    .map(|s| if s == d { &l.name } else { s })
                    .cloned()
                    .collect(),
            );
        }
    }
    pools.push(learned.iter().map(|l| l.name.clone()).collect());
    let mut out: Vec<(String, Vec<String>)> = Vec::new();
    for p in pools {
        if !p.is_empty() && !out.iter().any(|(_, q)| *q == p) {
            out.push((p.join("+"), p));
        }
    }
    out
}

/// Races each pool on the problems of generated scenes `seed .. seed + scenes` (in threads of
/// this process, as `homearm plan --in-process`), `learned` added to the settings.
pub fn bench(
    loaded: &mut Loaded,
    learned: Vec<SeedSettings>,
    scenes: u64,
    seed: u64,
    per_scene: usize,
    deadline: Duration,
    mut progress: impl FnMut(usize, usize),
) -> Result<SeedsBench, InputError> {
    let pools = pools(loaded, &learned);
    loaded
        .settings
        .seeds
        .extend(learned.into_iter().map(|s| SeedSettings { race: false, ..s }));
    let problems = scene_problems(loaded, seed..seed + scenes, per_scene)?;
    let mut runs: Vec<Vec<(Outcome, f64, String)>> = vec![Vec::new(); pools.len()];
    for (i, p) in problems.iter().enumerate() {
        progress(i, problems.len());
        for (k, (_, seeds)) in pools.iter().enumerate() {
            let methods: Vec<Method> = seeds
                .iter()
                .map(|s| Method::TrajOpt { seed: s.clone() })
                .collect();
            let pr = &p.prepared;
            let r = homearm_planner::race::race(&pr.planner, &methods, &pr.start, &pr.goals, deadline);
            runs[k].push((
                r.plan.outcome,
                r.plan.plan_ms,
                r.plan.method.seed_name().to_string(),
            ));
        }
    }
    let pools = pools
        .into_iter()
        .zip(runs)
        .map(|((pool, seeds), r)| pool_result(pool, seeds, &r))
        .collect();
    Ok(SeedsBench {
        scenes,
        seed,
        problems: problems.len(),
        deadline_ms: deadline.as_millis() as u64,
        start: START,
        pools,
    })
}

fn pool_result(pool: String, seeds: Vec<String>, runs: &[(Outcome, f64, String)]) -> PoolResult {
    let ok: Vec<&(Outcome, f64, String)> = runs.iter().filter(|r| r.0 == Outcome::Success).collect();
    let ms = sorted(ok.iter().map(|r| r.1).collect());
    let mut winners = BTreeMap::new();
    ok.iter()
        .for_each(|r| *winners.entry(r.2.clone()).or_insert(0) += 1);
    let mut failures = BTreeMap::new();
    runs.iter()
        .filter(|r| r.0 != Outcome::Success)
        .for_each(|r| *failures.entry(format!("{:?}", r.0)).or_insert(0) += 1);
    PoolResult {
        pool,
        seeds,
        n: runs.len(),
        success: ok.len(),
        success_rate: if runs.is_empty() {
            0.0
        } else {
            ok.len() as f64 / runs.len() as f64
        },
        median_ms: quantile(&ms, 0.5),
        mean_ms: (!ms.is_empty()).then(|| ms.iter().sum::<f64>() / ms.len() as f64),
        p95_ms: quantile(&ms, 0.95),
        winners,
        failures,
    }
}

/// Writes `text` to `path` whole: a temporary file beside it, renamed when written.
pub fn write_seeds(path: &Path, text: &str) -> Result<(), InputError> {
    let tmp = path.with_extension("toml.partial");
    let fail = |e: std::io::Error| InputError(format!("--out {}: {e}", path.display()));
    std::fs::write(&tmp, text).map_err(fail)?;
    std::fs::rename(&tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        fail(e)
    })
}

impl std::fmt::Display for LearnReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let ms = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.1}"));
        writeln!(
            f,
            "{} problems from {} scenes (seed {}), {} candidates",
            self.problems, self.scenes, self.seed, self.candidates
        )?;
        for s in &self.seeds {
            writeln!(
                f,
                "{:<12} alone {}/{} median {} QPs, {} ms; seed path clear in {}, obstruction {}, detour {} rad",
                s.name,
                s.success,
                self.problems,
                ms(s.median_qps),
                ms(s.median_ms),
                s.clear.map_or("-".into(), |c| c.to_string()),
                s.mean_obstruction_m.map_or("-".into(), |v| format!("{v:.3}")),
                s.mean_detour_rad.map_or("-".into(), |v| format!("{v:.2}")),
            )?;
        }
        for (what, p) in [
            ("settings' pool", &self.existing_pool),
            ("chosen pool", &self.chosen_pool),
        ] {
            writeln!(
                f,
                "{what}: {} (emulated: {} failures, median {} QPs, {} ms)",
                p.seeds.join(" + "),
                p.failures,
                ms(p.median_qps),
                ms(p.median_ms)
            )?;
        }
        write!(f, "wrote {} ({})", self.out, self.learned.join(", "))
    }
}

impl std::fmt::Display for SeedsBench {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            f,
            "{} problems from {} scenes (seed {}), from {}, deadline {} ms",
            self.problems, self.scenes, self.seed, self.start, self.deadline_ms
        )?;
        for p in &self.pools {
            let ms = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.1}"));
            writeln!(
                f,
                "{:<32} {}/{} ({:.0}%), median {} ms, mean {}, p95 {}; winners {:?}; failures {:?}",
                p.pool,
                p.success,
                p.n,
                100.0 * p.success_rate,
                ms(p.median_ms),
                ms(p.mean_ms),
                ms(p.p95_ms),
                p.winners,
                p.failures
            )?;
        }
        Ok(())
    }
}
