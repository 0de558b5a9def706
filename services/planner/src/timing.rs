//! Time parameterisation of a joint-space path and the dense validation of the result.
//!
//! The path (waypoints joined by straight segments) is resampled so no joint moves more than
//! 1 degree between samples (coarser when that would exceed the point budget). Along it, the path
//! speed is found by the classic forward-backward integration (TOPP by numerical integration):
//! joint velocity `|q'(s) sdot| <= v_max` and acceleration `|q'(s) sddot + q''(s) sdot^2| <= a_max`
//! with finite-difference `q'` and `q''`, at rest at both ends. The executor (the sim) joins the
//! points by cubic Hermite curves; the limits are then checked the way it checks them, and times
//! are stretched uniformly if a discrete difference still exceeds them.

use crate::settings::{TimingSettings, ValidationSettings};
use homearm_collision::CollisionChecker;

/// A time-parameterised trajectory: times from the start, positions and velocities per point.
#[derive(Debug, Clone, PartialEq)]
pub struct Timed {
    pub t: Vec<f64>,
    pub q: Vec<Vec<f64>>,
    pub qd: Vec<Vec<f64>>,
}

impl Timed {
    /// Writes the points into a wire message's arrays, as many as they hold; the joints and
    /// points written.
    pub fn write_points<const J: usize>(
        &self,
        time_s: &mut [f64],
        positions: &mut [[f64; J]],
        velocities: &mut [[f64; J]],
    ) -> (usize, usize) {
        let n = self.q.first().map_or(0, |q| q.len()).min(J);
        let np = self
            .t
            .len()
            .min(time_s.len())
            .min(positions.len())
            .min(velocities.len());
        for i in 0..np {
            time_s[i] = self.t[i];
            positions[i][..n].copy_from_slice(&self.q[i][..n]);
            velocities[i][..n].copy_from_slice(&self.qd[i][..n]);
        }
        (n, np)
    }

    pub fn duration(&self) -> f64 {
        *self.t.last().unwrap_or(&0.0)
    }

    /// Length of the path in joint space: the summed Euclidean steps between points, rad.
    pub fn joint_path_len(&self) -> f64 {
        self.q
            .windows(2)
            .map(|w| {
                w[0].iter()
                    .zip(&w[1])
                    .map(|(a, b)| (a - b).powi(2))
                    .sum::<f64>()
                    .sqrt()
            })
            .sum()
    }

    /// Position and velocity at time `time`, by the executor's cubic Hermite interpolation.
    pub fn sample(&self, time: f64) -> (Vec<f64>, Vec<f64>) {
        let n = self.t.len();
        if time >= self.t[n - 1] {
            return (self.q[n - 1].clone(), self.qd[n - 1].clone());
        }
        let i = self.t.partition_point(|&x| x <= time).saturating_sub(1);
        hermite(self, i, (time - self.t[i]) / (self.t[i + 1] - self.t[i]))
    }
}

fn hermite(tr: &Timed, i: usize, s: f64) -> (Vec<f64>, Vec<f64>) {
    let h = tr.t[i + 1] - tr.t[i];
    (0..tr.q[i].len())
        .map(|k| {
            homearm_ipc_types::command::hermite(
                tr.q[i][k],
                tr.q[i + 1][k],
                tr.qd[i][k],
                tr.qd[i + 1][k],
                h,
                s,
            )
        })
        .unzip()
}

/// States checked on segment `i` of `tr` (besides its start, the previous segment's end), at
/// `s = j / m`, so that every state the executor's Hermite curve passes is within `step` of a
/// checked one in every joint. Per joint the curve is `p0 + s D + h10(s) (h v0 - D) + h11(s)
/// (h v1 - D)` (D = p1 - p0, h the duration, h10 = s (1 - s)^2, h11 = -s^2 (1 - s), whose
/// derivatives stay within [-1/3, 1]), so its speed in `s` is at most `|D| + |h v0 - D| + |h v1 -
/// D|`, and every `s` lies within `1 / (2m)` of a sample.
pub fn segment_samples(tr: &Timed, i: usize, step: f64) -> usize {
    let h = tr.t[i + 1] - tr.t[i];
    let speed = (0..tr.q[i].len())
        .map(|k| {
            let d = tr.q[i + 1][k] - tr.q[i][k];
            d.abs() + (h * tr.qd[i][k] - d).abs() + (h * tr.qd[i + 1][k] - d).abs()
        })
        .fold(0.0, f64::max);
    ((speed / (2.0 * step)).ceil() as usize).max(1)
}

fn max_step(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max)
}

/// `path` resampled so no joint moves more than `step` between samples; corners kept.
pub fn densify(path: &[Vec<f64>], step: f64) -> Vec<Vec<f64>> {
    let mut out = vec![path[0].clone()];
    for w in path.windows(2) {
        let d = max_step(&w[0], &w[1]);
        if d < 1e-12 {
            continue;
        }
        let m = (d / step).ceil() as usize;
        for j in 1..m {
            let f = j as f64 / m as f64;
            out.push(w[0].iter().zip(&w[1]).map(|(a, b)| a + (b - a) * f).collect());
        }
        out.push(w[1].clone());
    }
    out
}

/// Times the path within the joint velocity limits `vmax` (already scaled) and `settings`'
/// acceleration limit, in at most `max_points` points.
pub fn parameterize(path: &[Vec<f64>], vmax: &[f64], settings: &TimingSettings, max_points: usize) -> Timed {
    let amax = settings.accel_limit;
    let mut step = 1f64.to_radians();
    let mut pts = densify(path, step);
    while pts.len() > max_points {
        step *= 1.2;
        pts = densify(path, step);
    }
    let n = pts[0].len();
    let np = pts.len();
    if np == 1 {
        return Timed {
            t: vec![0.0, 0.1],
            q: vec![pts[0].clone(), pts[0].clone()],
            qd: vec![vec![0.0; n]; 2],
        };
    }
    let dist = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum::<f64>().sqrt();
    let mut s = vec![0.0; np];
    for i in 1..np {
        s[i] = s[i - 1] + dist(&pts[i - 1], &pts[i]);
    }
    let d1: Vec<Vec<f64>> = (0..np)
        .map(|i| {
            let (a, b) = (i.saturating_sub(1), (i + 1).min(np - 1));
            (0..n).map(|k| (pts[b][k] - pts[a][k]) / (s[b] - s[a])).collect()
        })
        .collect();
    let d2: Vec<Vec<f64>> = (0..np)
        .map(|i| {
            if i == 0 || i == np - 1 {
                return vec![0.0; n];
            }
            let (h0, h1) = (s[i] - s[i - 1], s[i + 1] - s[i]);
            (0..n)
                .map(|k| {
                    2.0 * ((pts[i + 1][k] - pts[i][k]) / h1 - (pts[i][k] - pts[i - 1][k]) / h0) / (h0 + h1)
                })
                .collect()
        })
        .collect();
    // Largest path speed squared at each point.
    let cap: Vec<f64> = (0..np)
        .map(|i| {
            let mut c = f64::INFINITY;
            for k in 0..n {
                if d1[i][k].abs() > 1e-12 {
                    c = c.min((vmax[k] / d1[i][k].abs()).powi(2));
                }
                if d2[i][k].abs() > 1e-12 {
                    c = c.min(amax / d2[i][k].abs());
                }
            }
            c
        })
        .collect();
    // Range of path acceleration at point i with path speed squared x.
    let accel_range = |i: usize, x: f64| {
        let (mut lo, mut hi) = (f64::NEG_INFINITY, f64::INFINITY);
        for k in 0..n {
            let (a, b) = (d1[i][k], d2[i][k] * x);
            if a.abs() < 1e-12 {
                continue;
            }
            let (l, h) = ((-amax - b) / a, (amax - b) / a);
            let (l, h) = if a > 0.0 { (l, h) } else { (h, l) };
            lo = lo.max(l);
            hi = hi.min(h);
        }
        (lo.min(0.0), hi.max(0.0))
    };
    let mut x = vec![0.0; np];
    for i in 0..np - 1 {
        let (_, hi) = accel_range(i, x[i]);
        x[i + 1] = cap[i + 1].min(x[i] + 2.0 * (s[i + 1] - s[i]) * hi);
    }
    x[np - 1] = 0.0;
    for i in (0..np - 1).rev() {
        let (lo, _) = accel_range(i + 1, x[i + 1]);
        x[i] = x[i].min(x[i + 1] - 2.0 * (s[i + 1] - s[i]) * lo);
    }
    x[0] = 0.0;
    let sd: Vec<f64> = x.iter().map(|v| v.max(0.0).sqrt()).collect();
    let mut t = vec![0.0; np];
    for i in 1..np {
        let v = sd[i - 1] + sd[i];
        t[i] = t[i - 1]
            + if v > 1e-9 {
                2.0 * (s[i] - s[i - 1]) / v
            } else {
                1e-3
            };
    }
    let qd: Vec<Vec<f64>> = (0..np)
        .map(|i| d1[i].iter().map(|d| d * sd[i]).collect())
        .collect();
    let mut timed = Timed { t, q: pts, qd };
    stretch_to_limits(&mut timed, vmax, amax);
    timed
}

/// Times the path stopping at every vertex: each segment rest to rest, so the executed curve is
/// exactly the straight segments (no rounded corners), at the price of time.
pub fn parameterize_with_stops(
    path: &[Vec<f64>],
    vmax: &[f64],
    settings: &TimingSettings,
    max_points: usize,
) -> Timed {
    let segments: Vec<&[Vec<f64>]> = path
        .windows(2)
        .filter(|w| max_step(&w[0], &w[1]) > 1e-12)
        .collect();
    if segments.is_empty() {
        return parameterize(path, vmax, settings, max_points);
    }
    let per = (max_points / segments.len()).max(2);
    let mut out = Timed {
        t: Vec::new(),
        q: Vec::new(),
        qd: Vec::new(),
    };
    for w in segments {
        let seg = parameterize(w, vmax, settings, per);
        let offset = out.duration();
        let skip = usize::from(!out.t.is_empty());
        out.t.extend(seg.t.iter().skip(skip).map(|t| t + offset));
        out.q.extend(seg.q.into_iter().skip(skip));
        out.qd.extend(seg.qd.into_iter().skip(skip));
    }
    out
}

/// The largest ratio of a discrete velocity or acceleration to its limit, as the executor checks.
pub fn limit_ratio(tr: &Timed, vmax: &[f64], amax: f64) -> f64 {
    let mut r: f64 = 0.0;
    for i in 0..tr.t.len() {
        for (k, &vm) in vmax.iter().enumerate() {
            r = r.max(tr.qd[i][k].abs() / vm);
            if i > 0 {
                let dt = tr.t[i] - tr.t[i - 1];
                r = r.max(((tr.q[i][k] - tr.q[i - 1][k]) / dt).abs() / vm);
                r = r.max((((tr.qd[i][k] - tr.qd[i - 1][k]) / dt).abs() / amax).sqrt());
            }
        }
    }
    r
}

/// Slows the whole trajectory uniformly until every discrete difference is within the limits.
fn stretch_to_limits(tr: &mut Timed, vmax: &[f64], amax: f64) {
    let r = limit_ratio(tr, vmax, amax);
    if r > 1.0 {
        // Velocities scale by 1/r, accelerations by 1/r^2: both then within their limits.
        let k = r * (1.0 + 1e-9);
        tr.t.iter_mut().for_each(|t| *t *= k);
        tr.qd.iter_mut().flatten().for_each(|v| *v /= k);
    }
}

/// What the dense validation found.
#[derive(Debug, Clone, PartialEq)]
pub struct Checks {
    /// Largest joint speed over the checked states, rad/s.
    pub max_joint_velocity: f64,
    /// Smallest signed clearance over the checked states, metres (capped at 1 m).
    pub min_clearance_m: f64,
    pub valid: bool,
    /// Why it is not valid.
    pub failure: Option<String>,
}

/// Checks `tr` densely, as executed: every state the executor passes within `max_step_deg` (in
/// every joint) of a checked state ([`segment_samples`]), each checked one within the joint
/// limits and clear of collision by `clearance_m`; velocities and accelerations within the
/// limits.
pub fn validate(
    checker: &CollisionChecker,
    tr: &Timed,
    vmax: &[f64],
    timing: &TimingSettings,
    v: &ValidationSettings,
) -> Checks {
    validate_states(checker, tr, vmax, timing, v, true)
}

/// [`validate`], with or without skipping the pairs distance bounds prove no nearer than the
/// smallest clearance so far (`bounded`; the checks come out the same).
fn validate_states(
    checker: &CollisionChecker,
    tr: &Timed,
    vmax: &[f64],
    timing: &TimingSettings,
    v: &ValidationSettings,
    bounded: bool,
) -> Checks {
    let limits = &checker.chain.limits;
    let mut ws = checker.workspace();
    let mut checks = Checks {
        max_joint_velocity: 0.0,
        min_clearance_m: 1.0,
        valid: true,
        failure: None,
    };
    let fail = |c: &mut Checks, why: String| {
        if c.valid {
            c.valid = false;
            c.failure = Some(why);
        }
    };
    let ratio = limit_ratio(tr, vmax, timing.accel_limit);
    if ratio > 1.0 + 1e-6 {
        fail(
            &mut checks,
            format!("velocity or acceleration {ratio:.3} times its limit"),
        );
    }
    if tr.t.windows(2).any(|w| w[1] <= w[0]) {
        fail(&mut checks, "times are not increasing".into());
    }
    let step = v.max_step_deg.to_radians();
    // Each state's clearance is the smallest over the pairs nearer than the smallest so far
    // (all that can lower it); pairs the last states' distances and the step since prove
    // farther are skipped (`PairBounds`: the answer is the same).
    let mut bounds = checker.pair_bounds();
    // The last checked state, and the step from it (reused buffers: a state per degree).
    let (mut last, mut dq): (Vec<f64>, Vec<f64>) = (Vec::new(), Vec::new());
    let mut check_state = |c: &mut Checks, q: &[f64], qd: &[f64], where_: String| {
        for (k, l) in limits.iter().enumerate() {
            if q[k] < l.lower - 1e-9 || q[k] > l.upper + 1e-9 {
                fail(
                    c,
                    format!(
                        "{where_}: joint {k} at {:.4} outside [{:.4}, {:.4}]",
                        q[k], l.lower, l.upper
                    ),
                );
            }
            c.max_joint_velocity = c.max_joint_velocity.max(qd[k].abs());
        }
        if bounded && last.len() == q.len() {
            dq.clear();
            dq.extend(q.iter().zip(&last).map(|(a, b)| a - b));
            checker.advance_bounds(&mut bounds, &dq);
        } else {
            bounds.forget();
        }
        last.clear();
        last.extend_from_slice(q);
        checker.set_configuration(q, &mut ws);
        let d = checker.clearance_bounded(&ws, c.min_clearance_m, &mut bounds);
        c.min_clearance_m = c.min_clearance_m.min(d);
        if d < v.clearance_m {
            fail(
                c,
                format!("{where_}: clearance {d:.4} m below {} m", v.clearance_m),
            );
        }
    };
    check_state(&mut checks, &tr.q[0], &tr.qd[0], "t = 0".into());
    for i in 0..tr.t.len() - 1 {
        let m = segment_samples(tr, i, step);
        for j in 1..=m {
            let (q, qd) = hermite(tr, i, j as f64 / m as f64);
            check_state(
                &mut checks,
                &q,
                &qd,
                format!(
                    "t = {:.3} s",
                    tr.t[i] + (tr.t[i + 1] - tr.t[i]) * j as f64 / m as f64
                ),
            );
        }
    }
    checks
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn respects_limits_and_rests_at_the_ends() {
        let path = vec![vec![0.0, 0.0], vec![1.0, 0.5], vec![1.2, -0.6], vec![0.2, -0.2]];
        let vmax = [2.0, 1.0];
        let ts = TimingSettings {
            velocity_scale: 1.0,
            accel_limit: 6.0,
        };
        let tr = parameterize(&path, &vmax, &ts, 256);
        assert!(limit_ratio(&tr, &vmax, ts.accel_limit) <= 1.0 + 1e-6);
        assert_eq!(tr.q[0], path[0]);
        assert_eq!(tr.q.last().unwrap(), path.last().unwrap());
        assert!(tr.qd[0].iter().chain(tr.qd.last().unwrap()).all(|v| *v == 0.0));
        assert!(tr.t.windows(2).all(|w| w[1] > w[0]));
        // Dense resampling: at most 1 degree between points.
        assert!(
            tr.q.windows(2)
                .all(|w| max_step(&w[0], &w[1]) <= 1f64.to_radians() + 1e-12)
        );
        // A straight rest-to-rest move of 1 rad at 2 rad/s, 6 rad/s^2 takes at least the
        // bang-bang time 2*sqrt(1/6) = 0.816 s; the profile should be near it.
        let line = parameterize(&[vec![0.0], vec![1.0]], &[2.0], &ts, 256);
        let d = line.duration();
        assert!((0.81..0.9).contains(&d), "{d}");
    }

    /// The validation's pair skipping never changes its checks (validity, the first failure,
    /// the smallest clearance, the fastest joint) against checking every pair at every state,
    /// on random trajectories of the right arm among boxes, valid ones and invalid ones.
    #[test]
    fn skipping_proven_pairs_gives_the_dense_checks() {
        use homearm_collision::CollisionWorld;
        use homearm_urdf::{AcmOptions, AllowedCollisionMatrix, Robot};
        use nalgebra::{Isometry3, Vector3};
        use rand::{Rng, SeedableRng};

        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/robot.toml");
        let r = Robot::from_settings(&dir).unwrap();
        let cache = std::env::temp_dir().join("homearm-planner-test-cache");
        let acm = AllowedCollisionMatrix::load_or_compute(&r.model, &AcmOptions::default(), &cache).unwrap();
        let chain = r.group("right_arm").unwrap();
        let natural = r.named_config("right_arm", "natural").unwrap().to_vec();
        let mut q_base = vec![0.0; r.model.dof()];
        r.group("left_arm")
            .unwrap()
            .scatter(r.named_config("left_arm", "hang").unwrap(), &mut q_base);
        // A table 15 cm under the hand at the natural configuration, a can 15 cm beside it.
        let probe = CollisionChecker::new(&r.model, &acm, chain, CollisionWorld::default(), &q_base);
        let mut ws = probe.workspace();
        probe.set_configuration(&natural, &mut ws);
        let ee = r.model.link_index("right_tool_link").unwrap();
        let hand = ws.poses[ee].translation.vector;

        let mut world = CollisionWorld::default();
        world.add_box(
            "table".into(),
            &Isometry3::translation(hand.x, hand.y, hand.z - 0.15),
            Vector3::new(0.4, 0.6, 0.02),
        );
        world.add_box(
            "can".into(),
            &Isometry3::translation(hand.x, hand.y - 0.15, hand.z),
            Vector3::new(0.04, 0.04, 0.1),
        );
        let checker = CollisionChecker::new(&r.model, &acm, chain, world, &q_base);
        let limits = &checker.chain.limits;
        let vmax: Vec<f64> = limits.iter().map(|l| l.velocity).collect();
        let (ts, v) = (TimingSettings::default(), ValidationSettings::default());
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let (mut valid, mut invalid) = (0, 0);
        for case in 0..24 {
            let path: Vec<Vec<f64>> = (0..4)
                .map(|i| {
                    let spread = 0.1 * i as f64;
                    (0..7)
                        .map(|k| {
                            (natural[k] + rng.random_range(-spread..=spread))
                                .clamp(limits[k].lower, limits[k].upper)
                        })
                        .collect()
                })
                .collect();
            let tr = parameterize(&path, &vmax, &ts, 4096);
            let dense = validate_states(&checker, &tr, &vmax, &ts, &v, false);
            assert_eq!(
                validate_states(&checker, &tr, &vmax, &ts, &v, true),
                dense,
                "case {case}"
            );
            if dense.valid { valid += 1 } else { invalid += 1 }
        }
        assert!(valid > 0 && invalid > 0, "{valid} valid, {invalid} invalid");
    }

    /// Every state the executor passes (the Hermite curves sampled 200 times per segment) lies
    /// within the step of a state the validation checks, on random timed paths and on
    /// segments whose velocities make the curve bulge.
    #[test]
    fn every_executed_state_is_within_a_step_of_a_checked_one() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let step = 1f64.to_radians();
        let ts = TimingSettings::default();
        let mut trs = Vec::new();
        for _ in 0..20 {
            let path: Vec<Vec<f64>> = (0..5)
                .map(|_| (0..3).map(|_| rng.random_range(-2.0..2.0)).collect())
                .collect();
            trs.push(parameterize(&path, &[2.0; 3], &ts, 256));
        }
        // Short segments with large, opposed velocities (as no timing law makes them).
        for _ in 0..50 {
            let q = vec![vec![0.0, 0.0], vec![rng.random_range(-0.02..0.02), 0.01]];
            let qd = vec![
                vec![rng.random_range(-3.0..3.0), rng.random_range(-3.0..3.0)],
                vec![rng.random_range(-3.0..3.0), 0.0],
            ];
            trs.push(Timed {
                t: vec![0.0, rng.random_range(0.005..0.05)],
                q,
                qd,
            });
        }
        let mut bulging = 0;
        for tr in &trs {
            for i in 0..tr.t.len() - 1 {
                let m = segment_samples(tr, i, step);
                bulging += usize::from(m > 2);
                let checked: Vec<Vec<f64>> = (0..=m).map(|j| hermite(tr, i, j as f64 / m as f64).0).collect();
                for f in 0..=200 {
                    let q = hermite(tr, i, f as f64 / 200.0).0;
                    let near = checked
                        .iter()
                        .map(|c| max_step(c, &q))
                        .fold(f64::INFINITY, f64::min);
                    assert!(
                        near <= step + 1e-12,
                        "segment {i}: {near} rad from every checked state"
                    );
                }
            }
        }
        assert!(bulging > 10, "{bulging} segments needed more than two states");
    }

    #[test]
    fn point_budget_is_kept() {
        let path = vec![vec![0.0; 7], vec![3.0; 7]];
        let ts = TimingSettings::default();
        let tr = parameterize(&path, &[2.0; 7], &ts, 100);
        assert!(tr.t.len() <= 100);
    }
}
