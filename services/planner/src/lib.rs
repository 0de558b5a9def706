//! The planner pool's algorithms: heuristic-seeded TrajOpt (sequential convex programming, its
//! QPs by a banded interior-point solver, Clarabel as the reference) and BiRRT on the shared
//! collision world, then time parameterisation and dense validation of every trajectory. No IPC
//! here: `main.rs` wires a [`plan::Planner`] to the pool's topics, `homearm plan --in-process`
//! calls it from threads.

pub mod banded;
pub mod birrt;
pub mod learn;
pub mod member;
pub mod plan;
pub mod pool;
pub mod profile;
pub mod race;
pub mod settings;
pub mod subproblem;
pub mod termination;
pub mod timing;
pub mod trajopt;
pub mod validity;
pub mod wire;

pub use plan::{Method, Outcome, Plan, Planner, PlannerError};
pub use profile::Profile;
pub use settings::PlannerSettings;
pub use termination::{Stop, Termination};
