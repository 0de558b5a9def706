//! `homearm tidy`: pick every graspable object off the table into a bin, one `homearm pick
//! --place-into` after another on the running system ([`homearm_pick::tidy::Tidy`] chooses and
//! stops), and `homearm bench tidy`: that on generated scenes, against what the ground truth
//! says was graspable.

use std::fmt;
use std::path::Path;
use std::time::{Duration, Instant};

use serde::Serialize;

use homearm_grasp_ik::request::{GoalChoice, Grasper, Side};
use homearm_pick::tidy::{Next, Stop, Tidy, in_bin, knocked_over};
use homearm_scene::{Bin, ObjectKind, Scene, Top};

use crate::InputError;
use crate::lifecycle::{LifecycleError, down, running_supervisor, up_detached};
use crate::pick::{PickError, PickOptions, PickOutcome, PickReport, TargetChoice, pick};
use crate::system::System;

/// What one tidy does.
#[derive(Debug, Clone)]
pub struct TidyOptions {
    /// The bin everything goes into.
    pub bin: Bin,
    /// Where an object the arm holding it cannot bring to the bin is set down nearer it, for the
    /// other arm (the scene's table).
    pub relay_on: Option<Top>,
    /// Planning time allowed per plan.
    pub deadline: Duration,
}

/// `homearm tidy --json`: each pick (its outcome, object and stage times), and the totals.
#[derive(Debug, Clone, Serialize)]
pub struct TidyReport {
    pub bin: String,
    /// Picks that ended with the object in the bin (their own ground-truth check), those that
    /// set it down nearer the bin for the other arm, and the rest.
    pub placed: usize,
    pub relayed: usize,
    pub failed: usize,
    pub stopped: Stop,
    pub duration_s: f64,
    /// Objects inside the bin at the end (ground truth) per minute of the tidy.
    pub objects_per_minute: f64,
    /// The ground truth's ids inside the bin at the end.
    pub in_bin: Vec<u32>,
    /// Ids of the objects the picks knocked over that are not in the bin.
    pub knocked_over: Vec<u32>,
    pub collision_faults: u32,
    pub picks: Vec<PickReport>,
}

impl fmt::Display for TidyReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (k, r) in self.picks.iter().enumerate() {
            let what = r
                .object
                .map(|o| format!("{} ({})", o.id, o.label.as_str().unwrap_or("")))
                .unwrap_or_else(|| "-".into());
            let total: f64 = r.stages_ms.values().sum();
            writeln!(
                f,
                "pick {}: {what}: {} in {:.1} s{}",
                k + 1,
                r.outcome.name(),
                total / 1e3,
                if r.detail.is_empty() {
                    String::new()
                } else {
                    format!(" ({})", r.detail)
                }
            )?;
        }
        write!(
            f,
            "{} in '{}' after {} picks ({} relayed, {} failed), stopped: {:?}; {:.1} s, {:.1} objects/min; knocked over {:?}; collision faults {}",
            self.in_bin.len(),
            self.bin,
            self.picks.len(),
            self.relayed,
            self.failed,
            self.stopped,
            self.duration_s,
            self.objects_per_minute,
            self.knocked_over,
            self.collision_faults
        )
    }
}

/// The bin `name` of `scene` (its first bin when no name is given; a usage error naming the
/// bins it has otherwise), and its first table or counter to relay on.
pub fn choose_bin(scene: &Path, name: Option<&str>) -> Result<(Bin, Option<Top>), InputError> {
    let s = Scene::load(scene).map_err(|e| InputError(e.to_string()))?;
    let bin = match name {
        Some(n) => crate::pick::parse_place_into(n, scene)
            .map_err(|e| InputError(e.0.replace("--place-into", "--into")))?,
        None => {
            s.bins().into_iter().next().ok_or_else(|| {
                InputError(format!(
                    "{} has no bin to tidy into: add a [[surface]] of kind \"bin\" (see config/scenes/kitchen_table.toml)",
                    scene.display()
                ))
            })?
        }
    };
    Ok((bin, s.tops().into_iter().next()))
}

/// Tidies on the running `system` until [`Tidy`] says stop; `progress` gets each pick's report.
pub fn tidy(
    system: &System,
    config_dir: &Path,
    o: &TidyOptions,
    mut progress: impl FnMut(&PickReport),
) -> Result<TidyReport, PickError> {
    let t0 = Instant::now();
    let mut state = Tidy::default();
    let mut picks = Vec::new();
    let stopped = loop {
        let (target, taken) = match state.next() {
            Next::Pick(t, taken) => (t, taken),
            Next::Done(stop) => break stop,
        };
        let r = pick(system, config_dir, &pick_options(o, target, taken))?;
        progress(&r);
        state.record(&r);
        picks.push(r);
    };
    let duration_s = t0.elapsed().as_secs_f64();
    let last_truth = picks.iter().rev().find_map(|r| r.truth_at_end.as_deref());
    let inside = last_truth.map(|t| in_bin(t, &o.bin)).unwrap_or_default();
    // The last pick found nothing: it is no pick of an object.
    if picks
        .last()
        .is_some_and(|r| r.outcome == PickOutcome::ObjectNotFound)
    {
        picks.pop();
    }
    let count = |o: PickOutcome| picks.iter().filter(|r| r.outcome == o).count();
    let (placed, relayed) = (count(PickOutcome::Success), count(PickOutcome::Relayed));
    Ok(TidyReport {
        bin: o.bin.floor.name.clone(),
        placed,
        relayed,
        failed: picks.len() - placed - relayed,
        stopped,
        duration_s,
        objects_per_minute: inside.len() as f64 / (duration_s / 60.0).max(1e-9),
        knocked_over: knocked_over(&picks, &inside),
        in_bin: inside,
        collision_faults: picks.iter().map(|r| r.collision_faults).sum(),
        picks,
    })
}

fn pick_options(o: &TidyOptions, target: TargetChoice, taken: Vec<[f64; 4]>) -> PickOptions {
    PickOptions {
        target,
        deadline: o.deadline,
        arm: None,
        trace: None,
        stages: None,
        place_at: None,
        place_on: None,
        place_into: Some(o.bin.clone()),
        bin_taken: taken,
        relay_on: o.relay_on.clone(),
    }
}

/// What `homearm bench tidy` measures.
#[derive(Debug, Clone)]
pub struct BenchOptions {
    pub scenes: usize,
    pub seed: u64,
    pub objects: usize,
    pub deadline: Duration,
}

/// `homearm bench tidy --json`.
#[derive(Debug, Clone, Serialize)]
pub struct TidyBenchReport {
    pub scenes: usize,
    pub seed: u64,
    /// Objects in all the scenes.
    pub objects: usize,
    /// Of them, those that fit the open hand and some arm reaches (grasp-ik on the true scene
    /// from the arms at wing), and those that ended in the bin (reached once the clutter in
    /// front of them went).
    pub graspable: usize,
    /// Graspable objects that ended in the bin, of the graspable.
    pub success_rate: Option<f64>,
    /// Objects in the bin per minute of tidying, over all scenes.
    pub objects_per_minute: f64,
    /// Collision faults over all picks.
    pub collisions: u32,
    /// Objects knocked over and not in the bin, over all scenes.
    pub knocked_over: usize,
    pub runs: Vec<TidyRun>,
}

/// One scene of the benchmark.
#[derive(Debug, Clone, Serialize)]
pub struct TidyRun {
    pub scene_seed: u64,
    pub objects: usize,
    /// Ids of its graspable objects (a grasp goal from the arms at wing in the ground truth, or
    /// in the bin at the end: reached once the clutter before it went), and of those in the bin
    /// at the end.
    pub graspable: Vec<u32>,
    pub in_bin: Vec<u32>,
    pub knocked_over: Vec<u32>,
    pub collision_faults: u32,
    pub picks: usize,
    pub stopped: Stop,
    pub duration_s: f64,
    /// Outcome name per pick, in order.
    pub outcomes: Vec<&'static str>,
    /// Per pick, in order: the true target's id (0: unknown), the arm (and "+waist"), and the
    /// outcome's detail (empty for a success).
    pub details: Vec<String>,
}

impl fmt::Display for TidyBenchReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} scenes, {} objects, {} graspable: {} in the bin; {:.1} objects/min; collisions {}, knocked over {}",
            self.scenes,
            self.objects,
            self.graspable,
            self.success_rate
                .map_or("-".to_string(), |r| format!("{:.0}%", r * 100.0)),
            self.objects_per_minute,
            self.collisions,
            self.knocked_over
        )
    }
}

/// The ids of `scene`'s objects that fit the open hand and that some arm (the waist bending or
/// not) has a collision-free grasp goal for, from the arms at wing.
pub fn graspable(grasper: &Grasper, scene: &Scene) -> Result<Vec<u32>, InputError> {
    let q = grasper
        .robot
        .both_arms_at("wing", homearm_urdf::DEFAULT_NECK_RAD)
        .map_err(|e| InputError(e.to_string()))?;
    let fits = |o: &homearm_scene::PlacedObject| {
        homearm_grasp_ik::grasp::fits_open_hand(
            o.kind == ObjectKind::Cylinder,
            [o.dimensions[0], o.dimensions[1]],
        )
    };
    Ok(scene
        .objects
        .iter()
        .filter(|o| fits(o))
        .filter(|o| {
            [Side::Right, Side::Left].iter().any(|&side| {
                [false, true].iter().any(|&torso| {
                    grasper
                        .request_with(scene, o.id, side, torso, GoalChoice::Natural, &q)
                        .is_ok_and(|a| !a.ranked_goals(1).is_empty())
                })
            })
        })
        .map(|o| o.id)
        .collect())
}

/// Runs the benchmark: per scene (generated, with the standard bin) a fresh system and a tidy;
/// `progress` gets each scene's run.
pub fn bench_tidy(
    system: &System,
    config_dir: &Path,
    o: &BenchOptions,
    mut progress: impl FnMut(&TidyRun),
) -> Result<TidyBenchReport, LifecycleError> {
    let input = |e: String| LifecycleError::Input(InputError(e));
    if o.scenes == 0 || o.objects == 0 || o.objects > 30 {
        return Err(input("--scenes must be at least 1, --objects 1..=30".into()));
    }
    if running_supervisor(system).is_some() {
        return Err(input(format!(
            "a system runs for prefix '{}': the benchmark starts its own per scene; `homearm down` first",
            system.config.ipc.prefix
        )));
    }
    let robot = homearm_urdf::Robot::from_settings(&config_dir.join("robot.toml"))
        .map_err(|e| input(e.to_string()))?;
    let options =
        homearm_grasp_ik::settings::load(&config_dir.join("grasp.toml")).map_err(|e| input(e.to_string()))?;
    let grasper =
        Grasper::new(robot, options, &homearm_urdf::cache_dir()).map_err(|e| input(e.to_string()))?;
    std::fs::create_dir_all(&system.state_dir)
        .map_err(|e| LifecycleError::Failed(format!("{}: {e}", system.state_dir.display())))?;
    let scene_file = system.state_dir.join("bench-tidy-scene.toml");
    let mut runs = Vec::new();
    let mut tidy_s = 0.0;
    let mut in_bin_total = 0;
    for i in 0..o.scenes {
        let seed = o.seed.wrapping_add(i as u64);
        let scene = homearm_scene::generate(seed, o.objects)
            .and_then(homearm_scene::with_bin)
            .map_err(|e| input(e.to_string()))?;
        let graspable = graspable(&grasper, &scene).map_err(|e| input(e.0))?;
        homearm_supervisor::os::write_atomic(&scene_file, scene.to_toml().as_bytes())
            .map_err(|e| LifecycleError::Failed(format!("{}: {e}", scene_file.display())))?;
        let sys = crate::system::with_scene(system, &scene_file).map_err(LifecycleError::Input)?;
        let t = TidyOptions {
            bin: scene.bins().remove(0),
            relay_on: scene.tops().into_iter().next(),
            deadline: o.deadline,
        };
        up_detached(&sys, Duration::from_secs(30))?;
        let r = tidy(&sys, config_dir, &t, |_| {});
        down(&sys, Duration::from_secs(10))?;
        let r = r.map_err(|e| LifecycleError::Failed(e.to_string()))?;
        // Reachable only once the clutter in front of it went: graspable too, by proof.
        let mut graspable = graspable;
        for id in &r.in_bin {
            if !graspable.contains(id) {
                graspable.push(*id);
            }
        }
        graspable.sort_unstable();
        tidy_s += r.duration_s;
        in_bin_total += r.in_bin.len();
        let run = TidyRun {
            scene_seed: seed,
            objects: scene.objects.len(),
            graspable,
            in_bin: r.in_bin,
            knocked_over: r.knocked_over,
            collision_faults: r.collision_faults,
            picks: r.picks.len(),
            stopped: r.stopped,
            duration_s: r.duration_s,
            outcomes: r.picks.iter().map(|p| p.outcome.name()).collect(),
            details: r.picks.iter().map(pick_detail).collect(),
        };
        progress(&run);
        runs.push(run);
    }
    Ok(summary(o, runs, tidy_s, in_bin_total))
}

/// A pick as a bench run lists it: "target N, ARM[+waist]: detail".
fn pick_detail(p: &PickReport) -> String {
    format!(
        "target {}, {}{}: {}",
        p.target_true_id.unwrap_or(0),
        homearm_pick::arm_name(p.arm),
        if p.torso { "+waist" } else { "" },
        p.detail
    )
}

fn summary(o: &BenchOptions, runs: Vec<TidyRun>, tidy_s: f64, in_bin_total: usize) -> TidyBenchReport {
    let graspable: usize = runs.iter().map(|r| r.graspable.len()).sum();
    let binned: usize = runs
        .iter()
        .map(|r| r.graspable.iter().filter(|id| r.in_bin.contains(id)).count())
        .sum();
    TidyBenchReport {
        scenes: o.scenes,
        seed: o.seed,
        objects: runs.iter().map(|r| r.objects).sum(),
        graspable,
        success_rate: (graspable > 0).then(|| binned as f64 / graspable as f64),
        objects_per_minute: in_bin_total as f64 / (tidy_s / 60.0).max(1e-9),
        collisions: runs.iter().map(|r| r.collision_faults).sum(),
        knocked_over: runs.iter().map(|r| r.knocked_over.len()).sum(),
        runs,
    }
}
