//! Where a plan's time goes, stage by stage: measured on every plan (a clock read per stage,
//! a few per QP), carried on the wire, reported by `homearm plan --json` and `bench table2`.

use std::time::Instant;

/// A plan's time per stage, milliseconds (`qps` a count). The stages do not overlap; what is
/// left of the plan's time ([`Profile::other_ms`]) is the start and goal checks, seeding and the
/// optimizer's bookkeeping.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct Profile {
    /// TrajOpt subproblems solved (or tried).
    pub qps: usize,
    /// The subproblems, whole: formulation, the solver's setup, its iterations, reconstruction.
    pub qp_ms: f64,
    /// Subproblems the banded solver refused or did not solve, solved by Clarabel instead.
    pub qp_fallbacks: usize,
    /// Of `qp_ms`: the solver's setup (Clarabel: data checks, ordering, symbolic factorization,
    /// allocation; banded: the structure analysis).
    pub qp_setup_ms: f64,
    /// Of `qp_ms`: building the QP (objective and constraint triplets) from an evaluation.
    pub qp_formulate_ms: f64,
    /// TrajOpt's trajectory evaluations: costs, contacts and their gradients at every waypoint
    /// and swept sample.
    pub eval_ms: f64,
    /// BiRRT's tree growth (its state and edge checks included).
    pub search_ms: f64,
    /// Dense validation of the time-parameterised trajectories.
    pub validate_ms: f64,
    /// Time parameterisation.
    pub timing_ms: f64,
}

impl Profile {
    /// The plan's time outside the stages (never below 0).
    pub fn other_ms(&self, plan_ms: f64) -> f64 {
        let staged = self.qp_ms + self.eval_ms + self.search_ms + self.validate_ms + self.timing_ms;
        (plan_ms - staged).max(0.0)
    }

    /// Adds another's counts and times.
    pub fn add(&mut self, o: &Profile) {
        self.qps += o.qps;
        self.qp_fallbacks += o.qp_fallbacks;
        self.qp_ms += o.qp_ms;
        self.qp_setup_ms += o.qp_setup_ms;
        self.qp_formulate_ms += o.qp_formulate_ms;
        self.eval_ms += o.eval_ms;
        self.search_ms += o.search_ms;
        self.validate_ms += o.validate_ms;
        self.timing_ms += o.timing_ms;
    }
}

/// Runs `f`, adding its time to `*ms`.
pub fn timed<R>(ms: &mut f64, f: impl FnOnce() -> R) -> R {
    let t0 = Instant::now();
    let r = f();
    *ms += t0.elapsed().as_secs_f64() * 1e3;
    r
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn other_is_what_the_stages_leave_and_adding_sums_every_field() {
        let mut p = Profile {
            qps: 2,
            qp_fallbacks: 1,
            qp_ms: 1.0,
            qp_setup_ms: 0.25,
            qp_formulate_ms: 0.125,
            eval_ms: 0.5,
            search_ms: 0.0,
            validate_ms: 0.25,
            timing_ms: 0.125,
        };
        assert_eq!(p.other_ms(2.0), 0.125);
        assert_eq!(p.other_ms(1.0), 0.0);
        let q = p;
        p.add(&q);
        assert_eq!((p.qps, p.qp_ms, p.qp_setup_ms, p.timing_ms), (4, 2.0, 0.5, 0.25));
        assert_eq!(p.qp_fallbacks, 2);
        let mut ms = 0.0;
        assert_eq!(timed(&mut ms, || 7), 7);
        assert!(ms >= 0.0);
    }
}
