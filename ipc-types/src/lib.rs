//! Wire types: every payload that crosses a process boundary, and the service names.
//!
//! Rules (see `design.md`): `#[repr(C)]`, [`ZeroCopySend`] with an explicit versioned type name,
//! only fixed-size numbers and arrays (capacities are named constants with a `len` beside them),
//! a [`Header`] first in every payload, and a `validate()` used by receivers. Messages are grouped
//! by direction: what the simulator publishes ([`sim`]), commands to it ([`command`]), perception's
//! outputs ([`perception`]), grasp/IK ([`grasp`]), planning ([`plan`]) and the system's own
//! messages ([`system`]).
//!
//! Joint vectors in [`sim::JointState`] follow the robot model's variable order (tree order of the
//! URDF's free joints); `model_fingerprint` lets receivers check that both sides loaded the same model.

pub mod command;
pub mod grasp;
pub mod header;
pub mod names;
pub mod perception;
pub mod plan;
pub mod replay;
pub mod sim;
pub mod system;
pub mod wire;

pub use header::{Header, PublisherId, RestartWatch, Source};
pub use names::ServiceNames;
pub use wire::{Label, Payload, Quat, ValidationError, Vec3};

/// The derive used by every payload; re-exported so service crates need not name iceoryx2 for it.
pub use iceoryx2::prelude::ZeroCopySend;

/// Calls macro `$m` with the path of every payload type, so code that dispatches on type names
/// (recorder, replay) lists them once.
#[macro_export]
macro_rules! with_all_payloads {
    ($m:ident) => {
        $m!(
            $crate::sim::JointState,
            $crate::sim::HandRange,
            $crate::sim::DepthFrame,
            $crate::sim::Detections,
            $crate::sim::TrajectoryStatus,
            $crate::sim::GroundTruth,
            $crate::sim::CommandApplied,
            $crate::command::JointTrajectory,
            $crate::command::HandCommand,
            $crate::perception::SceneEstimate,
            $crate::perception::ObstacleMesh,
            $crate::grasp::GraspRequest,
            $crate::grasp::IkGoals,
            $crate::plan::PlanRequest,
            $crate::plan::PlanResult,
            $crate::plan::PoolRace,
            $crate::system::Heartbeat,
            $crate::system::Fault,
            $crate::system::Ping
        )
    };
}
