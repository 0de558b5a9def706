//! SRDF (MoveIt's semantic robot description): planning groups, named group states and the link
//! pairs whose contact self-collision checking ignores (`disable_collisions`).
//!
//! Groups given as a `<chain base_link tip_link/>` or as a list of `<joint>`s (the tip is then
//! the child link of the last joint, or the `<end_effector parent_link>` of the group when that
//! lies beyond it) become chains; a group of other groups, or one whose joints do not form a
//! chain, is kept with the reason it cannot be planned for.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::acm::{AllowedCollisionMatrix, AllowedPair, AllowedReason};
use crate::chain::Chain;
use crate::error::ModelError;
use crate::model::RobotModel;

#[derive(Debug, Deserialize)]
struct RawSrdf {
    #[serde(rename = "@name", default)]
    name: String,
    #[serde(rename = "group", default)]
    groups: Vec<RawGroup>,
    #[serde(rename = "group_state", default)]
    states: Vec<RawState>,
    #[serde(rename = "end_effector", default)]
    end_effectors: Vec<RawEndEffector>,
    #[serde(rename = "disable_collisions", default)]
    disabled: Vec<RawPair>,
}

#[derive(Debug, Deserialize)]
struct RawGroup {
    #[serde(rename = "@name")]
    name: String,
    #[serde(rename = "chain", default)]
    chains: Vec<RawChain>,
    #[serde(rename = "joint", default)]
    joints: Vec<RawNamed>,
    #[serde(rename = "link", default)]
    links: Vec<RawNamed>,
    #[serde(rename = "group", default)]
    subgroups: Vec<RawNamed>,
}

#[derive(Debug, Deserialize)]
struct RawChain {
    #[serde(rename = "@base_link")]
    base_link: String,
    #[serde(rename = "@tip_link")]
    tip_link: String,
}

#[derive(Debug, Deserialize)]
struct RawNamed {
    #[serde(rename = "@name")]
    name: String,
}

#[derive(Debug, Deserialize)]
struct RawState {
    #[serde(rename = "@name")]
    name: String,
    #[serde(rename = "joint", default)]
    joints: Vec<RawJointValue>,
}

#[derive(Debug, Deserialize)]
struct RawJointValue {
    #[serde(rename = "@name")]
    name: String,
    #[serde(rename = "@value")]
    value: String,
}

#[derive(Debug, Deserialize)]
struct RawEndEffector {
    #[serde(rename = "@parent_link")]
    parent_link: String,
    #[serde(rename = "@group", default)]
    group: Option<String>,
}

#[derive(Debug, Deserialize)]
struct RawPair {
    #[serde(rename = "@link1")]
    link1: String,
    #[serde(rename = "@link2")]
    link2: String,
    #[serde(rename = "@reason", default)]
    reason: String,
}

/// An SRDF checked against its robot model.
#[derive(Debug, Clone)]
pub struct Srdf {
    pub path: PathBuf,
    pub name: String,
    /// Groups that form a chain.
    pub groups: BTreeMap<String, Chain>,
    /// Groups that do not, and why.
    pub unplannable: BTreeMap<String, String>,
    /// Named configurations per chain group: each group state, restricted to each chain group
    /// whose joints it gives all values of.
    pub configs: BTreeMap<String, BTreeMap<String, Vec<f64>>>,
    /// The `disable_collisions` pairs, as link indices with the SRDF's reason.
    pub disabled: Vec<(usize, usize, String)>,
}

impl Srdf {
    /// Reads an SRDF and checks every name in it against `model`.
    pub fn load(path: &Path, model: &RobotModel) -> Result<Self, ModelError> {
        let text = homearm_settings::input::read_text(path, homearm_settings::InputKind::Urdf)?;
        Self::from_text(&text, path, model)
    }

    /// An SRDF from its text; `path` names it in errors.
    pub fn from_text(text: &str, path: &Path, model: &RobotModel) -> Result<Self, ModelError> {
        let raw: RawSrdf = quick_xml::de::from_str(text).map_err(|e| ModelError::Parse {
            path: path.to_path_buf(),
            message: format!("not a valid SRDF document: {e}"),
        })?;
        let err = |element: String, message: String| ModelError::Structure {
            path: path.to_path_buf(),
            element,
            message,
        };
        let mut disabled = Vec::new();
        for p in &raw.disabled {
            let element = format!("disable_collisions {}/{}", p.link1, p.link2);
            let a = model
                .link_index(&p.link1)
                .ok_or_else(|| err(element.clone(), format!("no link '{}' in the URDF", p.link1)))?;
            let b = model
                .link_index(&p.link2)
                .ok_or_else(|| err(element.clone(), format!("no link '{}' in the URDF", p.link2)))?;
            disabled.push((a, b, p.reason.clone()));
        }
        let mut groups = BTreeMap::new();
        let mut unplannable = BTreeMap::new();
        for g in &raw.groups {
            match group_chain(model, g, &raw.end_effectors) {
                Ok(chain) => {
                    groups.insert(g.name.clone(), chain);
                }
                Err(why) => {
                    unplannable.insert(g.name.clone(), why);
                }
            }
        }
        let configs = group_configs(&raw.states, &groups, model, path)?;
        Ok(Self {
            path: path.to_path_buf(),
            name: raw.name,
            groups,
            unplannable,
            configs,
            disabled,
        })
    }

    /// The allowed-collision matrix the SRDF declares: exactly its `disable_collisions` pairs.
    pub fn allowed_collisions(&self, model: &RobotModel) -> AllowedCollisionMatrix {
        let pairs = self
            .disabled
            .iter()
            .map(|&(a, b, _)| AllowedPair {
                a: model.links[a].name.clone(),
                b: model.links[b].name.clone(),
                reason: AllowedReason::Declared,
            })
            .collect();
        AllowedCollisionMatrix::from_pairs(model, pairs)
    }
}

/// The chain of one SRDF group, or why it has none.
fn group_chain(model: &RobotModel, g: &RawGroup, effectors: &[RawEndEffector]) -> Result<Chain, String> {
    if !g.subgroups.is_empty() || !g.links.is_empty() {
        return Err("a group of groups or links is not a chain: plan for one of its chain groups".into());
    }
    match (g.chains.as_slice(), g.joints.as_slice()) {
        ([c], []) => Chain::new(model, &c.base_link, &c.tip_link).map_err(|e| e.to_string()),
        ([], [first, .., last]) | ([], [first @ last]) => {
            let j0 = model.require_joint(&first.name).map_err(|e| e.to_string())?;
            let j1 = model.require_joint(&last.name).map_err(|e| e.to_string())?;
            let base = model.links[model.joints[j0].parent].name.clone();
            let mut tip = model.links[model.joints[j1].child].name.clone();
            // The group's end effector, when it hangs (through fixed joints) below the last joint.
            if let Some(e) = effectors.iter().find(|e| e.group.as_deref() == Some(&g.name))
                && let Some(l) = model.link_index(&e.parent_link)
                && model.path(model.joints[j1].child, l).is_ok()
            {
                tip = e.parent_link.clone();
            }
            let names: Vec<String> = g.joints.iter().map(|j| j.name.clone()).collect();
            Chain::with_joints(model, &base, &tip, &names).map_err(|e| e.to_string())
        }
        _ => Err("neither one <chain> nor a list of <joint>s".into()),
    }
}

/// Each group state as a named configuration of every chain group it gives all joints of.
fn group_configs(
    states: &[RawState],
    groups: &BTreeMap<String, Chain>,
    model: &RobotModel,
    path: &Path,
) -> Result<BTreeMap<String, BTreeMap<String, Vec<f64>>>, ModelError> {
    let mut configs: BTreeMap<String, BTreeMap<String, Vec<f64>>> = BTreeMap::new();
    for s in states {
        let mut values = BTreeMap::new();
        for j in &s.joints {
            let element = format!("group_state {} joint {}", s.name, j.name);
            let bad = |message: String| ModelError::Value {
                path: path.to_path_buf(),
                element: element.clone(),
                message,
            };
            let v: f64 = j
                .value
                .trim()
                .parse()
                .ok()
                .filter(|v: &f64| v.is_finite())
                .ok_or_else(|| bad(format!("value '{}' is not a finite number", j.value)))?;
            model
                .joint_index(&j.name)
                .ok_or_else(|| bad("no such joint in the URDF".into()))?;
            values.insert(j.name.as_str(), v);
        }
        for (gname, chain) in groups {
            let q: Option<Vec<f64>> = chain
                .joint_names
                .iter()
                .map(|n| values.get(n.as_str()).copied())
                .collect();
            let Some(q) = q else { continue };
            let inside = q
                .iter()
                .zip(&chain.limits)
                .all(|(v, l)| *v >= l.lower - 1e-9 && *v <= l.upper + 1e-9);
            if inside {
                let q = q
                    .iter()
                    .zip(&chain.limits)
                    .map(|(v, l)| v.clamp(l.lower, l.upper))
                    .collect();
                configs
                    .entry(gname.clone())
                    .or_default()
                    .insert(s.name.clone(), q);
            }
        }
    }
    Ok(configs)
}
