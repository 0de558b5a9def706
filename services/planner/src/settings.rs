//! `config/planner.toml`: optimizer, seeds, BiRRT, timing, validation and barrier walls.

use std::path::Path;

use serde::Deserialize;

use homearm_collision::Barrier;

/// TrajOpt settings, each with its default.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrajOptSettings {
    /// Waypoints including start and goal. Default 20.
    pub waypoints: usize,
    /// Convex subproblems (QPs) at most, over all penalty rounds. Default 20.
    pub max_iterations: usize,
    /// Clearance every waypoint and swept sample keeps, metres. Default 0.02.
    pub safety_margin_m: f64,
    /// Clearance between the robot's own links (their hulls are already generous), metres.
    /// Default 0.005.
    pub self_margin_m: f64,
    /// Contacts up to this far beyond the margin enter the subproblem, metres. Default 0.1.
    pub penalty_zone_m: f64,
    /// Weight of the squared, joint-weighted waypoint steps (eq. 1's velocity term). Default 1.
    pub velocity_cost: f64,
    /// Weight of the squared, joint-weighted deviation from the natural configuration. Default 0.02.
    pub nominal_cost: f64,
    /// Initial l1 penalty on constraint violations. Default 10.
    pub penalty: f64,
    /// Penalty factor between rounds. Default 10.
    pub penalty_growth: f64,
    /// Penalty rounds at most. Default 3.
    pub penalty_rounds: usize,
    /// Initial trust region (per joint), radians. Default 0.3.
    pub trust_region_rad: f64,
    /// The optimizer gives up a round below this trust region, radians. Default 0.001.
    pub min_trust_region_rad: f64,
    /// Largest end-effector move per axis between waypoints (Cartesian velocity), metres. Default 0.1.
    pub max_ee_step_m: f64,
    /// Swept collision: samples between waypoints so no joint moves more than this between two
    /// samples, radians. Default 0.04 (with a 0.9 m arm: 3.6 cm, below a thin wall's band of
    /// thickness plus twice the margin).
    pub swept_step_rad: f64,
    /// Converged when the trajectory is feasible and the merit improves by less than this
    /// fraction. Default 0.1.
    pub improve_ratio: f64,
    /// Weight of a desired end-effector orientation (eq. 1's Cartesian term, where a request
    /// gives one): on the squared distances, m^2, of two points [`crate::trajopt::FRAME_ARM_M`]
    /// along the tool's approach and up axes from where the desired frame puts them. Default 50.
    pub frame_cost: f64,
}

impl Default for TrajOptSettings {
    fn default() -> Self {
        Self {
            waypoints: 20,
            max_iterations: 20,
            safety_margin_m: 0.02,
            self_margin_m: 0.005,
            penalty_zone_m: 0.1,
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
    /// Whether `homearm plan --in-process` and the benches race this seed. Default true.
    /// (The process pool runs the seeds `config/system.toml` lists.)
    #[serde(default = "yes")]
    pub race: bool,
    /// Whether a portfolio race (this seed beside BiRRT) runs this seed, in-process and in the
    /// process pool. Default true. A member more than the machine has cores slows every member.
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
    /// Largest extension step, radians (max norm). Default 0.3.
    pub range_rad: f64,
    /// Edges are checked at this joint resolution, radians. Default 0.0175 (1 degree).
    pub edge_resolution_rad: f64,
    /// Shortcut attempts after a path is found. Default 100.
    pub shortcut_iterations: usize,
    /// Tree nodes at most (both trees). Default 50000.
    pub max_nodes: usize,
    /// Random seed. Default 1.
    pub seed: u64,
    /// Clearance tree states and edges keep, metres: above the validation's, because the timed
    /// trajectory rounds the path's corners and validation samples elsewhere. Default 0.015.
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
            clearance_m: 0.015,
        }
    }
}

/// Time parameterisation limits.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TimingSettings {
    /// Share of each joint's URDF velocity limit used. Default 0.95.
    pub velocity_scale: f64,
    /// Joint acceleration limit, rad/s^2 (the sim accepts 8). Default 6.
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
    /// Largest joint step between checked states, degrees. Default 1.
    pub max_step_deg: f64,
    /// Clearance every checked state must keep, metres. Default 0.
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
    /// Planning time allowed when a request gives none, milliseconds. Default 2000.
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
        s.validate()
            .map_err(|(field, message)| SettingsError::new(file, &field, message))?;
        Ok(s)
    }

    fn validate(&self) -> Result<(), (String, String)> {
        let err = |f: &str, m: String| Err((f.to_string(), m));
        let t = &self.trajopt;
        if !(3..=200).contains(&t.waypoints) {
            return err("trajopt.waypoints", format!("{}: accepted 3 to 200", t.waypoints));
        }
        if !(1..=1000).contains(&t.max_iterations) {
            return err(
                "trajopt.max_iterations",
                format!("{}: accepted 1 to 1000", t.max_iterations),
            );
        }
        let positive = [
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
            ("timing.velocity_scale", self.timing.velocity_scale),
            ("timing.accel_limit", self.timing.accel_limit),
            ("validation.max_step_deg", self.validation.max_step_deg),
        ];
        for (f, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return err(f, format!("{v}: must be a finite number above 0"));
            }
        }
        if !(t.nominal_cost.is_finite() && t.nominal_cost >= 0.0) {
            return err(
                "trajopt.nominal_cost",
                format!("{}: must be 0 or more", t.nominal_cost),
            );
        }
        if !(t.penalty_growth.is_finite() && t.penalty_growth > 1.0) {
            return err(
                "trajopt.penalty_growth",
                format!("{}: must be above 1", t.penalty_growth),
            );
        }
        if t.penalty_rounds == 0 {
            return err("trajopt.penalty_rounds", "0: at least 1".into());
        }
        if self.timing.velocity_scale > 1.0 {
            return err(
                "timing.velocity_scale",
                format!("{}: at most 1 (the URDF limit)", self.timing.velocity_scale),
            );
        }
        if self.validation.max_step_deg > 5.0 {
            return err(
                "validation.max_step_deg",
                format!("{}: at most 5 degrees", self.validation.max_step_deg),
            );
        }
        if !(self.validation.clearance_m.is_finite() && self.validation.clearance_m >= 0.0) {
            return err("validation.clearance_m", "must be 0 or more metres".into());
        }
        if !(self.birrt.clearance_m.is_finite() && self.birrt.clearance_m >= 0.0) {
            return err("birrt.clearance_m", "must be 0 or more metres".into());
        }
        if self.birrt.max_nodes < 2 {
            return err("birrt.max_nodes", "at least 2".into());
        }
        if self.default_deadline_ms == 0 {
            return err("default_deadline_ms", "0: must be above 0".into());
        }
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
