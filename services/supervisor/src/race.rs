//! The planner pool's race judge: on the first valid success for a plan request, the pool
//! members still working on it are the losers. Which members work on which requests it learns
//! over IPC: every member announces in its heartbeats the planner codes it answers
//! (`Heartbeat::answers_planners`), so the judge never reads planner settings.

use std::collections::BTreeMap;

use homearm_ipc_types::plan::{MAX_POOL_LOSERS, PlanOutcome, PlanRequest, PlanResult, PoolRace, planner_bit};
use homearm_runtime::{Publisher, Runtime, RuntimeError, Subscriber};

/// Requests remembered at most (oldest forgotten first).
const OPEN_REQUESTS: usize = 64;

/// A request one member won: whom to kill.
#[derive(Debug, Clone, PartialEq)]
pub struct RaceWon {
    pub request_id: u64,
    pub winner_pid: u32,
    pub winner_seed: u32,
    /// The winner's send stamp (monotonic clock), or when it was read if that is earlier.
    pub since_ns: u64,
    /// When the judge read the result (monotonic clock).
    pub read_ns: u64,
    /// The live members that answer the request's planner and had not answered it.
    pub losers: Vec<u32>,
}

/// One open request: its planner code and the pids that answered it.
struct Open {
    planner: u32,
    answered: Vec<u32>,
}

/// The judge's ports and what it knows.
pub struct PoolRaceJudge {
    requests: Subscriber<PlanRequest>,
    results: Subscriber<PlanResult>,
    reports: Publisher<PoolRace>,
    open: BTreeMap<u64, Open>,
    /// Each announcing process's planner bits, by pid.
    members: BTreeMap<u32, u32>,
}

impl PoolRaceJudge {
    pub fn new(rt: &Runtime) -> Result<Self, RuntimeError> {
        Ok(Self {
            requests: rt.subscriber(&rt.names.plan_request())?,
            results: rt.subscriber(&rt.names.plan_result())?,
            reports: rt.publisher(&rt.names.pool_race())?,
            open: BTreeMap::new(),
            members: BTreeMap::new(),
        })
    }

    /// The results' subscriber (its listener wakes the loop when a member reports).
    pub fn results(&self) -> &Subscriber<PlanResult> {
        &self.results
    }

    /// A heartbeat of `pid` announcing `answers_planners` (0: not a pool member).
    pub fn heard(&mut self, pid: u32, answers_planners: u32) {
        if answers_planners == 0 {
            self.members.remove(&pid);
        } else {
            self.members.insert(pid, answers_planners);
        }
    }

    /// Reads new requests and results; returns the races won since the last call, each with its
    /// losers among the `live` pids.
    pub fn poll(&mut self, live: &[u32]) -> Result<Vec<RaceWon>, RuntimeError> {
        self.requests.receive(|r| {
            self.open.insert(
                r.request_id,
                Open {
                    planner: r.planner,
                    answered: Vec::new(),
                },
            );
        })?;
        while self.open.len() > OPEN_REQUESTS {
            self.open.pop_first();
        }
        let mut results = Vec::new();
        self.results.receive(|r| results.push(*r))?;
        let mut won = Vec::new();
        for r in results {
            let read_ns = homearm_runtime::monotonic_ns();
            let pid = r.header.publisher_pid;
            let Some(open) = self.open.get_mut(&r.request_id) else {
                continue;
            };
            open.answered.push(pid);
            if r.outcome != PlanOutcome::Success as u32 || r.valid != 1 {
                continue;
            }
            let open = self.open.remove(&r.request_id).expect("present");
            won.push(RaceWon {
                request_id: r.request_id,
                winner_pid: pid,
                winner_seed: r.seed,
                since_ns: r.header.stamp_ns.min(read_ns),
                read_ns,
                losers: losers(open.planner, pid, &open.answered, live, &self.members),
            });
        }
        Ok(won)
    }

    /// Publishes the race's report (`plan/pool_race`) once its losers are dead.
    pub fn report(
        &self,
        rt: &Runtime,
        won: &RaceWon,
        killed: &[u32],
        kill_ns: u64,
    ) -> Result<(), RuntimeError> {
        self.reports.publish(&rt.clock, 0, |r| {
            r.request_id = won.request_id;
            r.kill_losers_ns = kill_ns;
            r.winner_pid = won.winner_pid;
            r.winner_seed = won.winner_seed;
            r.n_killed = killed.len().min(MAX_POOL_LOSERS) as u32;
            for (k, p) in killed.iter().take(MAX_POOL_LOSERS).enumerate() {
                r.killed_pids[k] = *p;
            }
        })
    }
}

/// The losers of a race for planner code `planner` that `winner` won: every `live` pid whose
/// announced bits include the planner, other than the winner and those that already answered.
pub fn losers(
    planner: u32,
    winner: u32,
    answered: &[u32],
    live: &[u32],
    members: &BTreeMap<u32, u32>,
) -> Vec<u32> {
    let bit = planner_bit(planner);
    live.iter()
        .copied()
        .filter(|p| *p != winner && !answered.contains(p))
        .filter(|p| members.get(p).is_some_and(|m| m & bit != 0))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use homearm_ipc_types::plan::PlannerKind;

    #[test]
    fn losers_are_the_live_members_that_answer_the_planner_and_have_not_answered() {
        let bit = |k: PlannerKind| planner_bit(k as u32);
        let (trajopt, birrt, portfolio) = (
            PlannerKind::TrajOpt as u32,
            PlannerKind::BiRrt as u32,
            PlannerKind::Portfolio as u32,
        );
        // 10: straight (TrajOpt only), 11: wing (TrajOpt, portfolio), 12: BiRRT (BiRRT,
        // portfolio), 13: not a member (sim), 14: a member that died (not live).
        let members = BTreeMap::from([
            (10, bit(PlannerKind::TrajOpt)),
            (11, bit(PlannerKind::TrajOpt) | bit(PlannerKind::Portfolio)),
            (12, bit(PlannerKind::BiRrt) | bit(PlannerKind::Portfolio)),
            (14, bit(PlannerKind::TrajOpt)),
        ]);
        let live = [10, 11, 12, 13];
        assert_eq!(losers(trajopt, 11, &[], &live, &members), vec![10]);
        assert_eq!(losers(trajopt, 11, &[10], &live, &members), Vec::<u32>::new());
        assert_eq!(losers(portfolio, 12, &[], &live, &members), vec![11]);
        assert_eq!(losers(portfolio, 11, &[], &live, &members), vec![12]);
        assert_eq!(losers(birrt, 12, &[], &live, &members), Vec::<u32>::new());
        assert_eq!(
            losers(PlannerKind::MAX + 1, 12, &[], &live, &members),
            Vec::<u32>::new()
        );
    }
}
