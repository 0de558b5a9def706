//! `homearm pick` as a pure policy: the paper's whole pipeline as a state machine over plain
//! inputs. The arm goes to the ready (wing) configuration, perception's next estimate gives the
//! target, grasp/IK its ranked goals, the planner pool races a trajectory that stops short of
//! it, the sim executes it, the palm range sensor servos the final approach, the hand closes,
//! the arm lifts by 10 cm, and the sim's ground truth tells whether the object rose with the
//! hand.
//!
//! [`PickPolicy`] takes [`Event`]s (messages received, time passing) and returns [`Command`]s
//! (messages to publish); it never sees a port. The `homearm` CLI's adapter does the IPC, and
//! [`replay::PickReplay`] feeds it a recorded trace.

pub mod disturb;
mod io;
mod policy;
pub mod replay;
mod report;
pub mod tidy;

pub use io::{Command, Event, Input, Kind, OUTPUT_TOPICS, Restart, Wants, input_topic};
pub use policy::{PickModel, PickPolicy, PickStart, READY_STAGE};
pub use report::{
    BadOption, ModelError, NoTarget, PickOutcome, PickReport, STAGES, StepCost, TargetChoice, arm_name,
    fits_open_hand, parse_arm, select_targets,
};
