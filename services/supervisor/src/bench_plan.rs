//! Planning benchmarks: the paper's Table II protocol (`homearm bench table2`) and friends. Each
//! plan is a race in threads of this process (`homearm plan --in-process`), with the same planner
//! code as the pool.

use std::path::Path;
use std::time::Duration;

use serde_json::{Value, json};

use homearm_grasp_ik::ik::weighted_distance;
use homearm_grasp_ik::request::GoalChoice;
use homearm_planner::race::RaceResult;
use homearm_planner::timing::Timed;
use homearm_planner::{Outcome, Planner};
use homearm_scene::Scene;

use crate::InputError;
use crate::plan_cli::{Loaded, PlannerChoice, Target};

/// The Table II grid over the part of the table the right arm reaches (base frame, metres):
/// x = 0.42 + 0.02 i (i = 0..10, 11 rows away from the robot), y = -0.50 + 0.033 j (j = 0..17,
/// 18 columns from the right), 198 positions. `--quick` takes every fifth: 40 positions.
pub fn table2_grid(quick: bool) -> Vec<[f64; 2]> {
    let mut g = Vec::new();
    for i in 0..11 {
        for j in 0..18 {
            g.push([0.42 + 0.02 * i as f64, -0.50 + 0.033 * j as f64]);
        }
    }
    if quick {
        g = g.into_iter().step_by(5).collect();
    }
    g
}

/// The table2 scene with its cylinder (object 1) moved to `xy`.
pub fn scene_with_target(scene: &Scene, xy: [f64; 2]) -> Result<Scene, InputError> {
    let mut file = scene.file.clone();
    let o = file
        .objects
        .iter_mut()
        .find(|o| o.id == 1)
        .ok_or_else(|| InputError("table2 scene: object 1 (the target cylinder) is missing".into()))?;
    o.position = vec![xy[0], xy[1]];
    Scene::from_file(file, "table2").map_err(|e| InputError(e.to_string()))
}

/// Path quality of a trajectory.
#[derive(Debug, Clone, Copy, Default)]
pub struct Quality {
    pub joint_path_len: f64,
    pub ee_path_ratio: f64,
    pub max_natural_dev: f64,
    pub smoothness: f64,
    pub min_clearance_m: f64,
}

/// Joint and end-effector path lengths, the largest weighted distance to the natural
/// configuration, summed squared joint accelerations (times dt), the validated clearance.
pub fn quality(planner: &Planner, t: &Timed, min_clearance_m: f64) -> Quality {
    let dist = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum::<f64>().sqrt();
    let mut ws = planner.checker.workspace();
    let ee: Vec<nalgebra::Vector3<f64>> =
        t.q.iter()
            .map(|q| {
                planner.checker.set_configuration(q, &mut ws);
                ws.poses[planner.ee_link].translation.vector
            })
            .collect();
    let ee_len: f64 = ee.windows(2).map(|w| (w[1] - w[0]).norm()).sum();
    let straight = (ee[ee.len() - 1] - ee[0]).norm();
    let mut smooth = 0.0;
    for i in 1..t.t.len() {
        let dt = t.t[i] - t.t[i - 1];
        smooth += t.qd[i]
            .iter()
            .zip(&t.qd[i - 1])
            .map(|(a, b)| ((a - b) / dt).powi(2))
            .sum::<f64>()
            * dt;
    }
    Quality {
        joint_path_len: t.q.windows(2).map(|w| dist(&w[0], &w[1])).sum(),
        ee_path_ratio: if straight > 1e-6 { ee_len / straight } else { 1.0 },
        max_natural_dev: t
            .q
            .iter()
            .map(|q| weighted_distance(q, &planner.nominal, &planner.weights))
            .fold(0.0, f64::max),
        smoothness: smooth,
        min_clearance_m,
    }
}

/// One plan of a benchmark.
#[derive(Debug, Clone)]
pub struct Run {
    pub pose: usize,
    pub planner: &'static str,
    pub start: String,
    pub outcome: Outcome,
    pub seed: String,
    pub plan_ms: f64,
    pub quality: Option<Quality>,
    /// Why it failed.
    pub detail: String,
}

fn run_of(pose: usize, planner: &'static str, start: &str, p: &Planner, r: &RaceResult) -> Run {
    let plan = &r.plan;
    Run {
        pose,
        planner,
        start: start.to_string(),
        outcome: plan.outcome,
        seed: plan.method.seed_name().to_string(),
        plan_ms: plan.plan_ms,
        detail: plan.detail.clone(),
        quality: match (&plan.trajectory, &plan.checks) {
            (Some(t), Some(c)) if plan.outcome == Outcome::Success => Some(quality(p, t, c.min_clearance_m)),
            _ => None,
        },
    }
}

fn pct(sorted: &[f64], q: f64) -> Option<f64> {
    (!sorted.is_empty()).then(|| sorted[((sorted.len() - 1) as f64 * q).round() as usize])
}

/// Per planner and start: successes, the paper's bins, finer bins, time statistics, quality.
pub fn summarize(runs: &[Run], planner: &str, start: &str) -> Value {
    let rs: Vec<&Run> = runs
        .iter()
        .filter(|r| r.planner == planner && r.start == start)
        .collect();
    let ok: Vec<&Run> = rs
        .iter()
        .copied()
        .filter(|r| r.outcome == Outcome::Success)
        .collect();
    let mut ms: Vec<f64> = ok.iter().map(|r| r.plan_ms).collect();
    ms.sort_by(f64::total_cmp);
    let in_s = |lo: f64, hi: f64| ms.iter().filter(|&&m| m >= lo * 1e3 && m < hi * 1e3).count();
    let at_most = |lim: f64| ms.iter().filter(|&&m| m <= lim).count();
    let mean_q = |f: &dyn Fn(&Quality) -> f64| -> Option<f64> {
        let v: Vec<f64> = ok.iter().filter_map(|r| r.quality.as_ref().map(f)).collect();
        (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
    };
    let mut failures = std::collections::BTreeMap::new();
    for r in rs.iter().filter(|r| r.outcome != Outcome::Success) {
        *failures.entry(r.outcome.name()).or_insert(0) += 1;
    }
    json!({
        "planner": planner,
        "start": start,
        "n": rs.len(),
        "success": ok.len(),
        "success_rate": if rs.is_empty() { 0.0 } else { ok.len() as f64 / rs.len() as f64 },
        "failures": failures,
        "bins_s": {"0-1": in_s(0.0, 1.0), "1-2": in_s(1.0, 2.0), "2-3": in_s(2.0, 3.0), "3-5": in_s(3.0, 5.0), "5-10": in_s(5.0, 10.0)},
        "bins_ms": {"10": at_most(10.0), "25": at_most(25.0), "50": at_most(50.0), "100": at_most(100.0), "250": at_most(250.0), "1000": at_most(1000.0)},
        "mean_ms": (!ms.is_empty()).then(|| ms.iter().sum::<f64>() / ms.len() as f64),
        "median_ms": pct(&ms, 0.5),
        "p95_ms": pct(&ms, 0.95),
        "max_ms": ms.last(),
        "quality": {
            "joint_path_len": mean_q(&|q| q.joint_path_len),
            "ee_path_ratio": mean_q(&|q| q.ee_path_ratio),
            "max_natural_dev": mean_q(&|q| q.max_natural_dev),
            "smoothness": mean_q(&|q| q.smoothness),
            "min_clearance_m": ok.iter().filter_map(|r| r.quality.map(|q| q.min_clearance_m)).reduce(f64::min),
        },
    })
}

/// Options of `homearm bench table2`.
pub struct Table2Options {
    pub quick: bool,
    pub deadline: Duration,
    pub planners: Vec<PlannerChoice>,
    pub starts: Vec<String>,
}

/// Runs the Table II protocol; every run, in order, with a progress callback after each.
pub fn table2(
    config_dir: &Path,
    o: &Table2Options,
    mut progress: impl FnMut(&Run),
) -> Result<(Value, Vec<Run>), InputError> {
    let loaded = Loaded::new(config_dir)?;
    let scene_file = config_dir.join("scenes/table2.toml");
    let base = Scene::load(&scene_file).map_err(|e| InputError(e.to_string()))?;
    let grid = table2_grid(o.quick);
    let mut runs = Vec::new();
    for (i, xy) in grid.iter().enumerate() {
        let scene = scene_with_target(&base, *xy)?;
        for start in &o.starts {
            let q0 = crate::plan_cli::parse_start(&loaded.robot, "right_arm", start)?;
            let p = loaded.prepare(&scene, &scene_file, &q0, &Target::Object(1), GoalChoice::Natural)?;
            for &choice in &o.planners {
                let r = crate::plan_cli::plan_in_process(&p, choice, o.deadline);
                let run = run_of(i, choice.name(), start, &p.planner, &r);
                progress(&run);
                runs.push(run);
            }
        }
    }
    let results: Vec<Value> = o
        .planners
        .iter()
        .flat_map(|c| o.starts.iter().map(move |s| (c.name(), s.clone())))
        .map(|(c, s)| summarize(&runs, c, &s))
        .collect();
    Ok((
        json!({
            "protocol": {
                "poses": grid.len(),
                "scene": scene_file.display().to_string(),
                "quick": o.quick,
                "grid": "x = 0.42 + 0.02 i (i < 11), y = -0.50 + 0.033 j (j < 18), base frame; quick: every fifth",
                "deadline_ms": o.deadline.as_millis() as u64,
            },
            "results": results,
        }),
        runs,
    ))
}

/// The runs as CSV.
pub fn runs_csv(runs: &[Run]) -> String {
    let mut s = String::from(
        "pose,planner,start,outcome,seed,plan_ms,joint_path_len,ee_path_ratio,max_natural_dev,smoothness,min_clearance_m,detail\n",
    );
    for r in runs {
        let q = r.quality.unwrap_or_default();
        let has = r.quality.is_some();
        let f = |v: f64| if has { format!("{v}") } else { String::new() };
        s.push_str(&format!(
            "{},{},{},{},{},{:.3},{},{},{},{},{},\"{}\"\n",
            r.pose,
            r.planner,
            r.start,
            r.outcome.name(),
            r.seed,
            r.plan_ms,
            f(q.joint_path_len),
            f(q.ee_path_ratio),
            f(q.max_natural_dev),
            f(q.smoothness),
            f(q.min_clearance_m),
            r.detail.replace('"', "'")
        ));
    }
    s
}

/// Histograms of planning times like the paper's Figs. 9 and 10: successes per time bin, one bar
/// series per planner and start.
pub fn plot_histogram(
    path: &Path,
    title: &str,
    runs: &[Run],
    planners: &[PlannerChoice],
    starts: &[String],
) -> Result<(), String> {
    let edges = [
        0.0, 10.0, 25.0, 50.0, 100.0, 250.0, 1000.0, 2000.0, 5000.0, 10000.0,
    ];
    let categories: Vec<String> = edges
        .windows(2)
        .map(|w| format!("{}-{} ms", w[0], w[1]))
        .collect();
    let names: Vec<String> = planners
        .iter()
        .flat_map(|p| starts.iter().map(move |s| format!("{} from {s}", p.name())))
        .collect();
    let series: Vec<crate::plots::Series> = planners
        .iter()
        .flat_map(|p| starts.iter().map(move |s| (p.name(), s.clone())))
        .zip(&names)
        .map(|((p, s), name)| crate::plots::Series {
            name,
            values: edges
                .windows(2)
                .map(|w| {
                    runs.iter()
                        .filter(|r| {
                            r.planner == p
                                && r.start == s
                                && r.outcome == Outcome::Success
                                && r.plan_ms >= w[0]
                                && r.plan_ms < w[1]
                        })
                        .count() as f64
                })
                .collect(),
        })
        .collect();
    crate::plots::grouped_bars_log(path, title, "successful plans", &categories, &series)
}
