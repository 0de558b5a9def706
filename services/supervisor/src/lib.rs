//! The supervisor process (`homearm-supervisor`): starts every process of a system file, restarts
//! the dead and the hung, judges the planner pool's races (SIGKILLs the losers the moment a winner
//! reports) and stops everything cleanly. Its loop may run SCHED_FIFO: file and log I/O happen on
//! a thread of ordinary priority ([`report`]). The `homearm` CLI starts it (`homearm up`) and
//! reads what it writes ([`state`]).

pub mod cleanup;
pub mod os;
pub mod private;
pub mod race;
pub mod report;
pub mod state;
pub mod supervise;
pub mod system;

pub use supervise::Supervisor;
pub use system::{System, SystemError};
