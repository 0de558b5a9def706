//! `homearm plan` through the process pool: starts the system if none runs (and stops it after),
//! broadcasts the plan request, takes the first valid success, and reads the supervisor's report
//! of the losers it killed.

use std::time::{Duration, Instant};

use homearm_ipc_types::Source;
use homearm_ipc_types::command::Group;
use homearm_ipc_types::grasp::{MAX_GOAL_JOINTS, MAX_IK_GOALS};
use homearm_ipc_types::perception::NO_OBJECT;
use homearm_ipc_types::plan::{PlanRequest, PlanResult, PlannerKind, PoolRace, SCENE_FILE};
use homearm_planner::race::{RaceResult, failure_rank};
use homearm_planner::{Method, Outcome, Plan, PlannerSettings, wire};
use homearm_runtime::{Publisher, Runtime, Subscriber};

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
        start: &p.start,
        robot: None,
        goals: &p.goals,
        target_object: p.target_object,
        scene_seq: SCENE_FILE,
        seed_names: p.planner.seed_names(),
    };
    let result = race(system, &ask, kind, &members, deadline);
    if started_here {
        down(system, Duration::from_secs(10))?;
    }
    result.map_err(LifecycleError::Failed)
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
    is_planner.then_some(match seed {
        "birrt" => Method::BiRrt,
        _ => Method::TrajOpt {
            seed: seed.to_string(),
        },
    })
}

/// What one race asks of the pool.
pub struct PoolAsk<'a> {
    /// The planned group.
    pub group: Group,
    /// The group's start configuration.
    pub start: &'a [f64],
    /// The whole robot's configuration around the group (model joint order); `None`: the
    /// members' default (both arms hanging, the neck at the table).
    pub robot: Option<&'a [f64]>,
    /// Ranked goal configurations.
    pub goals: &'a [Vec<f64>],
    /// Left out of the collision world.
    pub target_object: Option<u32>,
    /// [`homearm_ipc_types::plan::LATEST_SCENE`] or [`SCENE_FILE`].
    pub scene_seq: u64,
    /// The TrajOpt seeds in settings order (results name their seed by index).
    pub seed_names: Vec<String>,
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
    pub fn new(system: &System) -> Result<Self, String> {
        let rt = Runtime::new(
            &system.config.ipc,
            &format!("plan-cli-{}", std::process::id()),
            Source::Tool,
            0,
        )
        .map_err(|e| e.to_string())?;
        Ok(Self {
            requests: rt
                .publisher::<PlanRequest>(&rt.names.plan_request())
                .map_err(|e| e.to_string())?,
            results: rt
                .subscriber::<PlanResult>(&rt.names.plan_result())
                .map_err(|e| e.to_string())?,
            reports: rt
                .subscriber::<PoolRace>(&rt.names.pool_race())
                .map_err(|e| e.to_string())?,
            rt,
            races: 0,
        })
    }

    /// Broadcasts `p` to the running pool and waits for the first valid success (or every
    /// member's failure), then for the supervisor's report of the losers it killed.
    pub fn race(
        &mut self,
        p: &PoolAsk<'_>,
        kind: u32,
        members: &[(String, Method)],
        deadline: Duration,
    ) -> Result<Raced, String> {
        self.races += 1;
        race_on(self, p, kind, members, deadline)
    }
}

/// Broadcasts `ask` to a running pool (through a client made for this race); the result, the
/// supervisor's kill time (ms) and the killed pids.
pub fn race(
    system: &System,
    p: &PoolAsk<'_>,
    kind: u32,
    members: &[(String, Method)],
    deadline: Duration,
) -> Result<(RaceResult, f64, Vec<u32>), String> {
    let r = PoolClient::new(system)?.race(p, kind, members, deadline)?;
    Ok((r.result, r.kill_ms, r.killed))
}

fn race_on(
    c: &PoolClient,
    p: &PoolAsk<'_>,
    kind: u32,
    members: &[(String, Method)],
    deadline: Duration,
) -> Result<Raced, String> {
    let (rt, requests, results, reports) = (&c.rt, &c.requests, &c.results, &c.reports);
    // Results and reports of earlier races are not this one's.
    results.receive(|_| {}).map_err(|e| e.to_string())?;
    reports.receive(|_| {}).map_err(|e| e.to_string())?;
    let request_id = (std::process::id() as u64) << 32 | ((rt.clock.now_ns() + c.races) & 0xffff_ffff);
    let n = p.start.len().min(MAX_GOAL_JOINTS);
    let began = Instant::now();
    requests
        .publish(&rt.clock, 0, |r| {
            r.request_id = request_id;
            r.deadline_ns = deadline.as_nanos() as u64;
            r.scene_seq = p.scene_seq;
            r.start = [0.0; MAX_GOAL_JOINTS];
            r.start[..n].copy_from_slice(&p.start[..n]);
            r.goals = [[0.0; MAX_GOAL_JOINTS]; MAX_IK_GOALS];
            for (k, g) in p.goals.iter().take(MAX_IK_GOALS).enumerate() {
                r.goals[k][..n].copy_from_slice(&g[..n]);
            }
            r.group = p.group as u32;
            let robot = p.robot.unwrap_or(&[]);
            let k = if robot.len() <= r.robot.len() {
                robot.len()
            } else {
                0
            };
            r.n_robot = k as u32;
            r.robot = [0.0; homearm_ipc_types::sim::MAX_JOINTS];
            r.robot[..k].copy_from_slice(&robot[..k]);
            r.n_joints = n as u32;
            r.n_goals = p.goals.len().min(MAX_IK_GOALS) as u32;
            r.planner = kind;
            r.target_object_id = p.target_object.unwrap_or(NO_OBJECT);
        })
        .map_err(|e| e.to_string())?;
    let until = began + deadline + GRACE;
    let mut answered: Vec<Plan> = Vec::new();
    // Each answer's publisher and when it arrived (the race's time to it, ms).
    let mut answered_by: Vec<(u32, f64)> = Vec::new();
    let mut winner: Option<Plan> = None;
    let mut winner_at = None;
    while winner.is_none() && answered.len() < members.len() && Instant::now() < until {
        let _ = rt.node().wait(Duration::from_micros(200));
        let mut got = Vec::new();
        results
            .receive(|r| {
                if r.request_id == request_id {
                    got.push(*r);
                }
            })
            .map_err(|e| e.to_string())?;
        for r in got {
            let method = members
                .iter()
                .map(|(_, m)| m.clone())
                .find(|m| {
                    wire::planner_code(m) == r.planner
                        && match m {
                            Method::TrajOpt { seed } => {
                                p.seed_names.iter().position(|s| s == seed) == Some(r.seed as usize)
                            }
                            Method::BiRrt => true,
                        }
                })
                .unwrap_or(Method::BiRrt);
            let mut plan = wire::plan_from_result(&r, method);
            let arrived_ms = began.elapsed().as_secs_f64() * 1e3;
            if plan.outcome == Outcome::Success && winner.is_none() {
                // The race's time: from the request to the winner's result, here.
                plan.plan_ms = arrived_ms;
                winner = Some(plan.clone());
                winner_at = Some(Instant::now());
            }
            answered.push(plan);
            answered_by.push((r.header.publisher_pid, arrived_ms));
        }
    }
    let mut kill_ms = 0.0;
    let mut killed = Vec::new();
    if winner.is_some() {
        let until = Instant::now() + GRACE;
        'wait: while Instant::now() < until {
            let _ = rt.node().wait(Duration::from_millis(1));
            let mut found = None;
            reports
                .receive(|r| {
                    if r.request_id == request_id {
                        found = Some((r.kill_losers_ns, r.winner_pid));
                        killed = r.killed_pids[..r.n_killed as usize].to_vec();
                    }
                })
                .map_err(|e| e.to_string())?;
            if let Some((ns, judged)) = found {
                kill_ms = ns as f64 / 1e6;
                // Two successes close together may reach the supervisor and this client in
                // different orders: the winner is the one the supervisor judged.
                if let Some(k) = answered_by.iter().position(|(pid, _)| *pid == judged)
                    && answered[k].outcome == Outcome::Success
                {
                    let mut w = answered[k].clone();
                    w.plan_ms = answered_by[k].1;
                    winner = Some(w);
                }
                break 'wait;
            }
        }
    }
    let plan = match &winner {
        Some(w) => w.clone(),
        None => answered
            .iter()
            .min_by_key(|p| failure_rank(p.outcome))
            .cloned()
            .unwrap_or_else(|| Plan {
                outcome: Outcome::Timeout,
                plan_ms: began.elapsed().as_secs_f64() * 1e3,
                detail: format!(
                    "no pool member answered within {} ms",
                    (deadline + GRACE).as_millis()
                ),
                ..Plan::empty(&members[0].1)
            }),
    };
    Ok(Raced {
        result: RaceResult {
            plan,
            members: answered,
            stop_losers_ms: kill_ms,
        },
        kill_ms,
        killed,
        winner_at,
    })
}
