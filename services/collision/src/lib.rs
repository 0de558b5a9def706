//! The collision world every planner and the trajectory validation share.
//!
//! - [`world`]: the obstacles in the robot's base frame: the scene's surfaces and objects (the
//!   grasp target left out on request), triangle meshes (the perception's obstacle mesh) and
//!   virtual barrier walls.
//! - [`held`]: an object in a hand, as a link of the robot while it is held.
//! - [`checker`]: a robot group against that world and against the rest of the robot (the
//!   allowed-collision matrix applied): signed distances with closest points and normals, their
//!   gradients with respect to the group's joints, and a fast clearance query. A broad phase
//!   (bounding spheres against boxes) runs before every exact query.
//!
//! Signed distances come from parry's `contact` query: negative when shapes overlap (then the
//! penetration depth). A link wholly inside a closed triangle mesh without touching a triangle is
//! not seen as overlapping: meshes are surfaces.

pub mod checker;
pub mod core;
pub mod held;
pub mod world;

pub use checker::{Clearances, CollisionChecker, LinkContact, Other, PairBounds};
pub use world::{Barrier, CollisionWorld, Obstacle, WorldError};
