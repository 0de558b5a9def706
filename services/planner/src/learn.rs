//! Seeds learned from where obstacles usually stand (the seed paper: "the planner can be tuned
//! to seed itself with waypoints that are spaced to avoid obstacles in the manipulation
//! workspace by statistically estimating the probability of major obstacle positions in the
//! environment").
//!
//! Two stages over training problems (a start, grasp goals and the collision world of a
//! generated scene):
//! 1. [`shortlist`], the statistical estimate: a candidate waypoint's *obstruction* in a problem
//!    is how far TrajOpt's seed trajectory through it (start -> waypoint -> first goal, as
//!    [`Planner::via_path`] builds it) falls short of the planners' margins, summed over its
//!    states; averaged over the problems it estimates how much obstacle that way meets where
//!    obstacles usually stand (its share of clear seed paths, the probability that they leave
//!    it free). Candidates (the group's named configurations, perturbations of them, uniform
//!    samples) are ranked by mean obstruction plus a detour term ([`DETOUR_WEIGHT_M_PER_RAD`]:
//!    a long way round is slow to optimise even when clear).
//! 2. [`measure`] and [`select`]: each shortlisted candidate and each existing seed plans every
//!    problem alone (TrajOpt, single thread); the pool (as many seeds as race) is chosen
//!    greedily by the race's outcome emulated as each problem's cheapest member: fewest
//!    failures, then fewest summed QPs (each QP brings an evaluation: TrajOpt's time follows
//!    them, and unlike a time they come out the same on every run, so the choice does).

use std::time::Duration;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use homearm_collision::checker::Workspace;

use crate::plan::{Method, Outcome, Planner};
use crate::termination::Termination;

/// One training problem: a planner over its scene's world, the start and the ranked goals
/// (the first one is the seed paths' end).
pub struct Problem<'a> {
    pub planner: &'a Planner,
    pub start: Vec<f64>,
    pub goals: Vec<Vec<f64>>,
}

/// What to learn.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LearnOptions {
    /// Candidate waypoints drawn: half around the named configurations (normal, sigma
    /// [`PERTURB_RAD`]), half uniformly within the joint limits; the named ones are candidates
    /// too.
    pub candidates: usize,
    /// Candidates the first stage keeps for planning.
    pub shortlist: usize,
    pub seed: u64,
    /// States along a seed path at most this far apart in every joint, radians.
    pub step_rad: f64,
}

impl Default for LearnOptions {
    fn default() -> Self {
        Self {
            candidates: 256,
            shortlist: 8,
            seed: 1,
            step_rad: 0.1,
        }
    }
}

/// The spread of the candidates drawn around named configurations, radians.
pub const PERTURB_RAD: f64 = 0.3;
/// The shortlist's rank: mean obstruction (m) plus this times the mean detour (rad) of the seed
/// path over the straight one.
pub const DETOUR_WEIGHT_M_PER_RAD: f64 = 0.02;

/// A candidate waypoint and its first-stage estimate.
#[derive(Debug, Clone, PartialEq)]
pub struct Candidate {
    pub via_q: Vec<f64>,
    /// Problems whose seed path through it is clear.
    pub clear: usize,
    /// Mean over the problems, metres summed over a path's states.
    pub mean_obstruction: f64,
    /// Mean extra joint path (sum over joints) over the straight seed's, radians.
    pub mean_detour_rad: f64,
}

impl Candidate {
    fn rank(&self) -> f64 {
        self.mean_obstruction + DETOUR_WEIGHT_M_PER_RAD * self.mean_detour_rad
    }
}

/// Why nothing can be learned.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LearnError {
    #[error("no training problems (no scene had a target with an IK goal)")]
    NoProblems,
    #[error("the problems' planners plan for different joint groups")]
    MixedGroups,
}

/// What a problem's seed paths are held to: the planners' margins of each kind, relieved by
/// the ends' own clearances (as the planners' ramps do near them). The same for every
/// candidate: computed once per problem.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Margins {
    pub world_m: f64,
    pub self_m: f64,
}

impl Margins {
    pub fn of(p: &Problem, ws: &mut Workspace) -> Margins {
        let (ch, s) = (&p.planner.checker, &p.planner.settings.trajopt);
        let mut clear_at = |q: &[f64]| {
            ch.set_configuration(q, ws);
            ch.clearances(ws, s.safety_margin_m)
        };
        let (a, b) = (clear_at(&p.start), clear_at(&p.goals[0]));
        Margins {
            world_m: s.safety_margin_m.min(a.world_m).min(b.world_m),
            self_m: s.self_margin_m.min(a.self_m).min(b.self_m),
        }
    }
}

/// How far the seed path through `via` (or straight, `None`) falls short of `margins` in `p`:
/// the summed shortfall of its states between the fixed ends (`ws`: a workspace of `p`'s
/// checker).
pub fn obstruction(
    p: &Problem,
    margins: Margins,
    ws: &mut Workspace,
    via: Option<&[f64]>,
    step_rad: f64,
) -> f64 {
    let ch = &p.planner.checker;
    let cap = p.planner.settings.trajopt.safety_margin_m;
    let path = p.planner.via_path(&p.start, via, &p.goals[0]);
    let mut short = 0.0;
    for (i, w) in path.windows(2).enumerate() {
        let step = w[0]
            .iter()
            .zip(&w[1])
            .map(|(x, y)| (y - x).abs())
            .fold(0.0, f64::max);
        let m = ((step / step_rad).ceil() as usize).max(1);
        // The start is never a sampled state; the goal is the last segment's end.
        for j in usize::from(i == 0)..m + usize::from(i + 2 == path.len()) {
            let f = j as f64 / m as f64;
            let q: Vec<f64> = w[0].iter().zip(&w[1]).map(|(x, y)| x + (y - x) * f).collect();
            ch.set_configuration(&q, ws);
            let c = ch.clearances(ws, cap);
            short += (margins.world_m - c.world_m).max(0.0) + (margins.self_m - c.self_m).max(0.0);
        }
    }
    short
}

/// Box-Muller.
fn standard_normal(rng: &mut impl Rng) -> f64 {
    let u: f64 = rng.random_range(f64::EPSILON..1.0);
    let v: f64 = rng.random();
    (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
}

fn l1(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).sum()
}

/// The first stage: `opts.shortlist` candidates by mean obstruction and detour over `problems`
/// (drawn around and among `named`, the group's named configurations).
pub fn shortlist(
    problems: &[Problem],
    named: &[Vec<f64>],
    opts: &LearnOptions,
) -> Result<Vec<Candidate>, LearnError> {
    let first = problems.first().ok_or(LearnError::NoProblems)?;
    let chain = &first.planner.checker.chain;
    if problems
        .iter()
        .any(|p| p.planner.checker.chain.joints != chain.joints)
    {
        return Err(LearnError::MixedGroups);
    }
    let mut rng = ChaCha8Rng::seed_from_u64(opts.seed);
    let named: Vec<&Vec<f64>> = named.iter().filter(|q| q.len() == chain.dof()).collect();
    let mut vias: Vec<Vec<f64>> = named.iter().map(|q| q.to_vec()).collect();
    for k in 0..opts.candidates {
        let q: Vec<f64> = match named.get((k / 2) % named.len().max(1)) {
            Some(c) if k % 2 == 0 => c
                .iter()
                .zip(&chain.limits)
                .map(|(v, l)| {
                    let (lo, hi) = l.sampling_range();
                    (v + PERTURB_RAD * standard_normal(&mut rng)).clamp(lo, hi)
                })
                .collect(),
            _ => chain.limits.iter().map(|l| l.sample(&mut rng)).collect(),
        };
        vias.push(q);
    }
    let mut workspaces: Vec<Workspace> = problems.iter().map(|p| p.planner.checker.workspace()).collect();
    let margins: Vec<Margins> = problems
        .iter()
        .zip(&mut workspaces)
        .map(|(p, ws)| Margins::of(p, ws))
        .collect();
    let mut out: Vec<Candidate> = vias
        .into_iter()
        .map(|via| {
            let o: Vec<f64> = problems
                .iter()
                .zip(&margins)
                .zip(&mut workspaces)
                .map(|((p, m), ws)| obstruction(p, *m, ws, Some(&via), opts.step_rad))
                .collect();
            let detour = problems
                .iter()
                .map(|p| l1(&p.start, &via) + l1(&via, &p.goals[0]) - l1(&p.start, &p.goals[0]))
                .sum::<f64>();
            Candidate {
                clear: o.iter().filter(|v| **v <= 0.0).count(),
                mean_obstruction: o.iter().sum::<f64>() / problems.len() as f64,
                mean_detour_rad: detour / problems.len() as f64,
                via_q: via,
            }
        })
        .collect();
    out.sort_by(|a, b| a.rank().total_cmp(&b.rank()));
    out.truncate(opts.shortlist);
    Ok(out)
}

/// One seed's plan of one problem.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measured {
    pub ms: f64,
    pub qps: usize,
}

/// The second stage's data: each seed of `seeds` (names of the problems' planners' seeds) plans
/// every problem alone within `deadline`: `[seed][problem]`, None when it failed.
pub fn measure(problems: &[Problem], seeds: &[String], deadline: Duration) -> Vec<Vec<Option<Measured>>> {
    seeds
        .iter()
        .map(|seed| {
            let m = Method::TrajOpt { seed: seed.clone() };
            problems
                .iter()
                .map(|p| {
                    let plan = p
                        .planner
                        .plan(&p.start, &p.goals, &m, &Termination::after(deadline));
                    (plan.outcome == Outcome::Success).then_some(Measured {
                        ms: plan.plan_ms,
                        qps: plan.profile.qps,
                    })
                })
                .collect()
        })
        .collect()
}

/// A pool's race emulated on measured costs `[seed][problem]` (each problem: its cheapest
/// member): failures, and the summed cost (a failure counts `penalty`).
pub fn emulate(costs: &[Vec<Option<f64>>], pool: &[usize], penalty: f64) -> (usize, f64) {
    cheapest(costs, pool).fold((0, 0.0), |(fails, sum), c| match c {
        Some(t) => (fails, sum + t),
        None => (fails + 1, sum + penalty),
    })
}

/// Per problem, the least cost of `pool`'s members (None where every member failed).
pub fn cheapest<'a>(
    costs: &'a [Vec<Option<f64>>],
    pool: &'a [usize],
) -> impl Iterator<Item = Option<f64>> + 'a {
    let problems = costs.first().map_or(0, |t| t.len());
    (0..problems).map(move |p| pool.iter().filter_map(|&s| costs[s][p]).min_by(f64::total_cmp))
}

/// The pool of `size` seeds (indices into `costs`) chosen greedily: each added seed makes the
/// emulated race fail least, then cost least (ties to the earlier seed).
pub fn select(costs: &[Vec<Option<f64>>], size: usize, penalty: f64) -> Vec<usize> {
    let mut pool: Vec<usize> = Vec::new();
    while pool.len() < size.min(costs.len()) {
        let best = (0..costs.len())
            .filter(|s| !pool.contains(s))
            .min_by(|&a, &b| {
                let with = |s: usize| {
                    let mut p = pool.clone();
                    p.push(s);
                    emulate(costs, &p, penalty)
                };
                let (fa, ta) = with(a);
                let (fb, tb) = with(b);
                fa.cmp(&fb).then(ta.total_cmp(&tb))
            })
            .expect("a seed not in the pool");
        pool.push(best);
    }
    pool
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_pool_takes_the_seeds_that_fail_least_then_save_most_time() {
        // Seed 0 solves everything slowly; 1 is fast but fails problem 2; 2 is fast only on 2.
        let times = vec![
            vec![Some(10.0), Some(10.0), Some(10.0)],
            vec![Some(1.0), Some(1.0), None],
            vec![None, None, Some(2.0)],
        ];
        assert_eq!(emulate(&times, &[1], 100.0), (1, 102.0));
        assert_eq!(emulate(&times, &[1, 2], 100.0), (0, 4.0));
        // Alone, 0 fails nothing; then 1 saves the most time (1 + 1 + 10 against 10 + 10 + 2).
        assert_eq!(select(&times, 2, 100.0), vec![0, 1]);
        assert_eq!(select(&times, 3, 100.0), vec![0, 1, 2]);
        assert_eq!(select(&[], 2, 100.0), Vec::<usize>::new());
    }
}
