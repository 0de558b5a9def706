//! The pick's steps, in order. Every wait is for the next input of some kinds (see
//! [`crate::io`]); times are the inputs' receive times, so a recorded trace of the inputs replays
//! the same decisions.

use std::collections::BTreeMap;
use std::future::Future;
use std::path::Path;
use std::pin::Pin;
use std::task::{Context, Poll, Waker};

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use homearm_grasp_ik::ik::{IkOptions, IkSolver};
use homearm_ipc_types::Payload;
use homearm_ipc_types::command::{Group, HandCommand, HandMode, JointTrajectory, MAX_TRAJ_POINTS};
use homearm_ipc_types::grasp::{GoalChoice, GraspRequest, GraspStatus, IkGoals, MAX_IK_GOALS, TargetKind};
use homearm_ipc_types::perception::{ObjectEstimate, SceneEstimate, SceneStatus};
use homearm_ipc_types::plan::{HeldObject, LATEST_SCENE, PlanRequest, PlannerKind};
use homearm_ipc_types::sim::{Arm, ExecutionState, GroundTruth, HandRange};
use homearm_perception::cloud::rigid_pose;
use homearm_planner::pool::{PoolAsk, RaceTally};
use homearm_planner::settings::PlannerSettings;
use homearm_planner::timing::{Timed, parameterize};
use homearm_planner::{Method, Outcome};
use homearm_urdf::Robot;

use crate::io::{Command, Event, Input, Io, Kind, Wants};
use crate::report::{ModelError, PickOutcome, PickReport, TargetChoice, arm_group, arm_name, select_targets};

mod place;
pub(crate) use place::{footprint_radius, inside_bin};

/// Finger closure of the open hand (the sim's fully splayed), rad.
const OPEN_RAD: f64 = homearm_sim::FINGER_OPEN;
/// Lift height, metres.
pub const LIFT_M: f64 = 0.10;
/// A pick succeeds when the object rose by at least this share of the lift.
const LIFTED_SHARE: f64 = 0.8;
/// Approach steps at most, and when the palm reading is close enough, metres.
const APPROACH_STEPS: usize = 3;
const APPROACH_TOL_M: f64 = 0.004;
/// Cartesian moves (approach, lift) are solved in steps of this, metres.
const CARTESIAN_STEP_M: f64 = 0.01;
/// Turns about the vertical a lift step may add (first none), and the lift's largest turn, rad.
const YAW_STEPS_RAD: [f64; 5] = [0.0, 0.05, -0.05, 0.1, -0.1];
const MAX_YAW_RAD: f64 = 0.8;
/// Share of the planner's joint speeds used for the ready, approach and lift moves.
const SLOW: f64 = 0.4;
/// Grasps tried (approach angles) before GraspMissed, and how far the hand backs off between.
const GRASP_ATTEMPTS: usize = 2;
const RETREAT_M: f64 = 0.06;
/// Candidate objects tried for a reachable grasp.
const MAX_CANDIDATES: usize = 5;
/// Slack on "steeper than the first tilted try", degrees (the grasp pose's rotation round trip).
const STEEP_TOL_DEG: f64 = 0.5;
/// Time allowed for messages that should come at once (a grasp answer, a fresh estimate), ns.
const ANSWER_WAIT_NS: u64 = 5_000_000_000;
/// The stage name while the arm goes to ready (not one of [`crate::STAGES`]: not timed).
pub const READY_STAGE: &str = "ready";
/// A joint state at most this old says the sim is running (it publishes at 1 kHz), ns.
const FRESH_JOINTS_NS: u64 = 5_000_000;
/// Time allowed for the hand to open or close, ns, and how often an open command is repeated.
const HAND_WAIT_NS: u64 = 3_000_000_000;
const HAND_REPEAT_NS: u64 = 500_000_000;
/// Time allowed beyond the deadline for plan results and the race report, ns.
const RACE_GRACE_NS: u64 = 2_000_000_000;
/// The arm is at ready within this per joint, rad.
const READY_TOL_RAD: f64 = 0.02;
/// The arm counts as hanging (and goes to ready straight) within this per joint, rad: the
/// straight move from that close to hang passes where the one from hang does.
const HANG_TOL_RAD: f64 = 0.1;
/// How long the pick waits for a ground truth it can do without (at its start and end; the
/// sim publishes one every 100 ms), ns.
const TRUTH_WAIT_NS: u64 = 300_000_000;

/// The models a pick plans and moves with (loaded once, shared by every pick).
#[derive(Debug, Clone)]
pub struct PickModel {
    pub robot: Robot,
    pub settings: PlannerSettings,
    /// grasp-ik's first tilted try (degrees) when it has steeper ones after it: answers steeper
    /// than this are a last resort (see `Pick::steep`).
    pub gentle_tilt_deg: Option<f64>,
    /// The objects' densities by label (config/sim.toml's): a held object's mass.
    pub physics: homearm_sim::physics::PhysicsParams,
}

impl PickModel {
    /// From a configuration folder's robot.toml, planner.toml, grasp.toml and sim.toml.
    pub fn load(config_dir: &Path) -> Result<Self, ModelError> {
        let e = |e: &dyn std::fmt::Display| ModelError(e.to_string());
        let robot = Robot::from_settings(&config_dir.join("robot.toml")).map_err(|x| e(&x))?;
        let settings = PlannerSettings::load(&config_dir.join("planner.toml")).map_err(|x| e(&x))?;
        let grasp = homearm_grasp_ik::settings::load(&config_dir.join("grasp.toml")).map_err(|x| e(&x))?;
        let gentle_tilt_deg = (grasp.tilted_approach_deg > 0.0 && grasp.tilted_approach_tries > 1)
            .then_some(grasp.tilted_approach_deg);
        let sim =
            homearm_sim::settings::SimSettings::load(&config_dir.join("sim.toml")).map_err(|x| e(&x))?;
        Ok(Self {
            robot,
            settings,
            gentle_tilt_deg,
            physics: sim.params,
        })
    }
}

/// What one pick is asked to do, and what it needs to know of the running system.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PickStart {
    pub target: TargetChoice,
    /// The arm to pick with; `None`: the right (the primary arm, as in the paper's
    /// experiments), else the left when the right has no reachable grasp.
    #[serde(with = "arm_field")]
    pub arm: Option<Arm>,
    /// Planning time allowed, ms.
    pub deadline_ms: u64,
    /// The pool members answering TrajOpt requests: `homearm-planner --seed` names (`birrt`
    /// for BiRRT).
    pub members: Vec<String>,
    /// The first id of this pick's requests and trajectories (the next ones count up).
    pub id_base: u64,
    /// Where to set the object down after the lift: the spot its bottom centre should rest on,
    /// base frame (`None`: the pick ends holding it).
    #[serde(default)]
    pub place_at: Option<[f64; 3]>,
    /// Or on a free spot of this top (the one nearest the object's carry seen clear).
    #[serde(default)]
    pub place_on: Option<homearm_scene::Top>,
    /// Or dropped into this bin, from just over its rim.
    #[serde(default)]
    pub place_into: Option<homearm_scene::Bin>,
    /// Footprints (x, y, z, radius; base frame) in the bin already taken by objects put there
    /// before (a tidy's earlier picks): its spots are chosen clear of them while any is.
    #[serde(default)]
    pub bin_taken: Vec<[f64; 4]>,
    /// With `place_into`: where the arm holding the object does not reach the bin, set it down
    /// on a free spot of this top nearest the bin instead (outcome `Relayed`).
    #[serde(default)]
    pub relay_on: Option<homearm_scene::Top>,
}

/// An arm as its `--arm` name (`right`, `left`; null: either).
mod arm_field {
    use homearm_ipc_types::sim::Arm;
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(arm: &Option<Arm>, s: S) -> Result<S::Ok, S::Error> {
        match arm {
            Some(a) => s.serialize_some(crate::report::arm_name(*a)),
            None => s.serialize_none(),
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Option<Arm>, D::Error> {
        let name = Option::<String>::deserialize(d)?;
        crate::report::parse_arm(name.as_deref()).map_err(serde::de::Error::custom)
    }
}

impl PickStart {
    fn methods(&self) -> Vec<Method> {
        self.members.iter().map(|s| Method::from_seed_name(s)).collect()
    }
}

/// One pick as a state machine: [`step`](Self::step) it with every input it [`wants`]
/// (Self::wants) and publish the commands it returns, until it has a [`report`](Self::report).
pub struct PickPolicy {
    io: Io,
    task: Pin<Box<dyn Future<Output = PickReport>>>,
    report: Option<PickReport>,
}

impl PickPolicy {
    /// Starts a pick at `now_ns`; the commands it sends at once.
    pub fn new(model: PickModel, start: PickStart, now_ns: u64) -> (Self, Vec<Command>) {
        let io = Io::default();
        io.set_now(now_ns);
        let task = Box::pin(pick(io.clone(), model, start));
        let mut p = Self {
            io,
            task,
            report: None,
        };
        p.poll();
        let out = p.io.take_out();
        (p, out)
    }

    /// Takes one input; the commands to publish in response.
    pub fn step(&mut self, e: Event) -> Vec<Command> {
        if self.report.is_none() {
            self.io.put(e);
            self.poll();
        }
        self.io.take_out()
    }

    /// What the pick waits for (`None` once it is done).
    pub fn wants(&self) -> Option<Wants> {
        self.report.is_none().then(|| self.io.wants()).flatten()
    }

    /// The stage the pick is in (one of [`crate::STAGES`], or [`READY_STAGE`] while the arm
    /// goes to ready; "" before the first), for tools that act at a stage (the chaos bench
    /// kills a service then).
    pub fn stage(&self) -> &'static str {
        self.io.stage()
    }

    /// How the pick ended, once it has.
    pub fn report(&self) -> Option<&PickReport> {
        self.report.as_ref()
    }

    fn poll(&mut self) {
        let mut cx = Context::from_waker(Waker::noop());
        if let Poll::Ready(r) = self.task.as_mut().poll(&mut cx) {
            self.report = Some(r);
        }
    }
}

type Step<T> = Result<T, (PickOutcome, String)>;

/// One ranked goal of a grasp answer.
#[derive(Debug, Clone, PartialEq)]
struct GraspGoal {
    /// The goal configuration of the picking group.
    q: Vec<f64>,
    /// Its grasp pose's index in the answer (the approach angle it belongs to).
    grasp_index: u32,
    /// How far its approach tilts below horizontal, degrees.
    tilt_deg: f64,
}

/// A winning plan: the trajectory, the supervisor's kill time, the goal reached, and when the
/// winner's result arrived (ns).
struct Planned {
    trajectory: Timed,
    kill_ms: f64,
    reached: usize,
    winner_ns: u64,
}

/// The state of one pick.
struct Pick {
    io: Io,
    model: PickModel,
    start: PickStart,
    /// The arm picking, whether the waist moves with it, the group's chain and the joint
    /// speeds of the slow moves.
    arm: Arm,
    torso: bool,
    chain: homearm_urdf::Chain,
    vmax: Vec<f64>,
    /// The outcome of the last pool race.
    plan_outcome: Option<Outcome>,
    /// The header sequence number of the last usable estimate perceived ([`LATEST_SCENE`]
    /// before one): plan requests name it, so the members plan among the objects pick saw.
    scene_seq: u64,
    next_id: u64,
    /// The ground truth when the pick began (`None`: the sim published none in time).
    initial_truth: Option<Box<GroundTruth>>,
    /// The target's id in the ground truth (the true object nearest to the perceived one).
    target_truth_id: Option<u32>,
    /// The sim's collision-fault count in the first trajectory status the pick saw, and in the
    /// latest.
    collision_count: std::cell::Cell<Option<(u32, u32)>>,
    /// The object in the hand, for the planners (set once it is lifted, cleared at release).
    held: Option<HeldObject>,
    /// The hand's closure when it took hold (the fingers stopped on the object; an
    /// underactuated finger that missed it goes on closing, and the model, whose fingers move
    /// together, would have all of them closed through the object and on each other).
    grip_rad: std::cell::Cell<Option<f64>>,
}

async fn pick(io: Io, model: PickModel, start: PickStart) -> PickReport {
    let mut report = PickReport {
        outcome: PickOutcome::Success,
        detail: String::new(),
        object: None,
        arm: Arm::Right,
        torso: false,
        stages_ms: BTreeMap::new(),
        sensor_to_plan_ms: None,
        lifted_m: 0.0,
        returned_to_ready: false,
        approach_axis: None,
        sim_restarts_at_rest: 0,
        sim_restart_seen_ns: None,
        collision_faults: 0,
        tipped_objects: Vec::new(),
        disturbed_objects: Vec::new(),
        sim_step_us: None,
        place: None,
        target_true_id: None,
        truth_at_end: None,
    };
    let mut p = match Pick::new(io, model, start) {
        Ok(p) => p,
        Err((outcome, detail)) => {
            (report.outcome, report.detail) = (outcome, detail);
            return report;
        }
    };
    p.initial_truth = p.truth_within(TRUTH_WAIT_NS).await;
    let result = run(&mut p, &mut report).await;
    // A sim restart during a move ends the pick whatever the step it cut short made of it.
    let result = match p.io.take_restart() {
        Some(r) => {
            report.sim_restart_seen_ns = Some(r.seen_ns);
            Err((PickOutcome::HardwareRestarted, restarted(&r)))
        }
        None => result,
    };
    report.sim_restarts_at_rest = p.io.restarts_at_rest();
    // (A carry may straighten the waist: the pick bent it.)
    report.arm = p.arm;
    report.torso |= p.torso;
    // A collision fault in any stage fails the pick, whatever the stage made of it.
    let result = match result {
        Ok(()) if p.collisions() > 0 => Err((
            PickOutcome::Collision,
            format!(
                "{} collision fault(s) during the pick: see the sim's faults",
                p.collisions()
            ),
        )),
        r => r,
    };
    if let Err((outcome, detail)) = result {
        (report.outcome, report.detail) = (outcome, detail);
        p.hand(HandMode::Open, OPEN_RAD);
        // Whatever the hand held is let go: the way back is planned without it.
        p.held = None;
        report.returned_to_ready = go_ready(&mut p, outcome).await.is_ok();
    }
    report.collision_faults = p.collisions();
    if let (Some(before), Some(after)) = (&p.initial_truth, p.truth_within(TRUTH_WAIT_NS).await) {
        let held = after.held[p.arm as usize];
        let except: Vec<u32> = [held, p.target_truth_id.unwrap_or(0)]
            .into_iter()
            .filter(|&i| i != 0)
            .collect();
        // A target dropped into a bin may come to rest on its side: that is no knocking over.
        let tipped_except = if p.start.place_into.is_some() {
            &except[..]
        } else {
            &[held][..]
        };
        (report.disturbed_objects, report.tipped_objects) =
            crate::disturb::disturbed(before, &after, tipped_except);
        report.disturbed_objects.retain(|d| !except.contains(&d.id));
        report.truth_at_end = Some(after);
    }
    report.target_true_id = p.target_truth_id;
    report
}

/// The detail of a pick the sim's restart ended (whatever step it cut short only saw its
/// wait end).
fn restarted(r: &crate::io::Restart) -> String {
    format!(
        "the sim restarted: its messages came from {} instead of {}",
        r.after, r.before
    )
}

impl Pick {
    fn new(io: Io, model: PickModel, start: PickStart) -> Step<Self> {
        let arm = start.arm.unwrap_or(Arm::Right);
        let (chain, vmax) =
            arm_chain(&model, arm_group(arm, false)).map_err(|e| (PickOutcome::NoReachableGrasp, e))?;
        Ok(Self {
            io,
            next_id: start.id_base,
            model,
            start,
            arm,
            torso: false,
            chain,
            vmax,
            plan_outcome: None,
            scene_seq: LATEST_SCENE,
            initial_truth: None,
            target_truth_id: None,
            collision_count: std::cell::Cell::new(None),
            held: None,
            grip_rad: Default::default(),
        })
    }

    /// Collision faults the sim raised since the first trajectory status the pick saw.
    fn collisions(&self) -> u32 {
        self.collision_count
            .get()
            .map_or(0, |(first, last)| last.saturating_sub(first))
    }

    /// The next ground truth within `limit_ns`, if the sim publishes one.
    async fn truth_within(&self, limit_ns: u64) -> Option<Box<GroundTruth>> {
        self.wait(Kind::Truth as u32, limit_ns, |i| match i {
            Input::Truth(t) => Some(t.clone()),
            _ => None,
        })
        .await
    }

    /// Fails the pick when the ground truth `now` has the target moved or tipped since the pick
    /// began (the pick must not push it before the grasp holds it).
    fn check_target(&self, now: &GroundTruth) -> Step<()> {
        let (Some(before), Some(id)) = (&self.initial_truth, self.target_truth_id) else {
            return Ok(());
        };
        match crate::disturb::target_disturbed(before, now, id) {
            Some(why) => Err((PickOutcome::TargetDisturbed, why)),
            None => Ok(()),
        }
    }

    fn now(&self) -> u64 {
        self.io.now()
    }

    /// Enters a stage (one of [`crate::STAGES`]); its start time.
    fn begin(&self, stage: &'static str) -> u64 {
        self.io.set_stage(stage);
        self.now()
    }

    fn fresh_id(&mut self) -> u64 {
        self.next_id += 1;
        self.next_id
    }

    /// Picks with `arm`, and the waist when `torso`, from now on.
    fn set_arm(&mut self, arm: Arm, torso: bool) -> Step<()> {
        if (arm, torso) != (self.arm, self.torso) {
            let (chain, vmax) = arm_chain(&self.model, arm_group(arm, torso))
                .map_err(|e| (PickOutcome::NoReachableGrasp, e))?;
            (self.arm, self.torso, self.chain, self.vmax) = (arm, torso, chain, vmax);
        }
        Ok(())
    }

    /// The group moving: the arm, with the waist when `torso`.
    fn group(&self) -> Group {
        arm_group(self.arm, self.torso)
    }

    /// A named configuration of the picking group.
    fn named(&self, name: &str, outcome: PickOutcome) -> Step<Vec<f64>> {
        self.model
            .robot
            .named_config(self.group().name(), name)
            .map(|q| q.to_vec())
            .map_err(|e| (outcome, e.to_string()))
    }

    /// The first input of a kind in `mask` for which `f` gives a value, within `limit_ns`.
    async fn wait<T>(&self, mask: u32, limit_ns: u64, mut f: impl FnMut(&Input) -> Option<T>) -> Option<T> {
        let until = self.now().saturating_add(limit_ns);
        loop {
            let input = self.io.next(mask, until).await?;
            if let Input::Status(s) = &input {
                let first = self.collision_count.get().map_or(s.collision_faults, |c| c.0);
                self.collision_count.set(Some((first, s.collision_faults)));
            }
            if let Some(v) = f(&input) {
                return Some(v);
            }
            if self.now() >= until {
                return None;
            }
        }
    }

    /// The picking arm's configuration in the next joint state.
    async fn arm_q(&self) -> Step<Vec<f64>> {
        Ok(self.chain.gather(&self.robot_q().await?))
    }

    /// The whole configuration (model joint order) in the next joint state.
    async fn robot_q(&self) -> Step<Vec<f64>> {
        let dof = self.model.robot.model.dof();
        let s = self
            .wait(Kind::Joints as u32, ANSWER_WAIT_NS, |i| match i {
                Input::Joints(s) => Some(s.clone()),
                _ => None,
            })
            .await
            .ok_or((
                PickOutcome::ExecutionFailed,
                "no joint state from the sim".to_string(),
            ))?;
        if s.len as usize != dof {
            return Err((
                PickOutcome::ExecutionFailed,
                format!("joint state of {} joints, the model has {dof}", s.len),
            ));
        }
        let mut q = s.position[..s.len as usize].to_vec();
        // Holding: the planning model's fingers as they closed on the object.
        if let (Some(_), Some(grip), Some(v)) = (self.held, self.grip_rad.get(), self.finger_var()) {
            q[v] = q[v].min(grip);
        }
        Ok(q)
    }

    /// The model variable of the picking hand's fingers (they move together in the model).
    fn finger_var(&self) -> Option<usize> {
        let m = &self.model.robot.model;
        let name = format!("{}_finger_a_proximal_joint", crate::report::arm_name(self.arm));
        m.require_joint(&name).ok().and_then(|j| m.joints[j].variable)
    }

    /// The lowest point of the picking hand at `q` (model variables), with its fingers as they
    /// are and opened (opening swings them out): what must clear a surface before it lets go.
    fn hand_lowest_z(&self, q: &[f64]) -> f64 {
        use homearm_collision::held::{hand_links, lowest_z};
        let robot = &self.model.robot;
        let Ok(links) = hand_links(robot, self.group().name()) else {
            return f64::NEG_INFINITY;
        };
        let mut open = q.to_vec();
        if let Some(v) = self.finger_var() {
            open[v] = OPEN_RAD;
        }
        lowest_z(robot, q, &links).min(lowest_z(robot, &open, &links))
    }

    /// Waits for a joint state the sim published just now (not one a sim that died since left
    /// queued): the sim is there to take a command. A restarted sim is seen here, at rest, and
    /// its first move goes to it.
    async fn sim_ready(&self) -> Step<()> {
        // Fresh: stamped at most FRESH_JOINTS_NS before it was received (the wait's input time).
        let io = &self.io;
        self.wait(Kind::Joints as u32, ANSWER_WAIT_NS, |i| match i {
            Input::Joints(s) if s.header.stamp_ns + FRESH_JOINTS_NS >= io.now() => Some(()),
            _ => None,
        })
        .await
        .ok_or((
            PickOutcome::ExecutionFailed,
            "no fresh joint state from the sim: it is not running".to_string(),
        ))
    }

    /// Sends a timed trajectory of the picking arm and waits until the sim has executed it.
    async fn execute(&mut self, t: &Timed) -> Step<()> {
        let id = self.fresh_id();
        let mut m = JointTrajectory::boxed_zeroed();
        m.header.source_stamp_ns = self.now();
        m.trajectory_id = id;
        m.group = self.group() as u32;
        let (n, points) = t.write_points(&mut m.time_s, &mut m.positions, &mut m.velocities);
        m.n_joints = n as u32;
        m.n_points = points as u32;
        self.sim_ready().await?;
        self.io.set_moving(true);
        self.io.send(Command::Trajectory(m));
        let limit_ns = ((t.duration() + 3.0) * 1e9) as u64;
        let state = self
            .wait(Kind::Status as u32, limit_ns, |i| match i {
                Input::Status(s) if s.trajectory_id == id && s.state != ExecutionState::Executing as u32 => {
                    Some(s.state)
                }
                _ => None,
            })
            .await;
        self.io.set_moving(false);
        match state {
            Some(s) if s == ExecutionState::Succeeded as u32 => Ok(()),
            Some(_) if self.collisions() > 0 => Err((
                PickOutcome::Collision,
                format!(
                    "trajectory {id} aborted ({} stage) by a collision fault: see the sim's faults",
                    self.io.stage()
                ),
            )),
            Some(s) => Err((
                PickOutcome::ExecutionFailed,
                format!("trajectory {id} ended in state {s} (rejected or aborted; see the sim's faults)"),
            )),
            None => Err((
                PickOutcome::ExecutionFailed,
                format!(
                    "trajectory {id} not finished within {:.1} s",
                    limit_ns as f64 / 1e9
                ),
            )),
        }
    }

    /// Moves the tool by `delta` (base frame) in a straight line keeping its orientation (see
    /// [`tool_path`]), and executes the move.
    async fn move_tool(
        &mut self,
        delta: &Vector3<f64>,
        min_share: f64,
        outcome: PickOutcome,
        yaw_free: bool,
    ) -> Step<()> {
        let q = self.arm_q().await?;
        let path = tool_path(&self.chain, q, delta, min_share, yaw_free).map_err(|e| (outcome, e))?;
        let t = parameterize(&path, &self.vmax, &self.model.settings.timing, MAX_TRAJ_POINTS);
        self.execute(&t).await
    }

    fn hand(&self, mode: HandMode, closure_rad: f64) {
        let mut h = HandCommand::boxed_zeroed();
        h.header.source_stamp_ns = self.now();
        h.arm = self.arm as u32;
        h.mode = mode as u32;
        h.closure_rad = closure_rad;
        h.max_effort_nm = 1.0;
        self.io.send(Command::Hand(h));
    }

    /// Opens the hand fully and waits until the fingers are open (a closed or half-open hand
    /// approaching a wide object would start with its fingers inside it); the command is
    /// repeated while the hand stays closed.
    async fn open_hand(&self) -> Step<()> {
        let k = self.arm as usize;
        for _ in 0..HAND_WAIT_NS / HAND_REPEAT_NS {
            self.hand(HandMode::Open, OPEN_RAD);
            let open = self.wait(Kind::Range as u32, HAND_REPEAT_NS, |i| match i {
                Input::Range(r) if r.closure_rad[k] <= OPEN_RAD + 0.05 => Some(()),
                _ => None,
            });
            if open.await.is_some() {
                return Ok(());
            }
        }
        Err((PickOutcome::ExecutionFailed, "the hand did not open".to_string()))
    }

    /// Closes the hand; `None` once it holds an object, else the closure it stopped at.
    async fn close_hand(&self) -> Step<Option<f64>> {
        self.hand(HandMode::Close, homearm_sim::FINGER_CLOSED);
        let k = self.arm as usize;
        let mut closure = 0.0;
        let held = self
            .wait(Kind::Range as u32, HAND_WAIT_NS, |i| match i {
                Input::Range(r) => {
                    closure = r.closure_rad[k];
                    (r.holding[k] == 1).then_some(())
                }
                _ => None,
            })
            .await;
        self.grip_rad.set(held.map(|_| closure));
        Ok(if held.is_some() { None } else { Some(closure) })
    }

    async fn next_range(&self) -> Step<HandRange> {
        self.wait(Kind::Range as u32, ANSWER_WAIT_NS, |i| match i {
            Input::Range(r) => Some(**r),
            _ => None,
        })
        .await
        .ok_or((PickOutcome::ExecutionFailed, "no hand range reading".to_string()))
    }

    /// The next ground-truth message.
    async fn truth(&self) -> Step<Box<GroundTruth>> {
        self.truth_within(ANSWER_WAIT_NS)
            .await
            .ok_or((PickOutcome::NotLifted, "no ground truth from the sim".to_string()))
    }

    /// The first usable scene estimate captured after now.
    async fn perceive(&mut self) -> Step<Box<SceneEstimate>> {
        let after_ns = self.now();
        let mut last_status = None;
        let found = self
            .wait(Kind::Scene as u32, ANSWER_WAIT_NS, |i| match i {
                Input::Scene(s) if s.header.source_stamp_ns > after_ns => {
                    last_status = Some(s.status);
                    (s.status == SceneStatus::Ok as u32).then(|| s.clone())
                }
                _ => None,
            })
            .await;
        if let Some(e) = &found {
            self.scene_seq = e.header.seq;
        }
        found.ok_or_else(|| {
            (
                PickOutcome::PerceptionFailed,
                match last_status {
                    Some(s) => format!("no usable scene estimate: the last had status {s}"),
                    None => "no scene estimate from perception".to_string(),
                },
            )
        })
    }

    /// Ranked goals for an object of the latest estimate, each with its grasp pose's index (its
    /// approach angle) and how far its approach tilts below horizontal, degrees.
    async fn grasp(&mut self, object: &ObjectEstimate) -> Step<Vec<GraspGoal>> {
        let mut r = GraspRequest::boxed_zeroed();
        r.target_kind = TargetKind::Object as u32;
        r.object_id = object.id;
        r.target_position = object.position;
        let answer = self
            .ik_goals(r, &format!("object {}", object.id))
            .await
            .map_err(|why| (PickOutcome::NoReachableGrasp, why))?;
        Ok(answer.goals[..answer.n_goals as usize]
            .iter()
            .map(|g| GraspGoal {
                q: g.q[..g.n_joints as usize].to_vec(),
                grasp_index: g.grasp_index,
                tilt_deg: tilt_deg(&g.grasp_position, &g.grasp_quat),
            })
            .collect())
    }

    /// grasp-ik's answer to `r` (its target set) for the picking arm from the robot as it is
    /// now; an answer without goals is an error naming `what` was asked.
    async fn ik_goals(&mut self, mut r: Box<GraspRequest>, what: &str) -> Result<Box<IkGoals>, String> {
        let q = self.robot_q().await.map_err(|e| e.1)?;
        let id = self.fresh_id();
        r.header.source_stamp_ns = self.now();
        r.request_id = id;
        r.arm = self.arm as u32;
        r.with_torso = self.torso as u32;
        r.goal_choice = GoalChoice::Natural as u32;
        r.max_goals = MAX_IK_GOALS as u32;
        // The estimate the object came from (the latest before one was perceived).
        r.scene_seq = self.scene_seq;
        // The robot as the pick saw it: the goals are solved from it.
        r.n_robot = q.len() as u32;
        r.robot[..q.len()].copy_from_slice(&q);
        if let Some(h) = self.held {
            r.held = h;
        }
        self.io.send(Command::Grasp(r));
        let answer = self
            .wait(Kind::Goals as u32, ANSWER_WAIT_NS, |i| match i {
                Input::Goals(g) if g.request_id == id => Some(g.clone()),
                _ => None,
            })
            .await
            .ok_or_else(|| "grasp-ik did not answer".to_string())?;
        if answer.status != GraspStatus::Ok as u32 || answer.n_goals == 0 {
            let why = if answer.status == GraspStatus::Ok as u32 {
                "no goals"
            } else {
                GraspStatus::describe(answer.status)
            };
            let waist = if self.torso { " and the waist" } else { "" };
            return Err(format!(
                "grasp-ik, {what} with the {} arm{waist}: {why}",
                arm_name(self.arm)
            ));
        }
        Ok(answer)
    }

    /// Whether every goal of an answer approaches steeper than grasp-ik's first tilted try (its
    /// later, steeper tries, or a box's top grasp): such grasps fail more often (the fingers
    /// close on a tilted section), so pick takes one only when no target has a gentler one.
    fn steep(&self, goals: &[GraspGoal]) -> bool {
        self.model
            .gentle_tilt_deg
            .is_some_and(|gentle| goals.iter().all(|g| g.tilt_deg > gentle + STEEP_TOL_DEG))
    }

    /// Races the pool from the current configuration to one of `goals`.
    async fn plan(&mut self, goals: &[Vec<f64>], target: Option<u32>) -> Step<Planned> {
        self.plan_outcome = None;
        let robot = self.robot_q().await?;
        if self.start.members.is_empty() {
            return Err((
                PickOutcome::PlanningFailed,
                "no pool member answers TrajOpt requests".into(),
            ));
        }
        let ask = PoolAsk {
            group: self.group(),
            start: self.chain.gather(&robot),
            robot: Some(robot),
            goals: goals.to_vec(),
            target_object: target,
            scene_seq: self.scene_seq,
            seed_names: self.model.settings.seeds.iter().map(|s| s.name.clone()).collect(),
        };
        let id = self.fresh_id();
        let kind = PlannerKind::TrajOpt as u32;
        let deadline_ns = self.start.deadline_ms * 1_000_000;
        let mut r = PlanRequest::boxed_zeroed();
        ask.fill(id, kind, deadline_ns, &mut r);
        if let Some(h) = self.held {
            r.held = h;
        }
        r.header.source_stamp_ns = self.now();
        self.io.send(Command::Plan(r));
        let began = self.now();
        let mut tally = RaceTally::new(id, self.start.methods(), ask.seed_names.clone());
        let until = began + deadline_ns + RACE_GRACE_NS;
        while tally.awaits_answers() {
            let Some(Input::PlanResult(r)) = self.io.next(Kind::PlanResult as u32, until).await else {
                break;
            };
            tally.answer(&r, (self.now() - began) as f64 / 1e6);
        }
        let winner_ns = tally.winner_ms().map(|ms| began + (ms * 1e6) as u64);
        if tally.has_winner() {
            let until = self.now() + RACE_GRACE_NS;
            while !tally.reported() {
                let Some(Input::PoolRace(r)) = self.io.next(Kind::PoolRace as u32, until).await else {
                    break;
                };
                tally.report(&r);
            }
        }
        let waited_ms = (deadline_ns + RACE_GRACE_NS) as f64 / 1e6;
        let (raced, kill_ms, _) = tally.finish((self.now() - began) as f64 / 1e6, waited_ms);
        let plan = raced.plan;
        self.plan_outcome = Some(plan.outcome);
        match (plan.outcome, plan.trajectory) {
            (Outcome::Success, Some(trajectory)) => Ok(Planned {
                trajectory,
                kill_ms,
                reached: plan.goal_index.unwrap_or(0),
                winner_ns: winner_ns.unwrap_or(self.now()),
            }),
            (o, _) => {
                let why = if plan.detail.is_empty() {
                    o.describe()
                } else {
                    &plan.detail
                };
                Err((PickOutcome::PlanningFailed, format!("{o:?}: {why}")))
            }
        }
    }
}

/// How far a grasp pose's approach (its z axis) tilts below horizontal, degrees (0 for a pose
/// that is not rigid; answers are validated, so theirs are).
fn tilt_deg(position: &[f64; 3], quat: &[f64; 4]) -> f64 {
    rigid_pose(position, quat).map_or(0.0, |pose| {
        (-(pose.rotation * Vector3::z()).z)
            .clamp(-1.0, 1.0)
            .asin()
            .to_degrees()
    })
}

/// The joint path moving the tool of `chain` from configuration `q` by `delta` (base frame) in
/// a straight line keeping its orientation: IK in steps of at most 1 cm, each from the last (no
/// jump to another arm branch). With `yaw_free` the tool may also turn about the vertical, a
/// few degrees a step, where the unturned step is out of reach (a lift: a held object stays
/// upright). When a step is unreachable the path goes as far as it can if that is at least
/// `min_share` of the move, else there is none.
fn tool_path(
    chain: &homearm_urdf::Chain,
    q: Vec<f64>,
    delta: &Vector3<f64>,
    min_share: f64,
    yaw_free: bool,
) -> Result<Vec<Vec<f64>>, String> {
    let start = chain.fk(&q);
    let steps = ((delta.norm() / CARTESIAN_STEP_M).ceil() as usize).max(1);
    let mut ik = IkSolver::new(chain.clone(), IkOptions::default());
    let mut path = vec![q];
    let turns: &[f64] = if yaw_free { &YAW_STEPS_RAD } else { &[0.0] };
    let mut yaw = 0.0;
    for k in 1..=steps {
        let mut reached = None;
        for &d in turns.iter().filter(|d| (yaw + **d).abs() <= MAX_YAW_RAD) {
            let mut target = start;
            target.translation.vector += delta * (k as f64 / steps as f64);
            target.rotation =
                nalgebra::Rotation3::from_axis_angle(&Vector3::z_axis(), yaw + d) * start.rotation;
            if let Some(next) = ik.descend(&target, path[path.len() - 1].clone()) {
                reached = Some((next, yaw + d));
                break;
            }
        }
        match reached {
            Some((next, y)) => {
                path.push(next);
                yaw = y;
            }
            None if (k - 1) as f64 >= min_share * steps as f64 => break,
            None => {
                return Err(format!(
                    "no IK solution moving the tool by {:.3} m (step {k} of {steps})",
                    delta.norm()
                ));
            }
        }
    }
    Ok(path)
}

/// The chain of `group` and its joint speeds for the slow moves.
fn arm_chain(model: &PickModel, group: Group) -> Result<(homearm_urdf::Chain, Vec<f64>), String> {
    let robot = &model.robot;
    let chain = robot.group(group.name()).map_err(|e| e.to_string())?.clone();
    let vmax = chain
        .joints
        .iter()
        .map(|&j| robot.model.joints[j].limits.velocity * model.settings.timing.velocity_scale * SLOW)
        .collect();
    Ok((chain, vmax))
}

/// Takes the picking arm to ready: nothing when it is there; from hang the pool plans the way
/// (straight from hang to ready the open fingers sweep through a kitchen table's near edge: with
/// physics that is a collision fault); from anywhere else (a grasp or a lift, the hand perhaps
/// still around an object, which is in the planner's world) it backs off along the tool's axis as
/// far as it can, up to 6 cm, and the pool plans the way back.
async fn go_ready(p: &mut Pick, outcome: PickOutcome) -> Step<()> {
    // Not a timed stage, but a move: a tool watching the stages sees it.
    p.io.set_stage(READY_STAGE);
    let ready = p.named("wing", outcome)?;
    let hang = p.named("hang", outcome)?;
    let here = p.arm_q().await?;
    let near = |q: &[f64], tol: f64| within(&here, q, tol);
    if near(&ready, READY_TOL_RAD) {
        return Ok(());
    }
    if !near(&hang, HANG_TOL_RAD) {
        let axis = p.chain.fk(&here).rotation * Vector3::z();
        let _ = p.move_tool(&(-axis * RETREAT_M), 0.0, outcome, false).await;
    }
    let planned = match p.plan(std::slice::from_ref(&ready), None).await {
        // Stopped against something (a collision fault holds the arm where it touched): up by
        // the lift, as far as it goes, and once more.
        Err(_) if p.plan_outcome == Some(Outcome::StartInCollision) => {
            let _ = p
                .move_tool(&Vector3::new(0.0, 0.0, LIFT_M), 0.0, outcome, true)
                .await;
            p.plan(std::slice::from_ref(&ready), None).await?
        }
        r => r?,
    };
    p.execute(&planned.trajectory).await
}

/// Whether every joint of `q` is within `tol` of `of`'s.
fn within(q: &[f64], of: &[f64], tol: f64) -> bool {
    q.iter().zip(of).all(|(a, b)| (a - b).abs() < tol)
}

/// A pick begins upright, each arm at hang or ready: an arm a failed pick left elsewhere (a
/// collision fault holds it where it touched) and a bent waist go to ready first, so that the
/// survey's camera sees the table past them.
async fn start_upright(p: &mut Pick) -> Step<()> {
    let outcome = PickOutcome::ExecutionFailed;
    for arm in [Arm::Right, Arm::Left] {
        // The arm with the waist: the waist first, then the arm's joints.
        p.set_arm(arm, true)?;
        let q = p.arm_q().await?;
        let mut at_rest = false;
        for name in ["hang", "wing"] {
            let rest = p.named(name, outcome)?;
            at_rest |= within(&q[1..], &rest[1..], HANG_TOL_RAD);
        }
        let bent = q[0].abs() > READY_TOL_RAD;
        if !at_rest || bent {
            p.set_arm(arm, bent)?;
            p.hand(HandMode::Open, OPEN_RAD);
            go_ready(p, outcome).await?;
        }
    }
    p.set_arm(p.start.arm.unwrap_or(Arm::Right), false)
}

/// Bending the waist moves the other arm too: from ready its hand would go down into the table
/// (and the palm-servoed approach and lift are not planned); it hangs beside the body first.
async fn other_arm_hangs(p: &mut Pick) -> Step<()> {
    let arm = p.arm;
    let other = match arm {
        Arm::Right => Arm::Left,
        Arm::Left => Arm::Right,
    };
    p.set_arm(other, false)?;
    let hang = p.named("hang", PickOutcome::ExecutionFailed)?;
    let q = p.arm_q().await?;
    if !within(&q, &hang, HANG_TOL_RAD) {
        let planned = p.plan(std::slice::from_ref(&hang), None).await?;
        p.execute(&planned.trajectory).await?;
    }
    p.set_arm(arm, true)
}

/// Adds the time since `t0_ns` to a stage (a retried grasp runs some stages twice).
fn stage(report: &mut PickReport, name: &'static str, t0_ns: u64, now_ns: u64) {
    *report.stages_ms.entry(name).or_default() += now_ns.saturating_sub(t0_ns) as f64 / 1e6;
}

/// `target` as estimate `est` has it (by track id), else as it was.
fn tracked(est: &SceneEstimate, target: ObjectEstimate) -> ObjectEstimate {
    let n = (est.n_objects as usize).min(est.objects.len());
    est.objects[..n]
        .iter()
        .find(|e| e.id == target.id)
        .copied()
        .unwrap_or(target)
}

/// The final approach along the tool's axis, servoed on the palm sensor: the tool point on the
/// object's axis reads the palm-to-tool distance less the radius. Returns the approach axis.
async fn approach(p: &mut Pick, target: &ObjectEstimate) -> Step<Vector3<f64>> {
    use homearm_grasp_ik::grasp::{PALM_TO_TOOL_M, box_face_toward, box_grasp_depth};
    use homearm_ipc_types::perception::ObjectKind;
    // How far the face the palm approaches lies before the grasp centre: a cylinder's radius; for
    // a box (its end face, or a long face when the box fits the hand that way too, whichever the
    // tool points at) half the box's extent toward it, at most the depth grasp-ik puts the grasp
    // centre behind the face for the width across.
    let d = target.dimensions;
    let mut axis = p.chain.fk(&p.arm_q().await?).rotation * Vector3::z();
    let (half_width, back) = if target.kind == ObjectKind::Cylinder as u32 {
        (d[0], 0.0)
    } else {
        // The estimate is validated: its pose is rigid.
        let box_x = rigid_pose(&target.position, &target.quat)
            .map_or(Vector3::x(), |pose| pose.rotation * Vector3::x());
        let (half, width) = box_face_toward(&axis, &box_x, d);
        let depth = box_grasp_depth(width).unwrap_or(0.0);
        (half.min(depth), (half - depth).max(0.0))
    };
    let want = (PALM_TO_TOOL_M - half_width).max(0.005);
    for _ in 0..APPROACH_STEPS {
        let q = p.arm_q().await?;
        let tool = p.chain.fk(&q);
        axis = tool.rotation * Vector3::z();
        let r = p.next_range().await?;
        let k = p.arm as usize;
        let step = if r.valid[2 * k] == 1 {
            r.palm_m[k] - want
        } else {
            // Nothing in the palm sensor's range: go by the estimate (horizontal distance).
            let d = Vector3::from(target.position) - tool.translation.vector;
            Vector3::new(d.x, d.y, 0.0).norm() - back
        };
        if step.abs() < APPROACH_TOL_M {
            break;
        }
        p.move_tool(&(axis * step), 1.0, PickOutcome::NoReachableGrasp, false)
            .await?;
    }
    Ok(axis)
}

/// The survey from where the arms are: the target and the arm (and waist) with a reachable grasp
/// of it, and that grasp's goals. The first candidate with a reachable grasp (with no --object:
/// the nearest graspable cylinder, up to MAX_CANDIDATES of them), by the right arm, else the
/// left, else either with the waist bending; a steep answer (see `Pick::steep`) is kept until
/// every candidate has been asked.
async fn survey(p: &mut Pick, report: &mut PickReport) -> Step<(ObjectEstimate, Vec<GraspGoal>)> {
    let t0 = p.begin("perceive");
    let survey = p.perceive().await?;
    stage(report, "perceive", t0, p.now());
    let candidates =
        select_targets(&survey, &p.start.target).map_err(|e| (PickOutcome::ObjectNotFound, e.0))?;
    let t0 = p.begin("grasp_ik");
    let mut chosen = None;
    let mut steep = None;
    let mut tried = Vec::new();
    let arms = match p.start.arm {
        Some(a) => vec![a],
        None => vec![Arm::Right, Arm::Left],
    };
    'search: for target in candidates.into_iter().take(MAX_CANDIDATES) {
        report.object = Some(target);
        for (torso, arm) in [false, true]
            .into_iter()
            .flat_map(|t| arms.iter().map(move |&a| (t, a)))
        {
            p.set_arm(arm, torso)?;
            match p.grasp(&target).await {
                Ok(goals) if p.steep(&goals) => {
                    steep = steep.or(Some((target, goals, arm, torso)));
                }
                Ok(goals) => {
                    chosen = Some((target, goals));
                    break 'search;
                }
                Err(e) => tried.push(e.1),
            }
        }
    }
    if chosen.is_none()
        && let Some((target, goals, arm, torso)) = steep
    {
        p.set_arm(arm, torso)?;
        report.object = Some(target);
        chosen = Some((target, goals));
    }
    stage(report, "grasp_ik", t0, p.now());
    chosen.ok_or_else(|| (PickOutcome::NoReachableGrasp, tried.join("; ")))
}

/// A fresh estimate, the target as it has it, and grasp-ik's goals for it from there.
async fn look_again(
    p: &mut Pick,
    report: &mut PickReport,
    target: ObjectEstimate,
) -> Step<(Box<SceneEstimate>, ObjectEstimate, Step<Vec<GraspGoal>>)> {
    let t0 = p.begin("perceive");
    let est = p.perceive().await?;
    stage(report, "perceive", t0, p.now());
    let target = tracked(&est, target);
    report.object = Some(target);
    let t0 = p.begin("grasp_ik");
    let goals = p.grasp(&target).await;
    stage(report, "grasp_ik", t0, p.now());
    Ok((est, target, goals))
}

/// Plans to one of `goals`; when the members find a goal in collision the first time (they
/// plan in the estimate pick perceived last, grasp-ik answered from its own latest one: its
/// goals may collide with an object seen a little differently there), once, fresh goals from a
/// fresh estimate. Returns the plan, and the estimate and goals it was planned to.
async fn plan_to_grasp(
    p: &mut Pick,
    report: &mut PickReport,
    est: Box<SceneEstimate>,
    target: ObjectEstimate,
    goals: Vec<GraspGoal>,
    may_ask_again: bool,
) -> Step<(Planned, Box<SceneEstimate>, ObjectEstimate, Vec<GraspGoal>)> {
    let t0 = p.begin("plan");
    let qs: Vec<Vec<f64>> = goals.iter().map(|g| g.q.clone()).collect();
    match p.plan(&qs, Some(target.id)).await {
        Ok(planned) => {
            // Planning ends with the winner's result; the kill report after it is kill_losers.
            stage(report, "plan", t0, planned.winner_ns);
            Ok((planned, est, target, goals))
        }
        Err((outcome, why)) if may_ask_again && p.plan_outcome == Some(Outcome::GoalInCollision) => {
            stage(report, "plan", t0, p.now());
            let (est, target, goals) = look_again(p, report, target).await?;
            let goals = goals.map_err(|(_, e)| (outcome, format!("{why}; asked grasp-ik again: {e}")))?;
            Box::pin(plan_to_grasp(p, report, est, target, goals, false)).await
        }
        Err(e) => Err(e),
    }
}

/// Why the fingers closed on nothing, from the closure they stopped at.
fn missed(closure: f64) -> String {
    let how = if closure >= homearm_sim::FINGER_CLOSED - 0.05 {
        ", fully closed: the object was not between them"
    } else {
        ", stopped on something not enclosed"
    };
    format!("the fingers closed on nothing (closure {closure:.2} rad{how})")
}

async fn run(p: &mut Pick, report: &mut PickReport) -> Step<()> {
    start_upright(p).await?;
    let (target, survey_goals) = survey(p, report).await?;
    if p.torso {
        other_arm_hangs(p).await?;
    }
    p.target_truth_id = p
        .initial_truth
        .as_ref()
        .and_then(|g| crate::disturb::true_target(g, target.position));
    // To ready, then a fresh estimate and goals from there: the plan starts from this frame.
    p.open_hand().await?;
    go_ready(p, PickOutcome::ExecutionFailed).await?;
    // The survey's goals when the target is no longer seen (the arm may hide it now).
    let (mut est, mut target, goals) = look_again(p, report, target).await?;
    let mut goals = goals.unwrap_or(survey_goals);
    let mut attempt = 0;
    let before = loop {
        attempt += 1;
        let planned;
        (planned, est, target, goals) = plan_to_grasp(p, report, est, target, goals, attempt == 1).await?;
        if attempt == 1 {
            report.stages_ms.insert("kill_losers", planned.kill_ms);
            // From the frame's capture to the winning plan's arrival (not to the kill report).
            report.sensor_to_plan_ms =
                Some(planned.winner_ns.saturating_sub(est.header.source_stamp_ns) as f64 / 1e6);
        }
        let t0 = p.begin("execute");
        p.execute(&planned.trajectory).await?;
        stage(report, "execute", t0, p.now());
        let t0 = p.begin("approach");
        let axis = approach(p, &target).await?;
        report.approach_axis = Some(axis.into());
        stage(report, "approach", t0, p.now());
        let t0 = p.begin("grasp");
        let before = p.truth().await?;
        p.check_target(&before)?;
        let closure = p.close_hand().await?;
        stage(report, "grasp", t0, p.now());
        let Some(closure) = closure else {
            // Held: as the close left it (not pushed away first).
            if let Some(now) = p.truth_within(TRUTH_WAIT_NS).await {
                p.check_target(&now)?;
            }
            break before;
        };
        let why = missed(closure);
        // Another approach angle: back off, open, drop the goals of this grasp pose, replan.
        let angle = goals[planned.reached.min(goals.len() - 1)].grasp_index;
        goals.retain(|g| g.grasp_index != angle);
        if attempt >= GRASP_ATTEMPTS || goals.is_empty() {
            return Err((PickOutcome::GraspMissed, why));
        }
        p.open_hand().await?;
        p.move_tool(&(-axis * RETREAT_M), 1.0, PickOutcome::GraspMissed, false)
            .await
            .map_err(|(o, d)| (o, format!("{why}; backing off: {d}")))?;
    };
    let grasp_tool = p.chain.fk(&p.arm_q().await?);
    lift(p, report, &before).await?;
    report.torso = p.torso;
    let to = match (p.start.place_at, &p.start.place_on, &p.start.place_into) {
        (Some(spot), _, _) => place::PlaceTarget::At(Vector3::from(spot)),
        (None, Some(top), _) => place::PlaceTarget::On(top.clone()),
        (None, None, Some(bin)) => place::PlaceTarget::Into(bin.clone()),
        (None, None, None) => return Ok(()),
    };
    place::place(p, report, &target, &grasp_tool, to).await
}

/// Lifts by [`LIFT_M`] and checks with the ground truth that the held object rose with the hand.
async fn lift(p: &mut Pick, report: &mut PickReport, before: &GroundTruth) -> Step<()> {
    let t0 = p.begin("lift");
    p.move_tool(
        &Vector3::new(0.0, 0.0, LIFT_M),
        LIFTED_SHARE,
        PickOutcome::ExecutionFailed,
        true,
    )
    .await?;
    stage(report, "lift", t0, p.now());
    let after = p.truth().await?;
    let held_id = after.held[p.arm as usize];
    let z = |g: &GroundTruth| {
        (0..g.n_objects as usize)
            .find(|&k| g.ids[k] == held_id)
            .map(|k| g.positions[k][2])
    };
    report.lifted_m = match (z(before), z(&after)) {
        (Some(a), Some(b)) => b - a,
        _ => 0.0,
    };
    if held_id == 0 || report.lifted_m < LIFT_M * LIFTED_SHARE {
        return Err((
            PickOutcome::NotLifted,
            format!(
                "the object rose {:.3} m with the hand (held id {held_id})",
                report.lifted_m
            ),
        ));
    }
    Ok(())
}
