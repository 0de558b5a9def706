//! One planning request end to end: check the start and goals, run the chosen planner over the
//! ranked goals while time remains, time-parameterise, validate densely. Outcomes are values.

use std::collections::BTreeSet;
use std::time::Instant;

use homearm_collision::checker::Workspace;
use homearm_collision::{CollisionChecker, CollisionWorld};
use homearm_ipc_types::plan::PlanOutcome;
use homearm_scene::{BoxShape, PlacedObject, Scene};
use homearm_urdf::{AllowedCollisionMatrix, Robot};
use nalgebra::Vector3;

use crate::birrt::{self, BiRrtOutcome, Validity};
use crate::profile::{Profile, timed};
use crate::settings::PlannerSettings;
use crate::subproblem::Subproblem;
use crate::termination::{Stop, Termination};
use crate::timing::{self, Checks, Timed};
use crate::trajopt::{CartesianTerm, TrajOpt, TrajOptProblem, TrajOptStatus};
use crate::validity::Required;

/// An unseen column the arm stands in is halved until clear; one lower than twice this is
/// dropped.
const MIN_UNSEEN_HALF_HEIGHT_M: f64 = 0.01;

/// What a planning attempt ended with (the wire's `PlanOutcome`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    Success,
    NoIkSolution,
    StartInCollision,
    GoalInCollision,
    Infeasible,
    Timeout,
    Cancelled,
}

impl Outcome {
    pub const ALL: [Outcome; 7] = [
        Outcome::Success,
        Outcome::NoIkSolution,
        Outcome::StartInCollision,
        Outcome::GoalInCollision,
        Outcome::Infeasible,
        Outcome::Timeout,
        Outcome::Cancelled,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Outcome::Success => "Success",
            Outcome::NoIkSolution => "NoIkSolution",
            Outcome::StartInCollision => "StartInCollision",
            Outcome::GoalInCollision => "GoalInCollision",
            Outcome::Infeasible => "Infeasible",
            Outcome::Timeout => "Timeout",
            Outcome::Cancelled => "Cancelled",
        }
    }

    /// What the outcome means, for messages that have no planner detail (results over the wire).
    pub fn describe(self) -> &'static str {
        match self {
            Outcome::Success => "a validated trajectory",
            Outcome::NoIkSolution => "no goal configuration was given",
            Outcome::StartInCollision => "the start is in collision or outside the joint limits",
            Outcome::GoalInCollision => {
                "every goal is in collision or outside the joint limits in the planner's world"
            }
            Outcome::Infeasible => "no collision-free trajectory was found to any goal",
            Outcome::Timeout => "the deadline passed",
            Outcome::Cancelled => "cancelled",
        }
    }

    /// The wire outcome this is.
    pub fn wire(self) -> PlanOutcome {
        match self {
            Outcome::Success => PlanOutcome::Success,
            Outcome::NoIkSolution => PlanOutcome::NoIkSolution,
            Outcome::StartInCollision => PlanOutcome::StartInCollision,
            Outcome::GoalInCollision => PlanOutcome::GoalInCollision,
            Outcome::Infeasible => PlanOutcome::Infeasible,
            Outcome::Timeout => PlanOutcome::Timeout,
            Outcome::Cancelled => PlanOutcome::Cancelled,
        }
    }

    /// The wire code (`homearm_ipc_types::plan::PlanOutcome`).
    pub fn code(self) -> u32 {
        self.wire() as u32
    }

    /// The outcome of a wire code, if the code is one.
    pub fn from_code(code: u32) -> Option<Self> {
        Self::ALL.into_iter().find(|o| o.code() == code)
    }
}

#[cfg(test)]
mod outcome_tests {
    use super::*;

    #[test]
    fn wire_codes_name_the_same_outcomes_both_ways() {
        assert_eq!(
            Outcome::ALL.len() as u32,
            PlanOutcome::MAX + 1,
            "one outcome per wire code"
        );
        for o in Outcome::ALL {
            assert_eq!(Outcome::from_code(o.code()), Some(o));
            assert_eq!(format!("{:?}", o.wire()), o.name(), "the same name on both sides");
        }
        assert_eq!(Outcome::from_code(PlanOutcome::MAX + 1), None);
    }
}

/// What an infeasible optimization's detail says of its failed subproblems (nothing if none).
fn qp_failure_note(failures: &[crate::trajopt::QpFailure]) -> String {
    match failures.last() {
        None => String::new(),
        Some(last) => format!(" ({} QPs without a step, the last: {last:?})", failures.len()),
    }
}

impl From<Stop> for Outcome {
    fn from(s: Stop) -> Self {
        match s {
            Stop::Timeout => Outcome::Timeout,
            Stop::Cancelled => Outcome::Cancelled,
        }
    }
}

/// Which planner runs.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Method {
    /// TrajOpt from the named seed of the settings.
    TrajOpt {
        seed: String,
    },
    BiRrt,
}

impl Method {
    pub fn planner_name(&self) -> &'static str {
        match self {
            Method::TrajOpt { .. } => "trajopt",
            Method::BiRrt => "birrt",
        }
    }
    /// The `homearm-planner --seed` name: the TrajOpt seed's, or `birrt`.
    pub fn seed_name(&self) -> &str {
        match self {
            Method::TrajOpt { seed } => seed,
            Method::BiRrt => "birrt",
        }
    }

    /// The method a `--seed` name runs (the inverse of [`Method::seed_name`]).
    pub fn from_seed_name(name: &str) -> Self {
        match name {
            "birrt" => Method::BiRrt,
            seed => Method::TrajOpt {
                seed: seed.to_string(),
            },
        }
    }
}

/// The result of one planner on one request.
#[derive(Debug, Clone)]
pub struct Plan {
    pub outcome: Outcome,
    pub method: Method,
    /// QPs (TrajOpt) or tree nodes (BiRRT) used.
    pub iterations: usize,
    /// Index into the request's goals of the goal reached.
    pub goal_index: Option<usize>,
    pub trajectory: Option<Timed>,
    pub checks: Option<Checks>,
    pub plan_ms: f64,
    /// Where the time went.
    pub profile: Profile,
    /// What went wrong, for outcomes other than Success.
    pub detail: String,
}

impl Plan {
    /// No result yet: Infeasible, nothing planned.
    pub fn empty(method: &Method) -> Self {
        Self {
            outcome: Outcome::Infeasible,
            method: method.clone(),
            iterations: 0,
            goal_index: None,
            trajectory: None,
            checks: None,
            plan_ms: 0.0,
            profile: Profile::default(),
            detail: String::new(),
        }
    }
}

/// A pre-loaded planner: the group, its collision checker and the settings.
pub struct Planner {
    pub checker: CollisionChecker,
    pub settings: PlannerSettings,
    pub group: String,
    pub joint_names: Vec<String>,
    pub nominal: Vec<f64>,
    pub weights: Vec<f64>,
    /// Scaled joint velocity limits, rad/s.
    pub vmax: Vec<f64>,
    pub ee_link: usize,
    /// Via configuration of each seed (None: the straight line).
    seeds: Vec<(String, Option<Vec<f64>>)>,
    /// When `Some`, TrajOpt's subproblems are kept here (see [`Planner::record_subproblems`]).
    subproblems: std::sync::Mutex<Option<Vec<Subproblem>>>,
}

/// Why a planner or a pool member could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum PlannerError {
    /// The robot model, its groups or named configurations.
    #[error(transparent)]
    Model(#[from] homearm_urdf::ModelError),
    /// The collision world (a barrier of the settings).
    #[error(transparent)]
    World(#[from] homearm_collision::world::WorldError),
    /// A TrajOpt seed of the settings does not fit the group.
    #[error("seed '{seed}': {why}")]
    Seed { seed: String, why: String },
    /// A pool member asked to run a seed the settings do not have.
    #[error("--seed '{given}': accepted birrt, {accepted}")]
    UnknownSeed { given: String, accepted: String },
    /// A held object that cannot be planned with.
    #[error(transparent)]
    Held(#[from] homearm_collision::held::HeldError),
}

impl Planner {
    /// A planner for `group` of `robot` in `world` (the barrier walls of the settings added), the
    /// rest of the robot at `q_base` (model variables).
    pub fn new(
        robot: &Robot,
        acm: &AllowedCollisionMatrix,
        group: &str,
        mut world: CollisionWorld,
        q_base: &[f64],
        settings: PlannerSettings,
    ) -> Result<Self, PlannerError> {
        let chain = robot.group(group)?;
        world.add_barriers(&settings.barriers)?;
        let nominal = robot
            .named_config(group, "natural")
            .map(|q| q.to_vec())
            .unwrap_or_else(|_| chain.limits.iter().map(|l| (l.lower + l.upper) / 2.0).collect());
        let weights = homearm_urdf::joint_weights(&robot.model, chain);
        let vmax = chain
            .joints
            .iter()
            .map(|&j| robot.model.joints[j].limits.velocity * settings.timing.velocity_scale)
            .collect();
        let mut seeds = Vec::new();
        for s in &settings.seeds {
            let via = match (&s.via, &s.via_q) {
                (Some(name), _) => Some(
                    robot
                        .named_config(group, name)
                        .map_err(|e| PlannerError::Seed {
                            seed: s.name.clone(),
                            why: e.to_string(),
                        })?
                        .to_vec(),
                ),
                // An arm's via_q for a group with the waist before the arm: the waist as in the
                // group's natural configuration.
                (None, Some(q)) if q.len() < chain.dof() && chain.dof() - q.len() <= nominal.len() => {
                    let lead = chain.dof() - q.len();
                    Some(nominal[..lead].iter().chain(q).copied().collect())
                }
                (None, Some(q)) if q.len() != chain.dof() => {
                    return Err(PlannerError::Seed {
                        seed: s.name.clone(),
                        why: format!(
                            "via_q has {} values; group {group} has {} joints",
                            q.len(),
                            chain.dof()
                        ),
                    });
                }
                (None, q) => q.clone(),
            };
            seeds.push((s.name.clone(), via));
        }
        Ok(Self {
            checker: CollisionChecker::new(&robot.model, acm, chain, world, q_base),
            group: group.to_string(),
            joint_names: chain.joint_names.clone(),
            nominal,
            weights,
            vmax,
            ee_link: chain.tip,
            seeds,
            subproblems: std::sync::Mutex::new(None),
            settings,
        })
    }

    /// Plans in `world` from now on (the settings' barrier walls added).
    pub fn set_world(&mut self, mut world: CollisionWorld) -> Result<(), PlannerError> {
        world.add_barriers(&self.settings.barriers)?;
        self.checker.world = world;
        Ok(())
    }

    /// Holds the joints outside the group at `q_base` (model variables) from now on.
    pub fn set_base(&mut self, q_base: &[f64]) {
        self.checker.set_base(q_base);
    }

    /// Where link `name` is with the group at `q` (the rest of the robot as last set); `None`
    /// for a link the model lacks or a `q` of the wrong length.
    pub fn link_pose_at(&self, q: &[f64], name: &str) -> Option<homearm_urdf::Pose> {
        let link = self.checker.model.link_index(name)?;
        if q.len() != self.checker.chain.dof() {
            return None;
        }
        let mut ws = self.checker.workspace();
        self.checker.set_configuration(q, &mut ws);
        Some(ws.poses[link])
    }

    /// `grown` (a perceived scene whose cut objects were assumed taller than `seen` shows them,
    /// and the tables' unseen parts occupied) as far as the group at `start` and at each of
    /// `goals` leaves it: each grown object the arm lies in taken at its seen size, each unseen
    /// column it lies in lowered until it is clear (dropped when even a low one is not): where
    /// the arm is, or must go, the assumed unseen top is not. Uses the rest of the robot as last
    /// set.
    pub fn ungrow_around(&mut self, start: &[f64], goals: &[Vec<f64>], grown: &Scene, seen: &Scene) -> Scene {
        let mut out = grown.clone();
        let dof = self.checker.chain.dof();
        if start.len() != dof {
            return out;
        }
        let alone = |objects: Vec<PlacedObject>, unseen: Vec<(String, BoxShape)>| Scene {
            boxes: Vec::new(),
            objects,
            unseen,
            ..grown.clone()
        };
        for o in out.objects.iter_mut() {
            let Some(small) = seen
                .objects
                .iter()
                .find(|s| s.id == o.id && s.dimensions != o.dimensions)
            else {
                continue;
            };
            if !self
                .touched(start, &alone(vec![o.clone()], Vec::new()))
                .is_empty()
            {
                *o = small.clone();
            }
        }
        let states: Vec<&[f64]> = std::iter::once(start)
            .chain(goals.iter().map(|g| g.as_slice()).filter(|g| g.len() == dof))
            .collect();
        // Each round lowers a column at least once; a column is lowered at most a few times
        // before it is dropped.
        loop {
            let columns = alone(Vec::new(), std::mem::take(&mut out.unseen));
            let hit: BTreeSet<usize> = states.iter().flat_map(|q| self.touched(q, &columns)).collect();
            out.unseen = columns.unseen;
            if hit.is_empty() {
                return out;
            }
            for &i in &hit {
                let b = &mut out.unseen[i].1;
                b.half_extents.z /= 2.0;
                b.base_from_box.translation.vector -=
                    b.base_from_box.rotation * Vector3::z() * b.half_extents.z;
            }
            out.unseen
                .retain(|(_, b)| b.half_extents.z >= MIN_UNSEEN_HALF_HEIGHT_M);
        }
    }

    /// The obstacles of `scene` (by index in its collision world) that the group at `q` touches
    /// at the validation clearance. Uses the rest of the robot as last set.
    pub(crate) fn touched(&mut self, q: &[f64], scene: &Scene) -> BTreeSet<usize> {
        let mut ws = self.checker.workspace();
        self.checker.set_configuration(q, &mut ws);
        let world = std::mem::replace(&mut self.checker.world, CollisionWorld::from_scene(scene, None));
        let mut contacts = Vec::new();
        self.checker
            .contacts(&ws, self.settings.validation.clearance_m, &mut contacts);
        self.checker.world = world;
        contacts
            .iter()
            .filter_map(|c| match c.other {
                homearm_collision::Other::Obstacle(i) => Some(i),
                homearm_collision::Other::Link(_) => None,
            })
            .collect()
    }

    /// Names of the seeds, in settings order.
    pub fn seed_names(&self) -> Vec<String> {
        self.seeds.iter().map(|(n, _)| n.clone()).collect()
    }

    fn state_problem(&self, q: &[f64], what: &str, ws: &mut Workspace) -> Option<String> {
        let c = &self.checker.chain;
        if q.len() != c.dof() {
            return Some(format!(
                "{what} has {} values; the group has {} joints",
                q.len(),
                c.dof()
            ));
        }
        if let Some(k) = q.iter().position(|v| !v.is_finite()) {
            return Some(format!("{what}: {} is not a finite number", c.joint_names[k]));
        }
        for (k, l) in c.limits.iter().enumerate() {
            if q[k] < l.lower - 1e-9 || q[k] > l.upper + 1e-9 {
                return Some(format!(
                    "{what}: {} = {:.4} rad is outside its limits [{:.4}, {:.4}]",
                    c.joint_names[k], q[k], l.lower, l.upper
                ));
            }
        }
        self.checker.set_configuration(q, ws);
        let d = self
            .checker
            .clearance(ws, 0.1, self.settings.validation.clearance_m);
        (d < self.settings.validation.clearance_m)
            .then(|| format!("{what} is in collision (clearance {d:.4} m)"))
    }

    /// Plans from `start` to the first reachable of the ranked `goals`.
    pub fn plan(&self, start: &[f64], goals: &[Vec<f64>], method: &Method, term: &Termination) -> Plan {
        let t0 = Instant::now();
        let mut plan = Plan::empty(method);
        let done = |mut p: Plan, outcome: Outcome, detail: String| {
            p.outcome = outcome;
            p.detail = detail;
            p.plan_ms = t0.elapsed().as_secs_f64() * 1e3;
            p
        };
        let mut ws = self.checker.workspace();
        if let Some(why) = self.state_problem(start, "the start", &mut ws) {
            return done(plan, Outcome::StartInCollision, why);
        }
        if goals.is_empty() {
            return done(plan, Outcome::NoIkSolution, "no goal configurations".into());
        }
        let mut valid_goals = Vec::new();
        let mut goal_problems = Vec::new();
        for (i, g) in goals.iter().enumerate() {
            match self.state_problem(g, &format!("goal {i}"), &mut ws) {
                None => valid_goals.push((i, g.clone())),
                Some(why) => goal_problems.push(why),
            }
        }
        if valid_goals.is_empty() {
            return done(plan, Outcome::GoalInCollision, goal_problems.join("; "));
        }
        let result = match method {
            Method::TrajOpt { seed } => self.run_trajopt(seed, start, &valid_goals, term, &mut plan),
            Method::BiRrt => self.run_birrt(start, &valid_goals, term, &mut plan),
        };
        match result {
            Ok(()) => done(plan, Outcome::Success, String::new()),
            Err((o, why)) => done(plan, o, why),
        }
    }

    /// The joint speed limits and timing settings for `path`: the planner's own, unless the
    /// group holds an object of some mass ([`homearm_collision::held::HELD_LINK`]). Then each
    /// joint's speed falls along the joints' torque-speed line by the share of its torque limit
    /// the object's weight takes at most along the path (a payload at the full limit leaves
    /// [`homearm_urdf::FULL_LOAD_SPEED_SHARE`] of the speed), and the acceleration limit by the
    /// least such factor: what the arm follows unloaded it follows as well loaded.
    pub fn loaded_limits(&self, path: &[Vec<f64>]) -> (Vec<f64>, crate::settings::TimingSettings) {
        let m = &self.checker.model;
        let limits = self.settings.timing;
        let Some(link) = m
            .link_index(homearm_collision::held::HELD_LINK)
            .filter(|&l| m.links[l].mass > 0.0)
        else {
            return (self.vmax.clone(), limits);
        };
        let weight = nalgebra::Vector3::new(0.0, 0.0, -9.81) * m.links[link].mass;
        let joints = &self.checker.chain.joints;
        let mut share = vec![0.0f64; joints.len()];
        let mut ws = self.checker.workspace();
        for q in path {
            self.checker.set_configuration(q, &mut ws);
            let at = ws.poses[link].translation.vector;
            let tau = m.point_load_torques(&ws.poses, link, &at, &weight);
            for (k, &j) in joints.iter().enumerate() {
                let (Some(v), effort) = (m.joints[j].variable, m.joints[j].limits.effort) else {
                    continue;
                };
                if effort > 0.0 {
                    share[k] = share[k].max(tau[v].abs() / effort);
                }
            }
        }
        let floor = homearm_urdf::FULL_LOAD_SPEED_SHARE;
        let factor: Vec<f64> = share
            .iter()
            .map(|s| (1.0 - (1.0 - floor) * s).clamp(floor, 1.0))
            .collect();
        let vmax = self.vmax.iter().zip(&factor).map(|(v, f)| v * f).collect();
        let least = factor.iter().copied().fold(1.0, f64::min);
        (
            vmax,
            crate::settings::TimingSettings {
                accel_limit: limits.accel_limit * least,
                ..limits
            },
        )
    }

    /// Time-parameterises and validates a path; the plan on success.
    fn finish_path(&self, path: &[Vec<f64>], goal_index: usize, plan: &mut Plan) -> Result<(), String> {
        const BUDGET: usize = homearm_ipc_types::command::MAX_TRAJ_POINTS;
        let s = &self.settings;
        let (vmax, limits) = self.loaded_limits(path);
        let prof = &mut plan.profile;
        let mut check = |tr: &Timed| {
            timed(&mut prof.validate_ms, || {
                timing::validate(&self.checker, tr, &vmax, &limits, &s.validation)
            })
        };
        let mut tr = timed(&mut prof.timing_ms, || {
            timing::parameterize(path, &vmax, &limits, BUDGET)
        });
        let mut checks = check(&tr);
        if !checks.valid && path.len() > 2 {
            // The rounded corners touched something: stop at the corners instead (exactly the
            // path that was checked), if the point budget allows.
            let stops = timed(&mut prof.timing_ms, || {
                timing::parameterize_with_stops(path, &vmax, &limits, BUDGET)
            });
            if stops.t.len() <= BUDGET {
                let c = check(&stops);
                if c.valid {
                    (tr, checks) = (stops, c);
                }
            }
        }
        if !checks.valid {
            return Err(checks.failure.clone().unwrap_or_default());
        }
        plan.goal_index = Some(goal_index);
        plan.trajectory = Some(tr);
        plan.checks = Some(checks);
        Ok(())
    }

    fn seed_path(&self, seed: &str, start: &[f64], goal: &[f64]) -> Result<Vec<Vec<f64>>, String> {
        let via = self.seed_via(seed)?;
        Ok(self.via_path(start, via.as_deref(), goal))
    }

    /// Adds (or replaces) a seed through `via` (None: straight) beside the settings' ones, for
    /// `Method::TrajOpt { seed: name }` (`homearm seeds learn` tries candidates so).
    pub fn add_seed(&mut self, name: &str, via: Option<Vec<f64>>) {
        self.seeds.retain(|(n, _)| n != name);
        self.seeds.push((name.to_string(), via));
    }

    /// The waypoint a seed of the settings passes through (None: the straight seed).
    pub fn seed_via(&self, seed: &str) -> Result<Option<Vec<f64>>, String> {
        Ok(self
            .seeds
            .iter()
            .find(|(n, _)| n == seed)
            .ok_or_else(|| {
                format!(
                    "seed '{seed}' is not in the planner settings ({:?})",
                    self.seed_names()
                )
            })?
            .1
            .clone())
    }

    /// TrajOpt's seed trajectory from `start` to `goal`: the straight line in joint space
    /// (`via` None), or through `via` at the middle waypoint; `[trajopt] waypoints` of them.
    pub fn via_path(&self, start: &[f64], via: Option<&[f64]>, goal: &[f64]) -> Vec<Vec<f64>> {
        let t_count = self.settings.trajopt.waypoints;
        let lerp = |a: &[f64], b: &[f64], f: f64| -> Vec<f64> {
            a.iter().zip(b).map(|(x, y)| x + (y - x) * f).collect()
        };
        match via {
            None => (0..t_count)
                .map(|t| lerp(start, goal, t as f64 / (t_count - 1) as f64))
                .collect(),
            Some(w) => {
                let mid = (t_count - 1) / 2;
                (0..t_count)
                    .map(|t| {
                        if t <= mid {
                            lerp(start, w, t as f64 / mid as f64)
                        } else {
                            lerp(w, goal, (t - mid) as f64 / (t_count - 1 - mid) as f64)
                        }
                    })
                    .collect()
            }
        }
    }

    /// From now on keeps every TrajOpt subproblem formulated (`on`), or stops (and drops them).
    pub fn record_subproblems(&self, on: bool) {
        *self.subproblems.lock().expect("not poisoned") = on.then(Vec::new);
    }

    /// The subproblems kept since the last call (none unless recording).
    pub fn take_subproblems(&self) -> Vec<Subproblem> {
        self.subproblems
            .lock()
            .expect("not poisoned")
            .as_mut()
            .map(std::mem::take)
            .unwrap_or_default()
    }

    fn run_trajopt(
        &self,
        seed: &str,
        start: &[f64],
        goals: &[(usize, Vec<f64>)],
        term: &Termination,
        plan: &mut Plan,
    ) -> Result<(), (Outcome, String)> {
        let mut opt = self.trajopt();
        let r = self.trajopt_to_goals(&mut opt, seed, start, goals, term, plan);
        self.absorb(opt, plan);
        r
    }

    /// An optimizer on this planner's checker, keeping its subproblems while recording.
    fn trajopt(&self) -> TrajOpt<'_> {
        let mut opt = TrajOpt::new(&self.checker, self.settings.trajopt);
        let recording = self.subproblems.lock().expect("not poisoned").is_some();
        opt.recorded = recording.then(Vec::new);
        opt
    }

    /// What `opt` measured into `plan`'s profile, what it kept into the recording.
    fn absorb(&self, opt: TrajOpt, plan: &mut Plan) {
        plan.profile.add(&opt.profile);
        if let (Some(kept), Some(log)) = (
            opt.recorded,
            self.subproblems.lock().expect("not poisoned").as_mut(),
        ) {
            log.extend(kept);
        }
    }

    /// TrajOpt to each goal in turn until one plan validates.
    fn trajopt_to_goals(
        &self,
        opt: &mut TrajOpt,
        seed: &str,
        start: &[f64],
        goals: &[(usize, Vec<f64>)],
        term: &Termination,
        plan: &mut Plan,
    ) -> Result<(), (Outcome, String)> {
        let mut why = Vec::new();
        for (gi, goal) in goals {
            let mut problem = TrajOptProblem {
                seed: self
                    .seed_path(seed, start, goal)
                    .map_err(|e| (Outcome::Infeasible, e))?,
                nominal: self.nominal.clone(),
                weights: self.weights.clone(),
                cartesian: Vec::new(),
                ee_link: self.ee_link,
                goal_position: None,
            };
            opt.swept_refinement = 1.0;
            // A dense-validation failure refines the swept samples and continues from there.
            for _attempt in 0..3 {
                let r = opt.optimize(&problem, term);
                plan.iterations += r.iterations;
                match r.status {
                    TrajOptStatus::Stopped(s) => return Err((s.into(), format!("stopped at goal {gi}"))),
                    TrajOptStatus::Infeasible => {
                        why.push(format!(
                            "goal {gi}: constraints violated by {:.4} m after {} QPs{}",
                            r.violation,
                            r.iterations,
                            qp_failure_note(&r.qp_failures)
                        ));
                        break;
                    }
                    TrajOptStatus::Converged => match self.finish_path(&r.waypoints, *gi, plan) {
                        Ok(()) => return Ok(()),
                        Err(e) => {
                            why.push(format!("goal {gi}: dense validation: {e}"));
                            opt.swept_refinement *= 2.0;
                            problem.seed = r.waypoints;
                        }
                    },
                }
            }
            if let Some(s) = term.check() {
                return Err((s.into(), why.join("; ")));
            }
        }
        Err((Outcome::Infeasible, why.join("; ")))
    }

    /// Plans from `start` until the end effector's origin is within `tolerance_m` (per axis) of
    /// `target` (base frame): TrajOpt with a free last waypoint, the goal a Cartesian
    /// constraint; the natural configuration a cost, and `orientation` (base from tool), if
    /// given, a Cartesian cost on the last waypoint (`frame_cost`); seeded from `seed`'s path to
    /// the natural configuration. No grasp heuristic, no IK.
    pub fn plan_to_position(
        &self,
        start: &[f64],
        target: &nalgebra::Vector3<f64>,
        tolerance_m: f64,
        orientation: Option<&nalgebra::Rotation3<f64>>,
        method: &Method,
        term: &Termination,
    ) -> Plan {
        let t0 = Instant::now();
        let mut plan = Plan::empty(method);
        let outcome = (|| -> Result<(), (Outcome, String)> {
            let mut ws = self.checker.workspace();
            if let Some(why) = self.state_problem(start, "the start", &mut ws) {
                return Err((Outcome::StartInCollision, why));
            }
            let Method::TrajOpt { seed } = method else {
                return Err((Outcome::Infeasible, "a position goal needs TrajOpt".into()));
            };
            let problem = TrajOptProblem {
                seed: self
                    .seed_path(seed, start, &self.nominal)
                    .map_err(|e| (Outcome::Infeasible, e))?,
                nominal: self.nominal.clone(),
                weights: self.weights.clone(),
                cartesian: orientation
                    .map(|r| {
                        CartesianTerm::frame_orientation(
                            self.settings.trajopt.waypoints - 1,
                            self.ee_link,
                            r,
                            self.settings.trajopt.frame_cost,
                        )
                        .to_vec()
                    })
                    .unwrap_or_default(),
                ee_link: self.ee_link,
                goal_position: Some(crate::trajopt::GoalPosition {
                    target: *target,
                    tolerance_m,
                }),
            };
            let mut opt = self.trajopt();
            let r = opt.optimize(&problem, term);
            self.absorb(opt, &mut plan);
            plan.iterations = r.iterations;
            match r.status {
                TrajOptStatus::Stopped(s) => Err((s.into(), "stopped".into())),
                TrajOptStatus::Infeasible => Err((
                    Outcome::Infeasible,
                    format!(
                        "constraints violated by {:.4} m after {} QPs{}",
                        r.violation,
                        r.iterations,
                        qp_failure_note(&r.qp_failures)
                    ),
                )),
                TrajOptStatus::Converged => self
                    .finish_path(&r.waypoints, 0, &mut plan)
                    .map_err(|e| (Outcome::Infeasible, format!("dense validation: {e}"))),
            }
        })();
        match outcome {
            Ok(()) => plan.outcome = Outcome::Success,
            Err((o, why)) => {
                plan.outcome = o;
                plan.detail = why;
            }
        }
        plan.plan_ms = t0.elapsed().as_secs_f64() * 1e3;
        plan
    }

    fn run_birrt(
        &self,
        start: &[f64],
        goals: &[(usize, Vec<f64>)],
        term: &Termination,
        plan: &mut Plan,
    ) -> Result<(), (Outcome, String)> {
        let s = &self.settings;
        let clearance = s.birrt.clearance_m.max(s.validation.clearance_m);
        // Between the robot's own links, the optimizer's self margin: one notion of valid.
        let margin = Required {
            world_m: clearance,
            self_m: s.trajopt.self_margin_m.max(s.validation.clearance_m),
        };
        let mut v = Validity::new(&self.checker, margin, s.birrt.edge_resolution_rad);
        // Near a start or goal closer than that, states keep what the end keeps.
        let ends: Vec<&[f64]> = goals.iter().map(|(_, g)| g.as_slice()).collect();
        v.set_ends(start, &ends);
        let r = timed(&mut plan.profile.search_ms, || {
            birrt::plan(&mut v, start, goals, &s.birrt, term)
        });
        plan.iterations = v.checked;
        match r {
            BiRrtOutcome::Found { path, goal_index } => self
                .finish_path(&path, goal_index, plan)
                .map_err(|e| (Outcome::Infeasible, format!("dense validation: {e}"))),
            BiRrtOutcome::Exhausted => Err((
                Outcome::Infeasible,
                format!("{} tree nodes without a connection", s.birrt.max_nodes),
            )),
            BiRrtOutcome::Stopped(st) => Err((st.into(), "stopped while growing the trees".into())),
        }
    }
}
