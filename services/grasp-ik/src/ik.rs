//! Numerical inverse kinematics for any serial chain of the robot model (IKFast is not available):
//! damped least squares on the 6D pose error with joint limits, restarted from seeded random
//! configurations, collecting several distinct solutions (different elbow / arm-angle branches).

use nalgebra::{Matrix6, Rotation3, Vector3, Vector6};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use homearm_urdf::{Chain, ChainState, Pose};

/// IK settings, each with its default.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IkOptions {
    /// Position tolerance, m.
    pub position_tol: f64,
    /// Orientation tolerance, rad.
    pub orientation_tol: f64,
    /// Iterations per attempt.
    pub max_iterations: usize,
    /// Attempts (the first from the seed, then random restarts) before giving up.
    pub max_attempts: usize,
    /// Damping of the least-squares step.
    pub damping: f64,
    /// Two solutions are distinct when some joint differs by more than this, rad.
    pub distinct_rad: f64,
    /// Seed of the restarts.
    pub seed: u64,
}

impl Default for IkOptions {
    fn default() -> Self {
        Self {
            position_tol: 5e-4,
            orientation_tol: 5e-3,
            max_iterations: 60,
            max_attempts: 150,
            damping: 0.02,
            distinct_rad: 0.15,
            seed: 1,
        }
    }
}

/// The 6D error from `current` to `target`: position (base frame) then rotation vector.
pub fn pose_error(current: &Pose, target: &Pose) -> Vector6<f64> {
    let dp = target.translation.vector - current.translation.vector;
    let dr: Rotation3<f64> = target.rotation * current.rotation.inverse();
    let w = dr.scaled_axis();
    Vector6::new(dp.x, dp.y, dp.z, w.x, w.y, w.z)
}

/// Whether a pose error is within the tolerances.
pub fn within(e: &Vector6<f64>, o: &IkOptions) -> bool {
    Vector3::new(e[0], e[1], e[2]).norm() <= o.position_tol
        && Vector3::new(e[3], e[4], e[5]).norm() <= o.orientation_tol
}

/// A reusable solver for one chain.
pub struct IkSolver {
    pub chain: Chain,
    pub options: IkOptions,
    state: ChainState,
    rng: ChaCha8Rng,
    lower: Vec<f64>,
    upper: Vec<f64>,
}

impl IkSolver {
    pub fn new(chain: Chain, options: IkOptions) -> Self {
        let (lower, upper) = chain.limits.iter().map(|l| l.sampling_range()).unzip();
        Self {
            state: chain.state(),
            rng: ChaCha8Rng::seed_from_u64(options.seed),
            chain,
            options,
            lower,
            upper,
        }
    }

    /// A random configuration within the limits.
    pub fn random_config(&mut self) -> Vec<f64> {
        (0..self.chain.dof())
            .map(|k| {
                if self.upper[k] > self.lower[k] {
                    self.rng.random_range(self.lower[k]..=self.upper[k])
                } else {
                    self.lower[k]
                }
            })
            .collect()
    }

    /// One damped-least-squares descent from `q`; returns the configuration reached if it is
    /// within tolerance.
    pub fn descend(&mut self, target: &Pose, mut q: Vec<f64>) -> Option<Vec<f64>> {
        let n = self.chain.dof();
        let origin = Vector3::zeros();
        let lambda2 = self.options.damping * self.options.damping;
        let mut prev = f64::INFINITY;
        for _ in 0..self.options.max_iterations {
            self.chain.fk_jacobian(&q, &origin, &mut self.state);
            let e = pose_error(&self.state.tip_pose, target);
            if within(&e, &self.options) {
                return Some(q);
            }
            let err = e.norm();
            // Stalled far from the target (a limit or a local minimum): give up on this start.
            if err > prev * 0.999 && err > 1e-2 {
                return None;
            }
            prev = err;
            let j = &self.state.jacobian;
            let jjt: Matrix6<f64> = j * j.transpose() + Matrix6::identity() * lambda2;
            let y = jjt.cholesky()?.solve(&e);
            let dq = j.transpose() * y;
            // Large steps overshoot on a 7-DoF arm: cap each at 0.5 rad.
            let scale = (0.5 / dq.amax().max(1e-12)).min(1.0);
            for k in 0..n {
                q[k] = (q[k] + scale * dq[k]).clamp(self.lower[k], self.upper[k]);
            }
        }
        self.chain.fk_jacobian(&q, &origin, &mut self.state);
        within(&pose_error(&self.state.tip_pose, target), &self.options).then_some(q)
    }

    /// The first solution from `seed` or from random restarts, within `max_attempts`.
    pub fn solve(&mut self, target: &Pose, seed: &[f64]) -> Option<Vec<f64>> {
        let mut start = seed.to_vec();
        for _ in 0..self.options.max_attempts {
            if let Some(q) = self.descend(target, start) {
                return Some(q);
            }
            start = self.random_config();
        }
        None
    }

    /// Up to `max` distinct solutions (no two within `distinct_rad` in every joint), each
    /// accepted by `accept` (collision checks), from `attempts` starts: `seeds` first, then random.
    pub fn solve_many(
        &mut self,
        target: &Pose,
        seeds: &[Vec<f64>],
        max: usize,
        attempts: usize,
        mut accept: impl FnMut(&[f64]) -> bool,
    ) -> Vec<Vec<f64>> {
        let mut out: Vec<Vec<f64>> = Vec::new();
        for a in 0..attempts {
            if out.len() >= max {
                break;
            }
            let start = seeds.get(a).cloned().unwrap_or_else(|| self.random_config());
            let Some(q) = self.descend(target, start) else {
                continue;
            };
            let distinct = out.iter().all(|s| {
                s.iter()
                    .zip(&q)
                    .any(|(a, b)| (a - b).abs() > self.options.distinct_rad)
            });
            if distinct && accept(&q) {
                out.push(q);
            }
        }
        out
    }
}

/// The paper's weighted distance (Algorithm 2, line 5): `sum_i (w_i (q_i - natural_i))^2`.
pub fn weighted_distance(q: &[f64], natural: &[f64], weights: &[f64]) -> f64 {
    q.iter()
        .zip(natural)
        .zip(weights)
        .map(|((a, b), w)| (w * (a - b)).powi(2))
        .sum()
}
