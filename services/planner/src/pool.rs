//! A pool race as its client sees it, as plain data: the request it broadcasts, the members'
//! answers, and the supervisor's report of the race. `homearm plan` and `homearm pick` drive
//! this over IPC; it never sees a port.

use homearm_ipc_types::command::Group;
use homearm_ipc_types::grasp::{MAX_GOAL_JOINTS, MAX_IK_GOALS};
use homearm_ipc_types::perception::NO_OBJECT;
use homearm_ipc_types::plan::{PlanRequest, PlanResult, PoolRace};

use crate::plan::{Method, Outcome, Plan};
use crate::race::{RaceResult, failure_rank};
use crate::wire;

/// What one race asks of the pool.
#[derive(Debug, Clone, PartialEq)]
pub struct PoolAsk {
    /// The planned group.
    pub group: Group,
    /// The group's start configuration.
    pub start: Vec<f64>,
    /// The whole robot's configuration around the group (model joint order); `None`: the
    /// members' default (both arms hanging, the neck at the table).
    pub robot: Option<Vec<f64>>,
    /// Ranked goal configurations.
    pub goals: Vec<Vec<f64>>,
    /// Left out of the collision world.
    pub target_object: Option<u32>,
    /// [`homearm_ipc_types::plan::LATEST_SCENE`] or [`homearm_ipc_types::plan::SCENE_FILE`].
    pub scene_seq: u64,
    /// The TrajOpt seeds in settings order (results name their seed by index).
    pub seed_names: Vec<String>,
}

impl PoolAsk {
    /// Writes the request (all but the header) for planner code `kind`.
    pub fn fill(&self, request_id: u64, kind: u32, deadline_ns: u64, r: &mut PlanRequest) {
        let n = self.start.len().min(MAX_GOAL_JOINTS);
        r.request_id = request_id;
        r.deadline_ns = deadline_ns;
        r.scene_seq = self.scene_seq;
        r.start = [0.0; MAX_GOAL_JOINTS];
        r.start[..n].copy_from_slice(&self.start[..n]);
        r.goals = [[0.0; MAX_GOAL_JOINTS]; MAX_IK_GOALS];
        for (k, g) in self.goals.iter().take(MAX_IK_GOALS).enumerate() {
            let m = g.len().min(n);
            r.goals[k][..m].copy_from_slice(&g[..m]);
        }
        r.group = self.group as u32;
        let robot = self.robot.as_deref().unwrap_or(&[]);
        let k = if robot.len() <= r.robot.len() {
            robot.len()
        } else {
            0
        };
        r.n_robot = k as u32;
        r.robot = [0.0; homearm_ipc_types::sim::MAX_JOINTS];
        r.robot[..k].copy_from_slice(&robot[..k]);
        r.n_joints = n as u32;
        r.n_goals = self.goals.len().min(MAX_IK_GOALS) as u32;
        r.planner = kind;
        r.target_object_id = self.target_object.unwrap_or(NO_OBJECT);
    }
}

/// One race's answers so far. Feed it the results and reports that arrive; it says when the
/// race is decided and what it came to.
#[derive(Debug, Clone)]
pub struct RaceTally {
    request_id: u64,
    members: Vec<Method>,
    seed_names: Vec<String>,
    answered: Vec<Plan>,
    /// Each answer's publisher and when it arrived (ms since the request).
    answered_by: Vec<(u32, f64)>,
    winner: Option<usize>,
    /// The supervisor's report: kill time (ms) and the killed pids.
    report: Option<(f64, Vec<u32>)>,
}

impl RaceTally {
    pub fn new(request_id: u64, members: Vec<Method>, seed_names: Vec<String>) -> Self {
        Self {
            request_id,
            members,
            seed_names,
            answered: Vec::new(),
            answered_by: Vec::new(),
            winner: None,
            report: None,
        }
    }

    pub fn request_id(&self) -> u64 {
        self.request_id
    }

    /// Takes a member's result that arrived `arrived_ms` after the request; false when it is not
    /// this race's.
    pub fn answer(&mut self, r: &PlanResult, arrived_ms: f64) -> bool {
        if r.request_id != self.request_id {
            return false;
        }
        let method = self
            .members
            .iter()
            .find(|m| {
                wire::planner_code(m) == r.planner
                    && match m {
                        Method::TrajOpt { seed } => {
                            self.seed_names.iter().position(|s| s == seed) == Some(r.seed as usize)
                        }
                        Method::BiRrt => true,
                    }
            })
            .cloned()
            .unwrap_or(Method::BiRrt);
        let plan = wire::plan_from_result(r, method);
        if plan.outcome == Outcome::Success && self.winner.is_none() {
            self.winner = Some(self.answered.len());
        }
        self.answered.push(plan);
        self.answered_by.push((r.header.publisher_pid, arrived_ms));
        true
    }

    /// Whether answers may still decide the race: no success yet and members yet to answer.
    pub fn awaits_answers(&self) -> bool {
        self.winner.is_none() && self.answered.len() < self.members.len()
    }

    /// Whether a member succeeded (the supervisor then reports the losers it killed).
    pub fn has_winner(&self) -> bool {
        self.winner.is_some()
    }

    /// When the (first) winner's result arrived, ms after the request.
    pub fn winner_ms(&self) -> Option<f64> {
        self.winner.map(|k| self.answered_by[k].1)
    }

    /// Takes the supervisor's report of a race; false when it is not this race's. Two
    /// successes close together may reach the supervisor and this client in different orders:
    /// the winner is the one the supervisor judged.
    pub fn report(&mut self, r: &PoolRace) -> bool {
        if r.request_id != self.request_id {
            return false;
        }
        let n = (r.n_killed as usize).min(r.killed_pids.len());
        self.report = Some((r.kill_losers_ns as f64 / 1e6, r.killed_pids[..n].to_vec()));
        if let Some(k) = self.answered_by.iter().position(|(pid, _)| *pid == r.winner_pid)
            && self.answered[k].outcome == Outcome::Success
        {
            self.winner = Some(k);
        }
        true
    }

    pub fn reported(&self) -> bool {
        self.report.is_some()
    }

    /// The race's result (the winner with its time to the result as `plan_ms`, else the most
    /// telling failure), the supervisor's kill time (ms) and the killed pids. `elapsed_ms` and
    /// `waited_ms` say how long the client waited, for the result nobody gave.
    pub fn finish(self, elapsed_ms: f64, waited_ms: f64) -> (RaceResult, f64, Vec<u32>) {
        let (kill_ms, killed) = self.report.clone().unwrap_or((0.0, Vec::new()));
        let plan = match self.winner {
            Some(k) => Plan {
                plan_ms: self.answered_by[k].1,
                ..self.answered[k].clone()
            },
            None => self
                .answered
                .iter()
                .min_by_key(|p| failure_rank(p.outcome))
                .cloned()
                .unwrap_or_else(|| Plan {
                    outcome: Outcome::Timeout,
                    plan_ms: elapsed_ms,
                    detail: format!("no pool member answered within {waited_ms:.0} ms"),
                    ..Plan::empty(self.members.first().unwrap_or(&Method::BiRrt))
                }),
        };
        let result = RaceResult {
            plan,
            members: self.answered,
            stop_losers_ms: kill_ms,
        };
        (result, kill_ms, killed)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use homearm_ipc_types::Payload;

    fn result(request_id: u64, pid: u32, seed: u32, outcome: Outcome) -> Box<PlanResult> {
        let mut r = PlanResult::boxed_zeroed();
        r.request_id = request_id;
        r.header.publisher_pid = pid;
        r.planner = homearm_ipc_types::plan::PlannerKind::TrajOpt as u32;
        r.seed = seed;
        r.outcome = outcome.code();
        r.goal_index = u32::MAX;
        r
    }

    fn tally() -> RaceTally {
        let members = vec![
            Method::TrajOpt { seed: "a".into() },
            Method::TrajOpt { seed: "b".into() },
        ];
        RaceTally::new(7, members, vec!["a".into(), "b".into()])
    }

    #[test]
    fn the_supervisors_judged_winner_replaces_the_first_success_seen() {
        let mut t = tally();
        assert!(
            !t.answer(&result(8, 1, 0, Outcome::Success), 1.0),
            "another race's result"
        );
        assert!(t.answer(&result(7, 11, 0, Outcome::Success), 2.0));
        assert!(!t.awaits_answers() && t.has_winner());
        assert!(t.answer(&result(7, 12, 1, Outcome::Success), 2.5));
        let mut report = PoolRace::boxed_zeroed();
        report.request_id = 7;
        report.winner_pid = 12;
        report.kill_losers_ns = 3_000_000;
        report.n_killed = 1;
        report.killed_pids[0] = 11;
        assert!(t.report(&report));
        let (r, kill_ms, killed) = t.finish(10.0, 100.0);
        assert_eq!(r.plan.method, Method::TrajOpt { seed: "b".into() });
        assert_eq!((r.plan.plan_ms, kill_ms, killed), (2.5, 3.0, vec![11]));
    }

    #[test]
    fn without_a_success_the_most_telling_failure_is_the_result() {
        let mut t = tally();
        t.answer(&result(7, 11, 0, Outcome::Timeout), 5.0);
        assert!(t.awaits_answers());
        t.answer(&result(7, 12, 1, Outcome::GoalInCollision), 6.0);
        assert!(!t.awaits_answers() && !t.has_winner());
        assert_eq!(t.finish(10.0, 100.0).0.plan.outcome, Outcome::GoalInCollision);
        let (none, _, _) = tally().finish(10.0, 100.0);
        assert_eq!(none.plan.outcome, Outcome::Timeout);
        assert!(none.plan.detail.contains("100 ms"), "{}", none.plan.detail);
    }
}
