//! The robot model: URDF -> kinematic tree, chains with fast forward kinematics and Jacobians,
//! collision shapes, the allowed-collision matrix, joint groups and named configurations.
//!
//! Frames are named `parent_from_child`; units are SI (metres, radians) throughout.

pub mod acm;
pub mod chain;
pub mod error;
pub mod geometry;
pub mod model;
pub mod parse;
pub mod settings;
pub mod srdf;

/// A rigid transform. Rotation stored as a matrix: composing chains is cheaper than with quaternions.
pub type Pose = nalgebra::IsometryMatrix3<f64>;

pub use acm::{AcmOptions, AllowedCollisionMatrix};
pub use chain::{Chain, ChainState};
pub use error::ModelError;
pub use geometry::{CollisionShape, Geometry};
pub use model::{FULL_LOAD_SPEED_SHARE, Joint, JointKind, Limits, Link, RobotModel};
pub use parse::LoadOptions;
pub use srdf::Srdf;
/// Where computed robot data is cached (allowed-collision matrices): `$XDG_CACHE_HOME/homearm`,
/// else `~/.cache/homearm`, else `homearm-cache` in the temporary folder.
pub fn cache_dir() -> std::path::PathBuf {
    use std::path::PathBuf;
    if let Some(x) = std::env::var_os("XDG_CACHE_HOME") {
        return PathBuf::from(x).join("homearm");
    }
    if let Some(h) = std::env::var_os("HOME") {
        return PathBuf::from(h).join(".cache/homearm");
    }
    std::env::temp_dir().join("homearm-cache")
}

pub use settings::{DEFAULT_GROUP, DEFAULT_NECK_RAD, Robot, RobotSettings, joint_weights};
