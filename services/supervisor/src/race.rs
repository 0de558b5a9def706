//! The planner pool's race judge: on the first valid success for a plan request, the pool
//! members still working on it are the losers. Which members work on which requests it learns
//! over IPC: every member announces in its heartbeats the planner codes it answers
//! (`Heartbeat::answers_planners`), so the judge never reads planner settings.

use std::collections::BTreeMap;

use homearm_ipc_types::plan::{MAX_POOL_LOSERS, PlanOutcome, PlanRequest, PlanResult, PoolRace, planner_bit};
use homearm_runtime::{Publisher, Runtime, RuntimeError, Subscriber};

/// Requests remembered at most (oldest forgotten first).
const OPEN_REQUESTS: usize = 64;
/// Answers older than this are forgotten, ns.
const FORGET_ANSWERS_NS: u64 = 60_000_000_000;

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

/// One plan result as the judge needs it.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Answer {
    request_id: u64,
    pid: u32,
    seed: u32,
    /// The member's send stamp (monotonic clock).
    stamp_ns: u64,
    /// A valid success.
    success: bool,
}

/// One open request: its planner code, the pids that answered it, and when its deadline ends
/// (monotonic clock: read time plus the request's deadline).
#[derive(Debug)]
struct Open {
    planner: u32,
    answered: Vec<u32>,
    until_ns: u64,
}

/// What the judge knows, apart from its ports: the open requests and the announced members.
#[derive(Debug, Default)]
struct Races {
    open: BTreeMap<u64, Open>,
    /// Each announcing process's planner bits, by pid.
    members: BTreeMap<u32, u32>,
    /// When each member's last answer was read (monotonic ns): a sign of life like a heartbeat.
    answered_at: BTreeMap<u32, u64>,
}

/// The judge's ports and what it knows.
pub struct PoolRaceJudge {
    requests: Subscriber<PlanRequest>,
    results: Subscriber<PlanResult>,
    reports: Publisher<PoolRace>,
    races: Races,
}

impl PoolRaceJudge {
    pub fn new(rt: &Runtime) -> Result<Self, RuntimeError> {
        Ok(Self {
            requests: rt.subscriber(&rt.names.plan_request())?,
            results: rt.subscriber(&rt.names.plan_result())?,
            reports: rt.publisher(&rt.names.pool_race())?,
            races: Races::default(),
        })
    }

    /// The results' subscriber (its listener wakes the loop when a member reports).
    pub fn results(&self) -> &Subscriber<PlanResult> {
        &self.results
    }

    /// Until when member `pid` is excused from heartbeats (monotonic ns): the latest deadline
    /// of the open requests it answers and has not answered yet, or its last answer's read
    /// time. A member plans in its loop's thread and sends no heartbeat meanwhile, so the
    /// supervisor gives it that long (plus the heartbeat timeout) before it calls it hung; its
    /// answer is a sign of life (the heartbeat after it may come later than the supervisor
    /// reads the answer).
    pub fn busy_until(&self, pid: u32) -> Option<u64> {
        self.races.busy_until(pid)
    }

    /// A heartbeat of `pid` announcing `answers_planners` (0: not a pool member).
    pub fn heard(&mut self, pid: u32, answers_planners: u32) {
        let members = &mut self.races.members;
        if answers_planners == 0 {
            members.remove(&pid);
        } else {
            members.insert(pid, answers_planners);
        }
    }

    /// Reads new requests and results; returns the races won since the last call, each with its
    /// losers among the `live` pids.
    pub fn poll(&mut self, live: &[u32]) -> Result<Vec<RaceWon>, RuntimeError> {
        let races = &mut self.races;
        let now = homearm_runtime::monotonic_ns();
        self.requests
            .receive(|r| races.opened(r.request_id, r.planner, now.saturating_add(r.deadline_ns)))?;
        let mut results = Vec::new();
        self.results.receive(|r| {
            results.push(Answer {
                request_id: r.request_id,
                pid: r.header.publisher_pid,
                seed: r.seed,
                stamp_ns: r.header.stamp_ns,
                success: r.outcome == PlanOutcome::Success as u32 && r.valid == 1,
            })
        })?;
        Ok(self.races.judge(&results, live, homearm_runtime::monotonic_ns()))
    }

    /// Publishes the race's report (`supervisor/pool_race`) once its losers are dead.
    pub fn report(&self, rt: &Runtime, won: &RaceWon, kill_ns: u64) -> Result<(), RuntimeError> {
        let killed = &won.losers;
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

impl Races {
    /// A request for planner code `planner` whose deadline ends at `until_ns` (the oldest
    /// forgotten beyond [`OPEN_REQUESTS`]).
    fn opened(&mut self, request_id: u64, planner: u32, until_ns: u64) {
        self.open.insert(
            request_id,
            Open {
                planner,
                answered: Vec::new(),
                until_ns,
            },
        );
        while self.open.len() > OPEN_REQUESTS {
            self.open.pop_first();
        }
    }

    fn busy_until(&self, pid: u32) -> Option<u64> {
        let bits = *self.members.get(&pid)?;
        self.open
            .values()
            .filter(|o| bits & planner_bit(o.planner) != 0 && !o.answered.contains(&pid))
            .map(|o| o.until_ns)
            .chain(self.answered_at.get(&pid).copied())
            .max()
    }

    /// Judges a batch of answers read at `read_ns`: every answer counts as given before any
    /// winner is judged (members whose results came in the same batch as the winner's are not
    /// losers), then the first valid success of each open request wins.
    fn judge(&mut self, answers: &[Answer], live: &[u32], read_ns: u64) -> Vec<RaceWon> {
        for a in answers {
            if let Some(open) = self.open.get_mut(&a.request_id) {
                open.answered.push(a.pid);
            }
            self.answered_at.insert(a.pid, read_ns);
        }
        // Long past answers excuse nothing (and dead members' pids go).
        self.answered_at
            .retain(|_, t| read_ns.saturating_sub(*t) < FORGET_ANSWERS_NS);
        let mut won = Vec::new();
        for a in answers.iter().filter(|a| a.success) {
            let Some(open) = self.open.remove(&a.request_id) else {
                continue;
            };
            won.push(RaceWon {
                request_id: a.request_id,
                winner_pid: a.pid,
                winner_seed: a.seed,
                since_ns: a.stamp_ns.min(read_ns),
                read_ns,
                losers: losers(open.planner, a.pid, &open.answered, live, &self.members),
            });
        }
        won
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
    /// Two members' successes read in one batch: the first wins, and the second, having
    /// answered, is no loser; a third still planning is; a later answer changes nothing.
    #[test]
    fn answers_of_one_batch_all_count_before_the_winner_is_judged() {
        let trajopt = planner_bit(PlannerKind::TrajOpt as u32);
        let mut r = Races {
            members: BTreeMap::from([(10, trajopt), (11, trajopt), (12, trajopt)]),
            ..Races::default()
        };
        r.opened(7, PlannerKind::TrajOpt as u32, 1_000);
        let answer = |pid: u32, success| Answer {
            request_id: 7,
            pid,
            seed: pid - 10,
            stamp_ns: 100,
            success,
        };
        let won = r.judge(&[answer(10, true), answer(11, true)], &[10, 11, 12], 150);
        assert_eq!(won.len(), 1);
        assert_eq!((won[0].winner_pid, won[0].losers.clone()), (10, vec![12]));
        assert_eq!((won[0].since_ns, won[0].read_ns), (100, 150));
        assert!(
            r.judge(&[answer(12, true)], &[11, 12], 200).is_empty(),
            "the race is over"
        );
        // A failure answers without winning.
        r.opened(8, PlannerKind::TrajOpt as u32, 2_000);
        let fail = Answer {
            request_id: 8,
            ..answer(11, false)
        };
        assert!(r.judge(&[fail], &[10, 11, 12], 300).is_empty());
        let success = Answer {
            request_id: 8,
            ..answer(10, true)
        };
        let won = r.judge(&[success], &[10, 11, 12], 400);
        assert_eq!(won[0].losers, vec![12], "11 answered (a failure) before");
    }

    /// A member is busy until the latest deadline of the open requests it answers and has not
    /// answered; answering, or the race being won, ends that.
    #[test]
    fn members_are_busy_until_the_deadlines_of_their_open_requests() {
        let (trajopt, birrt) = (PlannerKind::TrajOpt as u32, PlannerKind::BiRrt as u32);
        let mut r = Races {
            members: BTreeMap::from([(10, planner_bit(trajopt)), (12, planner_bit(birrt))]),
            ..Races::default()
        };
        assert_eq!(r.busy_until(10), None);
        r.opened(1, trajopt, 5_000);
        r.opened(2, trajopt, 9_000);
        r.opened(3, birrt, 7_000);
        assert_eq!(
            (r.busy_until(10), r.busy_until(12), r.busy_until(99)),
            (Some(9_000), Some(7_000), None)
        );
        let answer = |request_id, pid, success| Answer {
            request_id,
            pid,
            seed: 0,
            stamp_ns: 0,
            success,
        };
        r.judge(&[answer(2, 10, false)], &[10, 12], 100);
        assert_eq!(r.busy_until(10), Some(5_000), "request 2 answered");
        r.judge(&[answer(1, 10, true)], &[10, 12], 200);
        assert_eq!(
            r.busy_until(10),
            Some(200),
            "request 1 won: excused from its answer on"
        );
        assert_eq!(r.busy_until(12), Some(7_000));
    }
}
