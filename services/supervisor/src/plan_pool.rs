//! placeholder
use crate::InputError;
use crate::plan_cli::{PlannerChoice, Prepared};
use crate::system_config::System;
use homearm_planner::race::RaceResult;
use std::time::Duration;
pub fn plan_through_pool(
    _s: &System,
    _p: &Prepared,
    _c: PlannerChoice,
    _d: Duration,
) -> Result<(RaceResult, f64), InputError> {
    Err(InputError("pool: not yet".into()))
}
