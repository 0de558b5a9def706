//! Plans to and from the wire's `PlanResult`.

use homearm_ipc_types::plan::{PlanRequest, PlanResult, PlannerKind, StageProfile};

use crate::plan::{Method, Outcome, Plan};
use crate::profile::Profile;
use crate::settings::PlannerSettings;
use crate::timing::{Checks, Timed};

/// The wire code of a method's planner.
pub fn planner_code(m: &Method) -> u32 {
    match m {
        Method::TrajOpt { .. } => PlannerKind::TrajOpt as u32,
        Method::BiRrt => PlannerKind::BiRrt as u32,
    }
}

/// Whether a pool member running `m` answers a request for planner code `kind`: its own
/// planner's requests, and portfolio requests unless `settings` leave its seed out of them.
pub fn answers(m: &Method, kind: u32, settings: &PlannerSettings) -> bool {
    if kind == PlannerKind::Portfolio as u32 {
        return in_portfolio(m, settings);
    }
    kind == planner_code(m)
}

/// What a member running `m` announces in its heartbeats: the bits
/// ([`homearm_ipc_types::plan::planner_bit`]) of every planner code it [`answers`].
pub fn answers_mask(m: &Method, settings: &PlannerSettings) -> u32 {
    [PlannerKind::TrajOpt, PlannerKind::BiRrt, PlannerKind::Portfolio]
        .into_iter()
        .map(|k| k as u32)
        .filter(|&k| answers(m, k, settings))
        .map(homearm_ipc_types::plan::planner_bit)
        .fold(0, |a, b| a | b)
}

/// Whether a portfolio race runs `m`: BiRRT always, a TrajOpt seed unless its settings say
/// `portfolio = false` (a seed the settings do not list: yes).
pub fn in_portfolio(m: &Method, settings: &PlannerSettings) -> bool {
    match m {
        Method::BiRrt => true,
        Method::TrajOpt { seed } => settings.seed(seed).is_none_or(|s| s.portfolio),
    }
}

/// The request's start and goals as vectors.
pub fn request_states(r: &PlanRequest) -> (Vec<f64>, Vec<Vec<f64>>) {
    let n = r.n_joints as usize;
    let goals = r.goals[..r.n_goals as usize]
        .iter()
        .map(|g| g[..n].to_vec())
        .collect();
    (r.start[..n].to_vec(), goals)
}

/// Writes `plan` into a result message (header left to the publisher).
pub fn fill_result(plan: &Plan, request_id: u64, seed_index: u32, out: &mut PlanResult) {
    out.request_id = request_id;
    out.plan_ns = (plan.plan_ms * 1e6) as u64;
    out.outcome = plan.outcome.code();
    out.planner = planner_code(&plan.method);
    out.seed = seed_index;
    out.iterations = plan.iterations as u32;
    out.goal_index = plan.goal_index.map(|g| g as u32).unwrap_or(u32::MAX);
    out.max_joint_velocity = plan.checks.as_ref().map(|c| c.max_joint_velocity).unwrap_or(0.0);
    out.min_clearance_m = plan.checks.as_ref().map(|c| c.min_clearance_m).unwrap_or(0.0);
    out.valid = plan.checks.as_ref().is_some_and(|c| c.valid) as u32;
    out.profile = stage_profile(&plan.profile);
    out.n_joints = 0;
    out.n_points = 0;
    if let Some(t) = &plan.trajectory {
        let (n, np) = t.write_points(&mut out.time_s, &mut out.positions, &mut out.velocities);
        out.n_joints = n as u32;
        out.n_points = np as u32;
    }
}

/// A plan from a (validated) result message; `method` names the member that sent it.
pub fn plan_from_result(r: &PlanResult, method: Method) -> Plan {
    let (n, np) = (r.n_joints as usize, r.n_points as usize);
    let trajectory = (np > 0).then(|| Timed {
        t: r.time_s[..np].to_vec(),
        q: r.positions[..np].iter().map(|p| p[..n].to_vec()).collect(),
        qd: r.velocities[..np].iter().map(|p| p[..n].to_vec()).collect(),
    });
    let success = r.outcome == Outcome::Success.code();
    Plan {
        outcome: Outcome::from_code(r.outcome).unwrap_or(Outcome::Infeasible),
        method,
        iterations: r.iterations as usize,
        goal_index: (r.goal_index != u32::MAX).then_some(r.goal_index as usize),
        checks: success.then_some(Checks {
            max_joint_velocity: r.max_joint_velocity,
            min_clearance_m: r.min_clearance_m,
            valid: r.valid == 1,
            failure: None,
        }),
        trajectory,
        plan_ms: r.plan_ns as f64 / 1e6,
        profile: profile_of(&r.profile),
        detail: String::new(),
    }
}

/// A profile as the wire carries it (nanoseconds).
pub fn stage_profile(p: &Profile) -> StageProfile {
    let ns = |ms: f64| (ms * 1e6).round() as u64;
    StageProfile {
        qp_ns: ns(p.qp_ms),
        qp_setup_ns: ns(p.qp_setup_ms),
        qp_formulate_ns: ns(p.qp_formulate_ms),
        eval_ns: ns(p.eval_ms),
        search_ns: ns(p.search_ms),
        validate_ns: ns(p.validate_ms),
        timing_ns: ns(p.timing_ms),
        qps: p.qps.min(u32::MAX as usize) as u32,
        qp_fallbacks: p.qp_fallbacks.min(u32::MAX as usize) as u32,
    }
}

/// A profile from the wire.
pub fn profile_of(w: &StageProfile) -> Profile {
    let ms = |ns: u64| ns as f64 / 1e6;
    Profile {
        qps: w.qps as usize,
        qp_fallbacks: w.qp_fallbacks as usize,
        qp_ms: ms(w.qp_ns),
        qp_setup_ms: ms(w.qp_setup_ns),
        qp_formulate_ms: ms(w.qp_formulate_ns),
        eval_ms: ms(w.eval_ns),
        search_ms: ms(w.search_ns),
        validate_ms: ms(w.validate_ns),
        timing_ms: ms(w.timing_ns),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use homearm_ipc_types::Payload;

    #[test]
    fn portfolios_run_birrt_and_the_seeds_not_kept_out() {
        let s = PlannerSettings::parse(
            "[[seed]]\nname = \"straight\"\nportfolio = false\n[[seed]]\nname = \"wing\"\nvia = \"wing\"\n",
            "planner.toml",
        )
        .unwrap();
        let straight = Method::TrajOpt {
            seed: "straight".into(),
        };
        let wing = Method::TrajOpt { seed: "wing".into() };
        let [trajopt, birrt, portfolio] =
            [PlannerKind::TrajOpt, PlannerKind::BiRrt, PlannerKind::Portfolio].map(|k| k as u32);
        assert!(answers(&straight, trajopt, &s) && !answers(&straight, portfolio, &s));
        assert!(!answers(&straight, birrt, &s));
        assert!(answers(&wing, trajopt, &s) && answers(&wing, portfolio, &s));
        assert!(answers(&Method::BiRrt, birrt, &s) && answers(&Method::BiRrt, portfolio, &s));
        assert!(!answers(&Method::BiRrt, trajopt, &s));
        let bit = |k: PlannerKind| homearm_ipc_types::plan::planner_bit(k as u32);
        assert_eq!(answers_mask(&straight, &s), bit(PlannerKind::TrajOpt));
        assert_eq!(
            answers_mask(&wing, &s),
            bit(PlannerKind::TrajOpt) | bit(PlannerKind::Portfolio)
        );
        assert_eq!(
            answers_mask(&Method::BiRrt, &s),
            bit(PlannerKind::BiRrt) | bit(PlannerKind::Portfolio)
        );
        // The default: every seed runs in portfolios.
        assert!(answers(&straight, portfolio, &PlannerSettings::default()));
    }

    #[test]
    fn a_profile_crosses_the_wire_to_the_nanosecond() {
        let p = Profile {
            qps: 3,
            qp_fallbacks: 1,
            qp_ms: 1.5,
            qp_setup_ms: 0.375,
            qp_formulate_ms: 0.125,
            eval_ms: 0.75,
            search_ms: 0.0,
            validate_ms: 0.5,
            timing_ms: 0.03125,
        };
        let mut plan = Plan::empty(&Method::BiRrt);
        plan.profile = p;
        let mut r = PlanResult::boxed_zeroed();
        fill_result(&plan, 1, 0, &mut r);
        assert_eq!(r.profile.qp_setup_ns, 375_000);
        assert_eq!(plan_from_result(&r, Method::BiRrt).profile, p);
    }
}
