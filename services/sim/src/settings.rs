//! config/sim.toml: whether the sim runs physics, and its physics settings.

use std::collections::BTreeMap;
use std::path::Path;

use homearm_settings::{Ranges, SettingsError};
use serde::Deserialize;

use crate::physics::PhysicsParams;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct File {
    sim: Section,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Section {
    physics: Option<bool>,
    friction: Option<f64>,
    restitution: Option<f64>,
    grip_force_n: Option<f64>,
    fault_depth_m: Option<f64>,
    self_fault_depth_m: Option<f64>,
    default_density_kg_m3: Option<f64>,
    #[serde(default)]
    density_kg_m3: BTreeMap<String, f64>,
}

/// The sim's settings: whether physics is on, and its parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct SimSettings {
    pub physics: bool,
    pub params: PhysicsParams,
}

impl Default for SimSettings {
    fn default() -> Self {
        Self {
            physics: true,
            params: PhysicsParams::default(),
        }
    }
}

impl SimSettings {
    /// Reads `path`; a folder without the file gets the defaults (physics on).
    pub fn load(path: &Path) -> Result<Self, SettingsError> {
        if !path.exists() {
            return Ok(Self::default());
        }
        let text = homearm_settings::read(path)?;
        Self::parse(&text, &path.display().to_string())
    }

    /// Parses and checks a settings text; `file` names it in errors.
    pub fn parse(text: &str, file: &str) -> Result<Self, SettingsError> {
        let f: File = homearm_settings::parse(text, file)?;
        let s = f.sim;
        let d = PhysicsParams::default();
        let r = Ranges::new(file);
        let p = PhysicsParams {
            friction: s.friction.unwrap_or(d.friction),
            restitution: s.restitution.unwrap_or(d.restitution),
            grip_force_n: s.grip_force_n.unwrap_or(d.grip_force_n),
            fault_depth_m: s.fault_depth_m.unwrap_or(d.fault_depth_m),
            self_fault_depth_m: s.self_fault_depth_m.unwrap_or(d.self_fault_depth_m),
            default_density_kg_m3: s.default_density_kg_m3.unwrap_or(d.default_density_kg_m3),
            density_kg_m3: d.density_kg_m3.into_iter().chain(s.density_kg_m3).collect(),
        };
        r.within("sim.friction", p.friction, 0.0, 2.0)?;
        r.within("sim.restitution", p.restitution, 0.0, 1.0)?;
        r.positive("sim.grip_force_n", p.grip_force_n, 500.0)?;
        r.positive("sim.fault_depth_m", p.fault_depth_m, 0.05)?;
        r.positive("sim.self_fault_depth_m", p.self_fault_depth_m, 0.05)?;
        r.within(
            "sim.default_density_kg_m3",
            p.default_density_kg_m3,
            1.0,
            20_000.0,
        )?;
        for (label, v) in &p.density_kg_m3 {
            r.within(&format!("sim.density_kg_m3.{label}"), *v, 1.0, 20_000.0)?;
        }
        Ok(Self {
            physics: s.physics.unwrap_or(true),
            params: p,
        })
    }

    /// The physics to run: these settings', unless `flag` (`--physics`) says otherwise.
    pub fn physics(&self, flag: Option<bool>) -> Option<PhysicsParams> {
        flag.unwrap_or(self.physics).then(|| self.params.clone())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_and_overrides() {
        let s = SimSettings::parse("[sim]\n", "sim.toml").unwrap();
        assert_eq!(s, SimSettings::default());
        let s = SimSettings::parse("[sim]\nfriction = 0.4\n[sim.density_kg_m3]\nmug = 800.0\n", "s").unwrap();
        let p = s.physics(None).unwrap();
        assert_eq!(
            (p.friction, p.density("mug"), p.density("can")),
            (0.4, 800.0, 900.0)
        );
        let off = SimSettings::parse("[sim]\nphysics = false\n", "s").unwrap();
        assert_eq!(
            (off.physics(None), off.physics(Some(true)).is_some()),
            (None, true)
        );
        assert_eq!(s.physics(Some(false)), None);
    }

    #[test]
    fn bad_settings_name_the_file_and_field() {
        for (text, field) in [
            ("[sim]\nfriction = -1.0\n", "sim.friction"),
            ("[sim]\nrestitution = 2.0\n", "sim.restitution"),
            ("[sim]\ngrip_force_n = 0.0\n", "sim.grip_force_n"),
            ("[sim]\nfault_depth_m = 1.0\n", "sim.fault_depth_m"),
            ("[sim]\nself_fault_depth_m = -0.001\n", "sim.self_fault_depth_m"),
            ("[sim]\n[sim.density_kg_m3]\ncan = 0.0\n", "sim.density_kg_m3.can"),
            ("[sim]\nphysic = true\n", "toml"),
            ("[sim]\nphysics = 1\n", "toml"),
        ] {
            let e = SimSettings::parse(text, "sim.toml").unwrap_err();
            assert_eq!(
                (e.file.as_str(), e.field.as_str()),
                ("sim.toml", field),
                "{text}: {e}"
            );
        }
    }
}

/// Why the sim's physics could not be set up from a configuration folder.
#[derive(Debug, thiserror::Error)]
pub enum SetupError {
    #[error(transparent)]
    Settings(#[from] SettingsError),
    #[error(transparent)]
    Model(#[from] homearm_urdf::ModelError),
}

/// Sets `sim`'s physics as `homearm-sim` runs it from `config_dir`: sim.toml's settings unless
/// `flag` (`--physics`) says otherwise, and with physics the robot's allowed-collision matrix
/// (cached in `homearm_urdf::cache_dir()`). Returns whether physics is on.
pub fn configure(sim: &mut crate::Sim, config_dir: &Path, flag: Option<bool>) -> Result<bool, SetupError> {
    let physics = SimSettings::load(&config_dir.join("sim.toml"))?.physics(flag);
    let acm = match &physics {
        Some(_) => Some(homearm_urdf::AllowedCollisionMatrix::load_or_compute(
            &sim.robot.model,
            &homearm_urdf::AcmOptions::default(),
            &homearm_urdf::cache_dir(),
        )?),
        None => None,
    };
    let on = physics.is_some();
    sim.set_physics(physics, acm);
    Ok(on)
}
