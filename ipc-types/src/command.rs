//! Commands to the simulator (or robot): joint trajectories and hand commands.

use iceoryx2::prelude::ZeroCopySend;

use crate::header::Header;
use crate::wire::payload;

/// Capacity of joints in a trajectory (an arm with the torso has 8).
pub const MAX_TRAJ_JOINTS: usize = 8;
/// Capacity of trajectory points.
pub const MAX_TRAJ_POINTS: usize = 256;

/// A joint group, by code (the names of `config/robot.toml`).
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Group {
    RightArm = 0,
    LeftArm = 1,
    RightArmWithTorso = 2,
    LeftArmWithTorso = 3,
    Torso = 4,
    Neck = 5,
}

impl Group {
    pub const MAX: u32 = 5;
    pub const ALL: [Group; 6] = [
        Group::RightArm,
        Group::LeftArm,
        Group::RightArmWithTorso,
        Group::LeftArmWithTorso,
        Group::Torso,
        Group::Neck,
    ];

    /// The group's name in the robot settings.
    pub fn name(self) -> &'static str {
        match self {
            Group::RightArm => "right_arm",
            Group::LeftArm => "left_arm",
            Group::RightArmWithTorso => "right_arm_with_torso",
            Group::LeftArmWithTorso => "left_arm_with_torso",
            Group::Torso => "torso",
            Group::Neck => "neck",
        }
    }

    pub fn from_code(code: u32) -> Option<Self> {
        Self::ALL.get(code as usize).copied()
    }

    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.iter().copied().find(|g| g.name() == name)
    }
}

/// A time-parameterised joint trajectory for one group: `time_s[i]` from the start, with positions
/// and velocities of the group's joints (in group order).
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("homearm::JointTrajectory::v2")]
pub struct JointTrajectory {
    pub header: Header,
    pub trajectory_id: u64,
    /// A [`Group`] code.
    pub group: u32,
    pub n_joints: u32,
    pub n_points: u32,
    pub _pad: u32,
    pub time_s: [f64; MAX_TRAJ_POINTS],
    pub positions: [[f64; MAX_TRAJ_JOINTS]; MAX_TRAJ_POINTS],
    pub velocities: [[f64; MAX_TRAJ_JOINTS]; MAX_TRAJ_POINTS],
}

payload!(JointTrajectory, "homearm::JointTrajectory::v2", |s, c| {
    c.code("group", s.group, Group::MAX)?;
    let j = c.len("n_joints", s.n_joints, MAX_TRAJ_JOINTS)?;
    let n = c.len("n_points", s.n_points, MAX_TRAJ_POINTS)?;
    c.finite("time_s", &s.time_s[..n])?;
    for i in 0..n {
        c.finite(&format!("positions[{i}]"), &s.positions[i][..j])?;
        c.finite(&format!("velocities[{i}]"), &s.velocities[i][..j])?;
    }
    Ok(())
});

/// How an executor moves between two points of a [`JointTrajectory`] (the contract the planner
/// validates against): per joint, the cubic Hermite curve through positions `p0`, `p1` with
/// velocities `v0`, `v1` over a segment of `h` seconds, at fraction `s` in [0, 1]. Returns the
/// position and the velocity.
pub fn hermite(p0: f64, p1: f64, v0: f64, v1: f64, h: f64, s: f64) -> (f64, f64) {
    let (s2, s3) = (s * s, s * s * s);
    let q = (2.0 * s3 - 3.0 * s2 + 1.0) * p0
        + (s3 - 2.0 * s2 + s) * h * v0
        + (-2.0 * s3 + 3.0 * s2) * p1
        + (s3 - s2) * h * v1;
    let qd = ((6.0 * s2 - 6.0 * s) * p0
        + (3.0 * s2 - 4.0 * s + 1.0) * h * v0
        + (-6.0 * s2 + 6.0 * s) * p1
        + (3.0 * s2 - 2.0 * s) * h * v1)
        / h;
    (q, qd)
}

/// What a hand command asks.
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HandMode {
    /// Open to `closure_rad` (negative splays the fingers).
    Open = 0,
    /// Close until contact or `closure_rad`, with at most `max_effort_nm`.
    Close = 1,
    /// Hold the current closure.
    Hold = 2,
}

impl HandMode {
    pub const MAX: u32 = 2;
}

/// A command to one hand.
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("homearm::HandCommand::v2")]
pub struct HandCommand {
    pub header: Header,
    pub closure_rad: f64,
    pub max_effort_nm: f64,
    /// An [`crate::sim::Arm`] code.
    pub arm: u32,
    /// A [`HandMode`] code.
    pub mode: u32,
}

payload!(HandCommand, "homearm::HandCommand::v2", |s, c| {
    c.finite("closure_rad", &[s.closure_rad, s.max_effort_nm])?;
    c.code("arm", s.arm, crate::sim::Arm::MAX)?;
    c.code("mode", s.mode, HandMode::MAX)
});
