//! The kinematic tree built from a URDF: links, joints, variables, forward kinematics.

use std::collections::HashMap;
use std::path::PathBuf;

use nalgebra::{Rotation3, Translation3, Unit, Vector3};

use crate::Pose;
use crate::error::ModelError;
use crate::geometry::CollisionShape;

/// How a joint moves its child link.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JointKind {
    /// Rotation about the axis within limits.
    Revolute,
    /// Rotation about the axis without limits.
    Continuous,
    /// Translation along the axis within limits.
    Prismatic,
    /// No motion.
    Fixed,
}

impl JointKind {
    /// The URDF spelling of the kind.
    pub fn as_str(self) -> &'static str {
        match self {
            JointKind::Revolute => "revolute",
            JointKind::Continuous => "continuous",
            JointKind::Prismatic => "prismatic",
            JointKind::Fixed => "fixed",
        }
    }
}

/// Position, velocity and effort limits of a joint (SI units; radians for rotations).
///
/// A continuous joint has infinite position limits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    pub lower: f64,
    pub upper: f64,
    pub velocity: f64,
    pub effort: f64,
}

impl Limits {
    /// The range configurations are sampled from: the limits, or one turn (-pi ..= pi) for a
    /// joint without (continuous).
    pub fn sampling_range(&self) -> (f64, f64) {
        if self.lower.is_finite() {
            (self.lower, self.upper)
        } else {
            (-std::f64::consts::PI, std::f64::consts::PI)
        }
    }

    /// A value drawn uniformly from [`Limits::sampling_range`] (its lower end when it is empty).
    pub fn sample(&self, rng: &mut impl rand::Rng) -> f64 {
        let (lo, hi) = self.sampling_range();
        if hi > lo { rng.random_range(lo..=hi) } else { lo }
    }
}

/// A joint that copies another: `value = multiplier * leader + offset`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mimic {
    /// Index of the leading joint (itself never a mimic joint: chains of mimics are resolved).
    pub leader: usize,
    pub multiplier: f64,
    pub offset: f64,
}

/// The joints' torque-speed line: at its full torque limit (the URDF effort) a joint turns at
/// this share of its no-load speed (the URDF velocity); the paper's gearboxes run 120 deg/s
/// unloaded and 30 deg/s at full load.
pub const FULL_LOAD_SPEED_SHARE: f64 = 0.25;

/// One joint of the tree.
#[derive(Debug, Clone)]
pub struct Joint {
    pub name: String,
    pub kind: JointKind,
    /// Index of the parent link.
    pub parent: usize,
    /// Index of the child link.
    pub child: usize,
    /// The joint frame in the parent link's frame (the URDF `origin`).
    pub parent_from_joint: Pose,
    /// Unit axis in the joint frame.
    pub axis: Unit<Vector3<f64>>,
    pub limits: Limits,
    pub mimic: Option<Mimic>,
    /// Index into the configuration vector, for joints that move and are not mimic joints.
    pub variable: Option<usize>,
}

impl Joint {
    /// The child-from-joint motion for joint value `value` (radians or metres).
    #[inline]
    pub fn motion(&self, value: f64) -> Pose {
        match self.kind {
            JointKind::Revolute | JointKind::Continuous => Pose::from_parts(
                Translation3::identity(),
                Rotation3::from_axis_angle(&self.axis, value),
            ),
            JointKind::Prismatic => Pose::from_parts(
                Translation3::from(self.axis.into_inner() * value),
                Rotation3::identity(),
            ),
            JointKind::Fixed => Pose::identity(),
        }
    }

    /// Whether the joint moves at all.
    pub fn is_movable(&self) -> bool {
        self.kind != JointKind::Fixed
    }
}

/// One link of the tree.
#[derive(Debug, Clone)]
pub struct Link {
    pub name: String,
    /// The joint whose child this link is; `None` for the root.
    pub parent_joint: Option<usize>,
    /// Joints whose parent this link is.
    pub child_joints: Vec<usize>,
    /// Collision geometry in the link frame.
    pub collision: Vec<CollisionShape>,
    /// Mass in kilograms (0 where the URDF gives none).
    pub mass: f64,
    /// Centre of mass in the link frame.
    pub com: Vector3<f64>,
}

/// A robot's kinematic tree with collision geometry.
///
/// Links are stored parents-first and joints in the order their child links appear, so a single
/// forward pass computes forward kinematics.
#[derive(Debug, Clone)]
pub struct RobotModel {
    pub name: String,
    /// The URDF file this model came from.
    pub source: PathBuf,
    pub links: Vec<Link>,
    pub joints: Vec<Joint>,
    /// Joint index of each configuration variable, in tree order.
    pub variables: Vec<usize>,
    pub(crate) link_by_name: HashMap<String, usize>,
    pub(crate) joint_by_name: HashMap<String, usize>,
}

impl RobotModel {
    /// Number of configuration variables (free, movable joints).
    pub fn dof(&self) -> usize {
        self.variables.len()
    }

    /// Index of the root link (always 0: links are stored parents-first).
    pub fn root(&self) -> usize {
        0
    }

    pub fn link_index(&self, name: &str) -> Option<usize> {
        self.link_by_name.get(name).copied()
    }

    pub fn joint_index(&self, name: &str) -> Option<usize> {
        self.joint_by_name.get(name).copied()
    }

    /// This model with one more link, `name`, fixed to link `parent` at `parent_from_link` and
    /// carrying `collision` and `mass` (kg, at the link's origin): an object held in a hand,
    /// moving with it. Its index is the old link count (no other link or joint index changes, so
    /// chains and configurations stay valid).
    pub fn with_fixed_link(
        &self,
        parent: usize,
        name: &str,
        parent_from_link: Pose,
        collision: Vec<CollisionShape>,
        mass: f64,
    ) -> Result<Self, ModelError> {
        if parent >= self.links.len() {
            return Err(ModelError::lookup(format!(
                "robot '{}' has no link {parent} to fix '{name}' to",
                self.name
            )));
        }
        if self.link_by_name.contains_key(name) || self.joint_by_name.contains_key(name) {
            return Err(ModelError::lookup(format!(
                "robot '{}' already has a link or joint '{name}'",
                self.name
            )));
        }
        let mut m = self.clone();
        let (link, joint) = (m.links.len(), m.joints.len());
        m.joints.push(Joint {
            name: name.to_string(),
            kind: JointKind::Fixed,
            parent,
            child: link,
            parent_from_joint: parent_from_link,
            axis: Vector3::z_axis(),
            limits: Limits {
                lower: 0.0,
                upper: 0.0,
                velocity: 0.0,
                effort: 0.0,
            },
            mimic: None,
            variable: None,
        });
        m.links[parent].child_joints.push(joint);
        m.links.push(Link {
            name: name.to_string(),
            parent_joint: Some(joint),
            child_joints: Vec::new(),
            collision,
            mass: mass.max(0.0),
            com: Vector3::zeros(),
        });
        m.link_by_name.insert(name.to_string(), link);
        m.joint_by_name.insert(name.to_string(), joint);
        Ok(m)
    }

    /// Looks a link up by name, with an error listing what exists.
    pub fn require_link(&self, name: &str) -> Result<usize, ModelError> {
        self.link_index(name).ok_or_else(|| {
            ModelError::lookup(format!(
                "robot '{}' has no link '{name}'; links: {}",
                self.name,
                self.links
                    .iter()
                    .map(|l| l.name.as_str())
                    .collect::<Vec<_>>()
                    .join(", ")
            ))
        })
    }

    /// Looks a joint up by name, with an error listing what exists.
    pub fn require_joint(&self, name: &str) -> Result<usize, ModelError> {
        self.joint_index(name).ok_or_else(|| {
            ModelError::lookup(format!(
                "robot '{}' has no joint '{name}'; joints: {}",
                self.name,
                self.joints
                    .iter()
                    .map(|j| j.name.as_str())
                    .collect::<Vec<_>>()
                    .join(", ")
            ))
        })
    }

    /// The value of joint `j` under configuration `q` (mimic joints follow their leader).
    #[inline]
    pub fn joint_value(&self, j: usize, q: &[f64]) -> f64 {
        let joint = &self.joints[j];
        if let Some(v) = joint.variable {
            q[v]
        } else if let Some(m) = joint.mimic {
            let lv = self.joints[m.leader]
                .variable
                .expect("a mimic leader is a free joint");
            m.multiplier * q[lv] + m.offset
        } else {
            0.0
        }
    }

    /// Forward kinematics of every link: `world_from_link[i]` is link `i` in the root frame.
    ///
    /// Panics if `q.len() != self.dof()` or the output is too short (a programming error).
    pub fn forward_kinematics(&self, q: &[f64], world_from_link: &mut [Pose]) {
        assert_eq!(q.len(), self.dof(), "configuration length");
        world_from_link[0] = Pose::identity();
        for (i, j) in self.joints.iter().enumerate() {
            let v = self.joint_value(i, q);
            world_from_link[j.child] = world_from_link[j.parent] * j.parent_from_joint * j.motion(v);
        }
    }

    /// Convenience allocation of [`forward_kinematics`](Self::forward_kinematics).
    pub fn link_poses(&self, q: &[f64]) -> Vec<Pose> {
        let mut out = vec![Pose::identity(); self.links.len()];
        self.forward_kinematics(q, &mut out);
        out
    }

    /// Joint torques (forces for prismatic joints, per configuration variable) that hold a force
    /// `force` applied at `point` on link `link` (both in the root frame, the link poses
    /// `world_from_link`): e.g. the weight of an object the link holds. The sign convention is
    /// [`gravity_torques`](Self::gravity_torques)'s.
    pub fn point_load_torques(
        &self,
        world_from_link: &[Pose],
        link: usize,
        point: &Vector3<f64>,
        force: &Vector3<f64>,
    ) -> Vec<f64> {
        let mut tau = vec![0.0; self.dof()];
        let mut l = link;
        while let Some(ji) = self.links[l].parent_joint {
            let j = &self.joints[ji];
            l = j.parent;
            let (var, mult) = match (j.variable, j.mimic) {
                (Some(v), _) => (v, 1.0),
                (None, Some(m)) => match self.joints[m.leader].variable {
                    Some(v) => (v, m.multiplier),
                    None => continue,
                },
                _ => continue,
            };
            let frame = world_from_link[j.parent] * j.parent_from_joint;
            let axis = frame.rotation * j.axis.into_inner();
            tau[var] += mult
                * match j.kind {
                    JointKind::Prismatic => -axis.dot(force),
                    _ => -axis.dot(&(point - frame.translation.vector).cross(force)),
                };
        }
        tau
    }

    /// Joint torques (forces for prismatic joints) that hold the robot against gravity at the
    /// link poses `world_from_link` (from [`forward_kinematics`](Self::forward_kinematics)), per
    /// configuration variable; `gravity` is the acceleration in the root frame (e.g. `[0, 0, -9.81]`).
    /// Mimic joints add their share to their leader's variable.
    pub fn gravity_torques(&self, world_from_link: &[Pose], gravity: &Vector3<f64>) -> Vec<f64> {
        // Mass and mass-weighted centre of each subtree, accumulated leaves-first.
        let n = self.links.len();
        let mut mass = vec![0.0; n];
        let mut moment = vec![Vector3::zeros(); n];
        for (i, l) in self.links.iter().enumerate() {
            mass[i] = l.mass;
            moment[i] = (world_from_link[i] * nalgebra::Point3::from(l.com)).coords * l.mass;
        }
        for j in self.joints.iter().rev() {
            mass[j.parent] += mass[j.child];
            let m = moment[j.child];
            moment[j.parent] += m;
        }
        let mut tau = vec![0.0; self.dof()];
        for j in &self.joints {
            if !j.is_movable() {
                continue;
            }
            let (var, mult) = match (j.variable, j.mimic) {
                (Some(v), _) => (v, 1.0),
                (None, Some(m)) => (
                    self.joints[m.leader].variable.expect("leader is free"),
                    m.multiplier,
                ),
                _ => continue,
            };
            let frame = world_from_link[j.parent] * j.parent_from_joint;
            let axis = frame.rotation * j.axis.into_inner();
            let force = gravity * mass[j.child];
            let t = match j.kind {
                JointKind::Prismatic => -axis.dot(&force),
                _ => {
                    let com = if mass[j.child] > 0.0 {
                        moment[j.child] / mass[j.child]
                    } else {
                        frame.translation.vector
                    };
                    -axis.dot(&(com - frame.translation.vector).cross(&force))
                }
            };
            tau[var] += mult * t;
        }
        tau
    }

    /// The joint axis in the root frame at the all-zero configuration.
    pub fn axis_in_base_at_zero(&self, j: usize) -> Vector3<f64> {
        let poses = self.link_poses(&vec![0.0; self.dof()]);
        let joint = &self.joints[j];
        (poses[joint.parent] * joint.parent_from_joint).rotation * joint.axis.into_inner()
    }

    /// The variables' position limits, in variable order.
    pub fn variable_limits(&self) -> Vec<Limits> {
        self.variables.iter().map(|&j| self.joints[j].limits).collect()
    }

    /// Joints from the root down to `link`, in order.
    pub fn path_to_root(&self, link: usize) -> Vec<usize> {
        let mut joints = Vec::new();
        let mut l = link;
        while let Some(j) = self.links[l].parent_joint {
            joints.push(j);
            l = self.joints[j].parent;
        }
        joints.reverse();
        joints
    }

    /// Joints on the path from `base` down to `tip`, in order; an error if `base` is not an ancestor.
    pub fn path(&self, base: usize, tip: usize) -> Result<Vec<usize>, ModelError> {
        let mut joints = Vec::new();
        let mut l = tip;
        while l != base {
            match self.links[l].parent_joint {
                Some(j) => {
                    joints.push(j);
                    l = self.joints[j].parent;
                }
                None => {
                    return Err(ModelError::lookup(format!(
                        "link '{}' is not an ancestor of link '{}', so they do not form a chain",
                        self.links[base].name, self.links[tip].name
                    )));
                }
            }
        }
        joints.reverse();
        Ok(joints)
    }

    /// The default chain tip of a robot without settings: of the links with the most revolute
    /// variables between them and the root, the one nearest the root (for the Panda, `panda_link7`).
    pub fn longest_chain_tip(&self) -> usize {
        let mut best = (0usize, 0usize, usize::MAX);
        for i in 0..self.links.len() {
            let path = self.path_to_root(i);
            let n = path
                .iter()
                .filter(|&&j| {
                    self.joints[j].variable.is_some()
                        && matches!(self.joints[j].kind, JointKind::Revolute | JointKind::Continuous)
                })
                .count();
            if n > best.1 || (n == best.1 && path.len() < best.2) {
                best = (i, n, path.len());
            }
        }
        best.0
    }
}
