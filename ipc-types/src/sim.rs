//! What the simulator (or the real robot) publishes: joint state, hand range readings, depth
//! frames, 2D detections, trajectory execution status.

use iceoryx2::prelude::ZeroCopySend;

use crate::header::Header;
use crate::wire::{Label, Quat, Vec3, payload};

/// Capacity of a joint vector (our robot has 18 free joints).
pub const MAX_JOINTS: usize = 32;

/// Positions (rad or m), velocities and efforts (N m or N) of every free joint, in the robot
/// model's variable order.
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("homearm::JointState::v2")]
pub struct JointState {
    pub header: Header,
    /// Fingerprint of the robot model whose variable order the vectors follow.
    pub model_fingerprint: u64,
    pub position: [f64; MAX_JOINTS],
    pub velocity: [f64; MAX_JOINTS],
    pub effort: [f64; MAX_JOINTS],
    pub len: u32,
    pub _pad: u32,
}

payload!(JointState, "homearm::JointState::v2", |s, c| {
    let n = c.len("len", s.len, MAX_JOINTS)?;
    c.finite("position", &s.position[..n])?;
    c.finite("velocity", &s.velocity[..n])?;
    c.finite("effort", &s.effort[..n])
});

/// Which arm (and hand).
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Arm {
    Right = 0,
    Left = 1,
}

impl Arm {
    pub const MAX: u32 = 1;
}

/// Range readings of the palm and bottom-of-hand sensors of both hands (index: [`Arm`]).
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("homearm::HandRange::v2")]
pub struct HandRange {
    pub header: Header,
    /// Palm sensor distance along the approach axis, metres.
    pub palm_m: [f64; 2],
    /// Bottom-of-hand sensor distance, metres.
    pub bottom_m: [f64; 2],
    /// Finger closure (rad of the actuated joint) per hand.
    pub closure_rad: [f64; 2],
    /// 1 where the reading is valid (a surface within range), else 0: `[palm R, bottom R, palm L, bottom L]`.
    pub valid: [u8; 4],
    /// 1 where the hand holds an object, per hand (`[R, L]`), then padding.
    pub holding: [u8; 4],
}

payload!(HandRange, "homearm::HandRange::v2", |s, c| {
    c.finite("palm_m", &s.palm_m)?;
    c.finite("bottom_m", &s.bottom_m)?;
    c.finite("closure_rad", &s.closure_rad)?;
    for (i, v) in s.valid.iter().enumerate() {
        c.flag(&format!("valid[{i}]"), *v)?;
    }
    for (i, v) in s.holding[..2].iter().enumerate() {
        c.flag(&format!("holding[{i}]"), *v)?;
    }
    Ok(())
});

/// Depth image size (RealSense R200-like).
pub const DEPTH_WIDTH: usize = 640;
pub const DEPTH_HEIGHT: usize = 480;

/// A depth frame: millimetres per pixel, row-major, 0 = invalid; pinhole intrinsics; the
/// camera's optical frame (z forward, x right, y down) in the robot base frame.
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("homearm::DepthFrame::v2")]
pub struct DepthFrame {
    pub header: Header,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub base_from_camera_position: Vec3,
    pub base_from_camera_quat: Quat,
    /// Width and height actually filled (at most the capacities).
    pub width: u32,
    pub height: u32,
    pub depth_mm: [u16; DEPTH_WIDTH * DEPTH_HEIGHT],
}

payload!(DepthFrame, "homearm::DepthFrame::v2", |s, c| {
    c.len("width", s.width, DEPTH_WIDTH)?;
    c.len("height", s.height, DEPTH_HEIGHT)?;
    c.finite("intrinsics", &[s.fx, s.fy, s.cx, s.cy])?;
    if s.fx <= 0.0 || s.fy <= 0.0 {
        return Err(c.err("fx/fy", "focal lengths must be positive"));
    }
    c.finite("base_from_camera_position", &s.base_from_camera_position)?;
    c.unit_quat("base_from_camera_quat", &s.base_from_camera_quat)
});

/// Capacity of a detection list.
pub const MAX_DETECTIONS: usize = 32;

/// One 2D detection: a class label, a pixel box and a score in [0, 1].
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, ZeroCopySend)]
#[type_name("homearm::Detection::v1")]
pub struct Detection {
    pub label: Label,
    pub u_min: f32,
    pub v_min: f32,
    pub u_max: f32,
    pub v_max: f32,
    pub score: f32,
    pub _pad: u32,
}

/// The 2D detections of one camera frame (the paper's RGB detector stands behind these).
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("homearm::Detections::v2")]
pub struct Detections {
    pub header: Header,
    /// Sequence number of the depth frame the detections belong to.
    pub frame_seq: u64,
    pub len: u32,
    pub _pad: u32,
    pub items: [Detection; MAX_DETECTIONS],
}

payload!(Detections, "homearm::Detections::v2", |s, c| {
    let n = c.len("len", s.len, MAX_DETECTIONS)?;
    for (i, d) in s.items[..n].iter().enumerate() {
        c.label(&format!("items[{i}].label"), &d.label)?;
        c.finite_f32(
            &format!("items[{i}].box"),
            &[d.u_min, d.v_min, d.u_max, d.v_max, d.score],
        )?;
        if d.u_min > d.u_max || d.v_min > d.v_max {
            return Err(c.err(format!("items[{i}]"), "box min exceeds max"));
        }
        if !(0.0..=1.0).contains(&d.score) {
            return Err(c.err(
                format!("items[{i}].score"),
                format!("{} is outside [0, 1]", d.score),
            ));
        }
    }
    Ok(())
});

/// State of trajectory execution.
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ExecutionState {
    Idle = 0,
    Executing = 1,
    Succeeded = 2,
    /// The command was rejected (see the fault published with it).
    Rejected = 3,
    /// Stopped while moving (watchdog, fault).
    Aborted = 4,
}

impl ExecutionState {
    pub const MAX: u32 = 4;
}

/// Progress of the trajectory being executed.
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("homearm::TrajectoryStatus::v2")]
pub struct TrajectoryStatus {
    pub header: Header,
    pub trajectory_id: u64,
    /// Fraction of the trajectory's duration elapsed, 0..=1.
    pub progress: f64,
    /// Largest joint tracking error so far, radians.
    pub tracking_error_rad: f64,
    /// An [`ExecutionState`] code.
    pub state: u32,
    /// Collision faults the sim raised since it started (a robot link in fixed geometry or in
    /// its own body, physics on).
    pub collision_faults: u32,
}

payload!(TrajectoryStatus, "homearm::TrajectoryStatus::v3", |s, c| {
    c.finite("progress", &[s.progress, s.tracking_error_rad])?;
    c.code("state", s.state, ExecutionState::MAX)
});

/// `CommandApplied.kind`: a joint trajectory.
pub const APPLIED_TRAJECTORY: u32 = 0;
/// `CommandApplied.kind`: a hand command.
pub const APPLIED_HAND: u32 = 1;

/// The sim took a command at this step (accepted or rejected: the faults and the trajectory
/// status say which). With the commands themselves this is what replaying the sim needs: at
/// which step each command took effect.
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("homearm::CommandApplied::v1")]
pub struct CommandApplied {
    pub header: Header,
    /// Simulated milliseconds stepped before the command was applied.
    pub sim_ms: u64,
    /// The command's header: sequence number and publisher pid.
    pub command_seq: u64,
    pub command_pid: u32,
    /// [`APPLIED_TRAJECTORY`] or [`APPLIED_HAND`].
    pub kind: u32,
}

payload!(CommandApplied, "homearm::CommandApplied::v1", |s, c| {
    c.code("kind", s.kind, APPLIED_HAND)
});

/// Capacity of objects in a ground-truth message.
pub const MAX_TRUTH_OBJECTS: usize = 32;

/// The simulator's true object poses (for checks and benchmarks; a real robot has no such topic).
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("homearm::GroundTruth::v1")]
pub struct GroundTruth {
    pub header: Header,
    pub n_objects: u32,
    pub _pad: u32,
    /// Scene object ids.
    pub ids: [u32; MAX_TRUTH_OBJECTS],
    /// Id of the object each hand holds (index: [`Arm`]), 0 for none.
    pub held: [u32; 2],
    /// Object centres, base frame.
    pub positions: [Vec3; MAX_TRUTH_OBJECTS],
    pub quats: [Quat; MAX_TRUTH_OBJECTS],
}

payload!(GroundTruth, "homearm::GroundTruth::v1", |s, c| {
    let n = c.len("n_objects", s.n_objects, MAX_TRUTH_OBJECTS)?;
    for i in 0..n {
        c.finite(&format!("positions[{i}]"), &s.positions[i])?;
        c.unit_quat(&format!("quats[{i}]"), &s.quats[i])?;
    }
    Ok(())
});
