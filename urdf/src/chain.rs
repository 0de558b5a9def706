//! Serial chains: fast forward kinematics and Jacobians for one base-to-tip path of the tree.

use nalgebra::{Matrix6xX, Rotation3, Vector3};

use crate::Pose;
use crate::error::ModelError;
use crate::model::{JointKind, Limits, RobotModel};

#[derive(Debug, Clone, Copy, PartialEq)]
enum Motion {
    /// Rotation about a coordinate axis (0 = x, 1 = y, 2 = z) with a sign: the common URDF case,
    /// composed with two columns of work instead of a full matrix product.
    RevoluteAxis {
        axis: usize,
        sign: f64,
    },
    Revolute,
    Prismatic,
}

/// Where a moving joint of the chain takes its value from.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Source {
    /// `multiplier * q_chain[dof] + offset`.
    Dof {
        dof: usize,
        multiplier: f64,
        offset: f64,
    },
    /// A joint on the path that is not a chain variable, held at a value (see `set_held`).
    Held { joint: usize },
}

#[derive(Debug, Clone)]
struct Segment {
    /// Previous segment's moving frame to this joint's frame, fixed joints merged in.
    before: Pose,
    motion: Motion,
    axis: Vector3<f64>,
    source: Source,
    /// The link this joint moves.
    link: usize,
}

/// A serial chain from `base` to `tip`, whose variables are chosen joints on the path.
///
/// Joints on the path that are not variables (the waist for an arm group rooted at the base, say)
/// are held at values set by [`Chain::set_held`], zero by default. Poses are in the base link frame.
#[derive(Debug, Clone)]
pub struct Chain {
    pub base: usize,
    pub tip: usize,
    /// Joint names of the variables, base to tip.
    pub joint_names: Vec<String>,
    /// Joint index of each variable.
    pub joints: Vec<usize>,
    /// Model variable index of each chain variable.
    pub model_variables: Vec<usize>,
    pub limits: Vec<Limits>,
    segments: Vec<Segment>,
    held: Vec<f64>,
    /// Fixed transform from the last moving frame to the tip link.
    tail: Pose,
}

/// Scratch space of [`Chain::fk_jacobian`], reused across calls to avoid allocation.
#[derive(Debug, Clone)]
pub struct ChainState {
    /// Pose of each moving link (one per moving joint on the path), base frame.
    pub link_poses: Vec<Pose>,
    /// Tip pose in the base frame.
    pub tip_pose: Pose,
    /// Geometric Jacobian (rows: linear velocity, then angular velocity) of the tip point.
    pub jacobian: Matrix6xX<f64>,
    axes: Vec<Vector3<f64>>,
    origins: Vec<Vector3<f64>>,
}

impl Chain {
    /// The chain from `base` to `tip` whose variables are all free joints on the path.
    pub fn new(model: &RobotModel, base: &str, tip: &str) -> Result<Self, ModelError> {
        let b = model.require_link(base)?;
        let t = model.require_link(tip)?;
        let path = model.path(b, t)?;
        let names: Vec<String> = path
            .iter()
            .filter(|&&j| model.joints[j].variable.is_some())
            .map(|&j| model.joints[j].name.clone())
            .collect();
        Self::with_joints(model, base, tip, &names)
    }

    /// The chain from `base` to `tip` whose variables are the named joints, in path order.
    pub fn with_joints(
        model: &RobotModel,
        base: &str,
        tip: &str,
        joint_names: &[String],
    ) -> Result<Self, ModelError> {
        let b = model.require_link(base)?;
        let t = model.require_link(tip)?;
        let path = model.path(b, t)?;
        let mut joints = Vec::new();
        for name in joint_names {
            let j = model.require_joint(name)?;
            if !path.contains(&j) {
                return Err(ModelError::lookup(format!(
                    "joint '{name}' is not on the path from link '{base}' to link '{tip}'"
                )));
            }
            if model.joints[j].variable.is_none() {
                return Err(ModelError::lookup(format!(
                    "joint '{name}' is fixed or a mimic joint and cannot be a chain variable"
                )));
            }
            joints.push(j);
        }
        let mut sorted = joints.clone();
        sorted.sort_by_key(|j| path.iter().position(|p| p == j));
        if sorted != joints {
            return Err(ModelError::lookup(format!(
                "joints {joint_names:?} are not in base-to-tip order along the chain '{base}' -> '{tip}'"
            )));
        }
        let mut segments = Vec::new();
        let mut pending = Pose::identity();
        for &j in &path {
            let joint = &model.joints[j];
            let before = pending * joint.parent_from_joint;
            if !joint.is_movable() {
                pending = before;
                continue;
            }
            let leader = joint.mimic.map(|m| m.leader).unwrap_or(j);
            let (multiplier, offset) = joint
                .mimic
                .map(|m| (m.multiplier, m.offset))
                .unwrap_or((1.0, 0.0));
            let source = match joints.iter().position(|&x| x == leader) {
                Some(dof) => Source::Dof {
                    dof,
                    multiplier,
                    offset,
                },
                None => Source::Held { joint: j },
            };
            let a = joint.axis.into_inner();
            let aligned = (0..3).find(|&k| (a[k].abs() - 1.0).abs() < 1e-12);
            segments.push(Segment {
                before,
                motion: match (joint.kind, aligned) {
                    (JointKind::Prismatic, _) => Motion::Prismatic,
                    (_, Some(k)) => Motion::RevoluteAxis {
                        axis: k,
                        sign: a[k].signum(),
                    },
                    _ => Motion::Revolute,
                },
                axis: joint.axis.into_inner(),
                source,
                link: joint.child,
            });
            pending = Pose::identity();
        }
        Ok(Self {
            base: b,
            tip: t,
            joint_names: joint_names.to_vec(),
            model_variables: joints
                .iter()
                .map(|&j| model.joints[j].variable.unwrap_or(0))
                .collect(),
            limits: joints.iter().map(|&j| model.joints[j].limits).collect(),
            joints,
            held: vec![0.0; model.joints.len()],
            segments,
            tail: pending,
        })
    }

    /// Number of chain variables.
    pub fn dof(&self) -> usize {
        self.joints.len()
    }

    /// Number of moving links along the chain (one per moving joint on the path).
    pub fn moving_links(&self) -> usize {
        self.segments.len()
    }

    /// Link index of each moving link, base to tip.
    pub fn link_indices(&self) -> Vec<usize> {
        self.segments.iter().map(|s| s.link).collect()
    }

    /// Takes the values of held (non-variable) joints on the path from a full model configuration.
    pub fn set_held(&mut self, model: &RobotModel, q_model: &[f64]) {
        for (j, h) in self.held.iter_mut().enumerate() {
            *h = model.joint_value(j, q_model);
        }
    }

    /// Writes the chain variables of `q_chain` into a full model configuration.
    pub fn scatter(&self, q_chain: &[f64], q_model: &mut [f64]) {
        for (i, &v) in self.model_variables.iter().enumerate() {
            q_model[v] = q_chain[i];
        }
    }

    /// Reads the chain variables out of a full model configuration.
    pub fn gather(&self, q_model: &[f64]) -> Vec<f64> {
        self.model_variables.iter().map(|&v| q_model[v]).collect()
    }

    #[inline]
    fn value(&self, s: &Segment, q: &[f64]) -> f64 {
        match s.source {
            Source::Dof {
                dof,
                multiplier,
                offset,
            } => multiplier * q[dof] + offset,
            Source::Held { joint } => self.held[joint],
        }
    }

    /// `frame * motion(v)`, specialised for coordinate axes.
    #[inline]
    fn compose(frame: &Pose, s: &Segment, v: f64) -> Pose {
        match s.motion {
            Motion::RevoluteAxis { axis, sign } => {
                let (sn, c) = (sign * v).sin_cos();
                let (i, j) = match axis {
                    0 => (1, 2),
                    1 => (2, 0),
                    _ => (0, 1),
                };
                let m = frame.rotation.matrix();
                let mut r = *m;
                let ci = m.column(i);
                let cj = m.column(j);
                r.set_column(i, &(ci * c + cj * sn));
                r.set_column(j, &(cj * c - ci * sn));
                Pose::from_parts(frame.translation, Rotation3::from_matrix_unchecked(r))
            }
            _ => frame * Self::motion(s, v),
        }
    }

    #[inline]
    fn motion(s: &Segment, v: f64) -> Pose {
        match s.motion {
            Motion::RevoluteAxis { .. } | Motion::Revolute => {
                let (sn, c) = v.sin_cos();
                let a = s.axis;
                let t = 1.0 - c;
                let m = nalgebra::Matrix3::new(
                    t * a.x * a.x + c,
                    t * a.x * a.y - sn * a.z,
                    t * a.x * a.z + sn * a.y,
                    t * a.x * a.y + sn * a.z,
                    t * a.y * a.y + c,
                    t * a.y * a.z - sn * a.x,
                    t * a.x * a.z - sn * a.y,
                    t * a.y * a.z + sn * a.x,
                    t * a.z * a.z + c,
                );
                Pose::from_parts(
                    nalgebra::Translation3::identity(),
                    Rotation3::from_matrix_unchecked(m),
                )
            }
            Motion::Prismatic => Pose::from_parts((s.axis * v).into(), Rotation3::identity()),
        }
    }

    /// The tip pose in the base frame.
    pub fn fk(&self, q: &[f64]) -> Pose {
        assert_eq!(q.len(), self.dof(), "chain configuration length");
        let mut pose = Pose::identity();
        for s in &self.segments {
            pose = Self::compose(&(pose * s.before), s, self.value(s, q));
        }
        pose * self.tail
    }

    /// A scratch state sized for this chain.
    pub fn state(&self) -> ChainState {
        ChainState {
            link_poses: vec![Pose::identity(); self.segments.len()],
            tip_pose: Pose::identity(),
            jacobian: Matrix6xX::zeros(self.dof()),
            axes: vec![Vector3::zeros(); self.segments.len()],
            origins: vec![Vector3::zeros(); self.segments.len()],
        }
    }

    /// Poses of every moving link and the tip, plus the tip Jacobian of `point_in_tip`.
    pub fn fk_jacobian(&self, q: &[f64], point_in_tip: &Vector3<f64>, st: &mut ChainState) {
        assert_eq!(q.len(), self.dof(), "chain configuration length");
        let mut pose = Pose::identity();
        for (i, s) in self.segments.iter().enumerate() {
            let joint_frame = pose * s.before;
            st.axes[i] = joint_frame.rotation * s.axis;
            st.origins[i] = joint_frame.translation.vector;
            pose = Self::compose(&joint_frame, s, self.value(s, q));
            st.link_poses[i] = pose;
        }
        st.tip_pose = pose * self.tail;
        let p = st.tip_pose * nalgebra::Point3::from(*point_in_tip);
        self.fill_jacobian(&p.coords, self.segments.len(), st);
    }

    /// Jacobian of a point (base frame) rigidly attached to moving link `upto - 1`, from a state
    /// filled by [`fk_jacobian`](Self::fk_jacobian). Only joints before that link contribute.
    pub fn fill_jacobian(&self, point: &Vector3<f64>, upto: usize, st: &mut ChainState) {
        st.jacobian.fill(0.0);
        for (i, s) in self.segments.iter().enumerate().take(upto) {
            if let Source::Dof { dof, multiplier, .. } = s.source {
                let a = st.axes[i];
                let (lin, ang) = match s.motion {
                    Motion::Prismatic => (a, Vector3::zeros()),
                    _ => (a.cross(&(point - st.origins[i])), a),
                };
                let mut col = st.jacobian.column_mut(dof);
                col[0] += multiplier * lin.x;
                col[1] += multiplier * lin.y;
                col[2] += multiplier * lin.z;
                col[3] += multiplier * ang.x;
                col[4] += multiplier * ang.y;
                col[5] += multiplier * ang.z;
            }
        }
    }
}
