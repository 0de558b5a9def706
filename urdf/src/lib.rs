//! The robot model: URDF -> kinematic tree, chains with fast forward kinematics and Jacobians,
//! collision shapes, the allowed-collision matrix, joint groups and named configurations.
//!
//! Frames are named `parent_from_child`; units are SI (metres, radians) throughout.

pub mod acm;
pub mod chain;
pub mod error;
pub mod geometry;
pub mod model;
pub mod settings;

/// A rigid transform. Rotation stored as a matrix: composing chains is cheaper than with quaternions.
pub type Pose = nalgebra::IsometryMatrix3<f64>;

pub use acm::{AcmOptions, AllowedCollisionMatrix};
pub use chain::{Chain, ChainState};
pub use error::ModelError;
pub use geometry::{CollisionShape, Geometry};
pub use model::{Joint, JointKind, Limits, Link, LoadOptions, RobotModel};
pub use settings::{DEFAULT_GROUP, DEFAULT_NECK_RAD, Robot, RobotSettings, joint_weights};
