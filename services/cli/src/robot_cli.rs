//! `homearm robot ...`: describe a robot, forward kinematics, kinematics benchmark.

use std::path::{Path, PathBuf};
use std::time::Instant;

use nalgebra::{UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::{Value, json};

use homearm_urdf::{Chain, LoadOptions, Robot};

use crate::InputError;

/// Which robot a command is about: ours (from the settings file) or a bare URDF.
#[derive(Debug, Clone)]
pub enum RobotSource {
    Settings(PathBuf),
    Urdf(PathBuf),
}

/// Loads the robot a command names.
pub fn load_robot(source: &RobotSource) -> Result<Robot, InputError> {
    match source {
        RobotSource::Settings(p) => Robot::from_settings(p),
        RobotSource::Urdf(p) => Robot::from_urdf(p, &LoadOptions::default()),
    }
    .map_err(|e| InputError(e.to_string()))
}

/// How a command picks its chain: a named group, or a base and a tip link.
#[derive(Debug, Clone)]
pub enum ChainSpec {
    Group(String),
    Links { base: String, tip: String },
}

/// Resolves a chain spec, defaulting to `right_arm` (ours) or the bare URDF's default group.
pub fn resolve_chain(robot: &Robot, spec: Option<&ChainSpec>) -> Result<(String, Chain), InputError> {
    let err = |e: homearm_urdf::ModelError| InputError(e.to_string());
    match spec {
        Some(ChainSpec::Group(g)) => Ok((g.clone(), robot.group(g).map_err(err)?.clone())),
        Some(ChainSpec::Links { base, tip }) => Ok((
            format!("{base}->{tip}"),
            Chain::new(&robot.model, base, tip).map_err(err)?,
        )),
        None => {
            let name = if robot.groups.contains_key("right_arm") {
                "right_arm"
            } else {
                homearm_urdf::DEFAULT_GROUP
            };
            Ok((name.to_string(), robot.group(name).map_err(err)?.clone()))
        }
    }
}

fn finite_or_null(v: f64) -> Value {
    if v.is_finite() { json!(v) } else { Value::Null }
}

/// The `robot info` JSON document.
pub fn info_json(robot: &Robot) -> Value {
    let m = &robot.model;
    let joints: Vec<Value> = m
        .joints
        .iter()
        .enumerate()
        .map(|(i, j)| {
            let a = j.axis.into_inner();
            let ab = m.axis_in_base_at_zero(i);
            json!({
                "name": j.name,
                "type": j.kind.as_str(),
                "parent": m.links[j.parent].name,
                "child": m.links[j.child].name,
                "axis": [a.x, a.y, a.z],
                "axis_in_base": [ab.x, ab.y, ab.z],
                "lower": finite_or_null(j.limits.lower),
                "upper": finite_or_null(j.limits.upper),
                "velocity": j.limits.velocity,
                "effort": j.limits.effort,
                "mimic": j.mimic.map(|mm| json!({
                    "joint": m.joints[mm.leader].name,
                    "multiplier": mm.multiplier,
                    "offset": mm.offset,
                })),
            })
        })
        .collect();
    let groups: serde_json::Map<String, Value> = robot
        .groups
        .iter()
        .map(|(k, c)| (k.clone(), json!(c.joint_names)))
        .collect();
    let weights: serde_json::Map<String, Value> = robot
        .groups
        .iter()
        .map(|(k, c)| (k.clone(), json!(homearm_urdf::joint_weights(m, c))))
        .collect();
    json!({
        "robot": m.name,
        "source": m.source.display().to_string(),
        "dof": m.dof(),
        "links": m.links.iter().map(|l| l.name.clone()).collect::<Vec<_>>(),
        "joints": joints,
        "groups": groups,
        "configs": robot.configs,
        "joint_weights": weights,
    })
}

/// Human-readable summary of `robot info`.
pub fn info_text(robot: &Robot) -> String {
    let m = &robot.model;
    let mut s = format!(
        "robot '{}' from {}: {} links, {} joints, {} degrees of freedom\n",
        m.name,
        m.source.display(),
        m.links.len(),
        m.joints.len(),
        m.dof()
    );
    s.push_str("joints (name, type, limits rad|m, velocity, effort):\n");
    for j in m.joints.iter().filter(|j| j.is_movable()) {
        s.push_str(&format!(
            "  {:32} {:10} [{:8.4}, {:8.4}]  v {:6.3}  e {:7.2}{}\n",
            j.name,
            j.kind.as_str(),
            j.limits.lower,
            j.limits.upper,
            j.limits.velocity,
            j.limits.effort,
            j.mimic
                .map(|mm| format!("  mimics {} x{}", m.joints[mm.leader].name, mm.multiplier))
                .unwrap_or_default()
        ));
    }
    for (g, c) in &robot.groups {
        s.push_str(&format!(
            "group {g}: {} -> {}: {}\n",
            m.links[c.base].name,
            m.links[c.tip].name,
            c.joint_names.join(", ")
        ));
        if let Some(named) = robot.configs.get(g) {
            for (n, q) in named {
                s.push_str(&format!("  {n:8} {q:?}\n"));
            }
        }
    }
    s
}

/// Parses `--q v1,v2,...` for a chain of `dof` joints.
pub fn parse_q(text: &str, chain: &Chain) -> Result<Vec<f64>, InputError> {
    let values: Result<Vec<f64>, _> = text.split(',').map(|v| v.trim().parse::<f64>()).collect();
    let values = values.map_err(|_| {
        InputError(format!(
            "--q '{text}': expected comma-separated numbers (radians or metres)"
        ))
    })?;
    if values.len() != chain.dof() {
        return Err(InputError(format!(
            "--q has {} values; the chain has {} joints ({})",
            values.len(),
            chain.dof(),
            chain.joint_names.join(", ")
        )));
    }
    if let Some(v) = values.iter().find(|v| !v.is_finite()) {
        return Err(InputError(format!(
            "--q holds {v}; every value must be a finite number"
        )));
    }
    Ok(values)
}

/// The `robot fk` JSON: the tip pose in the chain's base frame.
pub fn fk_json(robot: &Robot, chain: &Chain, q: &[f64]) -> Value {
    let pose = chain.fk(q);
    let t = pose.translation.vector;
    let r = UnitQuaternion::from_rotation_matrix(&pose.rotation);
    json!({
        "base": robot.model.links[chain.base].name,
        "tip": robot.model.links[chain.tip].name,
        "joints": chain.joint_names,
        "q": q,
        "position": [t.x, t.y, t.z],
        "quaternion_xyzw": [r.i, r.j, r.k, r.w],
    })
}

/// Random configurations within the chain's limits (continuous joints in [-pi, pi]).
pub fn random_configs(chain: &Chain, n: usize, seed: u64) -> Vec<Vec<f64>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|_| {
            chain
                .limits
                .iter()
                .map(|l| {
                    let (lo, hi) = if l.lower.is_finite() {
                        (l.lower, l.upper)
                    } else {
                        (-std::f64::consts::PI, std::f64::consts::PI)
                    };
                    if hi > lo { rng.random_range(lo..=hi) } else { lo }
                })
                .collect()
        })
        .collect()
}

/// Median nanoseconds of one FK-of-all-chain-links plus tip Jacobian, over `rounds` rounds of
/// `per_round` random configurations each (the median of the per-round means).
pub fn bench_fk_jacobian(chain: &Chain, rounds: usize, per_round: usize, seed: u64) -> (f64, f64) {
    let configs = random_configs(chain, per_round, seed);
    let mut st = chain.state();
    let point = Vector3::zeros();
    let mut means = Vec::with_capacity(rounds);
    let mut checksum = 0.0;
    for _ in 0..rounds {
        let t0 = Instant::now();
        for q in &configs {
            chain.fk_jacobian(std::hint::black_box(q), &point, &mut st);
            checksum += st.jacobian[(0, 0)];
        }
        means.push(t0.elapsed().as_nanos() as f64 / per_round as f64);
    }
    std::hint::black_box(checksum);
    means.sort_by(f64::total_cmp);
    (means[means.len() / 2], means[means.len() * 99 / 100])
}

/// The configuration folder (see [`homearm_runtime::config_dir`]: `--config DIR`,
/// `$HOMEARM_CONFIG`, a `config/` folder here or above, else the source tree's).
pub fn config_dir(flag: Option<&Path>) -> PathBuf {
    homearm_runtime::config_dir(flag.map(Path::to_path_buf))
}
