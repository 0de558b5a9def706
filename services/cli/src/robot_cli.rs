//! `homearm robot ...`: describe a robot, forward kinematics, kinematics benchmark.

use std::collections::BTreeMap;
use std::fmt;
use std::path::{Path, PathBuf};
use std::time::Instant;

use nalgebra::Vector3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use homearm_urdf::{Chain, LoadOptions, Robot};

use crate::InputError;
use crate::report::PoseReport;

/// Which robot a command is about: ours (from the settings file) or a URDF, with its SRDF if
/// one is given.
#[derive(Debug, Clone)]
pub enum RobotSource {
    Settings(PathBuf),
    Urdf(PathBuf, Option<PathBuf>),
}

/// Loads the robot a command names (an SRDF's groups and group states added).
pub fn load_robot(source: &RobotSource) -> Result<Robot, InputError> {
    let err = |e: homearm_urdf::ModelError| InputError(e.to_string());
    match source {
        RobotSource::Settings(p) => Robot::from_settings(p).map_err(err),
        RobotSource::Urdf(p, srdf) => {
            let mut robot = Robot::from_urdf(p, &LoadOptions::default()).map_err(err)?;
            if let Some(s) = srdf {
                robot.add_srdf(&homearm_urdf::Srdf::load(s, &robot.model).map_err(err)?);
            }
            Ok(robot)
        }
    }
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

/// `homearm robot info`: links, joints, groups, named configurations, joint weights.
#[derive(Debug, Clone, Serialize)]
pub struct RobotInfo {
    pub robot: String,
    pub source: String,
    pub dof: usize,
    pub links: Vec<String>,
    pub joints: Vec<JointInfo>,
    /// Group name to its joints, in chain order.
    pub groups: BTreeMap<String, Vec<String>>,
    pub configs: BTreeMap<String, BTreeMap<String, Vec<f64>>>,
    pub joint_weights: BTreeMap<String, Vec<f64>>,
    /// Group name to its (base, tip) links (text only).
    #[serde(skip)]
    pub group_links: BTreeMap<String, (String, String)>,
}

#[derive(Debug, Clone, Serialize)]
pub struct JointInfo {
    pub name: String,
    #[serde(rename = "type")]
    pub kind: &'static str,
    pub parent: String,
    pub child: String,
    pub axis: [f64; 3],
    pub axis_in_base: [f64; 3],
    /// `null` when unbounded (continuous joints).
    pub lower: Option<f64>,
    pub upper: Option<f64>,
    pub velocity: f64,
    pub effort: f64,
    pub mimic: Option<MimicInfo>,
}

#[derive(Debug, Clone, Serialize)]
pub struct MimicInfo {
    pub joint: String,
    pub multiplier: f64,
    pub offset: f64,
}

fn finite(v: f64) -> Option<f64> {
    v.is_finite().then_some(v)
}

impl RobotInfo {
    pub fn of(robot: &Robot) -> Self {
        let m = &robot.model;
        let joints = m
            .joints
            .iter()
            .enumerate()
            .map(|(i, j)| {
                let a = j.axis.into_inner();
                let ab = m.axis_in_base_at_zero(i);
                JointInfo {
                    name: j.name.clone(),
                    kind: j.kind.as_str(),
                    parent: m.links[j.parent].name.clone(),
                    child: m.links[j.child].name.clone(),
                    axis: [a.x, a.y, a.z],
                    axis_in_base: [ab.x, ab.y, ab.z],
                    lower: finite(j.limits.lower),
                    upper: finite(j.limits.upper),
                    velocity: j.limits.velocity,
                    effort: j.limits.effort,
                    mimic: j.mimic.map(|mm| MimicInfo {
                        joint: m.joints[mm.leader].name.clone(),
                        multiplier: mm.multiplier,
                        offset: mm.offset,
                    }),
                }
            })
            .collect();
        let per_group =
            |f: &dyn Fn(&Chain) -> Vec<f64>| robot.groups.iter().map(|(k, c)| (k.clone(), f(c))).collect();
        Self {
            robot: m.name.clone(),
            source: m.source.display().to_string(),
            dof: m.dof(),
            links: m.links.iter().map(|l| l.name.clone()).collect(),
            joints,
            groups: robot
                .groups
                .iter()
                .map(|(k, c)| (k.clone(), c.joint_names.clone()))
                .collect(),
            configs: robot.configs.clone(),
            joint_weights: per_group(&|c| homearm_urdf::joint_weights(m, c)),
            group_links: robot
                .groups
                .iter()
                .map(|(k, c)| {
                    (
                        k.clone(),
                        (m.links[c.base].name.clone(), m.links[c.tip].name.clone()),
                    )
                })
                .collect(),
        }
    }
}

impl fmt::Display for RobotInfo {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "robot '{}' from {}: {} links, {} joints, {} degrees of freedom",
            self.robot,
            self.source,
            self.links.len(),
            self.joints.len(),
            self.dof
        )?;
        writeln!(f, "joints (name, type, limits rad|m, velocity, effort):")?;
        for j in self.joints.iter().filter(|j| j.kind != "fixed") {
            writeln!(
                f,
                "  {:32} {:10} [{:8.4}, {:8.4}]  v {:6.3}  e {:7.2}{}",
                j.name,
                j.kind,
                j.lower.unwrap_or(f64::NEG_INFINITY),
                j.upper.unwrap_or(f64::INFINITY),
                j.velocity,
                j.effort,
                j.mimic
                    .as_ref()
                    .map(|mm| format!("  mimics {} x{}", mm.joint, mm.multiplier))
                    .unwrap_or_default()
            )?;
        }
        for (g, joints) in &self.groups {
            let (base, tip) = &self.group_links[g];
            writeln!(f, "group {g}: {base} -> {tip}: {}", joints.join(", "))?;
            for (n, q) in self.configs.get(g).into_iter().flatten() {
                writeln!(f, "  {n:8} {q:?}")?;
            }
        }
        Ok(())
    }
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

/// `homearm robot fk`: the tip pose in the chain's base frame.
#[derive(Debug, Clone, Serialize)]
pub struct FkReport {
    pub base: String,
    pub tip: String,
    pub joints: Vec<String>,
    pub q: Vec<f64>,
    #[serde(flatten)]
    pub pose: PoseReport,
}

impl FkReport {
    pub fn of(robot: &Robot, chain: &Chain, q: &[f64]) -> Self {
        Self {
            base: robot.model.links[chain.base].name.clone(),
            tip: robot.model.links[chain.tip].name.clone(),
            joints: chain.joint_names.clone(),
            q: q.to_vec(),
            pose: PoseReport::of(&chain.fk(q)),
        }
    }
}

impl fmt::Display for FkReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "{} in {}: position {:?} quaternion_xyzw {:?}",
            self.tip, self.base, self.pose.position, self.pose.quaternion_xyzw
        )
    }
}

/// Random configurations within the chain's limits (continuous joints in [-pi, pi]).
pub fn random_configs(chain: &Chain, n: usize, seed: u64) -> Vec<Vec<f64>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|_| chain.limits.iter().map(|l| l.sample(&mut rng)).collect())
        .collect()
}

/// `homearm robot bench`: FK of every chain link plus the tip Jacobian, timed.
#[derive(Debug, Clone, Serialize)]
pub struct FkBenchReport {
    pub robot: String,
    pub chain: String,
    pub dof: usize,
    pub moving_links: usize,
    pub rounds: usize,
    pub evaluations_per_round: usize,
    /// Median over rounds of the per-round mean, ns.
    pub fk_jacobian_ns: f64,
    pub fk_jacobian_ns_p99_round: f64,
}

impl fmt::Display for FkBenchReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "{} chain '{}' ({} dof): FK of {} links + tip Jacobian: median {:.0} ns (p99 round {:.0} ns)",
            self.robot,
            self.chain,
            self.dof,
            self.moving_links,
            self.fk_jacobian_ns,
            self.fk_jacobian_ns_p99_round
        )
    }
}

/// Times one FK-of-all-chain-links plus tip Jacobian over `rounds` rounds of `per_round` random
/// configurations each: the median and the 99th percentile of the per-round means.
pub fn bench_fk_jacobian(
    robot: &Robot,
    (name, chain): (&str, &Chain),
    rounds: usize,
    per_round: usize,
    seed: u64,
) -> FkBenchReport {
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
    FkBenchReport {
        robot: robot.model.name.clone(),
        chain: name.to_string(),
        dof: chain.dof(),
        moving_links: chain.moving_links(),
        rounds,
        evaluations_per_round: per_round,
        fk_jacobian_ns: means[means.len() / 2],
        fk_jacobian_ns_p99_round: means[means.len() * 99 / 100],
    }
}

/// The configuration folder (see [`homearm_runtime::config_dir`]: `--config DIR`,
/// `$HOMEARM_CONFIG`, a `config/` folder here or above, else the source tree's).
pub fn config_dir(flag: Option<&Path>) -> PathBuf {
    homearm_runtime::config_dir(flag.map(Path::to_path_buf))
}
