//! The supervisor CLI's logic, as plain functions; `main.rs` only parses arguments and prints.

pub mod bench;
pub mod bench_perception;
pub mod bench_pick;
pub mod bench_plan;
pub mod cleanup;
pub mod grasp_cli;
pub mod latency;
pub mod lifecycle;
pub mod pick;
pub mod plan_cli;
pub mod plan_pool;
pub mod plots;
pub mod recording;
pub mod robot_cli;
pub mod supervise;
pub mod system_config;
pub mod traffic;

/// Unusable user input (a file, a field, an argument): the CLI reports it and exits with code 2.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct InputError(pub String);

impl std::fmt::Display for InputError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for InputError {}
