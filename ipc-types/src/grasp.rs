//! Grasp/IK: the request for a target, and the ranked IK goals answering it.

use iceoryx2::prelude::ZeroCopySend;

use crate::header::Header;
use crate::wire::{Quat, Vec3, payload};

/// What a grasp request targets.
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TargetKind {
    /// An object of the latest scene estimate, by id.
    Object = 0,
    /// A position on a table (an object centre), base frame.
    Position = 1,
    /// A full tool pose, base frame.
    Pose = 2,
}

impl TargetKind {
    pub const MAX: u32 = 2;
}

/// How goals are chosen among IK solutions.
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GoalChoice {
    /// Sorted by weighted distance to the natural configuration (the paper's Algorithm 2).
    Natural = 0,
    /// In random order (the paper's natural-versus-random experiment).
    Random = 1,
}

impl GoalChoice {
    pub const MAX: u32 = 1;
}

/// Ask grasp/IK for ranked goal configurations.
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("homearm::GraspRequest::v5")]
pub struct GraspRequest {
    pub header: Header,
    pub request_id: u64,
    pub target_position: Vec3,
    /// Used for [`TargetKind::Pose`] only.
    pub target_quat: Quat,
    pub object_id: u32,
    /// A [`TargetKind`] code.
    pub target_kind: u32,
    /// A [`crate::sim::Arm`] code.
    pub arm: u32,
    /// A [`GoalChoice`] code.
    pub goal_choice: u32,
    /// How many goals to return (at most [`MAX_IK_GOALS`]).
    pub max_goals: u32,
    /// 1: solve for the arm with the waist (the `*_arm_with_torso` group, 8 joints: the waist
    /// first), which reaches further; 0: the arm alone.
    pub with_torso: u32,
    /// The scene estimate to answer in: the header sequence number of the one the asker saw
    /// (grasp/IK keeps the last few usable ones; one it no longer holds, or
    /// [`crate::plan::LATEST_SCENE`], means the latest).
    pub scene_seq: u64,
    /// Entries of `robot` in use: the model's joint count, or 0 for the service's latest joint
    /// state.
    pub n_robot: u32,
    pub _pad: u32,
    /// The robot's configuration (model joint order) the asker saw: what the goals are solved
    /// from and checked with (the other arm, the neck), so live and replay answer the same.
    pub robot: [f64; crate::sim::MAX_JOINTS],
    /// What the arm's hand holds, checked with the goals as part of the robot (kind
    /// [`crate::plan::HeldKind::None`]: nothing).
    pub held: crate::plan::HeldObject,
}

/// Capacity of the ranked goal list.
pub const MAX_IK_GOALS: usize = 16;
/// Capacity of joints in a goal configuration.
pub const MAX_GOAL_JOINTS: usize = 8;

payload!(GraspRequest, "homearm::GraspRequest::v5", |s, c| {
    c.code("target_kind", s.target_kind, TargetKind::MAX)?;
    c.code("arm", s.arm, crate::sim::Arm::MAX)?;
    c.code("goal_choice", s.goal_choice, GoalChoice::MAX)?;
    c.code("with_torso", s.with_torso, 1)?;
    c.len("max_goals", s.max_goals, MAX_IK_GOALS)?;
    let r = c.len("n_robot", s.n_robot, crate::sim::MAX_JOINTS)?;
    c.finite("robot", &s.robot[..r])?;
    c.finite("target_position", &s.target_position)?;
    if s.target_kind == TargetKind::Pose as u32 {
        c.unit_quat("target_quat", &s.target_quat)?;
    }
    s.held.check(&c)
});

/// Outcome of a grasp request.
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GraspStatus {
    Ok = 0,
    NoIkSolution = 1,
    UnknownObject = 2,
    NotOnTable = 3,
    InvalidRequest = 4,
}

impl GraspStatus {
    pub const MAX: u32 = 4;

    /// What a status code says, for messages (an unknown code says so).
    pub fn describe(code: u32) -> &'static str {
        match code {
            0 => "goals found",
            1 => "no collision-free IK solution for any grasp pose",
            2 => "the object is not in grasp-ik's scene",
            3 => "the object does not stand on a table, counter or shelf",
            4 => "not a graspable target (e.g. a box too wide for the open hand, or a bad request)",
            _ => "an unknown status",
        }
    }
}

/// One goal configuration with the grasp pose it reaches.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, ZeroCopySend)]
#[type_name("homearm::IkGoal::v1")]
pub struct IkGoal {
    pub q: [f64; MAX_GOAL_JOINTS],
    pub n_joints: u32,
    /// Index of the grasp pose in heuristic order.
    pub grasp_index: u32,
    pub weighted_distance: f64,
    /// Approach angle in the table plane, radians.
    pub theta_rad: f64,
    pub grasp_position: Vec3,
    pub grasp_quat: Quat,
}

/// Ranked IK goals answering a [`GraspRequest`].
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("homearm::IkGoals::v2")]
pub struct IkGoals {
    pub header: Header,
    pub request_id: u64,
    /// A [`GraspStatus`] code.
    pub status: u32,
    pub n_goals: u32,
    pub theta_best_rad: f64,
    pub goals: [IkGoal; MAX_IK_GOALS],
}

payload!(IkGoals, "homearm::IkGoals::v2", |s, c| {
    c.code("status", s.status, GraspStatus::MAX)?;
    let n = c.len("n_goals", s.n_goals, MAX_IK_GOALS)?;
    c.finite("theta_best_rad", &[s.theta_best_rad])?;
    for (i, g) in s.goals[..n].iter().enumerate() {
        let j = c.len(&format!("goals[{i}].n_joints"), g.n_joints, MAX_GOAL_JOINTS)?;
        c.finite(&format!("goals[{i}].q"), &g.q[..j])?;
        c.finite(&format!("goals[{i}].grasp_position"), &g.grasp_position)?;
        c.unit_quat(&format!("goals[{i}].grasp_quat"), &g.grasp_quat)?;
        c.finite(
            &format!("goals[{i}].weighted_distance"),
            &[g.weighted_distance, g.theta_rad],
        )?;
    }
    Ok(())
});
