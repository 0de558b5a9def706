//! `homearm bench pick`: `homearm pick` (the nearest graspable cylinder, or the nearest object
//! with a label) on generated cluttered scenes, each on a freshly started system: success rate,
//! failure reasons, per-stage latency percentiles, and the time from a depth frame's capture to a
//! plan ready.

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Duration;

use serde_json::{Value, json};

use crate::InputError;
use crate::lifecycle::{LifecycleError, down, running_supervisor, up_detached};
use crate::pick::{PickOptions, PickOutcome, STAGES, TargetChoice, pick};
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

fn percentiles(v: &mut [f64]) -> Value {
    if v.is_empty() {
        return json!({"p50": null, "p95": null, "n": 0});
    }
    v.sort_by(f64::total_cmp);
    let q = |f: f64| v[((v.len() - 1) as f64 * f).round() as usize];
    json!({"p50": q(0.5), "p95": q(0.95), "n": v.len()})
}

/// Runs the benchmark; `progress` gets each scene's outcome (`None`: skipped, no such object).
pub fn bench_pick(
    system: &System,
    config_dir: &Path,
    o: &Options,
    mut progress: impl FnMut(Option<PickOutcome>),
) -> Result<Value, LifecycleError> {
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
    let (mut successes, mut failures) = (0usize, BTreeMap::<&str, usize>::new());
    let mut sensor_to_plan = Vec::new();
    let mut stages: BTreeMap<&str, Vec<f64>> = BTreeMap::new();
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
        let mut run = r.json();
        run["scene_seed"] = json!(seed);
        runs.push(run);
        progress(Some(r.outcome));
    }
    let stages_json: serde_json::Map<String, Value> = STAGES
        .iter()
        .map(|s| {
            (
                s.to_string(),
                percentiles(stages.get_mut(s).map(|v| &mut v[..]).unwrap_or(&mut [])),
            )
        })
        .collect();
    Ok(json!({
        "scenes": o.scenes,
        "seed": o.seed,
        "objects_per_scene": o.objects,
        "object": o.label,
        "picks": runs.len(),
        "skipped_seeds": skipped,
        "success_rate": (!runs.is_empty()).then(|| successes as f64 / runs.len() as f64),
        "failures": failures,
        "sensor_to_plan_ms": percentiles(&mut sensor_to_plan),
        "stages_ms": stages_json,
        "runs": runs,
    }))
}
