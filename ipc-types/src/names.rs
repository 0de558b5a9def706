//! Service names: every topic of the system under one prefix from config, so that tests run
//! isolated in parallel.

/// A topic: its service name and the type name of its payload.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Topic {
    pub name: String,
    pub type_name: &'static str,
}

/// Builds the service names of one system instance.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ServiceNames {
    prefix: String,
}

macro_rules! topics {
    ($($(#[$doc:meta])* $f:ident => $path:literal : $t:ty),* $(,)?) => {
        impl ServiceNames {
            $(
                $(#[$doc])*
                pub fn $f(&self) -> String {
                    format!("{}/{}", self.prefix, $path)
                }
            )*

            /// Every topic of the system, with its payload type name.
            pub fn all(&self) -> Vec<Topic> {
                vec![$(Topic {
                    name: self.$f(),
                    type_name: <$t as $crate::wire::Payload>::TYPE_NAME,
                }),*]
            }
        }
    };
}

impl ServiceNames {
    /// Names under `prefix` (letters, digits, `_`, `-`; see [`ServiceNames::valid_prefix`]).
    pub fn new(prefix: &str) -> Self {
        Self {
            prefix: prefix.to_string(),
        }
    }

    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    /// Whether a prefix can name services and files: 1-40 ASCII letters, digits, `_` or `-`.
    pub fn valid_prefix(prefix: &str) -> bool {
        !prefix.is_empty()
            && prefix.len() <= 40
            && prefix
                .bytes()
                .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-')
    }

    /// The topic whose name ends with `short` (`joint_state`, say), if any.
    pub fn find(&self, short: &str) -> Option<Topic> {
        self.all()
            .into_iter()
            .find(|t| t.name == short || t.name.ends_with(&format!("/{short}")))
    }
}

topics! {
    /// Joint state of every joint, 1 kHz.
    joint_state => "sim/joint_state": crate::sim::JointState,
    /// Palm and bottom-of-hand range readings.
    hand_range => "sim/hand_range": crate::sim::HandRange,
    /// Depth frames, 30 Hz.
    depth_frame => "sim/depth_frame": crate::sim::DepthFrame,
    /// 2D detections per camera frame.
    detections => "sim/detections": crate::sim::Detections,
    /// Progress of the executing trajectory.
    trajectory_status => "sim/trajectory_status": crate::sim::TrajectoryStatus,
    /// The sim's true object poses, 10 Hz (checks and benchmarks only).
    ground_truth => "sim/ground_truth": crate::sim::GroundTruth,
    /// The step at which the sim took each command (what replaying the sim needs).
    command_applied => "sim/applied": crate::sim::CommandApplied,
    /// Joint trajectory commands to the sim.
    joint_trajectory => "sim/cmd/joint_trajectory": crate::command::JointTrajectory,
    /// Hand commands to the sim.
    hand_command => "sim/cmd/hand": crate::command::HandCommand,
    /// Scene estimates, one per depth frame.
    scene_estimate => "perception/scene": crate::perception::SceneEstimate,
    /// Decimated obstacle meshes.
    obstacle_mesh => "perception/obstacle_mesh": crate::perception::ObstacleMesh,
    /// Grasp requests to grasp/IK.
    grasp_request => "grasp_ik/request": crate::grasp::GraspRequest,
    /// Ranked IK goals from grasp/IK.
    ik_goals => "grasp_ik/goals": crate::grasp::IkGoals,
    /// Plan requests broadcast to the pool.
    plan_request => "planner/request": crate::plan::PlanRequest,
    /// Plan results of every pool member.
    plan_result => "planner/result": crate::plan::PlanResult,
    /// The supervisor's report of each pool race (winner, killed losers).
    pool_race => "supervisor/pool_race": crate::plan::PoolRace,
    /// Heartbeats of every service.
    heartbeat => "system/heartbeat": crate::system::Heartbeat,
    /// Faults of every service.
    fault => "system/fault": crate::system::Fault,
    /// Latency probe, out.
    ping => "tool/ping": crate::system::Ping,
    /// Latency probe, back.
    pong => "tool/pong": crate::system::Ping,
    /// Latency probe with a full depth frame, out.
    ping_depth => "tool/ping_depth": crate::sim::DepthFrame,
    /// Latency probe with a full depth frame, back.
    pong_depth => "tool/pong_depth": crate::sim::DepthFrame,
}
