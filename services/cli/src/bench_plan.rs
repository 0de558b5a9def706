//! Planning benchmarks: the paper's Table II protocol (`homearm bench table2`) and friends. Each
//! plan is a race in threads of this process (`homearm plan --in-process`), with the same planner
//! code as the pool.

use std::collections::BTreeMap;
use std::fmt;
use std::path::Path;
use std::time::Duration;

use serde::Serialize;

use homearm_grasp_ik::ik::weighted_distance;
use homearm_grasp_ik::request::GoalChoice;
use homearm_planner::race::RaceResult;
use homearm_planner::timing::Timed;
use homearm_planner::{Outcome, Planner};
use homearm_scene::Scene;

use crate::InputError;
use crate::plan_cli::{Loaded, PlannerChoice, Target};
use crate::report::{or_dash, quantile, sorted};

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

/// `scene` with the target (a copy of `template`, given the next free id) standing at `xy` of
/// the robot's base frame on whatever surface is under it: the scene and the target's id, or why
/// it cannot stand there (no surface under it, an object in the way).
pub fn scene_with_target_added(
    scene: &Scene,
    template: &homearm_scene::Object,
    xy: [f64; 2],
) -> Result<(Scene, u32), String> {
    let mut file = scene.file.clone();
    let id = file.objects.iter().map(|o| o.id).max().unwrap_or(0) + 1;
    // The grid is in the base frame; object positions are in the scene's, where the base
    // stands at base_pose.
    let b = &file.base_pose;
    let (sin, cos) = b.yaw_deg.to_radians().sin_cos();
    let mut target = template.clone();
    target.id = id;
    target.position = vec![
        b.position[0] + cos * xy[0] - sin * xy[1],
        b.position[1] + sin * xy[0] + cos * xy[1],
    ];
    target.surface = None;
    target.level = None;
    file.objects.push(target);
    let name = file.name.clone();
    Scene::from_file(file, &name)
        .map(|s| (s, id))
        .map_err(|e| e.to_string())
}

/// A grid position `bench table2 --scene` could not place its target at, and why.
#[derive(Debug, Clone, Serialize)]
pub struct Skipped {
    pub pose: usize,
    pub why: String,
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
        joint_path_len: t.joint_path_len(),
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
    /// Where its time went.
    pub profile: homearm_planner::Profile,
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
        profile: plan.profile,
        detail: plan.detail.clone(),
        quality: match (&plan.trajectory, &plan.checks) {
            (Some(t), Some(c)) if plan.outcome == Outcome::Success => Some(quality(p, t, c.min_clearance_m)),
            _ => None,
        },
    }
}

/// Per planner and start of a planning benchmark: successes, the paper's bins, finer bins, time
/// statistics, path quality.
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    pub planner: String,
    pub start: String,
    /// `bench heuristic`: with_heuristic or without_heuristic.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub variant: Option<&'static str>,
    /// `bench ik-choice`: natural or random.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ik_choice: Option<&'static str>,
    pub n: usize,
    pub success: usize,
    pub success_rate: f64,
    /// Outcome name to count, of the failed plans.
    pub failures: BTreeMap<&'static str, usize>,
    /// Which member's plan came back, per successful plan: seed name (or `birrt`) to count (a
    /// portfolio's race: how often TrajOpt wins).
    pub winners: BTreeMap<String, usize>,
    /// The paper's bins: successes per planning-time range, seconds.
    pub bins_s: BTreeMap<&'static str, usize>,
    /// Successes within so many milliseconds.
    pub bins_ms: BTreeMap<&'static str, usize>,
    pub mean_ms: Option<f64>,
    pub median_ms: Option<f64>,
    pub p95_ms: Option<f64>,
    pub max_ms: Option<f64>,
    /// Means over the successful plans (the clearance: the smallest).
    pub quality: QualitySummary,
    /// Medians over the successful plans, stage by stage (each its own median).
    pub profile: ProfileMedians,
    /// `bench heuristic`, without the heuristic: the final approach axis's error.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub approach_error_deg: Option<MedianMax>,
}

#[derive(Debug, Clone, Copy, Serialize)]
pub struct QualitySummary {
    pub joint_path_len: Option<f64>,
    pub ee_path_ratio: Option<f64>,
    pub max_natural_dev: Option<f64>,
    pub smoothness: Option<f64>,
    pub min_clearance_m: Option<f64>,
}

/// Per stage of [`homearm_planner::Profile`], the median over some plans, ms (`qps`: a count);
/// `null` without plans.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct ProfileMedians {
    pub qps: Option<f64>,
    pub qp_ms: Option<f64>,
    pub qp_setup_ms: Option<f64>,
    pub qp_formulate_ms: Option<f64>,
    pub eval_ms: Option<f64>,
    pub search_ms: Option<f64>,
    pub validate_ms: Option<f64>,
    pub timing_ms: Option<f64>,
    pub other_ms: Option<f64>,
    /// Per QP (qp_ms / qps of each plan with QPs), the median.
    pub per_qp_ms: Option<f64>,
    /// Subproblems the banded solver left to Clarabel, summed over the plans.
    pub qp_fallbacks: usize,
}

impl ProfileMedians {
    pub fn of(runs: &[&Run]) -> Self {
        let median = |f: &dyn Fn(&Run) -> Option<f64>| {
            quantile(&sorted(runs.iter().filter_map(|r| f(r)).collect()), 0.5)
        };
        Self {
            qps: median(&|r| Some(r.profile.qps as f64)),
            qp_ms: median(&|r| Some(r.profile.qp_ms)),
            qp_setup_ms: median(&|r| Some(r.profile.qp_setup_ms)),
            qp_formulate_ms: median(&|r| Some(r.profile.qp_formulate_ms)),
            eval_ms: median(&|r| Some(r.profile.eval_ms)),
            search_ms: median(&|r| Some(r.profile.search_ms)),
            validate_ms: median(&|r| Some(r.profile.validate_ms)),
            timing_ms: median(&|r| Some(r.profile.timing_ms)),
            other_ms: median(&|r| Some(r.profile.other_ms(r.plan_ms))),
            per_qp_ms: median(&|r| (r.profile.qps > 0).then(|| r.profile.qp_ms / r.profile.qps as f64)),
            qp_fallbacks: runs.iter().map(|r| r.profile.qp_fallbacks).sum(),
        }
    }
}

#[derive(Debug, Clone, Copy, Serialize)]
pub struct MedianMax {
    pub median: Option<f64>,
    pub max: Option<f64>,
}

impl MedianMax {
    /// Of unsorted values.
    pub fn of(v: Vec<f64>) -> Self {
        let v = sorted(v);
        Self {
            median: quantile(&v, 0.5),
            max: v.last().copied(),
        }
    }
}

/// Summarises the runs of `planner` from `start`.
pub fn summarize(runs: &[Run], planner: &str, start: &str) -> Summary {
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
    let mut failures = BTreeMap::new();
    for r in rs.iter().filter(|r| r.outcome != Outcome::Success) {
        *failures.entry(r.outcome.name()).or_insert(0) += 1;
    }
    let mut winners = BTreeMap::new();
    for r in &ok {
        *winners.entry(r.seed.clone()).or_insert(0) += 1;
    }
    let bins_s = [
        ("0-1", 0.0, 1.0),
        ("1-2", 1.0, 2.0),
        ("2-3", 2.0, 3.0),
        ("3-5", 3.0, 5.0),
        ("5-10", 5.0, 10.0),
    ];
    let bins_ms = [
        ("10", 10.0),
        ("25", 25.0),
        ("50", 50.0),
        ("100", 100.0),
        ("250", 250.0),
        ("1000", 1000.0),
    ];
    Summary {
        planner: planner.to_string(),
        start: start.to_string(),
        variant: None,
        ik_choice: None,
        n: rs.len(),
        success: ok.len(),
        success_rate: if rs.is_empty() {
            0.0
        } else {
            ok.len() as f64 / rs.len() as f64
        },
        failures,
        winners,
        bins_s: bins_s.iter().map(|&(k, lo, hi)| (k, in_s(lo, hi))).collect(),
        bins_ms: bins_ms.iter().map(|&(k, lim)| (k, at_most(lim))).collect(),
        mean_ms: (!ms.is_empty()).then(|| ms.iter().sum::<f64>() / ms.len() as f64),
        median_ms: quantile(&ms, 0.5),
        p95_ms: quantile(&ms, 0.95),
        max_ms: ms.last().copied(),
        quality: QualitySummary {
            joint_path_len: mean_q(&|q| q.joint_path_len),
            ee_path_ratio: mean_q(&|q| q.ee_path_ratio),
            max_natural_dev: mean_q(&|q| q.max_natural_dev),
            smoothness: mean_q(&|q| q.smoothness),
            min_clearance_m: ok
                .iter()
                .filter_map(|r| r.quality.map(|q| q.min_clearance_m))
                .reduce(f64::min),
        },
        profile: ProfileMedians::of(&ok),
        approach_error_deg: None,
    }
}

/// A planning benchmark's report: how it was run, and one summary per planner (or variant) and
/// start.
#[derive(Debug, Clone, Serialize)]
pub struct GridReport<P> {
    pub protocol: P,
    pub results: Vec<Summary>,
}

/// `bench table2`'s protocol.
#[derive(Debug, Clone, Serialize)]
pub struct Table2Protocol {
    pub poses: usize,
    pub scene: String,
    /// `moved object 1` (config/scenes/table2.toml) or `added` (`--scene`).
    pub target: &'static str,
    /// Positions with no surface under the target or an object in its way (`--scene`).
    pub skipped: Vec<Skipped>,
    pub quick: bool,
    pub grid: &'static str,
    pub deadline_ms: u64,
}

/// `bench ik-choice`'s protocol.
#[derive(Debug, Clone, Serialize)]
pub struct IkChoiceProtocol {
    pub poses: usize,
    pub quick: bool,
    pub random_seed: u64,
    pub planner: &'static str,
}

/// `bench heuristic`'s protocol.
#[derive(Debug, Clone, Serialize)]
pub struct HeuristicProtocol {
    pub poses: usize,
    pub quick: bool,
    pub scene: String,
    pub without_heuristic: &'static str,
}

impl Summary {
    /// The line `bench table2` prints.
    pub fn table2_line(&self) -> String {
        format!(
            "{:>9} from {:<4}: {}/{} succeeded, median {}, p95 {}, max {}; plans from {}",
            self.planner,
            self.start,
            self.success,
            self.n,
            or_dash(self.median_ms, 1, " ms"),
            or_dash(self.p95_ms, 1, " ms"),
            or_dash(self.max_ms, 1, " ms"),
            self.winners
                .iter()
                .map(|(seed, n)| format!("{seed} {n}"))
                .collect::<Vec<_>>()
                .join(", ")
        )
    }
}

impl fmt::Display for ProfileMedians {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let ms = |v: Option<f64>| or_dash(v, 2, "");
        write!(
            f,
            "{} QPs {} ({} per QP, setup {}, {} left to Clarabel), evaluation {}, search {}, validation {}, timing {}, other {}",
            or_dash(self.qps, 0, ""),
            ms(self.qp_ms),
            ms(self.per_qp_ms),
            ms(self.qp_setup_ms),
            self.qp_fallbacks,
            ms(self.eval_ms),
            ms(self.search_ms),
            ms(self.validate_ms),
            ms(self.timing_ms),
            ms(self.other_ms)
        )
    }
}

impl fmt::Display for GridReport<Table2Protocol> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let p = &self.protocol;
        if !p.skipped.is_empty() {
            writeln!(
                f,
                "{}: {} of {} positions skipped (no surface under the target, or an object in its way)",
                p.scene,
                p.skipped.len(),
                p.poses
            )?;
        }
        for r in &self.results {
            writeln!(f, "{}", r.table2_line())?;
            writeln!(f, "{:>20}stage medians, ms: {}", "", r.profile)?;
        }
        Ok(())
    }
}

impl fmt::Display for GridReport<IkChoiceProtocol> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for r in &self.results {
            writeln!(
                f,
                "{:>7} IK from {:<4}: {}/{} succeeded, median {}, joint path {} rad, natural deviation {}",
                r.ik_choice.unwrap_or(""),
                r.start,
                r.success,
                r.n,
                or_dash(r.median_ms, 1, " ms"),
                or_dash(r.quality.joint_path_len, 2, ""),
                or_dash(r.quality.max_natural_dev, 2, "")
            )?;
        }
        Ok(())
    }
}

impl fmt::Display for GridReport<HeuristicProtocol> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for r in &self.results {
            writeln!(
                f,
                "{:>17} from {:<4}: {}/{} succeeded, median {}, p95 {}",
                r.variant.unwrap_or(""),
                r.start,
                r.success,
                r.n,
                or_dash(r.median_ms, 1, " ms"),
                or_dash(r.p95_ms, 1, " ms")
            )?;
        }
        Ok(())
    }
}

/// Options of `homearm bench table2`.
pub struct Table2Options {
    pub quick: bool,
    /// How the grasp IK goals are ordered (natural: the paper's ranking).
    pub goal_choice: GoalChoice,
    pub deadline: Duration,
    pub planners: Vec<PlannerChoice>,
    pub starts: Vec<String>,
    /// `--scene`: another scene, to which the target is added at each position (`None`:
    /// config/scenes/table2.toml, whose object 1 is the target, moved).
    pub scene: Option<std::path::PathBuf>,
}

/// Runs the Table II protocol; every run, in order, with a progress callback after each.
pub fn table2(
    config_dir: &Path,
    o: &Table2Options,
    mut progress: impl FnMut(&Run),
) -> Result<(GridReport<Table2Protocol>, Vec<Run>), InputError> {
    let loaded = Loaded::new(config_dir)?;
    let table2_file = config_dir.join("scenes/table2.toml");
    let table2 = Scene::load(&table2_file).map_err(|e| InputError(e.to_string()))?;
    let scene_file = o.scene.clone().unwrap_or_else(|| table2_file.clone());
    let base = match &o.scene {
        Some(f) => Scene::load(f).map_err(|e| InputError(format!("--scene: {e}")))?,
        None => table2.clone(),
    };
    let template = table2
        .file
        .objects
        .iter()
        .find(|o| o.id == 1)
        .cloned()
        .ok_or_else(|| InputError("table2 scene: object 1 (the target cylinder) is missing".into()))?;
    let grid = table2_grid(o.quick);
    let (mut runs, mut skipped) = (Vec::new(), Vec::new());
    for (i, xy) in grid.iter().enumerate() {
        let (scene, target) = match &o.scene {
            None => (scene_with_target(&base, *xy)?, 1),
            Some(_) => match scene_with_target_added(&base, &template, *xy) {
                Ok(placed) => placed,
                Err(why) => {
                    skipped.push(Skipped { pose: i, why });
                    continue;
                }
            },
        };
        for start in &o.starts {
            let q0 = crate::plan_cli::parse_start(&loaded.robot, "right_arm", start)?;
            let p = loaded.prepare(&scene, &scene_file, &q0, &Target::Object(target), o.goal_choice)?;
            for &choice in &o.planners {
                let r = crate::plan_cli::plan_in_process(&p, choice, o.deadline);
                let run = run_of(i, choice.name(), start, &p.planner, &r);
                progress(&run);
                runs.push(run);
            }
        }
    }
    let results = o
        .planners
        .iter()
        .flat_map(|c| o.starts.iter().map(move |s| (c.name(), s.clone())))
        .map(|(c, s)| summarize(&runs, c, &s))
        .collect();
    let report = GridReport {
        protocol: Table2Protocol {
            poses: grid.len(),
            scene: crate::shown_path(&scene_file),
            target: if o.scene.is_some() {
                "added"
            } else {
                "moved object 1"
            },
            skipped,
            quick: o.quick,
            grid: "x = 0.42 + 0.02 i (i < 11), y = -0.50 + 0.033 j (j < 18), base frame; quick: every fifth",
            deadline_ms: o.deadline.as_millis() as u64,
        },
        results,
    };
    Ok((report, runs))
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
) -> Result<(), crate::plots::PlotError> {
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

/// Triangles of a box tessellated with `n` x `n` squares per face (two triangles each).
pub fn box_mesh(
    base_from_box: &nalgebra::Isometry3<f64>,
    half: &nalgebra::Vector3<f64>,
    n: usize,
    vertices: &mut Vec<nalgebra::Point3<f64>>,
    triangles: &mut Vec<[u32; 3]>,
) {
    use nalgebra::{Point3, Vector3};
    // Each face: its normal axis and sign, and the two in-plane axes (right-handed, outward).
    for axis in 0..3 {
        for sign in [-1.0, 1.0] {
            let (u, v) = ((axis + 1) % 3, (axis + 2) % 3);
            let first = vertices.len() as u32;
            for i in 0..=n {
                for j in 0..=n {
                    let mut p = Vector3::zeros();
                    p[axis] = sign * half[axis];
                    p[u] = half[u] * (2.0 * i as f64 / n as f64 - 1.0);
                    p[v] = half[v] * (2.0 * j as f64 / n as f64 - 1.0);
                    vertices.push(base_from_box * Point3::from(p));
                }
            }
            let at = |i: usize, j: usize| first + (i * (n + 1) + j) as u32;
            for i in 0..n {
                for j in 0..n {
                    let (a, b, c, d) = (at(i, j), at(i + 1, j), at(i + 1, j + 1), at(i, j + 1));
                    if sign > 0.0 {
                        triangles.extend([[a, b, c], [a, c, d]]);
                    } else {
                        triangles.extend([[a, c, b], [a, d, c]]);
                    }
                }
            }
        }
    }
}

/// The scene's surfaces as one triangle mesh of about `target` triangles, and its objects (but
/// `exclude`) as primitives: the same geometry as [`CollisionWorld::from_scene`], tessellated.
/// With `piece_cell_m`, the mesh enters the world as convex pieces of that cell size
/// ([`homearm_collision::CollisionWorld::add_mesh_pieces`]); without, as a triangle mesh.
pub fn meshed_world(
    scene: &Scene,
    exclude: Option<u32>,
    target: usize,
    piece_cell_m: Option<f64>,
) -> Result<(homearm_collision::CollisionWorld, usize), String> {
    let boxes = scene.boxes.len().max(1);
    let n = ((target as f64 / (12.0 * boxes as f64)).sqrt().round() as usize).max(1);
    let (mut vertices, mut triangles) = (Vec::new(), Vec::new());
    for (_, b) in &scene.boxes {
        box_mesh(
            &b.base_from_box,
            &b.half_extents,
            n,
            &mut vertices,
            &mut triangles,
        );
    }
    let mut only_objects = scene.clone();
    only_objects.boxes.clear();
    let mut world = homearm_collision::CollisionWorld::from_scene(&only_objects, exclude);
    let count = triangles.len();
    match piece_cell_m {
        Some(cell) => world
            .add_mesh_pieces("surfaces".into(), &vertices, &triangles, cell)
            .map(|_| ())
            .map_err(|e| e.to_string())?,
        None => world
            .add_mesh("surfaces".into(), &vertices, &triangles)
            .map_err(|e| e.to_string())?,
    }
    Ok((world, count))
}

/// `homearm bench triangles`'s report: one point per mesh size and planner.
#[derive(Debug, Clone, Serialize)]
pub struct TrianglesReport {
    pub protocol: TrianglesProtocol,
    pub points: Vec<TrianglesPoint>,
}

#[derive(Debug, Clone, Serialize)]
pub struct TrianglesProtocol {
    pub scene: String,
    pub start: &'static str,
    pub poses: usize,
    pub deadline_ms: u64,
    /// `convex pieces` or `triangle mesh`.
    pub mesh: &'static str,
    pub piece_cell_m: Option<f64>,
}

#[derive(Debug, Clone, Serialize)]
pub struct TrianglesPoint {
    /// Triangles of the surfaces' mesh.
    pub triangles: usize,
    pub planner: &'static str,
    pub median_ms: Option<f64>,
    pub p95_ms: Option<f64>,
    pub success: usize,
    pub n: usize,
}

impl fmt::Display for TrianglesReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for p in &self.points {
            writeln!(
                f,
                "{:>7} triangles {:>9}: {}/{} succeeded, median {}",
                p.triangles,
                p.planner,
                p.success,
                p.n,
                or_dash(p.median_ms, 1, " ms")
            )?;
        }
        Ok(())
    }
}

/// `homearm bench triangles`: planning time against the obstacle mesh's triangle count (Fig. 11):
/// the table2 scene's surfaces as a mesh of about 1k to 200k triangles, `poses` positions of the
/// Table II grid (evenly spread), from the hang start, per planner.
pub fn triangles(
    config_dir: &Path,
    targets: &[usize],
    poses: usize,
    planners: &[PlannerChoice],
    deadline: Duration,
    piece_cell_m: Option<f64>,
    mut progress: impl FnMut(&str),
) -> Result<TrianglesReport, InputError> {
    let loaded = Loaded::new(config_dir)?;
    let scene_file = config_dir.join("scenes/table2.toml");
    let base = Scene::load(&scene_file).map_err(|e| InputError(e.to_string()))?;
    let grid = table2_grid(false);
    let step = (grid.len() / poses.max(1)).max(1);
    let chosen: Vec<[f64; 2]> = grid.into_iter().step_by(step).take(poses).collect();
    let q0 = crate::plan_cli::parse_start(&loaded.robot, "right_arm", "hang")?;
    let mut prepared = Vec::new();
    for xy in &chosen {
        let scene = scene_with_target(&base, *xy)?;
        prepared.push((
            scene.clone(),
            loaded.prepare(&scene, &scene_file, &q0, &Target::Object(1), GoalChoice::Natural)?,
        ));
    }
    let mut points = Vec::new();
    for &target in targets {
        for &choice in planners {
            let mut ms = Vec::new();
            let mut ok = 0;
            let mut count = 0;
            for (scene, p) in prepared.iter_mut() {
                let (world, n) =
                    meshed_world(scene, p.target_object, target, piece_cell_m).map_err(InputError)?;
                count = n;
                p.planner
                    .set_world(world)
                    .map_err(|e| InputError(e.to_string()))?;
                let r = crate::plan_cli::plan_in_process(p, choice, deadline);
                if r.plan.outcome == Outcome::Success {
                    ok += 1;
                    ms.push(r.plan.plan_ms);
                }
                progress(&format!(
                    "{} triangles, {}: {}",
                    n,
                    choice.name(),
                    r.plan.outcome.name()
                ));
            }
            ms.sort_by(f64::total_cmp);
            points.push(TrianglesPoint {
                triangles: count,
                planner: choice.name(),
                median_ms: quantile(&ms, 0.5),
                p95_ms: quantile(&ms, 0.95),
                success: ok,
                n: prepared.len(),
            });
        }
    }
    Ok(TrianglesReport {
        protocol: TrianglesProtocol {
            scene: crate::shown_path(&scene_file),
            start: "hang",
            poses: prepared.len(),
            deadline_ms: deadline.as_millis() as u64,
            mesh: if piece_cell_m.is_some() {
                "convex pieces"
            } else {
                "triangle mesh"
            },
            piece_cell_m,
        },
        points,
    })
}

/// `homearm bench ik-choice`: the Table II protocol with the TrajOpt pool, once with the IK goals
/// ranked by distance to the natural configuration and once in a seeded random order.
pub fn ik_choice(
    config_dir: &Path,
    quick: bool,
    deadline: Duration,
    seed: u64,
    mut progress: impl FnMut(&Run),
) -> Result<GridReport<IkChoiceProtocol>, InputError> {
    let mut results = Vec::new();
    for (label, goal_choice) in [
        ("natural", GoalChoice::Natural),
        ("random", GoalChoice::Random(seed)),
    ] {
        let o = Table2Options {
            quick,
            goal_choice,
            deadline,
            planners: vec![PlannerChoice::TrajOpt],
            starts: vec!["hang".into(), "wing".into()],
            scene: None,
        };
        let (report, _) = table2(config_dir, &o, &mut progress)?;
        results.extend(report.results.into_iter().map(|r| Summary {
            ik_choice: Some(label),
            ..r
        }));
    }
    Ok(GridReport {
        protocol: IkChoiceProtocol {
            poses: table2_grid(quick).len(),
            quick,
            random_seed: seed,
            planner: "trajopt",
        },
        results,
    })
}

/// Where the hand goes without the grasp heuristic (base from tool): the grasp point of object 1
/// (its axis, at the heuristic's grasp height) pulled back by the standoff toward the robot, the
/// hand approaching horizontally straight from the robot's base (tool z), its x axis up.
pub fn heuristic_free_target(loaded: &Loaded, scene: &Scene) -> Result<homearm_urdf::Pose, InputError> {
    let o = scene
        .object(1)
        .ok_or_else(|| InputError("table2 scene: object 1 (the target cylinder) is missing".into()))?;
    let g = &loaded.grasper.options.grasp;
    let c = o.base_from_object.translation.vector;
    let h = o.dimensions[1];
    let z = c.z - h / 2.0 + homearm_grasp_ik::grasp::grasp_height(h, g);
    let center = nalgebra::Vector3::new(c.x, c.y, z);
    Ok(homearm_grasp_ik::grasp::side_grasp(
        &center,
        c.y.atan2(c.x),
        0.0,
        g.standoff_m,
    ))
}

/// The angle, degrees, between the tool's approach axis at the end of `plan` and `desired`'s.
fn approach_error_deg(
    p: &Planner,
    plan: &homearm_planner::Plan,
    desired: &homearm_urdf::Pose,
) -> Option<f64> {
    let q = plan.trajectory.as_ref()?.q.last()?;
    let mut ws = p.checker.workspace();
    p.checker.set_configuration(q, &mut ws);
    let z = ws.poses[p.ee_link].rotation * nalgebra::Vector3::z();
    Some(z.angle(&(desired.rotation * nalgebra::Vector3::z())).to_degrees())
}

/// End-effector tolerance of the heuristic-free goal, per axis, metres.
pub const HEURISTIC_FREE_TOLERANCE_M: f64 = 0.01;

/// `homearm bench heuristic`: the Table II protocol with the TrajOpt seeds racing, once with the
/// grasp heuristic (ranked IK goal configurations) and once without it (the grasp position as a
/// Cartesian constraint on a free last waypoint, the natural configuration as a cost).
pub fn heuristic(
    config_dir: &Path,
    quick: bool,
    deadline: Duration,
    mut progress: impl FnMut(&Run),
) -> Result<GridReport<HeuristicProtocol>, InputError> {
    let loaded = Loaded::new(config_dir)?;
    let scene_file = config_dir.join("scenes/table2.toml");
    let base = Scene::load(&scene_file).map_err(|e| InputError(e.to_string()))?;
    let grid = table2_grid(quick);
    let starts = ["hang", "wing"];
    let mut runs = Vec::new();
    // Per start: the approach-axis errors of the heuristic-free plans that succeeded.
    let mut errors: std::collections::BTreeMap<&str, Vec<f64>> = Default::default();
    for (i, xy) in grid.iter().enumerate() {
        let scene = scene_with_target(&base, *xy)?;
        let target = heuristic_free_target(&loaded, &scene)?;
        for start in starts {
            let q0 = crate::plan_cli::parse_start(&loaded.robot, "right_arm", start)?;
            let p = loaded.prepare(&scene, &scene_file, &q0, &Target::Object(1), GoalChoice::Natural)?;
            let with = crate::plan_cli::plan_in_process(&p, PlannerChoice::TrajOpt, deadline);
            let run = run_of(i, "with_heuristic", start, &p.planner, &with);
            progress(&run);
            runs.push(run);
            let methods = PlannerChoice::TrajOpt.methods(&p.planner.settings);
            let without = homearm_planner::race::race_with(&methods, deadline, |m, term| {
                p.planner.plan_to_position(
                    &p.start,
                    &target.translation.vector,
                    HEURISTIC_FREE_TOLERANCE_M,
                    Some(&target.rotation),
                    m,
                    term,
                )
            });
            if without.plan.outcome == Outcome::Success {
                errors.entry(start).or_default().extend(approach_error_deg(
                    &p.planner,
                    &without.plan,
                    &target,
                ));
            }
            let run = run_of(i, "without_heuristic", start, &p.planner, &without);
            progress(&run);
            runs.push(run);
        }
    }
    let results = ["with_heuristic", "without_heuristic"]
        .iter()
        .flat_map(|v| starts.iter().map(move |s| (*v, *s)))
        .map(|(v, s)| Summary {
            variant: Some(v),
            approach_error_deg: (v == "without_heuristic")
                .then(|| MedianMax::of(errors.get(s).cloned().unwrap_or_default())),
            ..summarize(&runs, v, s)
        })
        .collect();
    Ok(GridReport {
        protocol: HeuristicProtocol {
            poses: grid.len(),
            quick,
            scene: crate::shown_path(&scene_file),
            without_heuristic: "end-effector origin within 1 cm per axis of the grasp point pulled back by the standoff; the hand approaching horizontally from the robot's base, its x axis up, as a Cartesian cost (approach_error_deg: the angle between the plans' final approach axis and that one)",
        },
        results,
    })
}
