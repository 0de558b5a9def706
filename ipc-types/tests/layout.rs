//! One layout test per payload: the size is the sum of the fields (no implicit padding, so every
//! byte is initialised and `as_bytes` is sound), the alignment, and the versioned type name. A
//! layout change must bump the version in the type name, and this test says where.

use homearm_ipc_types::command::*;
use homearm_ipc_types::grasp::*;
use homearm_ipc_types::perception::*;
use homearm_ipc_types::plan::*;
use homearm_ipc_types::sim::*;
use homearm_ipc_types::system::*;
use homearm_ipc_types::{Header, Label, Payload, Quat, Vec3, ZeroCopySend};
use std::mem::{align_of, size_of};

macro_rules! layout {
    ($t:ty, $name:literal, $align:literal, [$($f:ty),* $(,)?]) => {{
        let fields = 0 $(+ size_of::<$f>())*;
        assert_eq!(size_of::<$t>(), fields, concat!(stringify!($t), ": implicit padding"));
        assert_eq!(align_of::<$t>(), $align, stringify!($t));
        // SAFETY: reading the static type name.
        assert_eq!(unsafe { <$t as ZeroCopySend>::type_name() }, $name);
        fields
    }};
}

#[test]
fn building_blocks() {
    let _ = layout!(
        Header,
        "homearm::Header::v2",
        8,
        [u64, u64, u64, u32, u32, u32, u32]
    );
    let _ = layout!(Label, "homearm::Label::v1", 1, [[u8; 32]]);
    let _ = layout!(
        Detection,
        "homearm::Detection::v1",
        4,
        [Label, f32, f32, f32, f32, f32, u32]
    );
    let _ = layout!(
        TablePlane,
        "homearm::TablePlane::v1",
        8,
        [Vec3, f64, [f64; 2], [f64; 2]]
    );
    let _ = layout!(
        ObjectEstimate,
        "homearm::ObjectEstimate::v2",
        8,
        [u32, u32, Label, Vec3, Quat, Vec3, f64, f64, u32, u32]
    );
    let _ = layout!(
        Track,
        "homearm::Track::v1",
        8,
        [
            u32,
            u32,
            Label,
            [Vec3; MAX_TRACK_HISTORY],
            [u64; MAX_TRACK_HISTORY]
        ]
    );
    let _ = layout!(
        IkGoal,
        "homearm::IkGoal::v1",
        8,
        [[f64; 8], u32, u32, f64, f64, Vec3, Quat]
    );
}

fn type_name_matches<T: Payload>() {
    // SAFETY: reading the static type name.
    assert_eq!(T::TYPE_NAME, unsafe { <T as ZeroCopySend>::type_name() });
}

#[test]
fn sim_payloads() {
    let n = layout!(
        JointState,
        "homearm::JointState::v2",
        8,
        [Header, u64, [f64; 32], [f64; 32], [f64; 32], u32, u32]
    );
    assert_eq!(n, 40 + 8 + 3 * 256 + 8);
    let _ = layout!(
        HandRange,
        "homearm::HandRange::v2",
        8,
        [Header, [f64; 2], [f64; 2], [f64; 2], [u8; 4], [u8; 4]]
    );
    let _ = layout!(
        CommandApplied,
        "homearm::CommandApplied::v1",
        8,
        [Header, u64, u64, u32, u32]
    );
    let _ = layout!(
        GroundTruth,
        "homearm::GroundTruth::v1",
        8,
        [Header, u32, u32, [u32; 32], [u32; 2], [Vec3; 32], [Quat; 32]]
    );
    let n = layout!(
        DepthFrame,
        "homearm::DepthFrame::v2",
        8,
        [
            Header,
            f64,
            f64,
            f64,
            f64,
            Vec3,
            Quat,
            u32,
            u32,
            [u16; DEPTH_WIDTH * DEPTH_HEIGHT]
        ]
    );
    assert!(n > 640 * 480 * 2);
    let _ = layout!(
        Detections,
        "homearm::Detections::v2",
        8,
        [Header, u64, u32, u32, [Detection; MAX_DETECTIONS]]
    );
    let _ = layout!(
        TrajectoryStatus,
        "homearm::TrajectoryStatus::v2",
        8,
        [Header, u64, f64, f64, u32, u32]
    );
    type_name_matches::<JointState>();
    type_name_matches::<DepthFrame>();
}

#[test]
fn command_payloads() {
    let _ = layout!(
        JointTrajectory,
        "homearm::JointTrajectory::v2",
        8,
        [
            Header,
            u64,
            u32,
            u32,
            u32,
            u32,
            [f64; 256],
            [[f64; 8]; 256],
            [[f64; 8]; 256]
        ]
    );
    let _ = layout!(
        HandCommand,
        "homearm::HandCommand::v2",
        8,
        [Header, f64, f64, u32, u32]
    );
    type_name_matches::<JointTrajectory>();
}

#[test]
fn perception_payloads() {
    let _ = layout!(
        SceneEstimate,
        "homearm::SceneEstimate::v4",
        8,
        [
            Header,
            u64,
            u32,
            u32,
            u32,
            u32,
            TablePlane,
            CameraView,
            [ObjectEstimate; MAX_OBJECTS],
            [Track; MAX_OBJECTS]
        ]
    );
    let _ = layout!(
        ObstacleMesh,
        "homearm::ObstacleMesh::v2",
        8,
        [
            Header,
            u64,
            u32,
            u32,
            u32,
            u32,
            [[f32; 3]; MAX_MESH_VERTICES],
            [[u32; 3]; MAX_MESH_TRIANGLES]
        ]
    );
    let _ = layout!(
        CameraView,
        "homearm::CameraView::v1",
        8,
        [Vec3, Quat, f64, f64, f64, f64, f64, f64, u32, u32]
    );
    type_name_matches::<SceneEstimate>();
}

#[test]
fn grasp_and_plan_payloads() {
    let _ = layout!(
        GraspRequest,
        "homearm::GraspRequest::v5",
        8,
        [
            Header,
            u64,
            Vec3,
            Quat,
            u32,
            u32,
            u32,
            u32,
            u32,
            u32,
            u64,
            u32,
            u32,
            [f64; homearm_ipc_types::sim::MAX_JOINTS],
            HeldObject
        ]
    );
    let _ = layout!(
        IkGoals,
        "homearm::IkGoals::v2",
        8,
        [Header, u64, u32, u32, f64, [IkGoal; MAX_IK_GOALS]]
    );
    let _ = layout!(
        PlanRequest,
        "homearm::PlanRequest::v4",
        8,
        [
            Header,
            u64,
            u64,
            u64,
            [f64; 8],
            [[f64; 8]; 16],
            u32,
            u32,
            u32,
            u32,
            u32,
            u32,
            [f64; 32],
            HeldObject
        ]
    );
    let _ = layout!(
        HeldObject,
        "homearm::HeldObject::v1",
        8,
        [u32, u32, [f64; 3], [f64; 3], [f64; 4], f64]
    );
    let _ = layout!(
        PlanResult,
        "homearm::PlanResult::v3",
        8,
        [
            Header,
            u64,
            u64,
            f64,
            f64,
            u32,
            u32,
            u32,
            u32,
            u32,
            u32,
            u32,
            u32,
            StageProfile,
            [f64; 256],
            [[f64; 8]; 256],
            [[f64; 8]; 256]
        ]
    );
    type_name_matches::<PlanResult>();
    let _ = layout!(
        StageProfile,
        "homearm::StageProfile::v1",
        8,
        [u64, u64, u64, u64, u64, u64, u64, u32, u32]
    );
    let _ = layout!(
        PoolRace,
        "homearm::PoolRace::v1",
        8,
        [Header, u64, u64, u32, u32, u32, u32, [u32; 16]]
    );
    type_name_matches::<PoolRace>();
}

#[test]
fn system_payloads() {
    let _ = layout!(
        Heartbeat,
        "homearm::Heartbeat::v3",
        8,
        [Header, u64, u64, u64, u64, u32, u32, u32, u32, Label]
    );
    let _ = layout!(
        Fault,
        "homearm::Fault::v2",
        8,
        [Header, u32, u32, Label, [u8; FAULT_TEXT_CAPACITY]]
    );
    let _ = layout!(Ping, "homearm::Ping::v2", 8, [Header, [u64; 4]]);
    type_name_matches::<Heartbeat>();
}
