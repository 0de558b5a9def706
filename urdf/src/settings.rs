//! Robot settings (`config/robot.toml`): the URDF to load, joint groups, named configurations.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::chain::Chain;
use crate::error::ModelError;
use crate::model::RobotModel;
use crate::parse::LoadOptions;

/// The neck tilt the robot starts with, rad: the table in front in view.
pub const DEFAULT_NECK_RAD: f64 = 0.75;
/// One joint group: a chain from `base` to `tip` whose variables are `joints`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GroupSettings {
    /// Base link; default: the robot's root link.
    #[serde(default)]
    pub base: Option<String>,
    /// Tip link (the frame whose pose `fk` reports).
    pub tip: String,
    /// The group's joints in base-to-tip order.
    pub joints: Vec<String>,
}

/// The contents of a robot settings file.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotSettings {
    /// The URDF, relative to the settings file.
    pub urdf: PathBuf,
    /// Extra `package://` search folders, relative to the settings file. Default: none.
    #[serde(default)]
    pub package_paths: Vec<PathBuf>,
    /// Joint groups by name.
    pub groups: BTreeMap<String, GroupSettings>,
    /// Named configurations per group: `configs.GROUP.NAME = [radians...]`.
    #[serde(default)]
    pub configs: BTreeMap<String, BTreeMap<String, Vec<f64>>>,
}

/// A loaded robot: the model, its groups as chains, and its named configurations.
#[derive(Debug, Clone)]
pub struct Robot {
    pub model: RobotModel,
    /// The settings file this robot came from, if any.
    pub settings_path: Option<PathBuf>,
    /// Groups by name, each with its chain.
    pub groups: BTreeMap<String, Chain>,
    /// Named configurations per group, validated against the joint limits.
    pub configs: BTreeMap<String, BTreeMap<String, Vec<f64>>>,
    /// Groups (an SRDF's) that cannot be planned for, and why.
    pub unplannable: BTreeMap<String, String>,
}

/// The name of the group a robot without settings gets: root to [`RobotModel::longest_chain_tip`].
pub const DEFAULT_GROUP: &str = "arm";

impl Robot {
    /// Loads a robot from its settings file (`config/robot.toml`).
    pub fn from_settings(path: &Path) -> Result<Self, ModelError> {
        let settings_err = |field: &str, message: String| ModelError::Settings {
            path: path.to_path_buf(),
            field: field.to_string(),
            message,
        };
        let text = homearm_settings::read(path).map_err(|e| settings_err("file", e.message))?;
        let settings: RobotSettings = toml::from_str(&text)
            .map_err(|e| settings_err("toml", e.to_string().trim_end().replace('\n', " ")))?;
        let dir = path.parent().unwrap_or(Path::new("."));
        let options = LoadOptions {
            package_paths: settings.package_paths.iter().map(|p| dir.join(p)).collect(),
        };
        let model = RobotModel::from_urdf_file(&dir.join(&settings.urdf), &options)?;
        let mut groups = BTreeMap::new();
        for (name, g) in &settings.groups {
            let base = g
                .base
                .clone()
                .unwrap_or_else(|| model.links[model.root()].name.clone());
            let chain = Chain::with_joints(&model, &base, &g.tip, &g.joints)
                .map_err(|e| settings_err(&format!("groups.{name}"), e.to_string()))?;
            groups.insert(name.clone(), chain);
        }
        for (group, named) in &settings.configs {
            let chain = groups.get(group).ok_or_else(|| {
                settings_err(
                    &format!("configs.{group}"),
                    format!(
                        "names no group; groups: {}",
                        groups.keys().cloned().collect::<Vec<_>>().join(", ")
                    ),
                )
            })?;
            for (cname, q) in named {
                let field = format!("configs.{group}.{cname}");
                if q.len() != chain.dof() {
                    return Err(settings_err(
                        &field,
                        format!(
                            "has {} values; group '{group}' has {} joints",
                            q.len(),
                            chain.dof()
                        ),
                    ));
                }
                for (i, v) in q.iter().enumerate() {
                    let l = chain.limits[i];
                    if !v.is_finite() || *v < l.lower || *v > l.upper {
                        return Err(settings_err(
                            &format!("{field}[{i}]"),
                            format!(
                                "{v} rad is outside the limits of joint '{}': accepted {} ..= {} rad",
                                chain.joint_names[i], l.lower, l.upper
                            ),
                        ));
                    }
                }
            }
        }
        Ok(Self {
            model,
            settings_path: Some(path.to_path_buf()),
            groups,
            configs: settings.configs,
            unplannable: BTreeMap::new(),
        })
    }

    /// A robot from a bare URDF: one group, [`DEFAULT_GROUP`], from the root to the longest chain.
    pub fn from_urdf(path: &Path, options: &LoadOptions) -> Result<Self, ModelError> {
        let model = RobotModel::from_urdf_file(path, options)?;
        let mut groups = BTreeMap::new();
        let tip = model.longest_chain_tip();
        if tip != model.root() {
            let chain = Chain::new(&model, &model.links[model.root()].name, &model.links[tip].name)?;
            groups.insert(DEFAULT_GROUP.to_string(), chain);
        }
        Ok(Self {
            model,
            settings_path: None,
            groups,
            configs: BTreeMap::new(),
            unplannable: BTreeMap::new(),
        })
    }

    /// Adds an SRDF's chain groups and named group states (an SRDF group replaces a group of the
    /// same name).
    pub fn add_srdf(&mut self, srdf: &crate::Srdf) {
        for (name, chain) in &srdf.groups {
            self.groups.insert(name.clone(), chain.clone());
            self.configs.remove(name);
        }
        for (group, named) in &srdf.configs {
            self.configs
                .entry(group.clone())
                .or_default()
                .extend(named.clone());
        }
        self.unplannable.extend(srdf.unplannable.clone());
    }

    /// A group's chain, with an error listing the groups that exist.
    pub fn group(&self, name: &str) -> Result<&Chain, ModelError> {
        if let Some(why) = self.unplannable.get(name) {
            return Err(ModelError::lookup(format!(
                "group '{name}' cannot be planned for: {why}"
            )));
        }
        self.groups.get(name).ok_or_else(|| {
            ModelError::lookup(format!(
                "unknown group '{name}'; groups of robot '{}': {}",
                self.model.name,
                if self.groups.is_empty() {
                    "(none: use --base LINK --tip LINK)".to_string()
                } else {
                    self.groups.keys().cloned().collect::<Vec<_>>().join(", ")
                }
            ))
        })
    }

    /// A named configuration of a group.
    pub fn named_config(&self, group: &str, name: &str) -> Result<&[f64], ModelError> {
        self.group(group)?;
        let named = self.configs.get(group);
        named.and_then(|m| m.get(name)).map(Vec::as_slice).ok_or_else(|| {
            ModelError::lookup(format!(
                "group '{group}' has no named configuration '{name}'; it has: {}",
                named
                    .map(|m| m.keys().cloned().collect::<Vec<_>>().join(", "))
                    .unwrap_or_default()
            ))
        })
    }

    /// Both arms at their named configuration `arms` (`hang`, `wing`, ...), the neck tilted by
    /// `neck_rad` (positive looks down), every other joint at zero: how the sim starts, and the
    /// configuration the services assume until a joint state says otherwise.
    pub fn both_arms_at(&self, arms: &str, neck_rad: f64) -> Result<Vec<f64>, ModelError> {
        let mut q = vec![0.0; self.model.dof()];
        for arm in ["right_arm", "left_arm"] {
            self.group(arm)?.scatter(self.named_config(arm, arms)?, &mut q);
        }
        self.group("neck")?.scatter(&[neck_rad], &mut q);
        Ok(q)
    }

    /// The configuration the robot starts in, and every service assumes until a joint state says
    /// otherwise: both arms at `hang`, the neck at [`DEFAULT_NECK_RAD`], every other joint at zero.
    pub fn default_configuration(&self) -> Result<Vec<f64>, ModelError> {
        self.both_arms_at("hang", DEFAULT_NECK_RAD)
    }

    /// Joint weights of a group from its link geometry; see [`joint_weights`].
    pub fn joint_weights(&self, group: &str) -> Result<Vec<f64>, ModelError> {
        Ok(joint_weights(&self.model, self.group(group)?))
    }
}

/// Joint weights from link geometry: `w_i = L_i / L_1`, where `L_i` is the length of the chain
/// distal to joint `i` (the summed distances between consecutive joint origins from joint `i` to
/// the tip, at the zero configuration). Moving a proximal joint moves more of the arm, so it costs
/// more; the weights are normalised so the most proximal joint has weight 1. A floor of 0.05 keeps
/// wrist joints (whose distal length is only the hand) from costing nothing.
pub fn joint_weights(model: &RobotModel, chain: &Chain) -> Vec<f64> {
    let q0 = vec![0.0; chain.dof()];
    // Origins of the chain's variable joints and the tip, base frame, zero configuration.
    let poses = {
        let mut c = chain.clone();
        c.set_held(model, &vec![0.0; model.dof()]);
        let mut s = c.state();
        c.fk_jacobian(&q0, &nalgebra::Vector3::zeros(), &mut s);
        s
    };
    let links = chain.link_indices();
    let mut origins: Vec<nalgebra::Vector3<f64>> = chain
        .joints
        .iter()
        .map(|&j| {
            let k = links
                .iter()
                .position(|&l| l == model.joints[j].child)
                .unwrap_or(0);
            poses.link_poses[k].translation.vector
        })
        .collect();
    origins.push(poses.tip_pose.translation.vector);
    let distal: Vec<f64> = (0..chain.dof())
        .map(|i| {
            (i..chain.dof())
                .map(|k| (origins[k + 1] - origins[k]).norm())
                .sum()
        })
        .collect();
    let first = distal.first().copied().unwrap_or(1.0).max(1e-9);
    distal.iter().map(|d| (d / first).max(0.05)).collect()
}
