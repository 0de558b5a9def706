//! The race in one process: every method on its own thread, the first valid success wins and
//! cancels the rest. The process pool runs the same planners, one process each.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use crate::plan::{Method, Outcome, Plan, Planner};
use crate::termination::Termination;

/// The race's result.
#[derive(Debug, Clone)]
pub struct RaceResult {
    /// The winner, or the most telling failure.
    pub plan: Plan,
    /// Every member's plan, in the order of `methods`.
    pub members: Vec<Plan>,
    /// From the winner's result to every other member stopped, ms (0 without a winner).
    pub stop_losers_ms: f64,
}

/// Which failure to report when nobody succeeds: problems of the request first.
pub fn failure_rank(o: Outcome) -> usize {
    match o {
        Outcome::StartInCollision => 0,
        Outcome::GoalInCollision => 1,
        Outcome::NoIkSolution => 2,
        Outcome::Timeout => 3,
        Outcome::Infeasible => 4,
        Outcome::Cancelled => 5,
        Outcome::Success => 6,
    }
}

/// Runs `methods` in parallel threads on `planner` until one succeeds or the deadline passes.
pub fn race(
    planner: &Planner,
    methods: &[Method],
    start: &[f64],
    goals: &[Vec<f64>],
    deadline: Duration,
) -> RaceResult {
    race_with(methods, deadline, |m, term| planner.plan(start, goals, m, term))
}

/// Runs `run` for every method in parallel threads until one succeeds or the deadline passes.
pub fn race_with(
    methods: &[Method],
    deadline: Duration,
    run: impl Fn(&Method, &Termination) -> Plan + Sync,
) -> RaceResult {
    let began = Instant::now();
    let cancel = Arc::new(AtomicBool::new(false));
    let term = Termination::after(deadline).with_cancel(cancel.clone());
    let (tx, rx) = crossbeam::channel::unbounded::<(usize, Plan, Instant)>();
    let mut members: Vec<Option<Plan>> = vec![None; methods.len()];
    let mut winner: Option<(usize, Instant)> = None;
    std::thread::scope(|s| {
        for (i, m) in methods.iter().enumerate() {
            let tx = tx.clone();
            let term = term.clone();
            let run = &run;
            s.spawn(move || {
                let p = run(m, &term);
                let _ = tx.send((i, p, Instant::now()));
            });
        }
        drop(tx);
        for (i, p, at) in rx.iter() {
            if p.outcome == Outcome::Success && winner.is_none() {
                cancel.store(true, Ordering::Relaxed);
                winner = Some((i, at));
            }
            members[i] = Some(p);
        }
    });
    let done = Instant::now();
    let members: Vec<Plan> = members
        .into_iter()
        .map(|p| p.expect("every thread reports"))
        .collect();
    let (plan, stop_losers_ms) = match winner {
        Some((i, at)) => {
            let mut p = members[i].clone();
            // The race's time: from the request to the winner's result.
            p.plan_ms = (at - began).as_secs_f64() * 1e3;
            (p, (done - at).as_secs_f64() * 1e3)
        }
        None => (
            members
                .iter()
                .min_by_key(|p| failure_rank(p.outcome))
                .expect("at least one method")
                .clone(),
            0.0,
        ),
    };
    RaceResult {
        plan,
        members,
        stop_losers_ms,
    }
}
