//! `config/planner.toml`: optimizer, seeds, BiRRT, timing, validation and barrier walls.

use std::path::Path;

use serde::Deserialize;

use homearm_collision::Barrier;

/// TrajOpt settings; each default is written once, in `impl Default`.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrajOptSettings {
    /// Waypoints including start and goal.
    pub waypoints: usize,
    /// Convex subproblems (QPs) at most, over all penalty rounds.
    pub max_iterations: usize,
    /// Clearance every waypoint and swept sample keeps, metres.
    pub safety_margin_m: f64,
    /// Clearance between the robot's own links (their hulls are already generous), metres;
    /// BiRRT's states keep it too.
    pub self_margin_m: f64,
    /// Contacts up to this far beyond the margin enter the subproblem, metres.
    pub penalty_zone_m: f64,
    /// Weight of the squared, joint-weighted waypoint steps (eq. 1's velocity term).
    pub velocity_cost: f64,
    /// Weight of the squared, joint-weighted deviation from the natural configuration.
    pub nominal_cost: f64,
    /// Initial l1 penalty on constraint violations.
    pub penalty: f64,
    /// Penalty factor between rounds.
    pub penalty_growth: f64,
    /// Penalty rounds at most.
    pub penalty_rounds: usize,
    /// Initial trust region (per joint), radians.
    pub trust_region_rad: f64,
    /// The optimizer gives up a round below this trust region, radians.
    pub min_trust_region_rad: f64,
    /// Largest end-effector move per axis between waypoints (Cartesian velocity), metres.
    pub max_ee_step_m: f64,
    /// Swept collision: samples between waypoints so no joint moves more than this between two
    /// samples, radians (the default's 0.04 with a 0.9 m arm: 3.6 cm, below a thin wall's band
    /// of thickness plus twice the margin).
    pub swept_step_rad: f64,
    /// Converged when the trajectory is feasible and the merit improves by less than this
    /// fraction.
    pub improve_ratio: f64,
    /// Weight of a desired end-effector orientation (eq. 1's Cartesian term, where a request
    /// gives one): on the squared distances, m^2, of two points [`crate::trajopt::FRAME_ARM_M`]
    /// along the tool's approach and up axes from where the desired frame puts them.
    pub frame_cost: f64,
    /// The subproblems' QP solver.
    pub qp_solver: QpSolver,
}

/// Which solver TrajOpt's subproblems go to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum QpSolver {
    /// The structure-exploiting interior-point solver ([`crate::banded`]); a subproblem it
    /// refuses or does not solve goes to Clarabel.
    Banded,
    /// Clarabel alone (the reference).
    Clarabel,
}

impl Default for TrajOptSettings {
    fn default() -> Self {
        Self {
            waypoints: 20,
            max_iterations: 20,
            safety_margin_m: 0.02,
            self_margin_m: 0.005,
            penalty_zone_m: 0.05,
            velocity_cost: 1.0,
            nominal_cost: 0.02,
            penalty: 10.0,
            penalty_growth: 10.0,
            penalty_rounds: 3,
            trust_region_rad: 0.3,
            min_trust_region_rad: 1e-3,
            max_ee_step_m: 0.1,
            swept_step_rad: 0.04,
            improve_ratio: 0.1,
            frame_cost: 50.0,
            qp_solver: QpSolver::Banded,
        }
    }
}

/// A seed trajectory: the straight line, or through a waypoint.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SeedSettings {
    pub name: String,
    /// A named configuration of the group (`config/robot.toml`) to pass through.
    #[serde(default)]
    pub via: Option<String>,
    /// Or explicit joint values (radians) to pass through.
    #[serde(default)]
    pub via_q: Option<Vec<f64>>,
    /// Whether `homearm plan --in-process` and the benches race this seed.
    /// (The process pool runs the seeds `config/system.toml` lists.)
    #[serde(default = "yes")]
    pub race: bool,
    /// Whether a portfolio race (this seed beside BiRRT) runs this seed, in-process and in the
    /// process pool (by default, yes). A member more than the machine has cores slows every
    /// member.
    #[serde(default = "yes")]
    pub portfolio: bool,
}

fn yes() -> bool {
    true
}

/// BiRRT (RRT-Connect) settings.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BiRrtSettings {
    /// Largest extension step, radians (max norm).
    pub range_rad: f64,
    /// Edges are checked at this joint resolution, radians.
    pub edge_resolution_rad: f64,
    /// Shortcut attempts after a path is found.
    pub shortcut_iterations: usize,
    /// Tree nodes at most (both trees).
    pub max_nodes: usize,
    /// Random seed.
    pub seed: u64,
    /// Clearance from the world tree states and edges keep, metres: above the validation's,
    /// because the timed trajectory rounds the path's corners and validation samples elsewhere.
    /// (From the robot's own links: `trajopt.self_margin_m`.)
    pub clearance_m: f64,
}

impl Default for BiRrtSettings {
    fn default() -> Self {
        Self {
            range_rad: 0.3,
            edge_resolution_rad: 1f64.to_radians(),
            shortcut_iterations: 100,
            max_nodes: 50_000,
            seed: 1,
            clearance_m: 0.005,
        }
    }
}

/// Time parameterisation limits.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TimingSettings {
    /// Share of each joint's URDF velocity limit used.
    pub velocity_scale: f64,
    /// Joint acceleration limit, rad/s^2 (the sim accepts 8).
    pub accel_limit: f64,
}

impl Default for TimingSettings {
    fn default() -> Self {
        Self {
            velocity_scale: 0.95,
            accel_limit: 6.0,
        }
    }
}

/// Dense validation of every trajectory.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ValidationSettings {
    /// Largest joint step between checked states, degrees.
    pub max_step_deg: f64,
    /// Clearance every checked state must keep, metres.
    pub clearance_m: f64,
}

impl Default for ValidationSettings {
    fn default() -> Self {
        Self {
            max_step_deg: 1.0,
            clearance_m: 0.0,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
struct BarrierSettings {
    name: String,
    center: [f64; 3],
    size: [f64; 3],
    #[serde(default)]
    yaw_deg: f64,
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
struct File {
    #[serde(default)]
    trajopt: TrajOptSettings,
    #[serde(default)]
    seed: Vec<SeedSettings>,
    #[serde(default)]
    birrt: BiRrtSettings,
    #[serde(default)]
    timing: TimingSettings,
    #[serde(default)]
    validation: ValidationSettings,
    #[serde(default)]
    barrier: Vec<BarrierSettings>,
    /// Planning time allowed when a request gives none, milliseconds.
    #[serde(default = "default_deadline")]
    default_deadline_ms: u64,
}

fn default_deadline() -> u64 {
    2000
}

/// Every planner setting.
#[derive(Debug, Clone, PartialEq)]
pub struct PlannerSettings {
    pub trajopt: TrajOptSettings,
    pub seeds: Vec<SeedSettings>,
    pub birrt: BiRrtSettings,
    pub timing: TimingSettings,
    pub validation: ValidationSettings,
    pub barriers: Vec<Barrier>,
    pub default_deadline_ms: u64,
}

impl Default for PlannerSettings {
    fn default() -> Self {
        Self {
            trajopt: TrajOptSettings::default(),
            seeds: vec![SeedSettings {
                name: "straight".into(),
                via: None,
                via_q: None,
                race: true,
                portfolio: true,
            }],
            birrt: BiRrtSettings::default(),
            timing: TimingSettings::default(),
            validation: ValidationSettings::default(),
            barriers: Vec::new(),
            default_deadline_ms: default_deadline(),
        }
    }
}

pub use homearm_settings::SettingsError;

impl PlannerSettings {
    /// The seeds `homearm plan --in-process` and the benches race (`race = true`), in order.
    pub fn racing_seeds(&self) -> Vec<String> {
        self.seeds
            .iter()
            .filter(|s| s.race)
            .map(|s| s.name.clone())
            .collect()
    }

    /// Reads and validates `config/planner.toml`.
    pub fn load(path: &Path) -> Result<Self, SettingsError> {
        Self::parse(&homearm_settings::read(path)?, &path.display().to_string())
    }

    /// Parses and validates settings text; `file` names it in errors.
    pub fn parse(text: &str, file: &str) -> Result<Self, SettingsError> {
        let f: File = homearm_settings::parse(text, file)?;
        let s = Self {
            trajopt: f.trajopt,
            seeds: if f.seed.is_empty() {
                Self::default().seeds
            } else {
                f.seed
            },
            birrt: f.birrt,
            timing: f.timing,
            validation: f.validation,
            barriers: f
                .barrier
                .into_iter()
                .map(|b| Barrier {
                    name: b.name,
                    center: b.center,
                    size: b.size,
                    yaw_deg: b.yaw_deg,
                })
                .collect(),
            default_deadline_ms: f.default_deadline_ms,
        };
        s.validate(file)?;
        Ok(s)
    }

    fn validate(&self, file: &str) -> Result<(), SettingsError> {
        let r = homearm_settings::Ranges::new(file);
        let t = &self.trajopt;
        r.count("trajopt.waypoints", t.waypoints, 3, 200)?;
        r.count("trajopt.max_iterations", t.max_iterations, 1, 1000)?;
        r.count("trajopt.penalty_rounds", t.penalty_rounds, 1, usize::MAX)?;
        let any = f64::INFINITY;
        for (f, v) in [
            ("trajopt.safety_margin_m", t.safety_margin_m),
            ("trajopt.self_margin_m", t.self_margin_m),
            ("trajopt.penalty_zone_m", t.penalty_zone_m),
            ("trajopt.velocity_cost", t.velocity_cost),
            ("trajopt.penalty", t.penalty),
            ("trajopt.trust_region_rad", t.trust_region_rad),
            ("trajopt.min_trust_region_rad", t.min_trust_region_rad),
            ("trajopt.max_ee_step_m", t.max_ee_step_m),
            ("trajopt.swept_step_rad", t.swept_step_rad),
            ("trajopt.improve_ratio", t.improve_ratio),
            ("trajopt.frame_cost", t.frame_cost),
            ("birrt.range_rad", self.birrt.range_rad),
            ("birrt.edge_resolution_rad", self.birrt.edge_resolution_rad),
            ("timing.accel_limit", self.timing.accel_limit),
        ] {
            r.positive(f, v, any)?;
        }
        r.within("trajopt.nominal_cost", t.nominal_cost, 0.0, f64::MAX)?;
        r.above("trajopt.penalty_growth", t.penalty_growth, 1.0, any)?;
        // At most the URDF limit.
        r.positive("timing.velocity_scale", self.timing.velocity_scale, 1.0)?;
        r.positive("validation.max_step_deg", self.validation.max_step_deg, 5.0)?;
        r.within(
            "validation.clearance_m",
            self.validation.clearance_m,
            0.0,
            f64::MAX,
        )?;
        r.within("birrt.clearance_m", self.birrt.clearance_m, 0.0, f64::MAX)?;
        r.count("birrt.max_nodes", self.birrt.max_nodes, 2, usize::MAX)?;
        r.count(
            "default_deadline_ms",
            self.default_deadline_ms as usize,
            1,
            usize::MAX,
        )?;
        self.validate_seeds_and_barriers(&r)
    }

    fn validate_seeds_and_barriers(&self, r: &homearm_settings::Ranges<'_>) -> Result<(), SettingsError> {
        let err = |f: &str, m: String| Err(r.error(f, m));
        let mut names = std::collections::BTreeSet::new();
        for (i, s) in self.seeds.iter().enumerate() {
            let f = format!("seed[{i}]");
            if s.name.is_empty()
                || !s
                    .name
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
            {
                return err(
                    &format!("{f}.name"),
                    format!("'{}': letters, digits, '_' or '-'", s.name),
                );
            }
            if !names.insert(s.name.clone()) {
                return err(&format!("{f}.name"), format!("'{}' is listed twice", s.name));
            }
            if s.via.is_some() && s.via_q.is_some() {
                return err(&f, "give via or via_q, not both".into());
            }
            if let Some(q) = &s.via_q
                && q.iter().any(|v| !v.is_finite())
            {
                return err(&format!("{f}.via_q"), "non-finite joint value".into());
            }
        }
        for (i, b) in self.barriers.iter().enumerate() {
            if b.size.iter().any(|&v| !(v.is_finite() && v > 0.0)) {
                return err(
                    &format!("barrier[{i}].size"),
                    format!("{:?}: sizes above 0 m", b.size),
                );
            }
            if b.center.iter().any(|v| !v.is_finite()) || !b.yaw_deg.is_finite() {
                return err(&format!("barrier[{i}]"), "non-finite numbers".into());
            }
        }
        Ok(())
    }

    /// The seed named `name`.
    pub fn seed(&self, name: &str) -> Option<&SeedSettings> {
        self.seeds.iter().find(|s| s.name == name)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_settings_name_the_field() {
        let cases = [
            ("[trajopt]\nwaypoints = 1", "trajopt.waypoints"),
            ("[trajopt]\nsafety_margin_m = -0.1", "trajopt.safety_margin_m"),
            ("[trajopt]\nbogus = 1", "toml"),
            ("[trajopt]\nqp_solver = \"fast\"", "toml"),
            ("[timing]\nvelocity_scale = 1.5", "timing.velocity_scale"),
            ("[[seed]]\nname = \"a\"\n[[seed]]\nname = \"a\"", "seed[1].name"),
            ("[[seed]]\nname = \"a b\"", "seed[0].name"),
            ("[[seed]]\nname = \"a\"\nportfolio = 1", "toml"),
            (
                "[[barrier]]\nname = \"w\"\ncenter = [0,0,0]\nsize = [0,1,1]",
                "barrier[0].size",
            ),
        ];
        for (text, field) in cases {
            let e = PlannerSettings::parse(text, "planner.toml").unwrap_err();
            assert_eq!(e.field, field, "{text}: {e}");
            assert_eq!(e.file, "planner.toml");
        }
    }

    #[test]
    fn shipped_settings_load() {
        let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/planner.toml");
        let s = PlannerSettings::load(&p).unwrap();
        assert!(s.seed("straight").is_some());
        assert!(!s.barriers.is_empty());
    }
}
