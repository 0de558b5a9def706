//! `homearm bench pick`: `homearm pick` (the nearest graspable cylinder, or the nearest object
//! with a label) on generated cluttered scenes, each on a freshly started system: success rate,
//! failure reasons, per-stage latency percentiles, and the time from a depth frame's capture to a
//! plan ready.

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Duration;

use std::fmt;

use serde::Serialize;

use crate::InputError;
use crate::lifecycle::{LifecycleError, down, running_supervisor, up_detached};
use crate::pick::{PickOptions, PickOutcome, PickReport, STAGES, TargetChoice, pick};
use crate::report::{or_dash, quantile, sorted};
use crate::system::System;

/// What one run measures.
#[derive(Debug, Clone, PartialEq)]
pub struct Options {
    pub scenes: usize,
    pub seed: u64,
    /// Objects per generated scene.
    pub objects: usize,
    pub deadline: Duration,
    /// Pick the nearest object with this label; scenes without one are skipped.
    pub label: Option<String>,
}

/// The median and 95th percentile of some values (`null` when there are none), and how many.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Percentiles {
    pub p50: Option<f64>,
    pub p95: Option<f64>,
    pub n: usize,
}

impl Percentiles {
    pub fn of(v: Vec<f64>) -> Self {
        let v = sorted(v);
        Self {
            p50: quantile(&v, 0.5),
            p95: quantile(&v, 0.95),
            n: v.len(),
        }
    }
}

/// `homearm bench pick`: per scene a pick on a fresh system; outcomes and stage latencies.
#[derive(Debug, Clone, Serialize)]
pub struct PickBenchReport {
    pub scenes: usize,
    pub seed: u64,
    pub objects_per_scene: usize,
    /// `--object`: the label picked (`null`: the nearest graspable cylinder).
    pub object: Option<String>,
    pub picks: usize,
    /// Seeds of the scenes without such an object.
    pub skipped_seeds: Vec<u64>,
    pub success_rate: Option<f64>,
    /// Outcome name to count, of the failed picks.
    pub failures: BTreeMap<&'static str, usize>,
    pub sensor_to_plan_ms: Percentiles,
    pub stages_ms: BTreeMap<&'static str, Percentiles>,
    /// Collision faults over all picks, and the successful picks with any.
    pub collision_faults: u32,
    pub successes_with_collision_faults: usize,
    /// Successful picks that tipped some object over (each run lists them).
    pub successes_with_tipped_objects: usize,
    /// The sim's step cost with the system running, the largest p99 (and max) of the picks, us.
    pub sim_step_p99_us: Option<f64>,
    pub sim_step_max_us: Option<f64>,
    pub runs: Vec<PickRun>,
}

/// One pick of the benchmark: its report and its scene's seed.
#[derive(Debug, Clone, Serialize)]
pub struct PickRun {
    #[serde(flatten)]
    pub report: PickReport,
    pub scene_seed: u64,
}

impl fmt::Display for PickBenchReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let failures: Vec<String> = self.failures.iter().map(|(k, n)| format!("{k} {n}")).collect();
        writeln!(
            f,
            "{} scenes: {} picks, {} skipped (no such object); success {}, failures {{{}}}; sensor to plan p50 {}, p95 {}; successes with collision faults {}, with tipped objects {}; sim step p99 {} (worst pick)",
            self.scenes,
            self.picks,
            self.skipped_seeds.len(),
            self.success_rate
                .map_or("-".to_string(), |r| format!("{:.0}%", r * 100.0)),
            failures.join(", "),
            or_dash(self.sensor_to_plan_ms.p50, 1, " ms"),
            or_dash(self.sensor_to_plan_ms.p95, 1, " ms"),
            self.successes_with_collision_faults,
            self.successes_with_tipped_objects,
            or_dash(self.sim_step_p99_us, 0, " us")
        )
    }
}

/// Runs the benchmark; `progress` gets each scene's outcome (`None`: skipped, no such object).
pub fn bench_pick(
    system: &System,
    config_dir: &Path,
    o: &Options,
    mut progress: impl FnMut(Option<PickOutcome>),
) -> Result<PickBenchReport, LifecycleError> {
    if o.scenes == 0 || o.objects == 0 {
        return Err(LifecycleError::Input(InputError(
            "--scenes and --objects must be at least 1".into(),
        )));
    }
    if let Some(l) = &o.label
        && !homearm_scene::generated_labels().any(|g| g == l)
    {
        return Err(LifecycleError::Input(InputError(format!(
            "--object '{l}': generated scenes hold {}",
            homearm_scene::generated_labels().collect::<Vec<_>>().join(", ")
        ))));
    }
    let target = o.label.clone().map_or(TargetChoice::Nearest, TargetChoice::Label);
    if running_supervisor(system).is_some() {
        return Err(LifecycleError::Input(InputError(format!(
            "a system runs for prefix '{}': the benchmark starts its own per scene; `homearm down` first",
            system.config.ipc.prefix
        ))));
    }
    std::fs::create_dir_all(&system.state_dir)
        .map_err(|e| LifecycleError::Failed(format!("{}: {e}", system.state_dir.display())))?;
    let scene_file = system.state_dir.join("bench-pick-scene.toml");
    let (mut successes, mut failures) = (0usize, BTreeMap::<&'static str, usize>::new());
    let mut sensor_to_plan = Vec::new();
    let mut stages: BTreeMap<&'static str, Vec<f64>> = BTreeMap::new();
    let (mut runs, mut skipped) = (Vec::new(), Vec::new());
    for i in 0..o.scenes {
        let seed = o.seed.wrapping_add(i as u64);
        let scene = homearm_scene::generate(seed, o.objects)
            .map_err(|e| LifecycleError::Input(InputError(e.to_string())))?;
        if let Some(l) = &o.label
            && !scene.objects.iter().any(|p| &p.label == l)
        {
            skipped.push(seed);
            progress(None);
            continue;
        }
        homearm_supervisor::os::write_atomic(&scene_file, scene.to_toml().as_bytes())
            .map_err(|e| LifecycleError::Failed(format!("{}: {e}", scene_file.display())))?;
        let sys = crate::system::with_scene(system, &scene_file).map_err(LifecycleError::Input)?;
        up_detached(&sys, Duration::from_secs(30))?;
        let r = pick(
            &sys,
            config_dir,
            &PickOptions {
                target: target.clone(),
                deadline: o.deadline,
                arm: None,
                trace: None,
                stages: None,
                place_at: None,
                place_on: None,
                place_into: None,
                bin_taken: Vec::new(),
                relay_on: None,
            },
        );
        down(&sys, Duration::from_secs(10))?;
        let r = r.map_err(|e| LifecycleError::Failed(e.to_string()))?;
        if r.outcome == PickOutcome::Success {
            successes += 1;
        } else {
            *failures.entry(r.outcome.name()).or_default() += 1;
        }
        if let Some(ms) = r.sensor_to_plan_ms {
            sensor_to_plan.push(ms);
        }
        for (k, v) in &r.stages_ms {
            stages.entry(k).or_default().push(*v);
        }
        progress(Some(r.outcome));
        runs.push(PickRun {
            report: r,
            scene_seed: seed,
        });
    }
    let stages_ms = STAGES
        .iter()
        .map(|&s| (s, Percentiles::of(stages.remove(s).unwrap_or_default())))
        .collect();
    Ok(PickBenchReport {
        scenes: o.scenes,
        seed: o.seed,
        objects_per_scene: o.objects,
        object: o.label.clone(),
        picks: runs.len(),
        skipped_seeds: skipped,
        success_rate: (!runs.is_empty()).then(|| successes as f64 / runs.len() as f64),
        failures,
        sensor_to_plan_ms: Percentiles::of(sensor_to_plan),
        stages_ms,
        collision_faults: runs.iter().map(|r| r.report.collision_faults).sum(),
        successes_with_collision_faults: count_successes(&runs, |r| r.collision_faults > 0),
        successes_with_tipped_objects: count_successes(&runs, |r| !r.tipped_objects.is_empty()),
        sim_step_p99_us: worst(&runs, |c| c.p99),
        sim_step_max_us: worst(&runs, |c| c.max),
        runs,
    })
}

/// Successful runs for which `f` holds.
fn count_successes(runs: &[PickRun], f: impl Fn(&PickReport) -> bool) -> usize {
    runs.iter()
        .filter(|r| r.report.outcome == PickOutcome::Success && f(&r.report))
        .count()
}

/// The largest of a step-cost figure over the runs that measured it.
fn worst(runs: &[PickRun], f: impl Fn(&homearm_pick::StepCost) -> f64) -> Option<f64> {
    runs.iter()
        .filter_map(|r| r.report.sim_step_us.as_ref().map(&f))
        .reduce(f64::max)
}
