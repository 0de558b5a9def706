//! `homearm pick`: the paper's whole pipeline through the running processes. The arm goes to the
//! ready (wing) configuration, perception's next estimate gives the target, grasp/IK its ranked
//! goals, the planner pool races a trajectory that stops short of it, the sim executes it, the
//! palm range sensor servos the final approach, the hand closes, the arm lifts by 10 cm, and the
//! sim's ground truth tells whether the object rose with the hand.

use std::collections::BTreeMap;
use std::path::Path;
use std::time::{Duration, Instant};

use nalgebra::Vector3;
use serde_json::{Value, json};

use homearm_grasp_ik::grasp::{PALM_TO_TOOL_M, box_face_toward, box_grasp_depth, cylinder_fits_open_hand};
use homearm_grasp_ik::ik::{IkOptions, IkSolver};
use homearm_ipc_types::command::{Group, HandCommand, HandMode, JointTrajectory, MAX_TRAJ_POINTS};
use homearm_ipc_types::grasp::{GoalChoice, GraspRequest, GraspStatus, IkGoals, MAX_IK_GOALS, TargetKind};
use homearm_ipc_types::perception::{ObjectEstimate, ObjectKind, SceneEstimate, SceneStatus};
use homearm_ipc_types::plan::{LATEST_SCENE, PlannerKind};
use homearm_ipc_types::sim::{Arm, ExecutionState, GroundTruth, HandRange, JointState, TrajectoryStatus};
use homearm_ipc_types::{Payload, Source};
use homearm_perception::cloud::rigid_pose;
use homearm_planner::Outcome;
use homearm_planner::settings::PlannerSettings;
use homearm_planner::timing::{Timed, parameterize};
use homearm_runtime::{Publisher, Runtime, Subscriber};
use homearm_urdf::Robot;

use crate::InputError;
use crate::lifecycle::LifecycleError;
use crate::plan_cli::PlannerChoice;
use crate::plan_pool::{PoolAsk, PoolClient, pool_members};
use crate::system::System;

/// Which object to pick.
#[derive(Debug, Clone, PartialEq)]
pub enum TargetChoice {
    /// The graspable cylinder nearest the right shoulder.
    Nearest,
    /// An object whose detection label is this.
    Label(String),
    /// A perception track id.
    Id(u32),
}

impl TargetChoice {
    /// `--object LABEL|ID` (none: the nearest graspable cylinder).
    pub fn parse(s: Option<&str>) -> Result<Self, InputError> {
        match s {
            None => Ok(Self::Nearest),
            Some(t) if t.trim().is_empty() => Err(InputError("--object '': give a label or an id".into())),
            Some(t) => Ok(match t.parse::<u32>() {
                Ok(id) => Self::Id(id),
                Err(_) => Self::Label(t.to_string()),
            }),
        }
    }
}

/// How a pick ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PickOutcome {
    Success,
    /// No usable scene estimate (no table, no valid depth) in time.
    PerceptionFailed,
    ObjectNotFound,
    NoReachableGrasp,
    PlanningFailed,
    /// The sim rejected or aborted a trajectory.
    ExecutionFailed,
    /// The fingers closed on nothing.
    GraspMissed,
    /// Held, but the ground truth says the object did not rise with the hand.
    NotLifted,
}

impl PickOutcome {
    pub fn name(self) -> &'static str {
        match self {
            Self::Success => "Success",
            Self::PerceptionFailed => "PerceptionFailed",
            Self::ObjectNotFound => "ObjectNotFound",
            Self::NoReachableGrasp => "NoReachableGrasp",
            Self::PlanningFailed => "PlanningFailed",
            Self::ExecutionFailed => "ExecutionFailed",
            Self::GraspMissed => "GraspMissed",
            Self::NotLifted => "NotLifted",
        }
    }
}

/// The stages timed, in order.
pub const STAGES: [&str; 8] = [
    "perceive",
    "grasp_ik",
    "plan",
    "kill_losers",
    "execute",
    "approach",
    "grasp",
    "lift",
];

/// What a pick reports.
#[derive(Debug, Clone)]
pub struct PickReport {
    pub outcome: PickOutcome,
    pub detail: String,
    pub object: Option<ObjectEstimate>,
    /// The arm that picked (or last tried), and whether the waist moved with it.
    pub arm: Arm,
    pub torso: bool,
    pub stages_ms: BTreeMap<&'static str, f64>,
    /// From the depth frame's capture to the plan in hand.
    pub sensor_to_plan_ms: Option<f64>,
    /// How far the true object rose (ground truth), metres.
    pub lifted_m: f64,
    /// Whether the arm is back at ready after a failure.
    pub returned_to_ready: bool,
    /// The tool's axis (base frame) at the end of the last final approach, if one ended.
    pub approach_axis: Option<[f64; 3]>,
}

impl PickReport {
    /// The `homearm pick` JSON.
    pub fn json(&self) -> Value {
        let object = self.object.map(|o| {
            json!({
                "id": o.id,
                "label": o.label.as_str().unwrap_or(""),
                "kind": if o.kind == ObjectKind::Cylinder as u32 { "cylinder" } else { "box" },
                "position": o.position,
                "dimensions": o.dimensions,
                "flags": o.flags,
            })
        });
        json!({
            "outcome": self.outcome.name(),
            "object": object,
            "arm": arm_name(self.arm),
            "torso": self.torso,
            "stages_ms": self.stages_ms,
            "lifted_m": self.lifted_m,
            "sensor_to_plan_ms": self.sensor_to_plan_ms,
            "returned_to_ready": self.returned_to_ready,
            "approach_axis": self.approach_axis,
            "detail": self.detail,
        })
    }
}

/// Options of one pick.
#[derive(Debug, Clone)]
pub struct PickOptions {
    pub target: TargetChoice,
    /// Planning time allowed.
    pub deadline: Duration,
    /// The arm to pick with; `None`: the right (the primary arm, as in the paper's experiments),
    /// else the left when the right has no reachable grasp.
    pub arm: Option<Arm>,
}

/// `--arm right|left` (none: either).
pub fn parse_arm(s: Option<&str>) -> Result<Option<Arm>, InputError> {
    match s {
        None => Ok(None),
        Some("right") => Ok(Some(Arm::Right)),
        Some("left") => Ok(Some(Arm::Left)),
        Some(other) => Err(InputError(format!("--arm '{other}': accepted right, left"))),
    }
}

fn arm_name(arm: Arm) -> &'static str {
    match arm {
        Arm::Right => "right",
        Arm::Left => "left",
    }
}

/// The group that moves `arm`, with the waist when `torso`.
fn arm_group(arm: Arm, torso: bool) -> Group {
    match (arm, torso) {
        (Arm::Right, false) => Group::RightArm,
        (Arm::Left, false) => Group::LeftArm,
        (Arm::Right, true) => Group::RightArmWithTorso,
        (Arm::Left, true) => Group::LeftArmWithTorso,
    }
}

/// Finger closure of the open hand (the sim's fully splayed), rad.
const OPEN_RAD: f64 = homearm_sim::FINGER_OPEN;
/// Lift height, metres.
pub const LIFT_M: f64 = 0.10;
/// A pick succeeds when the object rose by at least this share of the lift.
const LIFTED_SHARE: f64 = 0.8;
/// The right shoulder in the base frame (urdf: torso at 0.7 m, shoulder 0.17 m right, 0.4 up).
const RIGHT_SHOULDER: [f64; 3] = [0.0, -0.17, 1.1];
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
/// Time allowed for messages that should come at once (a grasp answer, a fresh estimate).
const ANSWER_WAIT: Duration = Duration::from_secs(5);

/// The ports and models one pick uses.
struct Pick<'a> {
    rt: Runtime,
    system: &'a System,
    robot: Robot,
    settings: PlannerSettings,
    /// The arm picking, whether the waist moves with it, the group's chain and the joint
    /// speeds of the slow moves.
    arm: Arm,
    torso: bool,
    chain: homearm_urdf::Chain,
    vmax: Vec<f64>,
    trajectories: Publisher<JointTrajectory>,
    hands: Publisher<HandCommand>,
    grasps: Publisher<GraspRequest>,
    joints: Subscriber<JointState>,
    status: Subscriber<TrajectoryStatus>,
    range: Subscriber<HandRange>,
    scenes: Subscriber<SceneEstimate>,
    goals: Subscriber<IkGoals>,
    truth: Subscriber<GroundTruth>,
    pool: PoolClient,
    /// When the last race's winning plan arrived.
    plan_ready_at: Option<Instant>,
    /// The outcome of the last pool race.
    plan_outcome: Option<Outcome>,
    /// grasp-ik's first tilted try (degrees) when it has steeper ones after it: answers steeper
    /// than this are a last resort (see [`Pick::steep`]).
    gentle_tilt_deg: Option<f64>,
    next_id: u64,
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

impl<'a> Pick<'a> {
    fn new(system: &'a System, config_dir: &Path) -> Result<Self, String> {
        let robot = Robot::from_settings(&config_dir.join("robot.toml")).map_err(|e| e.to_string())?;
        let settings = PlannerSettings::load(&config_dir.join("planner.toml")).map_err(|e| e.to_string())?;
        let (chain, vmax) = arm_chain(&robot, &settings, arm_group(Arm::Right, false))?;
        let grasp = homearm_grasp_ik::settings::load(&config_dir.join("grasp.toml"))?;
        let gentle_tilt_deg = (grasp.tilted_approach_deg > 0.0 && grasp.tilted_approach_tries > 1)
            .then_some(grasp.tilted_approach_deg);
        let rt = Runtime::new(
            &system.config.ipc,
            &format!("pick-{}", std::process::id()),
            Source::Tool,
            0,
        )
        .map_err(|e| e.to_string())?;
        let e = |e: homearm_runtime::RuntimeError| e.to_string();
        Ok(Self {
            trajectories: rt.publisher(&rt.names.joint_trajectory()).map_err(e)?,
            hands: rt.publisher(&rt.names.hand_command()).map_err(e)?,
            grasps: rt.publisher(&rt.names.grasp_request()).map_err(e)?,
            joints: rt.subscriber(&rt.names.joint_state()).map_err(e)?,
            status: rt.subscriber(&rt.names.trajectory_status()).map_err(e)?,
            range: rt.subscriber(&rt.names.hand_range()).map_err(e)?,
            scenes: rt.subscriber(&rt.names.scene_estimate()).map_err(e)?,
            goals: rt.subscriber(&rt.names.ik_goals()).map_err(e)?,
            truth: rt.subscriber(&rt.names.ground_truth()).map_err(e)?,
            pool: PoolClient::new(system)?,
            plan_ready_at: None,
            plan_outcome: None,
            gentle_tilt_deg,
            rt,
            system,
            robot,
            settings,
            arm: Arm::Right,
            torso: false,
            chain,
            vmax,
            next_id: (std::process::id() as u64) << 32,
        })
    }

    /// Picks with `arm`, and the waist when `torso`, from now on.
    fn set_arm(&mut self, arm: Arm, torso: bool) -> Step<()> {
        if (arm, torso) != (self.arm, self.torso) {
            let (chain, vmax) = arm_chain(&self.robot, &self.settings, arm_group(arm, torso))
                .map_err(|e| (PickOutcome::NoReachableGrasp, e))?;
            (self.arm, self.torso, self.chain, self.vmax) = (arm, torso, chain, vmax);
        }
        Ok(())
    }

    /// The group moving: the arm, with the waist when `torso`.
    fn group(&self) -> Group {
        arm_group(self.arm, self.torso)
    }

    /// The picking group's ready (wing) configuration (the waist upright).
    fn ready(&self) -> Result<Vec<f64>, String> {
        self.robot
            .named_config(self.group().name(), "wing")
            .map(|q| q.to_vec())
            .map_err(|e| e.to_string())
    }

    /// Polls `f` on new messages until it gives a value or `limit` passes.
    fn wait<T>(
        &self,
        limit: Duration,
        mut f: impl FnMut(&Self) -> Result<Option<T>, String>,
    ) -> Result<Option<T>, String> {
        let until = Instant::now() + limit;
        loop {
            if let Some(v) = f(self)? {
                return Ok(Some(v));
            }
            if Instant::now() > until {
                return Ok(None);
            }
            let _ = self.rt.node().wait(Duration::from_millis(1));
        }
    }

    /// The latest joint state's configuration of the picking arm (waits for one).
    fn arm_q(&self) -> Step<Vec<f64>> {
        Ok(self.chain.gather(&self.robot_q()?))
    }

    /// The latest joint state's whole configuration, model joint order (waits for one).
    fn robot_q(&self) -> Step<Vec<f64>> {
        let s = self
            .wait(ANSWER_WAIT, |p| p.joints.latest().map_err(|e| e.to_string()))
            .map_err(|e| (PickOutcome::ExecutionFailed, e))?
            .ok_or((
                PickOutcome::ExecutionFailed,
                "no joint state from the sim".to_string(),
            ))?;
        if s.len as usize != self.robot.model.dof() {
            return Err((
                PickOutcome::ExecutionFailed,
                format!(
                    "joint state of {} joints, the model has {}",
                    s.len,
                    self.robot.model.dof()
                ),
            ));
        }
        Ok(s.position[..s.len as usize].to_vec())
    }

    /// Sends a timed trajectory of the picking arm and waits until the sim has executed it.
    fn execute(&mut self, t: &Timed) -> Step<()> {
        self.next_id += 1;
        let id = self.next_id;
        self.trajectories
            .publish(&self.rt.clock, 0, |m| {
                m.trajectory_id = id;
                m.group = self.group() as u32;
                let (n, points) = t.write_points(&mut m.time_s, &mut m.positions, &mut m.velocities);
                m.n_joints = n as u32;
                m.n_points = points as u32;
            })
            .map_err(|e| (PickOutcome::ExecutionFailed, e.to_string()))?;
        let limit = Duration::from_secs_f64(t.duration() + 3.0);
        let state = self
            .wait(limit, |p| {
                let mut done = None;
                p.status
                    .receive(|s| {
                        if s.trajectory_id == id && s.state != ExecutionState::Executing as u32 {
                            done = Some(s.state);
                        }
                    })
                    .map_err(|e| e.to_string())?;
                Ok(done)
            })
            .map_err(|e| (PickOutcome::ExecutionFailed, e))?;
        match state {
            Some(s) if s == ExecutionState::Succeeded as u32 => Ok(()),
            Some(s) => Err((
                PickOutcome::ExecutionFailed,
                format!("trajectory {id} ended in state {s} (rejected or aborted; see the sim's faults)"),
            )),
            None => Err((
                PickOutcome::ExecutionFailed,
                format!("trajectory {id} not finished within {:.1} s", limit.as_secs_f64()),
            )),
        }
    }

    /// A slow straight joint-space move from the current configuration to `to`.
    fn move_to(&mut self, to: &[f64]) -> Step<()> {
        let from = self.arm_q()?;
        if from.iter().zip(to).all(|(a, b)| (a - b).abs() < 1e-3) {
            return Ok(());
        }
        let t = parameterize(
            &[from, to.to_vec()],
            &self.vmax,
            &self.settings.timing,
            MAX_TRAJ_POINTS,
        );
        self.execute(&t)
    }

    /// Moves the tool by `delta` (base frame) in a straight line keeping its orientation: IK in
    /// steps of at most 1 cm, each from the last (no jump to another arm branch). With
    /// `yaw_free` the tool may also turn about the vertical, a few degrees a step, where the
    /// unturned step is out of reach (a lift: a held object stays upright). When a step is
    /// unreachable the move goes as far as it can if that is at least `min_share` of it, else
    /// fails with `outcome`.
    fn move_tool(
        &mut self,
        delta: &Vector3<f64>,
        min_share: f64,
        outcome: PickOutcome,
        yaw_free: bool,
    ) -> Step<()> {
        let q = self.arm_q()?;
        let start = self.chain.fk(&q);
        let steps = ((delta.norm() / CARTESIAN_STEP_M).ceil() as usize).max(1);
        let mut ik = IkSolver::new(self.chain.clone(), IkOptions::default());
        let mut path = vec![q.clone()];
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
                    return Err((
                        outcome,
                        format!(
                            "no IK solution moving the tool by {:.3} m (step {k} of {steps})",
                            delta.norm()
                        ),
                    ));
                }
            }
        }
        let t = parameterize(&path, &self.vmax, &self.settings.timing, MAX_TRAJ_POINTS);
        self.execute(&t)
    }

    fn hand(&self, mode: HandMode, closure_rad: f64) -> Step<()> {
        self.hands
            .publish(&self.rt.clock, 0, |h| {
                h.arm = self.arm as u32;
                h.mode = mode as u32;
                h.closure_rad = closure_rad;
                h.max_effort_nm = 1.0;
            })
            .map_err(|e| (PickOutcome::ExecutionFailed, e.to_string()))
    }

    /// Opens the hand fully and waits until the fingers are open (a closed or half-open hand
    /// approaching a wide object would start with its fingers inside it).
    fn open_hand(&self) -> Step<()> {
        let opened = self
            .wait(Duration::from_secs(3), |p| {
                p.hand(HandMode::Open, OPEN_RAD).map_err(|e| e.1)?;
                let mut open = None;
                p.range
                    .receive(|r| {
                        if r.closure_rad[p.arm as usize] <= OPEN_RAD + 0.05 {
                            open = Some(());
                        }
                    })
                    .map_err(|e| e.to_string())?;
                if open.is_none() {
                    std::thread::sleep(Duration::from_millis(20));
                }
                Ok(open)
            })
            .map_err(|e| (PickOutcome::ExecutionFailed, e))?;
        opened.ok_or((PickOutcome::ExecutionFailed, "the hand did not open".to_string()))
    }

    fn latest_range(&self) -> Step<HandRange> {
        self.wait(ANSWER_WAIT, |p| p.range.latest().map_err(|e| e.to_string()))
            .map_err(|e| (PickOutcome::ExecutionFailed, e))?
            .map(|b| *b)
            .ok_or((PickOutcome::ExecutionFailed, "no hand range reading".to_string()))
    }

    /// The next ground-truth message.
    fn truth(&self) -> Step<GroundTruth> {
        let _ = self.truth.latest();
        self.wait(ANSWER_WAIT, |p| p.truth.latest().map_err(|e| e.to_string()))
            .map_err(|e| (PickOutcome::NotLifted, e))?
            .map(|b| *b)
            .ok_or((PickOutcome::NotLifted, "no ground truth from the sim".to_string()))
    }

    /// The first usable scene estimate captured after `after_ns` (system clock).
    fn perceive(&self, after_ns: u64) -> Step<Box<SceneEstimate>> {
        let mut last_status = None;
        let found = self
            .wait(ANSWER_WAIT, |p| {
                let mut got = None;
                p.scenes
                    .receive(|s| {
                        if s.header.source_stamp_ns > after_ns {
                            last_status = Some(s.status);
                            if s.status == SceneStatus::Ok as u32 {
                                let mut b = SceneEstimate::boxed_zeroed();
                                *b = *s;
                                got = Some(b);
                            }
                        }
                    })
                    .map_err(|e| e.to_string())?;
                Ok(got)
            })
            .map_err(|e| (PickOutcome::PerceptionFailed, e))?;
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
    fn grasp(&mut self, object: &ObjectEstimate) -> Step<Vec<GraspGoal>> {
        self.next_id += 1;
        let id = self.next_id;
        self.grasps
            .publish(&self.rt.clock, 0, |r| {
                r.request_id = id;
                r.target_kind = TargetKind::Object as u32;
                r.object_id = object.id;
                r.target_position = object.position;
                r.arm = self.arm as u32;
                r.with_torso = self.torso as u32;
                r.goal_choice = GoalChoice::Natural as u32;
                r.max_goals = MAX_IK_GOALS as u32;
            })
            .map_err(|e| (PickOutcome::NoReachableGrasp, e.to_string()))?;
        let answer = self
            .wait(ANSWER_WAIT, |p| {
                let mut got = None;
                p.goals
                    .receive(|g| {
                        if g.request_id == id {
                            got = Some(*g);
                        }
                    })
                    .map_err(|e| e.to_string())?;
                Ok(got)
            })
            .map_err(|e| (PickOutcome::NoReachableGrasp, e))?
            .ok_or((
                PickOutcome::NoReachableGrasp,
                "grasp-ik did not answer".to_string(),
            ))?;
        if answer.status != GraspStatus::Ok as u32 || answer.n_goals == 0 {
            return Err((
                PickOutcome::NoReachableGrasp,
                format!(
                    "grasp-ik, object {} with the {} arm{}: {}",
                    object.id,
                    arm_name(self.arm),
                    if self.torso { " and the waist" } else { "" },
                    if answer.status == GraspStatus::Ok as u32 {
                        "no goals"
                    } else {
                        GraspStatus::describe(answer.status)
                    }
                ),
            ));
        }
        Ok(answer.goals[..answer.n_goals as usize]
            .iter()
            .map(|g| {
                // The answer is validated: its grasp poses are rigid.
                let tilt_deg = rigid_pose(&g.grasp_position, &g.grasp_quat).map_or(0.0, |pose| {
                    (-(pose.rotation * Vector3::z()).z)
                        .clamp(-1.0, 1.0)
                        .asin()
                        .to_degrees()
                });
                GraspGoal {
                    q: g.q[..g.n_joints as usize].to_vec(),
                    grasp_index: g.grasp_index,
                    tilt_deg,
                }
            })
            .collect())
    }

    /// Whether every goal of an answer approaches steeper than grasp-ik's first tilted try (its
    /// later, steeper tries, or a box's top grasp): such grasps fail more often (the fingers
    /// close on a tilted section), so pick takes one only when no target has a gentler one.
    fn steep(&self, goals: &[GraspGoal]) -> bool {
        self.gentle_tilt_deg
            .is_some_and(|gentle| goals.iter().all(|g| g.tilt_deg > gentle + STEEP_TOL_DEG))
    }

    /// Races the pool from the current configuration to one of `goals`; the trajectory, the kill
    /// time and the index of the goal reached.
    fn plan(
        &mut self,
        goals: &[Vec<f64>],
        target: Option<u32>,
        deadline: Duration,
    ) -> Step<(Timed, f64, usize)> {
        self.plan_outcome = None;
        let robot = self.robot_q()?;
        let start = self.chain.gather(&robot);
        let kind = PlannerKind::TrajOpt as u32;
        let members =
            pool_members(self.system, &self.settings, kind, PlannerChoice::TrajOpt).map_err(|e| match e {
                LifecycleError::Input(i) => (PickOutcome::PlanningFailed, i.0),
                LifecycleError::Failed(m) => (PickOutcome::PlanningFailed, m),
            })?;
        let ask = PoolAsk {
            group: self.group(),
            start: &start,
            robot: Some(&robot),
            goals,
            target_object: target,
            scene_seq: LATEST_SCENE,
            seed_names: self.settings.seeds.iter().map(|s| s.name.clone()).collect(),
        };
        let raced = self
            .pool
            .race(&ask, kind, &members, deadline)
            .map_err(|e| (PickOutcome::PlanningFailed, e))?;
        self.plan_ready_at = raced.winner_at;
        let (r, kill_ms) = (raced.result, raced.kill_ms);
        self.plan_outcome = Some(r.plan.outcome);
        match (r.plan.outcome, r.plan.trajectory) {
            (Outcome::Success, Some(t)) => Ok((t, kill_ms, r.plan.goal_index.unwrap_or(0))),
            (o, _) => Err((
                PickOutcome::PlanningFailed,
                format!(
                    "{o:?}: {}",
                    if r.plan.detail.is_empty() {
                        o.describe()
                    } else {
                        &r.plan.detail
                    }
                ),
            )),
        }
    }
}

/// The chain of `arm`'s group and its joint speeds for the slow moves.
fn arm_chain(
    robot: &Robot,
    settings: &PlannerSettings,
    group: Group,
) -> Result<(homearm_urdf::Chain, Vec<f64>), String> {
    let chain = robot.group(group.name()).map_err(|e| e.to_string())?.clone();
    let vmax = chain
        .joints
        .iter()
        .map(|&j| robot.model.joints[j].limits.velocity * settings.timing.velocity_scale * SLOW)
        .collect();
    Ok((chain, vmax))
}

/// The objects `choice` may mean among an estimate's objects, best first: the one with the id;
/// those with the label, nearest the right shoulder first; every graspable cylinder, nearest
/// first. A box partly unseen (cut by the sensor's minimum range or the frame's edge) comes after
/// every box seen whole: its footprint is a lower bound, and the hand closes across it (a cut
/// cylinder's radius and axis come from the arc seen).
pub fn select_targets(est: &SceneEstimate, choice: &TargetChoice) -> Result<Vec<ObjectEstimate>, String> {
    let objects = &est.objects[..(est.n_objects as usize).min(est.objects.len())];
    let seen = || {
        objects
            .iter()
            .map(|o| format!("{} ({})", o.id, o.label.as_str().unwrap_or("")))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let shoulder = Vector3::from(RIGHT_SHOULDER);
    let by_distance = |a: &&ObjectEstimate, b: &&ObjectEstimate| {
        let d = |o: &ObjectEstimate| (Vector3::from(o.position) - shoulder).norm();
        d(a).total_cmp(&d(b))
    };
    let mut found: Vec<ObjectEstimate> = objects
        .iter()
        .filter(|o| match choice {
            TargetChoice::Id(id) => o.id == *id,
            TargetChoice::Label(l) => o.label.as_str() == Some(l.as_str()),
            TargetChoice::Nearest => {
                o.kind == ObjectKind::Cylinder as u32 && cylinder_fits_open_hand(o.dimensions[0])
            }
        })
        .copied()
        .collect();
    let cut_box = |o: &ObjectEstimate| o.kind == ObjectKind::Box as u32 && o.flags != 0;
    found.sort_by(|a, b| cut_box(a).cmp(&cut_box(b)).then_with(|| by_distance(&a, &b)));
    if !found.is_empty() {
        return Ok(found);
    }
    Err(match choice {
        TargetChoice::Id(id) => format!("no object with track id {id}; seen: {}", seen()),
        TargetChoice::Label(l) => format!("no object labelled '{l}'; seen: {}", seen()),
        TargetChoice::Nearest => format!("no graspable cylinder; seen: {}", seen()),
    })
}

/// Runs one pick on a running system.
pub fn pick(system: &System, config_dir: &Path, o: &PickOptions) -> Result<PickReport, String> {
    let mut p = Pick::new(system, config_dir)?;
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
    };
    if let Some(arm) = o.arm {
        p.set_arm(arm, false).map_err(|e| e.1)?;
    }
    let result = run(&mut p, o, &mut report);
    (report.arm, report.torso) = (p.arm, p.torso);
    if let Err((outcome, detail)) = result {
        report.outcome = outcome;
        report.detail = detail;
        let _ = p.hand(HandMode::Open, OPEN_RAD);
        report.returned_to_ready = go_ready(&mut p, o.deadline, outcome).is_ok();
    }
    Ok(report)
}

/// The arm is at ready within this per joint, rad.
const READY_TOL_RAD: f64 = 0.02;
/// The arm counts as hanging (and goes to ready straight) within this per joint, rad: the
/// straight move from that close to hang passes where the one from hang does.
const HANG_TOL_RAD: f64 = 0.1;

/// Takes the picking arm to ready: nothing when it is there; straight from hang (the start
/// pose, clear of the table); from anywhere else (a grasp or a lift, the hand perhaps still
/// around an object, which is in the planner's world) it backs off along the tool's axis as far
/// as it can, up to 6 cm, and the pool plans the way back.
fn go_ready(p: &mut Pick<'_>, deadline: Duration, outcome: PickOutcome) -> Step<()> {
    let ready = p.ready().map_err(|e| (outcome, e))?;
    let hang = p
        .robot
        .named_config(p.group().name(), "hang")
        .map_err(|e| (outcome, e.to_string()))?
        .to_vec();
    let here = p.arm_q()?;
    let near = |q: &[f64], tol: f64| here.iter().zip(q).all(|(a, b)| (a - b).abs() < tol);
    if near(&ready, READY_TOL_RAD) {
        return Ok(());
    }
    if near(&hang, HANG_TOL_RAD) {
        return p.move_to(&ready);
    }
    let axis = p.chain.fk(&here).rotation * Vector3::z();
    let _ = p.move_tool(&(-axis * RETREAT_M), 0.0, outcome, false);
    let (t, _, _) = p.plan(std::slice::from_ref(&ready), None, deadline)?;
    p.execute(&t)
}

/// Adds the time since `t0` to a stage (a retried grasp runs some stages twice).
fn stage(report: &mut PickReport, name: &'static str, t0: Instant) {
    *report.stages_ms.entry(name).or_default() += t0.elapsed().as_secs_f64() * 1e3;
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
fn approach(p: &mut Pick<'_>, target: &ObjectEstimate) -> Step<Vector3<f64>> {
    // How far the face the palm approaches lies before the grasp centre: a cylinder's radius; for
    // a box (its end face, or a long face when the box fits the hand that way too, whichever the
    // tool points at) half the box's extent toward it, at most the depth grasp-ik puts the grasp
    // centre behind the face for the width across.
    let d = target.dimensions;
    let mut axis = p.chain.fk(&p.arm_q()?).rotation * Vector3::z();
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
        let q = p.arm_q()?;
        let tool = p.chain.fk(&q);
        axis = tool.rotation * Vector3::z();
        let r = p.latest_range()?;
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
        p.move_tool(&(axis * step), 1.0, PickOutcome::NoReachableGrasp, false)?;
    }
    Ok(axis)
}

/// Closes the hand; `None` once it holds an object, else the closure it stopped at.
fn close_hand(p: &mut Pick<'_>) -> Step<Option<f64>> {
    p.hand(HandMode::Close, homearm_sim::FINGER_CLOSED)?;
    let mut closure = 0.0;
    let held = p
        .wait(Duration::from_secs(3), |p| {
            let mut h = None;
            p.range
                .receive(|r| {
                    closure = r.closure_rad[p.arm as usize];
                    if r.holding[p.arm as usize] == 1 {
                        h = Some(());
                    }
                })
                .map_err(|e| e.to_string())?;
            Ok(h)
        })
        .map_err(|e| (PickOutcome::GraspMissed, e))?;
    Ok(if held.is_some() { None } else { Some(closure) })
}

/// The survey from where the arms are: the target and the arm (and waist) with a reachable grasp
/// of it, and that grasp's goals. The first candidate with a reachable grasp (with no --object:
/// the nearest graspable cylinder, up to MAX_CANDIDATES of them), by the right arm, else the
/// left, else either with the waist bending; a steep answer (see `Pick::steep`) is kept until
/// every candidate has been asked.
fn survey(
    p: &mut Pick<'_>,
    o: &PickOptions,
    report: &mut PickReport,
) -> Step<(ObjectEstimate, Vec<GraspGoal>)> {
    let t0 = Instant::now();
    let survey = p.perceive(p.rt.clock.now_ns())?;
    stage(report, "perceive", t0);
    let candidates = select_targets(&survey, &o.target).map_err(|e| (PickOutcome::ObjectNotFound, e))?;
    let t0 = Instant::now();
    let mut chosen = None;
    let mut steep = None;
    let mut tried = Vec::new();
    'search: for target in candidates.into_iter().take(MAX_CANDIDATES) {
        report.object = Some(target);
        let arms = match o.arm {
            Some(a) => vec![a],
            None => vec![Arm::Right, Arm::Left],
        };
        for (torso, arm) in [false, true]
            .into_iter()
            .flat_map(|t| arms.iter().map(move |&a| (t, a)))
        {
            p.set_arm(arm, torso)?;
            match p.grasp(&target) {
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
    stage(report, "grasp_ik", t0);
    chosen.ok_or_else(|| (PickOutcome::NoReachableGrasp, tried.join("; ")))
}

fn run(p: &mut Pick<'_>, o: &PickOptions, report: &mut PickReport) -> Step<()> {
    let (target, survey_goals) = survey(p, o, report)?;
    // To ready, then a fresh estimate and goals from there: the plan starts from this frame.
    p.open_hand()?;
    go_ready(p, o.deadline, PickOutcome::ExecutionFailed)?;
    let t0 = Instant::now();
    let mut est = p.perceive(p.rt.clock.now_ns())?;
    stage(report, "perceive", t0);
    let mut target = tracked(&est, target);
    report.object = Some(target);
    let t0 = Instant::now();
    // The survey's goals when the target is no longer seen (the arm may hide it now).
    let mut goals = p.grasp(&target).unwrap_or(survey_goals);
    stage(report, "grasp_ik", t0);
    let mut attempt = 0;
    let mut asked_again = false;
    let before = loop {
        attempt += 1;
        let t0 = Instant::now();
        let qs: Vec<Vec<f64>> = goals.iter().map(|g| g.q.clone()).collect();
        let (trajectory, kill_ms, reached) = match p.plan(&qs, Some(target.id), o.deadline) {
            Ok(r) => r,
            // The members plan in perception's latest estimate, grasp-ik answered from an
            // earlier one: its goals may collide with an object seen a little differently now.
            // Once, fresh goals from a fresh estimate.
            Err((outcome, why))
                if attempt == 1 && !asked_again && p.plan_outcome == Some(Outcome::GoalInCollision) =>
            {
                asked_again = true;
                attempt = 0;
                *report.stages_ms.entry("plan").or_default() += t0.elapsed().as_secs_f64() * 1e3;
                let t0 = Instant::now();
                est = p.perceive(p.rt.clock.now_ns())?;
                stage(report, "perceive", t0);
                target = tracked(&est, target);
                report.object = Some(target);
                let t0 = Instant::now();
                goals = p
                    .grasp(&target)
                    .map_err(|(_, e)| (outcome, format!("{why}; asked grasp-ik again: {e}")))?;
                stage(report, "grasp_ik", t0);
                continue;
            }
            Err(e) => return Err(e),
        };
        // Planning ends with the winner's result; the kill report after it is kill_losers.
        let planned = p
            .plan_ready_at
            .map(|w| w.duration_since(t0))
            .unwrap_or(t0.elapsed());
        *report.stages_ms.entry("plan").or_default() += planned.as_secs_f64() * 1e3;
        if attempt == 1 {
            report.stages_ms.insert("kill_losers", kill_ms);
            // From the frame's capture to the winning plan's arrival (not to the kill report).
            let since_ready = p
                .plan_ready_at
                .map(|t| t.elapsed().as_nanos() as u64)
                .unwrap_or(0);
            let ready_ns = p.rt.clock.now_ns().saturating_sub(since_ready);
            report.sensor_to_plan_ms = Some(ready_ns.saturating_sub(est.header.source_stamp_ns) as f64 / 1e6);
        }
        let t0 = Instant::now();
        p.execute(&trajectory)?;
        stage(report, "execute", t0);
        let t0 = Instant::now();
        let axis = approach(p, &target)?;
        report.approach_axis = Some(axis.into());
        stage(report, "approach", t0);
        let t0 = Instant::now();
        let before = p.truth()?;
        let closure = close_hand(p)?;
        stage(report, "grasp", t0);
        let Some(closure) = closure else {
            break before;
        };
        let why = format!(
            "the fingers closed on nothing (closure {closure:.2} rad{})",
            if closure >= homearm_sim::FINGER_CLOSED - 0.05 {
                ", fully closed: the object was not between them"
            } else {
                ", stopped on something not enclosed"
            }
        );
        // Another approach angle: back off, open, drop the goals of this grasp pose, replan.
        let angle = goals[reached.min(goals.len() - 1)].grasp_index;
        goals.retain(|g| g.grasp_index != angle);
        if attempt >= GRASP_ATTEMPTS || goals.is_empty() {
            return Err((PickOutcome::GraspMissed, why));
        }
        p.open_hand()?;
        p.move_tool(&(-axis * RETREAT_M), 1.0, PickOutcome::GraspMissed, false)
            .map_err(|(o, d)| (o, format!("{why}; backing off: {d}")))?;
    };
    let t0 = Instant::now();
    p.move_tool(
        &Vector3::new(0.0, 0.0, LIFT_M),
        LIFTED_SHARE,
        PickOutcome::ExecutionFailed,
        true,
    )?;
    stage(report, "lift", t0);
    let after = p.truth()?;
    let held_id = after.held[p.arm as usize];
    let z = |g: &GroundTruth| {
        (0..g.n_objects as usize)
            .find(|&k| g.ids[k] == held_id)
            .map(|k| g.positions[k][2])
    };
    report.lifted_m = match (z(&before), z(&after)) {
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

/// Time allowed for a system this command starts to come up.
const STARTUP: Duration = Duration::from_secs(30);

/// `homearm pick`: attaches to the running system, or starts it (on `scene` when given) and
/// stops it afterwards.
pub fn pick_with_system(
    system: &System,
    config_dir: &Path,
    scene: Option<&Path>,
    o: &PickOptions,
) -> Result<PickReport, LifecycleError> {
    let running = crate::lifecycle::running_supervisor(system).is_some();
    if let Some(s) = scene {
        homearm_scene::Scene::load(s).map_err(|e| LifecycleError::Input(InputError(e.to_string())))?;
        if running {
            return Err(LifecycleError::Input(InputError(format!(
                "--scene {}: a system already runs for prefix '{}' on its own scene; `homearm down` first, or drop --scene",
                s.display(),
                system.config.ipc.prefix
            ))));
        }
    }
    let sys = match scene {
        Some(s) => crate::system::with_scene(system, s).map_err(LifecycleError::Input)?,
        None => system.clone(),
    };
    if !running {
        crate::lifecycle::up_detached(&sys, STARTUP)?;
    }
    let r = pick(&sys, config_dir, o).map_err(LifecycleError::Failed);
    if !running {
        crate::lifecycle::down(&sys, Duration::from_secs(10))?;
    }
    r
}

#[cfg(test)]
mod tests {
    use super::*;
    use homearm_ipc_types::perception::{OBJECT_AT_FRAME_EDGE, OBJECT_TOO_CLOSE};
    use homearm_ipc_types::wire::Label;

    fn object(id: u32, kind: ObjectKind, label: &str, x: f64, flags: u32) -> ObjectEstimate {
        let mut e = SceneEstimate::boxed_zeroed();
        let o = &mut e.objects[0];
        o.id = id;
        o.kind = kind as u32;
        o.label = Label::new(label);
        o.position = [x, RIGHT_SHOULDER[1], 0.78];
        o.quat = [0.0, 0.0, 0.0, 1.0];
        o.dimensions = if kind == ObjectKind::Box {
            [0.08, 0.06, 0.07]
        } else {
            [0.03, 0.12, 0.0]
        };
        o.flags = flags;
        *o
    }

    /// Nearest first, but a box partly unseen after every box seen whole; a cut cylinder keeps
    /// its place.
    #[test]
    fn a_cut_box_is_picked_after_the_boxes_seen_whole() {
        let mut e = SceneEstimate::boxed_zeroed();
        let objects = [
            object(1, ObjectKind::Box, "tea_box", 0.45, OBJECT_TOO_CLOSE),
            object(2, ObjectKind::Box, "tea_box", 0.75, 0),
            object(3, ObjectKind::Box, "tea_box", 0.55, OBJECT_AT_FRAME_EDGE),
            object(4, ObjectKind::Box, "tea_box", 0.65, 0),
            object(5, ObjectKind::Cylinder, "can", 0.45, OBJECT_TOO_CLOSE),
            object(6, ObjectKind::Cylinder, "can", 0.60, 0),
        ];
        e.objects[..objects.len()].copy_from_slice(&objects);
        e.n_objects = objects.len() as u32;
        let ids =
            |c: TargetChoice| -> Vec<u32> { select_targets(&e, &c).unwrap().iter().map(|o| o.id).collect() };
        assert_eq!(ids(TargetChoice::Label("tea_box".into())), [4, 2, 1, 3]);
        assert_eq!(ids(TargetChoice::Label("can".into())), [5, 6]);
        assert_eq!(ids(TargetChoice::Nearest), [5, 6]);
        assert!(select_targets(&e, &TargetChoice::Label("jar".into())).is_err());
    }
}
