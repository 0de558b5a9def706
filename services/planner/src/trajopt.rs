//! TrajOpt-style trajectory optimization (Schulman et al. 2014, as the seed paper uses it):
//! sequential convex programming with a trust region and l1 penalties, each convex subproblem a
//! QP solved by the banded interior-point solver (Clarabel as the reference, `[trajopt]
//! qp_solver`).
//!
//! Formulate: T waypoints, start and goal fixed, the interior ones the variables. Cost (eq. 1):
//! `velocity_cost * sum_t |q_{t+1} - q_t|_W^2 + nominal_cost * sum_t |q_t - q_nominal|_W^2 +
//! sum_terms weight * |p_link(q_t) - p_desired|^2`, W the per-joint weights.
//! Constraints: joint limits (hard, with the trust region), clearance >= the safety margin at every
//! waypoint and at swept samples between waypoints (linearised through the contact normal and the
//! point Jacobian, l1-penalised), end-effector step per axis <= a bound (linearised, l1-penalised).
//! Solve: each QP at the current trajectory; the step is kept when the true merit improves by at
//! least a quarter of the model's prediction (the trust region then grows), else the region
//! shrinks. A round ends at a feasible trajectory once a step improves it by less than
//! `improve_ratio`, or once a step is rejected after one was kept. When no step helps, the
//! penalty grows, up to a number of rounds.
//! Reconstruct: the waypoints, with whether every constraint holds.

use std::time::Instant;

use nalgebra::{Matrix3xX, Vector3};

use homearm_collision::checker::Workspace;
use homearm_collision::{Clearances, CollisionChecker, LinkContact, PairBounds};

use crate::profile::Profile;
use crate::settings::TrajOptSettings;
pub use crate::subproblem::QpFailure;
use crate::subproblem::{Subproblem, Triplets};
use crate::termination::{Stop, Termination};
use crate::validity::{EndRelief, Required};

/// Interior waypoints stay this far inside the joint limits, so the executor's cubic
/// interpolation between them cannot overshoot a limit.
pub const LIMIT_MARGIN_RAD: f64 = 1e-3;

/// A constraint counts as met within this, metres (dense validation then checks the real thing).
pub const CONSTRAINT_TOL_M: f64 = 1e-3;

/// A Cartesian deviation term: `weight * |p(q_waypoint) - target|^2` for a point of a link, or
/// with `relative_to`, `weight * |p(q_waypoint) - r(q_waypoint) - target|^2` for the vector to
/// it from another point `r` of the link (a direction, whatever the link's position).
#[derive(Debug, Clone, PartialEq)]
pub struct CartesianTerm {
    pub waypoint: usize,
    pub link: usize,
    pub point_in_link: Vector3<f64>,
    /// A point of the same link, link frame.
    pub relative_to: Option<Vector3<f64>>,
    /// Base frame, metres.
    pub target: Vector3<f64>,
    pub weight: f64,
}

/// A frame term's points lie this far along the link frame's axes, metres.
pub const FRAME_ARM_M: f64 = 0.1;

impl CartesianTerm {
    /// The deviation of `link`'s frame at `waypoint` from the orientation `desired` (base from
    /// link): two terms, on the vectors [`FRAME_ARM_M`] along the frame's x and z axes from its
    /// origin, which fix the orientation wherever the origin is.
    pub fn frame_orientation(
        waypoint: usize,
        link: usize,
        desired: &nalgebra::Rotation3<f64>,
        weight: f64,
    ) -> [CartesianTerm; 2] {
        [Vector3::x(), Vector3::z()].map(|axis| CartesianTerm {
            waypoint,
            link,
            point_in_link: axis * FRAME_ARM_M,
            relative_to: Some(Vector3::zeros()),
            target: desired * (axis * FRAME_ARM_M),
            weight,
        })
    }
}

/// One problem for the optimizer.
#[derive(Debug, Clone)]
pub struct TrajOptProblem {
    /// Initial trajectory, waypoint-major: T rows of the group's joints; the first is the start,
    /// the last the goal, both kept fixed.
    pub seed: Vec<Vec<f64>>,
    pub nominal: Vec<f64>,
    /// Per-joint weights of the velocity and nominal terms.
    pub weights: Vec<f64>,
    pub cartesian: Vec<CartesianTerm>,
    /// The link whose origin the Cartesian step limit applies to.
    pub ee_link: usize,
    /// Without a goal configuration: the last waypoint is free, and `ee_link`'s origin must end
    /// within `tolerance_m` (per axis) of this base-frame position.
    pub goal_position: Option<GoalPosition>,
}

/// A Cartesian goal for the end effector's origin.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GoalPosition {
    pub target: Vector3<f64>,
    pub tolerance_m: f64,
}

impl TrajOptProblem {
    /// One past the last variable waypoint: the goal is a variable when it is only a position.
    fn vars_end(&self, t_count: usize) -> usize {
        if self.goal_position.is_some() {
            t_count
        } else {
            t_count - 1
        }
    }
}

/// How the optimizer ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TrajOptStatus {
    /// Every constraint holds at the returned waypoints.
    Converged,
    /// Iterations or penalty rounds exhausted with constraints still violated.
    Infeasible,
    Stopped(Stop),
}

/// The optimizer's answer.
#[derive(Debug, Clone)]
pub struct TrajOptResult {
    pub status: TrajOptStatus,
    pub waypoints: Vec<Vec<f64>>,
    /// QPs solved.
    pub iterations: usize,
    /// Eq. (1) cost of the returned waypoints.
    pub cost: f64,
    /// Summed constraint violation (metres) of the returned waypoints.
    pub violation: f64,
    /// The subproblems that gave no step, in order (each shrank the trust region).
    pub qp_failures: Vec<QpFailure>,
}

/// A linearised clearance constraint of one swept sample: between waypoints `t` and `t + 1` at
/// fraction `s`.
#[derive(Debug, Clone)]
struct ContactRow {
    t: usize,
    s: f64,
    required: f64,
    distance: f64,
    grad: Vec<f64>,
}

/// Everything the subproblem needs at one trajectory.
#[derive(Debug, Clone)]
struct Evaluation {
    rows: Vec<ContactRow>,
    ee: Vec<Vector3<f64>>,
    ee_jac: Vec<Matrix3xX<f64>>,
    /// Per Cartesian term: the point (or vector) and its Jacobian.
    cart: Vec<(Vector3<f64>, Matrix3xX<f64>)>,
    cost: f64,
    violation: f64,
    /// The largest single violation, metres.
    max_violation: f64,
}

/// The optimizer over one collision checker; holds its scratch space.
pub struct TrajOpt<'a> {
    pub checker: &'a CollisionChecker,
    pub settings: TrajOptSettings,
    /// Swept samples per joint step: `swept_step_rad` divided by this (doubled after a failed
    /// dense validation).
    pub swept_refinement: f64,
    /// Skip the pairs distance bounds prove irrelevant at a swept sample (default; the rows are
    /// the same without, only slower to find).
    pub skip_proven_pairs: bool,
    ws: Workspace,
    contacts: Vec<LinkContact>,
    /// Distance bounds of the pairs along a segment's samples, and each pair's row there.
    bounds: PairBounds,
    row_of: Vec<Option<usize>>,
    /// Swept samples per segment, fixed within a penalty round.
    samples: Vec<usize>,
    /// Time in subproblems and evaluations over every `optimize` so far.
    pub profile: Profile,
    /// When `Some`, every subproblem formulated is kept here (`homearm bench qp --record`).
    pub recorded: Option<Vec<Subproblem>>,
}

impl<'a> TrajOpt<'a> {
    pub fn new(checker: &'a CollisionChecker, settings: TrajOptSettings) -> Self {
        Self {
            checker,
            settings,
            swept_refinement: 1.0,
            skip_proven_pairs: true,
            ws: checker.workspace(),
            contacts: Vec::new(),
            bounds: checker.pair_bounds(),
            row_of: Vec::new(),
            samples: Vec::new(),
            profile: Profile::default(),
            recorded: None,
        }
    }

    /// Optimizes from the problem's seed.
    pub fn optimize(&mut self, p: &TrajOptProblem, term: &Termination) -> TrajOptResult {
        let n = self.checker.chain.dof();
        let t_count = p.seed.len();
        assert!(t_count >= 3 && p.seed.iter().all(|w| w.len() == n), "seed shape");
        let mut x: Vec<f64> = p.seed.iter().flatten().copied().collect();
        let limits = &self.checker.chain.limits;
        // Variable waypoints start inside the limits.
        for t in 1..p.vars_end(t_count) {
            for k in 0..n {
                x[t * n + k] = x[t * n + k].clamp(
                    limits[k].lower + LIMIT_MARGIN_RAD,
                    limits[k].upper - LIMIT_MARGIN_RAD,
                );
            }
        }
        let s = self.settings;
        let mut mu = s.penalty;
        let mut delta = s.trust_region_rad;
        let mut iterations = 0;
        self.set_samples(&x, n);
        let mut ev = self.evaluate(p, &x);
        let mut qp_failures = Vec::new();
        let finish = |status, x: &[f64], iterations, ev: &Evaluation, qp_failures| TrajOptResult {
            status,
            waypoints: x.chunks(n).map(|c| c.to_vec()).collect(),
            iterations,
            cost: ev.cost,
            violation: ev.violation,
            qp_failures,
        };
        for _round in 0..s.penalty_rounds {
            let mut accepted = false;
            loop {
                if let Some(stop) = term.check() {
                    return finish(TrajOptStatus::Stopped(stop), &x, iterations, &ev, qp_failures);
                }
                if iterations >= s.max_iterations {
                    break;
                }
                iterations += 1;
                let merit = ev.cost + mu * ev.violation;
                let candidate = match self.solve_qp(p, &x, &ev, mu, delta) {
                    Ok(c) => c,
                    Err(f) => {
                        qp_failures.push(f);
                        delta *= 0.5;
                        if delta < s.min_trust_region_rad {
                            break;
                        }
                        continue;
                    }
                };
                let model = self.model_merit(p, &x, &ev, &candidate, mu);
                let predicted = merit - model;
                if predicted <= 1e-9 * merit.abs().max(1e-9) {
                    break;
                }
                let ev_new = self.evaluate(p, &candidate);
                let actual = merit - (ev_new.cost + mu * ev_new.violation);
                if actual > 0.25 * predicted {
                    x = candidate;
                    ev = ev_new;
                    accepted = true;
                    delta = (delta * 1.5).min(s.trust_region_rad * 4.0);
                    if ev.max_violation <= CONSTRAINT_TOL_M && actual < s.improve_ratio * merit.abs() {
                        break;
                    }
                } else {
                    // A feasible trajectory already improved in this round: a rejected step means
                    // the model has stopped predicting well there; further shrunken steps improve
                    // the merit by little at a QP and an evaluation each.
                    if accepted && ev.max_violation <= CONSTRAINT_TOL_M {
                        break;
                    }
                    // Shrink below the rejected step, which may have been well inside the region.
                    let step = candidate
                        .iter()
                        .zip(&x)
                        .map(|(a, b)| (a - b).abs())
                        .fold(0.0, f64::max);
                    delta = 0.5 * delta.min(step);
                    if delta < s.min_trust_region_rad {
                        break;
                    }
                }
            }
            if ev.max_violation <= CONSTRAINT_TOL_M {
                return finish(TrajOptStatus::Converged, &x, iterations, &ev, qp_failures);
            }
            if iterations >= s.max_iterations {
                break;
            }
            mu *= s.penalty_growth;
            delta = delta.max(s.trust_region_rad * 0.5);
            // The samples follow the trajectory between rounds (within one, the merit must not
            // change its definition).
            self.set_samples(&x, n);
            ev = self.evaluate(p, &x);
        }
        finish(TrajOptStatus::Infeasible, &x, iterations, &ev, qp_failures)
    }

    /// Swept samples per segment of trajectory `x`.
    fn set_samples(&mut self, x: &[f64], n: usize) {
        let t_count = x.len() / n;
        self.samples = (0..t_count - 1)
            .map(|t| {
                let step = (0..n)
                    .map(|k| (x[(t + 1) * n + k] - x[t * n + k]).abs())
                    .fold(0.0, f64::max);
                ((step * self.swept_refinement / self.settings.swept_step_rad).ceil() as usize).max(1)
            })
            .collect();
    }

    /// Costs, violations and linearisations at trajectory `x` (waypoint-major, all T waypoints),
    /// timed.
    fn evaluate(&mut self, p: &TrajOptProblem, x: &[f64]) -> Evaluation {
        let t0 = Instant::now();
        let ev = self.evaluate_at(p, x);
        self.profile.eval_ms += t0.elapsed().as_secs_f64() * 1e3;
        ev
    }

    fn evaluate_at(&mut self, p: &TrajOptProblem, x: &[f64]) -> Evaluation {
        let ch = self.checker;
        let n = ch.chain.dof();
        let t_count = x.len() / n;
        let s = self.settings;
        let wp = |t: usize| &x[t * n..(t + 1) * n];
        let mut rows = Vec::new();
        let mut violation = 0.0;
        let mut max_violation: f64 = 0.0;
        // Contacts enter within the penalty zone beyond each kind's margin.
        let horizon = Required {
            world_m: s.safety_margin_m + s.penalty_zone_m,
            self_m: s.self_margin_m + s.penalty_zone_m,
        };
        // The fixed ends may sit closer than the margin (a grasp goal near the table, approached
        // parallel to it): a segment's samples keep the smaller requirement of its two ends.
        let margin = Required {
            world_m: s.safety_margin_m,
            self_m: s.self_margin_m,
        };
        let mut end_clearance = [Clearances {
            world_m: margin.world_m,
            self_m: margin.self_m,
        }; 2];
        // A free last waypoint (a position goal) is no fixed end: it keeps the full margin.
        let fixed_ends = if p.goal_position.is_some() { 1 } else { 2 };
        for (i, t) in [0, t_count - 1].into_iter().enumerate().take(fixed_ends) {
            ch.set_configuration(wp(t), &mut self.ws);
            end_clearance[i] = ch.clearances(&self.ws, s.safety_margin_m);
        }
        // Near such an end the requirement ramps up to the margins (the planners' one notion,
        // crate::validity), asked of each waypoint where the seed puts it, so the rows of a
        // waypoint keep one requirement however the iterates move.
        // (A free last waypoint's requirement stays the margin: it relaxes nothing.)
        let relief = EndRelief::of_motion(
            margin,
            (&p.seed[0], end_clearance[0]),
            &[(&p.seed[t_count - 1], end_clearance[1])],
        );
        let required_at = |t: usize| relief.required(&p.seed[t]);
        for t in 0..t_count - 1 {
            let first_row = rows.len();
            let required = required_at(t).min(required_at(t + 1));
            self.segment_rows(p, x, t, required, horizon, &mut rows);
            for r in &rows[first_row..] {
                let v = (r.required - r.distance).max(0.0);
                violation += v;
                max_violation = max_violation.max(v);
            }
        }
        let mut ee = Vec::with_capacity(t_count);
        let mut ee_jac = Vec::with_capacity(t_count);
        let mut cart = vec![(Vector3::zeros(), Matrix3xX::zeros(n)); p.cartesian.len()];
        for t in 0..t_count {
            ch.set_configuration(wp(t), &mut self.ws);
            let e = self.ws.poses[p.ee_link].translation.vector;
            ee_jac.push(ch.point_jacobian(&self.ws, p.ee_link, &e));
            ee.push(e);
            for (i, term) in p.cartesian.iter().enumerate().filter(|(_, c)| c.waypoint == t) {
                let point = |in_link: &Vector3<f64>| {
                    let pt = (self.ws.poses[term.link] * nalgebra::Point3::from(*in_link)).coords;
                    (pt, ch.point_jacobian(&self.ws, term.link, &pt))
                };
                let (pt, jac) = point(&term.point_in_link);
                cart[i] = match &term.relative_to {
                    None => (pt, jac),
                    Some(r) => {
                        let (rp, rj) = point(r);
                        (pt - rp, jac - rj)
                    }
                };
            }
        }
        for t in 0..t_count - 1 {
            for v in (ee[t + 1] - ee[t]).iter() {
                let v = (v.abs() - s.max_ee_step_m).max(0.0);
                violation += v;
                max_violation = max_violation.max(v);
            }
        }
        if let Some(g) = &p.goal_position {
            for v in (ee[t_count - 1] - g.target).iter() {
                let v = (v.abs() - g.tolerance_m).max(0.0);
                violation += v;
                max_violation = max_violation.max(v);
            }
        }
        let mut cost = quadratic_cost(p, x, n, &s);
        for (term, (pt, _)) in p.cartesian.iter().zip(&cart) {
            cost += term.weight * (pt - term.target).norm_squared();
        }
        Evaluation {
            rows,
            ee,
            ee_jac,
            cart,
            cost,
            violation,
            max_violation,
        }
    }

    /// Segment `t`'s contact rows, appended to `rows`: per (link, other) pair within `horizon`
    /// its worst swept sample (least slack against `required`), one row per pair like a
    /// swept-volume contact, with the distance's gradient there. A pair that the distances at
    /// earlier samples and the step since prove beyond the horizon or no worse than its row so
    /// far is not checked again ([`PairBounds`]): the rows are those every sample would give.
    fn segment_rows(
        &mut self,
        p: &TrajOptProblem,
        x: &[f64],
        t: usize,
        required: Required,
        horizon: Required,
        rows: &mut Vec<ContactRow>,
    ) {
        let ch = self.checker;
        let n = ch.chain.dof();
        let m = self.samples[t];
        let (a, b) = (&x[t * n..(t + 1) * n], &x[(t + 1) * n..(t + 2) * n]);
        let dq: Vec<f64> = (0..n).map(|k| (b[k] - a[k]) / m as f64).collect();
        if self.bounds.need.len() != ch.pair_count() {
            self.bounds = ch.pair_bounds();
        }
        self.bounds.forget();
        self.bounds.need.iter_mut().for_each(|v| *v = f64::INFINITY);
        self.row_of.clear();
        self.row_of.resize(ch.pair_count(), None);
        let (mut q, mut grad) = (vec![0.0; n], vec![0.0; n]);
        // The fixed start is never sampled (the planner checked it); a free last waypoint (a
        // position goal) is, at the end of the last segment.
        let free_end = t + 2 == x.len() / n && p.goal_position.is_some();
        let first = usize::from(t == 0);
        for j in first..m + usize::from(free_end) {
            if j > first {
                ch.advance_bounds(&mut self.bounds, &dq);
            }
            let f = j as f64 / m as f64;
            for (k, qk) in q.iter_mut().enumerate() {
                *qk = a[k] * (1.0 - f) + b[k] * f;
            }
            ch.set_configuration(&q, &mut self.ws);
            if !self.skip_proven_pairs {
                self.bounds.forget();
            }
            ch.contacts_bounded(
                &self.ws,
                horizon.world_m.max(horizon.self_m),
                horizon.self_m,
                &mut self.bounds,
                &mut self.contacts,
            );
            for c in &self.contacts {
                let required = c.other.pick(required.world_m, required.self_m);
                let slack = c.distance - required;
                let existing = self.row_of[c.pair];
                if let Some(i) = existing
                    && rows[i].distance - rows[i].required <= slack
                {
                    continue;
                }
                ch.distance_gradient(&self.ws, c, &mut grad);
                match existing {
                    Some(i) => {
                        let r = &mut rows[i];
                        (r.s, r.required, r.distance) = (f, required, c.distance);
                        r.grad.copy_from_slice(&grad);
                    }
                    None => {
                        self.row_of[c.pair] = Some(rows.len());
                        rows.push(ContactRow {
                            t,
                            s: f,
                            required,
                            distance: c.distance,
                            grad: grad.clone(),
                        });
                    }
                }
                self.bounds.need[c.pair] = c.distance;
            }
        }
    }

    /// The merit the subproblem predicts at `y` from the linearisation at `x`.
    fn model_merit(&self, p: &TrajOptProblem, x: &[f64], ev: &Evaluation, y: &[f64], mu: f64) -> f64 {
        let n = self.checker.chain.dof();
        let t_count = x.len() / n;
        let dx = |t: usize| -> Vec<f64> { (0..n).map(|k| y[t * n + k] - x[t * n + k]).collect() };
        let dot = |g: &[f64], d: &[f64]| g.iter().zip(d).map(|(a, b)| a * b).sum::<f64>();
        let mut v = 0.0;
        for r in &ev.rows {
            let d = r.distance + (1.0 - r.s) * dot(&r.grad, &dx(r.t)) + r.s * dot(&r.grad, &dx(r.t + 1));
            v += (r.required - d).max(0.0);
        }
        let step = |t: usize| ev.ee[t] + &ev.ee_jac[t] * nalgebra::DVector::from_vec(dx(t));
        for t in 0..t_count - 1 {
            let d = step(t + 1) - step(t);
            for a in 0..3 {
                v += (d[a].abs() - self.settings.max_ee_step_m).max(0.0);
            }
        }
        if let Some(g) = &p.goal_position {
            for a in (step(t_count - 1) - g.target).iter() {
                v += (a.abs() - g.tolerance_m).max(0.0);
            }
        }
        let mut cost = quadratic_cost(p, y, n, &self.settings);
        for (term, (pt, jac)) in p.cartesian.iter().zip(&ev.cart) {
            let lin = pt + jac * nalgebra::DVector::from_vec(dx(term.waypoint));
            cost += term.weight * (lin - term.target).norm_squared();
        }
        cost + mu * v
    }

    /// Solves the convex subproblem at `x` within trust region `delta`: formulate, solve,
    /// reconstruct. The new trajectory, or why the QP gave none.
    fn solve_qp(
        &mut self,
        p: &TrajOptProblem,
        x: &[f64],
        ev: &Evaluation,
        mu: f64,
        delta: f64,
    ) -> Result<Vec<f64>, QpFailure> {
        let t0 = Instant::now();
        let layout = Layout::new(
            self.checker.chain.dof(),
            p.vars_end(x.len() / self.checker.chain.dof()),
        );
        let qp = self.formulate(p, x, ev, mu, delta, &layout);
        let ms = |t: Instant| t.elapsed().as_secs_f64() * 1e3;
        self.profile.qp_formulate_ms += ms(t0);
        let prof = &mut self.profile;
        let y = qp.solve(
            self.settings.qp_solver,
            &mut prof.qp_setup_ms,
            &mut prof.qp_fallbacks,
        );
        if let Some(log) = &mut self.recorded {
            log.push(qp);
        }
        let step = y.map(|y| self.reconstruct(x, &y, &layout));
        self.profile.qps += 1;
        self.profile.qp_ms += ms(t0);
        step
    }

    /// The subproblem's QP: eq. (1) linearised at `x` (objective), the joint limits within the
    /// trust region, and the contact, end-effector step and goal rows that the trust region can
    /// make active, violated ones with an l1-penalised slack (weight `mu`).
    fn formulate(
        &self,
        p: &TrajOptProblem,
        x: &[f64],
        ev: &Evaluation,
        mu: f64,
        delta: f64,
        layout: &Layout,
    ) -> Subproblem {
        let (p_upper, mut c) = self.objective(p, x, ev, layout);
        let (rows, n_vars) = self.constraints(p, x, ev, delta, layout);
        c.resize(n_vars, mu);
        Subproblem {
            n_vars,
            p_upper,
            c,
            a: Triplets {
                i: rows.i,
                j: rows.j,
                v: rows.v,
            },
            b: rows.b,
        }
    }

    /// Eq. (1) as `1/2 y'Py + c'y` over the variable waypoints: P's upper triangle, and c.
    fn objective(
        &self,
        p: &TrajOptProblem,
        x: &[f64],
        ev: &Evaluation,
        layout: &Layout,
    ) -> (Triplets, Vec<f64>) {
        let s = &self.settings;
        let n = layout.n;
        let t_count = x.len() / n;
        let var = |t, k| layout.var(t, k);
        let mut pm = Triplets::default();
        let mut c = vec![0.0; layout.n_waypoint_vars()];
        for t in 0..t_count - 1 {
            for k in 0..n {
                let w = 2.0 * s.velocity_cost * p.weights[k];
                match (var(t, k), var(t + 1, k)) {
                    (Some(a), Some(b)) => {
                        pm.add_sym(a, a, w);
                        pm.add_sym(b, b, w);
                        pm.add_sym(a, b, -w);
                    }
                    (Some(a), None) => {
                        pm.add_sym(a, a, w);
                        c[a] -= w * x[(t + 1) * n + k];
                    }
                    (None, Some(b)) => {
                        pm.add_sym(b, b, w);
                        c[b] -= w * x[t * n + k];
                    }
                    (None, None) => {}
                }
            }
        }
        for t in 1..t_count - 1 {
            for k in 0..n {
                let w = 2.0 * s.nominal_cost * p.weights[k];
                let a = var(t, k).expect("interior");
                pm.add_sym(a, a, w);
                c[a] -= w * p.nominal[k];
            }
        }
        for (term, (pt, jac)) in p.cartesian.iter().zip(&ev.cart) {
            let t = term.waypoint;
            if var(t, 0).is_none() {
                continue;
            }
            // w |J y + (pt - J x - target)|^2
            let xt = nalgebra::DVector::from_column_slice(&x[t * n..(t + 1) * n]);
            let e = pt - jac * &xt - term.target;
            let jtj = jac.transpose() * jac;
            let jte = jac.transpose() * e;
            for a in 0..n {
                for b in a..n {
                    pm.add_sym(
                        var(t, a).unwrap(),
                        var(t, b).unwrap(),
                        2.0 * term.weight * jtj[(a, b)],
                    );
                }
                c[var(t, a).unwrap()] += 2.0 * term.weight * jte[a];
            }
        }
        (pm, c)
    }

    /// The rows `A y <= b` (slack variables numbered after the waypoints'), and the number of
    /// variables with the slacks.
    fn constraints(
        &self,
        p: &TrajOptProblem,
        x: &[f64],
        ev: &Evaluation,
        delta: f64,
        layout: &Layout,
    ) -> (Rows, usize) {
        let s = &self.settings;
        let n = layout.n;
        let t_count = x.len() / n;
        let var = |t, k| layout.var(t, k);
        // Bounds, then contact and end-effector rows of up to two waypoints and a slack each.
        let entries = 2 * layout.n_waypoint_vars() + (ev.rows.len() + 6 * t_count) * (2 * n + 1);
        let mut rows = Rows::with_capacity(
            2 * layout.n_waypoint_vars() + ev.rows.len() + 9 * t_count,
            entries,
        );
        let limits = &self.checker.chain.limits;
        for t in 1..layout.vars_end {
            for k in 0..n {
                let v = var(t, k).unwrap();
                let xv = x[t * n + k];
                let (lo, hi) = (
                    (xv - delta).max(limits[k].lower + LIMIT_MARGIN_RAD),
                    (xv + delta).min(limits[k].upper - LIMIT_MARGIN_RAD),
                );
                rows.push([(v, 1.0)], None, hi);
                rows.push([(v, -1.0)], None, -lo);
            }
        }
        // A contact farther from its bound than the trust region can move it stays inactive
        // in the linear model: leaving it out changes nothing but the QP's size.
        let active: Vec<&ContactRow> = ev
            .rows
            .iter()
            .filter(|r| r.distance - r.required <= delta * r.grad.iter().map(|g| g.abs()).sum::<f64>())
            .collect();
        // The same for the end-effector step rows.
        let jac_l1 = |t: usize, a: usize| -> f64 {
            if var(t, 0).is_some() {
                (0..n).map(|k| ev.ee_jac[t][(a, k)].abs()).sum()
            } else {
                0.0
            }
        };
        let vel_active: Vec<(usize, usize)> = (0..t_count - 1)
            .flat_map(|t| (0..3).map(move |a| (t, a)))
            .filter(|&(t, a)| {
                (ev.ee[t + 1][a] - ev.ee[t][a]).abs() + delta * (jac_l1(t, a) + jac_l1(t + 1, a))
                    > s.max_ee_step_m
            })
            .collect();
        // Rows met at the current trajectory stay hard (the current point satisfies them, so the
        // QP stays feasible); only violated rows get an l1-penalised slack.
        let mut next_slack = layout.n_waypoint_vars();
        let mut slack_for = |violated: bool| {
            violated.then(|| {
                next_slack += 1;
                next_slack - 1
            })
        };
        let contact_slacks: Vec<Option<usize>> = active
            .iter()
            .map(|r| slack_for(r.distance < r.required))
            .collect();
        let vel_slacks: Vec<Option<usize>> = vel_active
            .iter()
            .map(|&(t, a)| slack_for((ev.ee[t + 1][a] - ev.ee[t][a]).abs() > s.max_ee_step_m))
            .collect();
        let last = t_count - 1;
        let goal_slacks: Vec<Option<usize>> = match &p.goal_position {
            Some(g) => (0..3)
                .map(|a| slack_for((ev.ee[last][a] - g.target[a]).abs() > g.tolerance_m))
                .collect(),
            None => Vec::new(),
        };
        // Appends the terms (variable, coefficient, current value) of waypoint t's joints scaled
        // by f(k) to `tm` (one buffer for every row).
        let terms = |tm: &mut Vec<(usize, f64, f64)>, t: usize, f: &dyn Fn(usize) -> f64| {
            tm.extend(
                (0..n)
                    .filter_map(|k| var(t, k).map(|v| (v, f(k), x[t * n + k])))
                    .filter(|&(_, g, _)| g != 0.0),
            );
        };
        let mut tm = Vec::with_capacity(2 * n);
        for (r, slack) in active.iter().zip(&contact_slacks) {
            // d + (1-s) g.dx_t + s g.dx_{t+1} + slack >= required
            tm.clear();
            terms(&mut tm, r.t, &|k| (1.0 - r.s) * r.grad[k]);
            terms(&mut tm, r.t + 1, &|k| r.s * r.grad[k]);
            rows.push_at_least(r.distance, &tm, r.required, *slack);
        }
        for (&(t, a), slack) in vel_active.iter().zip(&vel_slacks) {
            // |ee_{t+1} + J dx_{t+1} - ee_t - J dx_t| <= max + slack
            tm.clear();
            terms(&mut tm, t + 1, &|k| ev.ee_jac[t + 1][(a, k)]);
            terms(&mut tm, t, &|k| -ev.ee_jac[t][(a, k)]);
            rows.push_abs(ev.ee[t + 1][a] - ev.ee[t][a], &tm, s.max_ee_step_m, *slack);
        }
        if let Some(g) = &p.goal_position {
            // |ee + J dx - target| <= tolerance (+ slack), per axis.
            for (a, slack) in goal_slacks.iter().enumerate() {
                tm.clear();
                terms(&mut tm, last, &|k| ev.ee_jac[last][(a, k)]);
                rows.push_abs(ev.ee[last][a] - g.target[a], &tm, g.tolerance_m, *slack);
            }
        }
        (rows, next_slack)
    }

    /// The trajectory of a QP solution `y`: the fixed ends of `x`, the variable waypoints from `y`
    /// kept inside the limits' margin.
    fn reconstruct(&self, x: &[f64], y: &[f64], layout: &Layout) -> Vec<f64> {
        let limits = &self.checker.chain.limits;
        let mut out = x.to_vec();
        for t in 1..layout.vars_end {
            for (k, l) in limits.iter().enumerate() {
                out[t * layout.n + k] = y[layout.var(t, k).unwrap()]
                    .clamp(l.lower + LIMIT_MARGIN_RAD, l.upper - LIMIT_MARGIN_RAD);
            }
        }
        out
    }
}

/// Where the variables of a subproblem live: waypoint `t`'s joint `k` for the variable waypoints
/// `1..vars_end` (the start, and a fixed goal, are constants), then the slacks.
struct Layout {
    n: usize,
    vars_end: usize,
}

impl Layout {
    fn new(n: usize, vars_end: usize) -> Self {
        Self { n, vars_end }
    }

    /// The variable of waypoint `t`, joint `k` (None for the fixed ends).
    fn var(&self, t: usize, k: usize) -> Option<usize> {
        (t >= 1 && t < self.vars_end).then(|| (t - 1) * self.n + k)
    }

    /// The number of waypoint variables (the slacks come after).
    fn n_waypoint_vars(&self) -> usize {
        (self.vars_end - 1) * self.n
    }
}

/// Constraint rows `A y <= b` of a subproblem, as triplets.
#[derive(Debug, Default)]
struct Rows {
    i: Vec<usize>,
    j: Vec<usize>,
    v: Vec<f64>,
    b: Vec<f64>,
}

impl Rows {
    fn with_capacity(rows: usize, entries: usize) -> Self {
        Self {
            i: Vec::with_capacity(entries),
            j: Vec::with_capacity(entries),
            v: Vec::with_capacity(entries),
            b: Vec::with_capacity(rows),
        }
    }

    /// `sum coeffs . y - slack <= rhs`, coefficients as (variable, value).
    fn push(&mut self, coeffs: impl IntoIterator<Item = (usize, f64)>, slack: Option<usize>, rhs: f64) {
        let r = self.b.len();
        for (j, v) in coeffs.into_iter().chain(slack.map(|s| (s, -1.0))) {
            self.i.push(r);
            self.j.push(j);
            self.v.push(v);
        }
        self.b.push(rhs);
    }

    /// `slack >= 0`.
    fn push_slack(&mut self, slack: Option<usize>) {
        if slack.is_some() {
            self.push([], slack, 0.0);
        }
    }

    /// `value + sum g (y - y0) + slack >= bound` for terms (variable, g, y0).
    fn push_at_least(&mut self, value: f64, terms: &[(usize, f64, f64)], bound: f64, slack: Option<usize>) {
        let lin: f64 = terms.iter().map(|(_, g, y0)| g * y0).sum();
        self.push(terms.iter().map(|&(j, g, _)| (j, -g)), slack, value - bound - lin);
        self.push_slack(slack);
    }

    /// `|value + sum g (y - y0)| <= bound + slack` for terms (variable, g, y0): two rows.
    fn push_abs(&mut self, value: f64, terms: &[(usize, f64, f64)], bound: f64, slack: Option<usize>) {
        let lin: f64 = terms.iter().map(|(_, g, y0)| g * y0).sum();
        for sign in [1.0, -1.0] {
            self.push(
                terms.iter().map(|&(j, g, _)| (j, sign * g)),
                slack,
                bound - sign * value + sign * lin,
            );
        }
        self.push_slack(slack);
    }
}

/// The quadratic part of eq. (1) at trajectory `x`.
fn quadratic_cost(p: &TrajOptProblem, x: &[f64], n: usize, s: &TrajOptSettings) -> f64 {
    let t_count = x.len() / n;
    let mut cost = 0.0;
    for t in 0..t_count - 1 {
        for k in 0..n {
            cost += s.velocity_cost * p.weights[k] * (x[(t + 1) * n + k] - x[t * n + k]).powi(2);
        }
    }
    for t in 1..t_count - 1 {
        for k in 0..n {
            cost += s.nominal_cost * p.weights[k] * (x[t * n + k] - p.nominal[k]).powi(2);
        }
    }
    cost
}
