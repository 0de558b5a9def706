//! The kinematic tree built from a URDF: links, joints, variables, forward kinematics.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use nalgebra::{Rotation3, Translation3, Unit, Vector3};

use crate::Pose;
use crate::error::ModelError;
use crate::geometry::{self, CollisionShape};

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

/// A joint that copies another: `value = multiplier * leader + offset`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mimic {
    /// Index of the leading joint (itself never a mimic joint: chains of mimics are resolved).
    pub leader: usize,
    pub multiplier: f64,
    pub offset: f64,
}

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

/// Options for loading a URDF.
#[derive(Debug, Clone, Default)]
pub struct LoadOptions {
    /// Extra folders searched for `package://NAME/...` mesh URIs, after the URDF's own folder and
    /// its parent. Default: empty.
    pub package_paths: Vec<PathBuf>,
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
    link_by_name: HashMap<String, usize>,
    joint_by_name: HashMap<String, usize>,
}

/// A URDF `<origin>` (xyz, roll-pitch-yaw) as a pose.
pub(crate) fn pose_from_urdf(origin: &urdf_rs::Pose) -> Pose {
    let [x, y, z] = origin.xyz.0;
    let [r, p, yw] = origin.rpy.0;
    Pose::from_parts(Translation3::new(x, y, z), Rotation3::from_euler_angles(r, p, yw))
}

fn all_finite(values: &[f64]) -> bool {
    values.iter().all(|v| v.is_finite())
}

impl RobotModel {
    /// Loads a URDF file, resolving its collision meshes relative to the file.
    pub fn from_urdf_file(path: &Path, options: &LoadOptions) -> Result<Self, ModelError> {
        let text = std::fs::read_to_string(path).map_err(|source| ModelError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_urdf_str(&text, path, options)
    }

    /// Builds a model from URDF text; `path` names the file in errors and anchors relative meshes.
    pub fn from_urdf_str(text: &str, path: &Path, options: &LoadOptions) -> Result<Self, ModelError> {
        let robot = urdf_rs::read_from_string(text).map_err(|e| ModelError::Parse {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        Self::from_urdf(&robot, path, options)
    }

    fn from_urdf(robot: &urdf_rs::Robot, path: &Path, options: &LoadOptions) -> Result<Self, ModelError> {
        let structure = |element: String, message: String| ModelError::Structure {
            path: path.to_path_buf(),
            element,
            message,
        };
        let value = |element: String, message: String| ModelError::Value {
            path: path.to_path_buf(),
            element,
            message,
        };
        if robot.links.is_empty() {
            return Err(structure("robot".into(), "has no <link> elements".into()));
        }
        let mut urdf_link_index = HashMap::new();
        for (i, l) in robot.links.iter().enumerate() {
            if urdf_link_index.insert(l.name.clone(), i).is_some() {
                return Err(structure(format!("link '{}'", l.name), "is defined twice".into()));
            }
        }
        let mut parent_of: Vec<Option<usize>> = vec![None; robot.links.len()];
        let mut seen_joints = HashMap::new();
        for (ji, j) in robot.joints.iter().enumerate() {
            if seen_joints.insert(j.name.clone(), ji).is_some() {
                return Err(structure(
                    format!("joint '{}'", j.name),
                    "is defined twice".into(),
                ));
            }
            let known = |name: &str, role: &str| {
                urdf_link_index.get(name).copied().ok_or_else(|| {
                    structure(
                        format!("joint '{}'", j.name),
                        format!("{role} link '{name}' is not a <link> of this robot"),
                    )
                })
            };
            let p = known(&j.parent.link, "parent")?;
            let c = known(&j.child.link, "child")?;
            if p == c {
                return Err(structure(
                    format!("joint '{}'", j.name),
                    format!("connects link '{}' to itself", j.parent.link),
                ));
            }
            if let Some(prev) = parent_of[c] {
                return Err(structure(
                    format!("joint '{}'", j.name),
                    format!(
                        "link '{}' already has parent joint '{}': a link may have one parent only",
                        j.child.link, robot.joints[prev].name
                    ),
                ));
            }
            parent_of[c] = Some(ji);
        }
        let roots: Vec<usize> = (0..robot.links.len())
            .filter(|&i| parent_of[i].is_none())
            .collect();
        if roots.is_empty() {
            return Err(structure(
                "robot".into(),
                "every link has a parent joint, so the joints form a kinematic cycle".into(),
            ));
        }
        if roots.len() > 1 {
            let names: Vec<&str> = roots.iter().map(|&i| robot.links[i].name.as_str()).collect();
            return Err(structure(
                "robot".into(),
                format!(
                    "has several root links ({}); a URDF must form one tree",
                    names.join(", ")
                ),
            ));
        }
        // Depth-first from the root gives a parents-first order in which each branch (an arm,
        // say) has contiguous variables.
        let mut children: Vec<Vec<usize>> = vec![Vec::new(); robot.links.len()];
        for (ji, j) in robot.joints.iter().enumerate() {
            children[urdf_link_index[&j.parent.link]].push(ji);
        }
        let mut order = Vec::new();
        let mut joint_order = Vec::new();
        let mut stack: Vec<(usize, Option<usize>)> = vec![(roots[0], None)];
        while let Some((l, via)) = stack.pop() {
            order.push(l);
            if let Some(ji) = via {
                joint_order.push(ji);
            }
            for &ji in children[l].iter().rev() {
                stack.push((urdf_link_index[&robot.joints[ji].child.link], Some(ji)));
            }
        }
        if order.len() != robot.links.len() {
            let cyc = (0..robot.links.len())
                .find(|i| !order.contains(i))
                .map(|i| robot.links[i].name.clone())
                .unwrap_or_default();
            return Err(structure(
                format!("link '{cyc}'"),
                "is part of a kinematic cycle (not reachable from the root link)".into(),
            ));
        }
        let new_link_index: HashMap<usize, usize> = order.iter().enumerate().map(|(n, &o)| (o, n)).collect();
        let mut links = Vec::with_capacity(order.len());
        for &o in &order {
            let l = &robot.links[o];
            let mut collision = Vec::new();
            for c in &l.collision {
                if let Some(shape) = geometry::load_collision(c, &l.name, path, options)? {
                    collision.push(shape);
                }
            }
            let com = Vector3::from(l.inertial.origin.xyz.0);
            let mass = l.inertial.mass.value;
            if !mass.is_finite() || mass < 0.0 || !all_finite(com.as_slice()) {
                return Err(value(
                    format!("link '{}' <inertial>", l.name),
                    "mass must be a finite number >= 0 and the origin finite".into(),
                ));
            }
            links.push(Link {
                name: l.name.clone(),
                parent_joint: None,
                child_joints: Vec::new(),
                collision,
                mass,
                com,
            });
        }
        let new_joint_index: HashMap<usize, usize> =
            joint_order.iter().enumerate().map(|(n, &o)| (o, n)).collect();
        let mut joints = Vec::with_capacity(joint_order.len());
        for &ji in &joint_order {
            let j = &robot.joints[ji];
            let element = format!("joint '{}'", j.name);
            let kind = match j.joint_type {
                urdf_rs::JointType::Revolute => JointKind::Revolute,
                urdf_rs::JointType::Continuous => JointKind::Continuous,
                urdf_rs::JointType::Prismatic => JointKind::Prismatic,
                urdf_rs::JointType::Fixed => JointKind::Fixed,
                ref other => {
                    return Err(value(
                        element,
                        format!(
                            "type {other:?} is not supported; accepted: revolute, continuous, prismatic, fixed"
                        ),
                    ));
                }
            };
            if !all_finite(&j.origin.xyz.0) || !all_finite(&j.origin.rpy.0) {
                return Err(value(element, "<origin> must hold finite numbers".into()));
            }
            let axis_v = Vector3::from(j.axis.xyz.0);
            let axis = if kind == JointKind::Fixed {
                Vector3::z_axis()
            } else {
                if !all_finite(axis_v.as_slice()) || axis_v.norm() < 1e-9 {
                    return Err(value(
                        element,
                        "<axis xyz> must be a finite, non-zero vector".into(),
                    ));
                }
                Unit::new_normalize(axis_v)
            };
            let lim = &j.limit;
            let limits = match kind {
                JointKind::Continuous => Limits {
                    lower: f64::NEG_INFINITY,
                    upper: f64::INFINITY,
                    velocity: lim.velocity,
                    effort: lim.effort,
                },
                JointKind::Fixed => Limits {
                    lower: 0.0,
                    upper: 0.0,
                    velocity: 0.0,
                    effort: 0.0,
                },
                _ => {
                    if !all_finite(&[lim.lower, lim.upper, lim.velocity, lim.effort]) || lim.lower > lim.upper
                    {
                        return Err(value(
                            element,
                            format!(
                                "<limit> needs finite lower <= upper (got {} .. {}) and finite velocity, effort",
                                lim.lower, lim.upper
                            ),
                        ));
                    }
                    Limits {
                        lower: lim.lower,
                        upper: lim.upper,
                        velocity: lim.velocity,
                        effort: lim.effort,
                    }
                }
            };
            let parent = new_link_index[&urdf_link_index[&j.parent.link]];
            let child = new_link_index[&urdf_link_index[&j.child.link]];
            joints.push(Joint {
                name: j.name.clone(),
                kind,
                parent,
                child,
                parent_from_joint: pose_from_urdf(&j.origin),
                axis,
                limits,
                mimic: None,
                variable: None,
            });
        }
        // Mimic joints: resolve each to a leader that is itself free, detecting cycles.
        let joint_by_name: HashMap<String, usize> = joints
            .iter()
            .enumerate()
            .map(|(i, j)| (j.name.clone(), i))
            .collect();
        let mut direct: Vec<Option<(usize, f64, f64)>> = vec![None; joints.len()];
        for &ji in &joint_order {
            let j = &robot.joints[ji];
            if let Some(m) = &j.mimic {
                let me = new_joint_index[&ji];
                let leader = *joint_by_name.get(&m.joint).ok_or_else(|| {
                    structure(
                        format!("joint '{}' <mimic>", j.name),
                        format!("follows joint '{}', which is not a joint of this robot", m.joint),
                    )
                })?;
                let multiplier = m.multiplier.unwrap_or(1.0);
                let offset = m.offset.unwrap_or(0.0);
                if !multiplier.is_finite() || !offset.is_finite() {
                    return Err(value(
                        format!("joint '{}' <mimic>", j.name),
                        "multiplier and offset must be finite".into(),
                    ));
                }
                if !joints[leader].is_movable() {
                    return Err(structure(
                        format!("joint '{}' <mimic>", j.name),
                        format!("follows joint '{}', which is fixed", m.joint),
                    ));
                }
                direct[me] = Some((leader, multiplier, offset));
            }
        }
        for i in 0..joints.len() {
            if !joints[i].is_movable() || direct[i].is_none() {
                continue;
            }
            let (mut leader, mut mult, mut off) = direct[i].unwrap_or((i, 1.0, 0.0));
            let mut steps = 0;
            while let Some((l2, m2, o2)) = direct[leader] {
                leader = l2;
                off += mult * o2;
                mult *= m2;
                steps += 1;
                if steps > joints.len() {
                    return Err(structure(
                        format!("joint '{}' <mimic>", joints[i].name),
                        "mimic joints follow each other in a cycle".into(),
                    ));
                }
            }
            joints[i].mimic = Some(Mimic {
                leader,
                multiplier: mult,
                offset: off,
            });
        }
        let mut variables = Vec::new();
        for (i, j) in joints.iter_mut().enumerate() {
            if j.is_movable() && j.mimic.is_none() {
                j.variable = Some(variables.len());
                variables.push(i);
            }
        }
        for (i, j) in joints.iter().enumerate() {
            links[j.child].parent_joint = Some(i);
            links[j.parent].child_joints.push(i);
        }
        let link_by_name = links
            .iter()
            .enumerate()
            .map(|(i, l)| (l.name.clone(), i))
            .collect();
        Ok(Self {
            name: robot.name.clone(),
            source: path.to_path_buf(),
            links,
            joints,
            variables,
            link_by_name,
            joint_by_name,
        })
    }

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
