//! Grasping: the paper's grasp heuristic (Algorithm 1) and multi-solution numerical IK ranked by
//! the weighted distance to the natural configuration (Algorithm 2, lines 1-7). Plain functions;
//! a service binary wires them to iceoryx2.

pub mod collision;
pub mod grasp;
pub mod ik;
pub mod replay;
pub mod request;
pub mod settings;
pub mod wire;
