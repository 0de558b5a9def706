//! `homearm plan` through the process pool: starts the system if none runs (and stops it after),
//! broadcasts the plan request, takes the first valid success, and reads the supervisor's report
//! of the losers it killed.

use std::time::{Duration, Instant};

use homearm_ipc_types::Source;
use homearm_ipc_types::command::Group;
use homearm_ipc_types::plan::{PlanRequest, PlanResult, PlannerKind, PoolRace, SCENE_FILE};
use homearm_planner::pool::{PoolAsk, RaceTally};
use homearm_planner::race::RaceResult;
use homearm_planner::{Method, PlannerSettings, wire};
use homearm_runtime::{Publisher, Runtime, RuntimeError, Subscriber};

use crate::lifecycle::{LifecycleError, down, running_supervisor, up_detached};
use crate::plan_cli::{PlannerChoice, Prepared};
use crate::system::System;

/// Time allowed beyond the deadline for results and the race report to arrive.
const GRACE: Duration = Duration::from_secs(2);
/// Time allowed for a system this command starts to come up.
const STARTUP: Duration = Duration::from_secs(30);

/// Races the pool of `system`; the result, the supervisor's kill time (ms) and the killed pids.
pub fn plan_through_pool(
    system: &System,
    p: &Prepared,
    choice: PlannerChoice,
    deadline: Duration,
) -> Result<(RaceResult, f64, Vec<u32>), LifecycleError> {
    let kind = match choice {
        PlannerChoice::TrajOpt => PlannerKind::TrajOpt,
        PlannerChoice::BiRrt => PlannerKind::BiRrt,
        PlannerChoice::Portfolio => PlannerKind::Portfolio,
    } as u32;
    let members = pool_members(system, &p.planner.settings, kind, choice)?;
    let started_here = running_supervisor(system).is_none();
    if started_here {
        up_detached(system, STARTUP)?;
    }
    let ask = PoolAsk {
        group: Group::RightArm,
        start: p.start.clone(),
        robot: None,
        goals: p.goals.clone(),
        target_object: p.target_object,
        scene_seq: SCENE_FILE,
        seed_names: p.planner.seed_names(),
    };
    let result = race(system, &ask, kind, &members, deadline);
    if started_here {
        down(system, Duration::from_secs(10))?;
    }
    result.map_err(|e| LifecycleError::Failed(e.to_string()))
}

/// The pool members of `system` that run `kind` (a [`PlannerKind`] code) with `settings` (the
/// members' planner settings), with their methods.
pub fn pool_members(
    system: &System,
    settings: &PlannerSettings,
    kind: u32,
    choice: PlannerChoice,
) -> Result<Vec<(String, Method)>, LifecycleError> {
    let members: Vec<(String, Method)> = system
        .instances
        .iter()
        .filter_map(|i| crate::plan_pool::pool_method(i).map(|m| (i.name.clone(), m)))
        .filter(|(_, m)| wire::answers(m, kind, settings))
        .collect();
    if members.is_empty() {
        return Err(LifecycleError::Input(crate::InputError(format!(
            "{}: no homearm-planner process answers --planner {}",
            system.path.display(),
            choice.name()
        ))));
    }
    Ok(members)
}

/// The pool member's method from its arguments (`--seed NAME` of a `homearm-planner`), if it
/// is a pool member.
pub fn pool_method(inst: &crate::system::Instance) -> Option<Method> {
    let is_planner = inst.binary.file_name().is_some_and(|n| n == "homearm-planner");
    let seed = inst
        .args
        .windows(2)
        .find(|w| w[0] == "--seed")
        .map(|w| w[1].as_str())?;
    is_planner.then(|| Method::from_seed_name(seed))
}

/// The ports a client of the pool races through (made once, reused for many races).
pub struct PoolClient {
    rt: Runtime,
    requests: Publisher<PlanRequest>,
    results: Subscriber<PlanResult>,
    reports: Subscriber<PoolRace>,
    races: u64,
}

/// One race's outcome: the result, the supervisor's kill time (ms), the killed pids, and when
/// the winner's result arrived.
pub struct Raced {
    pub result: RaceResult,
    pub kill_ms: f64,
    pub killed: Vec<u32>,
    pub winner_at: Option<Instant>,
}

impl PoolClient {
    pub fn new(system: &System) -> Result<Self, RuntimeError> {
        let rt = Runtime::new(
            &system.config.ipc,
            &format!("plan-cli-{}", std::process::id()),
            Source::Tool,
            0,
        )?;
        Ok(Self {
            requests: rt.publisher::<PlanRequest>(&rt.names.plan_request())?,
            results: rt.subscriber::<PlanResult>(&rt.names.plan_result())?,
            reports: rt.subscriber::<PoolRace>(&rt.names.pool_race())?,
            rt,
            races: 0,
        })
    }

    /// Broadcasts `p` to the running pool and waits for the first valid success (or every
    /// member's failure), then for the supervisor's report of the losers it killed.
    pub fn race(
        &mut self,
        p: &PoolAsk,
        kind: u32,
        members: &[(String, Method)],
        deadline: Duration,
    ) -> Result<Raced, RuntimeError> {
        self.races += 1;
        race_on(self, p, kind, members, deadline)
    }
}

/// Broadcasts `ask` to a running pool (through a client made for this race); the result, the
/// supervisor's kill time (ms) and the killed pids.
pub fn race(
    system: &System,
    p: &PoolAsk,
    kind: u32,
    members: &[(String, Method)],
    deadline: Duration,
) -> Result<(RaceResult, f64, Vec<u32>), RuntimeError> {
    let r = PoolClient::new(system)?.race(p, kind, members, deadline)?;
    Ok((r.result, r.kill_ms, r.killed))
}

fn race_on(
    c: &PoolClient,
    p: &PoolAsk,
    kind: u32,
    members: &[(String, Method)],
    deadline: Duration,
) -> Result<Raced, RuntimeError> {
    let (rt, requests, results, reports) = (&c.rt, &c.requests, &c.results, &c.reports);
    // Results and reports of earlier races are not this one's.
    results.receive(|_| {})?;
    reports.receive(|_| {})?;
    let request_id = (std::process::id() as u64) << 32 | ((rt.clock.now_ns() + c.races) & 0xffff_ffff);
    let methods = members.iter().map(|(_, m)| m.clone()).collect();
    let mut tally = RaceTally::new(request_id, methods, p.seed_names.clone());
    let began = Instant::now();
    requests.publish(&rt.clock, 0, |r| {
        p.fill(request_id, kind, deadline.as_nanos() as u64, r)
    })?;
    let until = began + deadline + GRACE;
    let mut winner_at = None;
    while tally.awaits_answers() && Instant::now() < until {
        let _ = rt.node().wait(Duration::from_micros(200));
        let mut got = Vec::new();
        results.receive(|r| got.push(*r))?;
        for r in got {
            tally.answer(&r, began.elapsed().as_secs_f64() * 1e3);
            if tally.has_winner() && winner_at.is_none() {
                winner_at = Some(Instant::now());
            }
        }
    }
    if tally.has_winner() {
        let until = Instant::now() + GRACE;
        while !tally.reported() && Instant::now() < until {
            let _ = rt.node().wait(Duration::from_millis(1));
            let mut got = Vec::new();
            reports.receive(|r| got.push(*r))?;
            if !got.is_empty() {
                // Every result the supervisor read before judging was published before its
                // report: take them first, so the members answered and the winner it names
                // are ones this client has seen.
                let mut late = Vec::new();
                results.receive(|r| late.push(*r))?;
                for r in late {
                    tally.answer(&r, began.elapsed().as_secs_f64() * 1e3);
                }
            }
            for r in got {
                tally.report(&r);
            }
        }
    }
    let waited = (deadline + GRACE).as_millis() as f64;
    let (result, kill_ms, killed) = tally.finish(began.elapsed().as_secs_f64() * 1e3, waited);
    Ok(Raced {
        result,
        kill_ms,
        killed,
        winner_at,
    })
}
