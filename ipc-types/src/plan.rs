//! Planning: the request broadcast to the planner pool, and each member's result.

use iceoryx2::prelude::ZeroCopySend;

use crate::command::{MAX_TRAJ_JOINTS, MAX_TRAJ_POINTS};
use crate::grasp::{MAX_GOAL_JOINTS, MAX_IK_GOALS};
use crate::header::Header;
use crate::wire::payload;

/// Which planner to run.
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PlannerKind {
    TrajOpt = 0,
    BiRrt = 1,
    /// TrajOpt seeds and BiRRT racing.
    Portfolio = 2,
}

impl PlannerKind {
    pub const MAX: u32 = 2;
}

/// The bit of planner code `kind` in a heartbeat's `answers_planners` (0 for a code beyond
/// [`PlannerKind::MAX`]).
pub fn planner_bit(kind: u32) -> u32 {
    if kind > PlannerKind::MAX { 0 } else { 1 << kind }
}

/// `scene_seq`: plan among the objects perception saw last (estimates' sequence numbers start at 1).
pub const LATEST_SCENE: u64 = 0;
/// `scene_seq`: plan among the objects of the member's scene file.
pub const SCENE_FILE: u64 = u64::MAX;

/// What the planned group's hand holds: nothing, a cylinder or a box.
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HeldKind {
    None = 0,
    Cylinder = 1,
    Box = 2,
}

impl HeldKind {
    pub const MAX: u32 = 2;
}

/// An object in the planned group's hand: while held it moves with the hand and is planned as
/// part of the robot (against the world and the robot's other links; not the hand's).
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("homearm::HeldObject::v1")]
pub struct HeldObject {
    /// A [`HeldKind`] code.
    pub kind: u32,
    /// The object's id in the scene the request plans in, left out of the world while held
    /// ([`crate::perception::NO_OBJECT`]: it is not there).
    pub object_id: u32,
    /// Cylinder: radius, height, 0 (perception's convention; its axis the object frame's z);
    /// box: full extents along x, y, z. Metres, positive.
    pub dimensions: [f64; 3],
    /// The object's centre in the frame of the group's tip link (the tool), metres.
    pub tip_from_object_position: [f64; 3],
    /// Its orientation there (x, y, z, w).
    pub tip_from_object_quat: crate::wire::Quat,
    /// Its mass, kg (0: unknown; the planners then take the arm as unloaded).
    pub mass_kg: f64,
}

impl HeldObject {
    /// Its fields as part of a payload's validation (the field names `held.*`): nothing is
    /// looked at when nothing is held.
    pub(crate) fn check(&self, c: &crate::wire::Check) -> Result<(), crate::wire::ValidationError> {
        c.code("held.kind", self.kind, HeldKind::MAX)?;
        if self.kind == HeldKind::None as u32 {
            return Ok(());
        }
        c.finite("held.dimensions", &self.dimensions)?;
        let used = if self.kind == HeldKind::Cylinder as u32 {
            2
        } else {
            3
        };
        if self.dimensions[..used].iter().any(|d| *d <= 0.0) {
            return Err(c.err(
                "held.dimensions",
                "a cylinder's radius and height, a box's three extents, must be > 0",
            ));
        }
        c.finite("held.tip_from_object_position", &self.tip_from_object_position)?;
        c.unit_quat("held.tip_from_object_quat", &self.tip_from_object_quat)?;
        c.finite("held.mass_kg", &[self.mass_kg])?;
        if self.mass_kg < 0.0 {
            return Err(c.err("held.mass_kg", "a mass must be >= 0"));
        }
        Ok(())
    }
}

/// Plan from `start` to the first reachable of the ranked `goals` before the deadline.
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("homearm::PlanRequest::v4")]
pub struct PlanRequest {
    pub header: Header,
    pub request_id: u64,
    /// Time allowed from receipt, nanoseconds.
    pub deadline_ns: u64,
    /// Which scene to plan in: the header sequence number of the scene estimate the request's
    /// goals came from (a member keeps the last few usable ones; one it no longer holds, or
    /// [`LATEST_SCENE`], means the latest; the member's scene file until one has arrived), or
    /// [`SCENE_FILE`] (the member's scene file, whose object ids `homearm plan` uses).
    pub scene_seq: u64,
    pub start: [f64; MAX_GOAL_JOINTS],
    pub goals: [[f64; MAX_GOAL_JOINTS]; MAX_IK_GOALS],
    /// A [`crate::command::Group`] code.
    pub group: u32,
    pub n_joints: u32,
    pub n_goals: u32,
    /// A [`PlannerKind`] code.
    pub planner: u32,
    /// The grasp target, left out of the collision world ([`crate::perception::NO_OBJECT`]: none).
    pub target_object_id: u32,
    /// Entries of `robot` in use: the model's joint count, or 0 for the member's default (both
    /// arms hanging, the neck at the table).
    pub n_robot: u32,
    /// The whole robot's configuration (model joint order) around the planned group, whose own
    /// joints `start` overrides: where the other arm, the waist and the neck are.
    pub robot: [f64; crate::sim::MAX_JOINTS],
    /// What the group's hand holds (kind [`HeldKind::None`]: nothing).
    pub held: HeldObject,
}

payload!(PlanRequest, "homearm::PlanRequest::v4", |s, c| {
    c.code("group", s.group, crate::command::Group::MAX)?;
    c.code("planner", s.planner, PlannerKind::MAX)?;
    let j = c.len("n_joints", s.n_joints, MAX_GOAL_JOINTS)?;
    let n = c.len("n_goals", s.n_goals, MAX_IK_GOALS)?;
    c.finite("start", &s.start[..j])?;
    let r = c.len("n_robot", s.n_robot, crate::sim::MAX_JOINTS)?;
    c.finite("robot", &s.robot[..r])?;
    for (i, g) in s.goals[..n].iter().enumerate() {
        c.finite(&format!("goals[{i}]"), &g[..j])?;
    }
    s.held.check(&c)
});

/// What a planning attempt ended with.
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PlanOutcome {
    Success = 0,
    NoIkSolution = 1,
    StartInCollision = 2,
    GoalInCollision = 3,
    Infeasible = 4,
    Timeout = 5,
    Cancelled = 6,
}

impl PlanOutcome {
    pub const MAX: u32 = 6;
}

/// Where a member's planning time went, per stage, nanoseconds (see `homearm_planner::Profile`).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("homearm::StageProfile::v1")]
pub struct StageProfile {
    pub qp_ns: u64,
    pub qp_setup_ns: u64,
    pub qp_formulate_ns: u64,
    pub eval_ns: u64,
    pub search_ns: u64,
    pub validate_ns: u64,
    pub timing_ns: u64,
    /// TrajOpt subproblems solved (or tried).
    pub qps: u32,
    /// Of them, those the banded solver left to Clarabel (0 in recordings made before it).
    pub qp_fallbacks: u32,
}

/// One pool member's result: the outcome and, on success, a validated, time-parameterised trajectory.
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("homearm::PlanResult::v3")]
pub struct PlanResult {
    pub header: Header,
    pub request_id: u64,
    /// Planning time from receipt of the request, nanoseconds.
    pub plan_ns: u64,
    pub max_joint_velocity: f64,
    pub min_clearance_m: f64,
    /// A [`PlanOutcome`] code.
    pub outcome: u32,
    /// A [`PlannerKind`] code.
    pub planner: u32,
    /// The seed index within the pool.
    pub seed: u32,
    pub iterations: u32,
    /// Index into the request's goals of the goal reached.
    pub goal_index: u32,
    pub n_joints: u32,
    pub n_points: u32,
    /// 1 if dense validation passed.
    pub valid: u32,
    pub profile: StageProfile,
    pub time_s: [f64; MAX_TRAJ_POINTS],
    pub positions: [[f64; MAX_TRAJ_JOINTS]; MAX_TRAJ_POINTS],
    pub velocities: [[f64; MAX_TRAJ_JOINTS]; MAX_TRAJ_POINTS],
}

payload!(PlanResult, "homearm::PlanResult::v3", |s, c| {
    c.code("outcome", s.outcome, PlanOutcome::MAX)?;
    c.code("planner", s.planner, PlannerKind::MAX)?;
    c.code("valid", s.valid, 1)?;
    if s.outcome == PlanOutcome::Success as u32 && s.valid != 1 {
        return Err(c.err("valid", "a Success must carry a validated trajectory"));
    }
    let j = c.len("n_joints", s.n_joints, MAX_TRAJ_JOINTS)?;
    let n = c.len("n_points", s.n_points, MAX_TRAJ_POINTS)?;
    c.finite("time_s", &s.time_s[..n])?;
    for i in 0..n {
        c.finite(&format!("positions[{i}]"), &s.positions[i][..j])?;
        c.finite(&format!("velocities[{i}]"), &s.velocities[i][..j])?;
    }
    c.finite("checks", &[s.max_joint_velocity, s.min_clearance_m])
});

/// Capacity of the killed-loser list of a [`PoolRace`].
pub const MAX_POOL_LOSERS: usize = 16;

/// The supervisor's report of one race: the winner, and the losers it killed and respawns.
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("homearm::PoolRace::v1")]
pub struct PoolRace {
    pub header: Header,
    pub request_id: u64,
    /// From the winner's result sent (its header stamp, the monotonic clock) to every killed
    /// loser reaped, ns: the supervisor sleeps until a result arrives, then kills.
    pub kill_losers_ns: u64,
    pub winner_pid: u32,
    /// The winner's seed index.
    pub winner_seed: u32,
    pub n_killed: u32,
    pub _pad: u32,
    pub killed_pids: [u32; MAX_POOL_LOSERS],
}

payload!(PoolRace, "homearm::PoolRace::v1", |s, c| {
    c.len("n_killed", s.n_killed, MAX_POOL_LOSERS)?;
    Ok(())
});
