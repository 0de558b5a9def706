//! A joint group of the robot against the world and the rest of the robot.

use nalgebra::Vector3;
use parry3d_f64::query::contact;

use crate::core::{Core, Placed, convex_contact};

use homearm_urdf::geometry::to_parry_pose;
use homearm_urdf::{AllowedCollisionMatrix, Chain, JointKind, Pose, RobotModel};

use crate::world::CollisionWorld;

/// What a link is near.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Other {
    /// An obstacle of the world, by index.
    Obstacle(usize),
    /// Another robot link, by index.
    Link(usize),
}

impl Other {
    /// `world` for an obstacle, `own` for a robot link.
    pub fn pick(self, world: f64, own: f64) -> f64 {
        match self {
            Other::Obstacle(_) => world,
            Other::Link(_) => own,
        }
    }
}

/// A configuration's clearance from the world and from the robot's own links, metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Clearances {
    pub world_m: f64,
    pub self_m: f64,
}

/// The signed distance between one link and an obstacle or another link, base frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinkContact {
    pub link: usize,
    pub other: Other,
    /// Metres; negative when overlapping (the penetration depth).
    pub distance: f64,
    /// Closest point on the link.
    pub point_link: Vector3<f64>,
    /// Closest point on the other shape.
    pub point_other: Vector3<f64>,
    /// Unit normal from the link toward the other shape.
    pub normal: Vector3<f64>,
    /// The checked pair's index (see [`PairBounds`]).
    pub pair: usize,
}

/// Lower bounds on every checked pair's signed distance, carried from one configuration to the
/// next: a step `dq` of the group brings two shapes closer by at most how far it moves their
/// points, `sum_i |dq_i| reach_i` (each joint's step times the largest distance from its axis
/// to a point of the link, from the URDF's link lengths: configuration-free). A query given
/// bounds skips every pair whose bound already reaches what the query needs of it (its
/// horizon, or a caller's `need`), so its answer is the one it would give without them.
#[derive(Debug, Clone)]
pub struct PairBounds {
    lb: Vec<f64>,
    skip: Vec<bool>,
    /// Per pair, the distance below which the caller wants to hear of it (default: any).
    pub need: Vec<f64>,
    link_step: Vec<f64>,
    /// Per pair, GJK's last direction ([`crate::core::convex_contact`]'s warm start).
    warm: Vec<Option<parry3d_f64::math::Vector>>,
}

impl PairBounds {
    /// Forgets every bound (the next query checks every pair).
    pub fn forget(&mut self) {
        self.lb.iter_mut().for_each(|b| *b = f64::NEG_INFINITY);
    }

    /// The pair's lower bound.
    pub fn lower_bound(&self, pair: usize) -> f64 {
        self.lb[pair]
    }

    /// Decides the skips of one query within `horizon`; the pairs it will check get bound +inf,
    /// lowered by what the query finds.
    fn plan(&mut self, horizon: f64) {
        for ((lb, skip), need) in self.lb.iter_mut().zip(&mut self.skip).zip(&self.need) {
            *skip = *lb >= horizon.min(*need);
            if !*skip {
                *lb = f64::INFINITY;
            }
        }
    }

    #[inline]
    fn skips(&self, pair: usize) -> bool {
        self.skip[pair]
    }

    /// The pair is at least `d` away (one of its shapes' results).
    #[inline]
    fn found(&mut self, pair: usize, d: f64) {
        self.lb[pair] = self.lb[pair].min(d);
    }
}

/// A joint moving with a group variable: `value = multiplier * q[dof] + offset`.
#[derive(Debug, Clone, Copy)]
struct Influence {
    joint: usize,
    dof: usize,
    multiplier: f64,
}

/// Scratch space of one thread's queries: the full configuration, the link poses and the
/// collision shapes' poses (`shapes[shape_start[link] + k]`: link's k-th shape), all from
/// [`CollisionChecker::set_configuration`].
#[derive(Debug, Clone)]
pub struct Workspace {
    pub q_full: Vec<f64>,
    pub poses: Vec<Pose>,
    shapes: Vec<Pose>,
    shape_start: Vec<usize>,
}

impl Workspace {
    /// The world pose of `link`'s `k`-th collision shape.
    #[inline]
    fn shape(&self, link: usize, k: usize) -> &Pose {
        &self.shapes[self.shape_start[link] + k]
    }
}

/// Collision queries of one group (a [`Chain`]) with the rest of the robot held still.
///
/// Checked: every link the group moves against every obstacle, and against every link whose
/// pose relative to it the group changes, unless the allowed-collision matrix allows the pair.
/// Pairs that move rigidly together keep their distance and are not checked.
#[derive(Debug, Clone)]
pub struct CollisionChecker {
    pub model: RobotModel,
    pub chain: Chain,
    pub world: CollisionWorld,
    /// Model configuration of the joints outside the group.
    pub q_base: Vec<f64>,
    /// Links with collision shapes that the group moves.
    moving: Vec<usize>,
    /// (moving link, other link) pairs to check.
    self_pairs: Vec<(usize, usize)>,
    influences: Vec<Influence>,
    /// `moved_by[i][link]`: influence `i` moves `link`.
    moved_by: Vec<Vec<bool>>,
    /// `reach[i][link]`: how far a unit step of influence `i` moves a point of `link`'s shapes
    /// at most (0 for links it does not move).
    reach: Vec<Vec<f64>>,
    /// The joints whose child the group moves, in the model's (parent-first) order: all that
    /// forward kinematics recomputes for a new group configuration.
    moved_joints: Vec<usize>,
    /// `cores[link][k]`: the core of the link's k-th shape, if it is a swept one
    /// ([`crate::core`]).
    cores: Vec<Vec<Option<Core>>>,
}

/// The largest distance from `joint`'s axis to a point of `link`'s shapes, for any
/// configuration (`link` below the joint): the link lengths along the chain, prismatic joints
/// at their longest, plus the shapes' extent; per unit of a prismatic joint's travel, 1.
fn reach(model: &RobotModel, joint: usize, link: usize) -> f64 {
    let j = &model.joints[joint];
    if j.kind == homearm_urdf::model::JointKind::Prismatic {
        return 1.0;
    }
    let Ok(path) = model.path(j.child, link) else {
        return f64::INFINITY;
    };
    let chain: f64 = path
        .iter()
        .map(|&k| {
            let jk = &model.joints[k];
            let travel = match jk.kind {
                homearm_urdf::model::JointKind::Prismatic => jk.limits.lower.abs().max(jk.limits.upper.abs()),
                _ => 0.0,
            };
            jk.parent_from_joint.translation.vector.norm() + travel
        })
        .sum();
    let extent = model.links[link]
        .collision
        .iter()
        .map(|s| s.link_from_shape.translation.vector.norm() + s.bounding_radius)
        .fold(0.0, f64::max);
    chain + extent
}

impl CollisionChecker {
    /// Checks for `chain` in `world`, the other joints at `q_base` (model variables).
    pub fn new(
        model: &RobotModel,
        acm: &AllowedCollisionMatrix,
        chain: &Chain,
        world: CollisionWorld,
        q_base: &[f64],
    ) -> Self {
        let mut chain = chain.clone();
        chain.set_held(model, q_base);
        let influences: Vec<Influence> = model
            .joints
            .iter()
            .enumerate()
            .filter(|(_, j)| j.is_movable())
            .filter_map(|(ji, j)| {
                let (leader, multiplier) = j.mimic.map(|m| (m.leader, m.multiplier)).unwrap_or((ji, 1.0));
                let var = model.joints[leader].variable?;
                let dof = chain.model_variables.iter().position(|&v| v == var)?;
                Some(Influence {
                    joint: ji,
                    dof,
                    multiplier,
                })
            })
            .collect();
        let n = model.links.len();
        let moved_by: Vec<Vec<bool>> = influences
            .iter()
            .map(|inf| {
                let child = model.joints[inf.joint].child;
                (0..n)
                    .map(|l| l == child || model.path(child, l).is_ok())
                    .collect()
            })
            .collect();
        let has_shapes = |l: usize| !model.links[l].collision.is_empty();
        let moves = |l: usize| moved_by.iter().any(|m| m[l]);
        let same_motion = |a: usize, b: usize| moved_by.iter().all(|m| m[a] == m[b]);
        let moving: Vec<usize> = (0..n).filter(|&l| has_shapes(l) && moves(l)).collect();
        let mut self_pairs = Vec::new();
        for &a in &moving {
            for b in (0..n).filter(|&b| has_shapes(b)) {
                if acm.is_allowed(a, b) || same_motion(a, b) || (moves(b) && b < a) {
                    continue;
                }
                self_pairs.push((a, b));
            }
        }
        let reach = influences
            .iter()
            .zip(&moved_by)
            .map(|(inf, moved)| {
                (0..n)
                    .map(|l| {
                        if moved[l] {
                            inf.multiplier.abs() * reach(model, inf.joint, l)
                        } else {
                            0.0
                        }
                    })
                    .collect()
            })
            .collect();
        let moved_joints = (0..model.joints.len())
            .filter(|&j| moves(model.joints[j].child))
            .collect();
        let cores = model
            .links
            .iter()
            .map(|l| l.collision.iter().map(|s| Core::of(s.parry.as_ref())).collect())
            .collect();
        Self {
            model: model.clone(),
            chain,
            world,
            q_base: q_base.to_vec(),
            moving,
            self_pairs,
            influences,
            moved_by,
            reach,
            moved_joints,
            cores,
        }
    }

    /// Holds the joints outside the group at `q_base` (model variables) from now on.
    pub fn set_base(&mut self, q_base: &[f64]) {
        self.q_base = q_base.to_vec();
        self.chain.set_held(&self.model, q_base);
    }

    /// Scratch space for one thread, its poses those of the base configuration.
    pub fn workspace(&self) -> Workspace {
        let mut shape_start = vec![0];
        for l in &self.model.links {
            shape_start.push(shape_start.last().copied().unwrap_or(0) + l.collision.len());
        }
        let mut ws = Workspace {
            q_full: self.q_base.clone(),
            poses: vec![Pose::identity(); self.model.links.len()],
            shapes: vec![Pose::identity(); *shape_start.last().unwrap_or(&0)],
            shape_start,
        };
        self.model.forward_kinematics(&ws.q_full, &mut ws.poses);
        for l in 0..self.model.links.len() {
            self.place_shapes(l, &mut ws);
        }
        ws
    }

    fn place_shapes(&self, link: usize, ws: &mut Workspace) {
        for (k, shape) in self.model.links[link].collision.iter().enumerate() {
            ws.shapes[ws.shape_start[link] + k] = ws.poses[link] * shape.link_from_shape;
        }
    }

    /// Link and collision shape poses for group configuration `q`: only what the group moves
    /// is recomputed (the rest keeps the base configuration's, from [`Self::workspace`]).
    pub fn set_configuration(&self, q: &[f64], ws: &mut Workspace) {
        self.chain.scatter(q, &mut ws.q_full);
        for &j in &self.moved_joints {
            let joint = &self.model.joints[j];
            let v = self.model.joint_value(j, &ws.q_full);
            ws.poses[joint.child] = ws.poses[joint.parent] * joint.parent_from_joint * joint.motion(v);
            self.place_shapes(joint.child, ws);
        }
    }

    /// Number of link pairs checked between robot links.
    pub fn self_pair_count(&self) -> usize {
        self.self_pairs.len()
    }

    /// Pairs checked: (moving link, obstacle) pairs first, numbered `moving * obstacles +
    /// obstacle`, then the self pairs.
    pub fn pair_count(&self) -> usize {
        self.moving.len() * self.world.obstacles.len() + self.self_pairs.len()
    }

    /// Bounds for every pair, none known yet.
    pub fn pair_bounds(&self) -> PairBounds {
        let n = self.pair_count();
        PairBounds {
            lb: vec![f64::NEG_INFINITY; n],
            skip: vec![false; n],
            need: vec![f64::INFINITY; n],
            link_step: vec![0.0; self.model.links.len()],
            warm: vec![None; n],
        }
    }

    /// Lowers every bound by how much closer its pair can have come in the group step `dq`
    /// (any path between the two configurations whose joints stay within `|dq|` of the first).
    pub fn advance_bounds(&self, b: &mut PairBounds, dq: &[f64]) {
        b.link_step.iter_mut().for_each(|v| *v = 0.0);
        for (inf, reach) in self.influences.iter().zip(&self.reach) {
            let step = dq[inf.dof].abs();
            if step > 0.0 {
                b.link_step
                    .iter_mut()
                    .zip(reach)
                    .for_each(|(v, r)| *v += step * r);
            }
        }
        let n_obst = self.world.obstacles.len();
        for (ma, &a) in self.moving.iter().enumerate() {
            let step = b.link_step[a];
            b.lb[ma * n_obst..(ma + 1) * n_obst]
                .iter_mut()
                .for_each(|lb| *lb -= step);
        }
        let off = self.moving.len() * n_obst;
        for (p, &(a, o)) in self.self_pairs.iter().enumerate() {
            b.lb[off + p] -= b.link_step[a] + b.link_step[o];
        }
    }

    /// [`CollisionChecker::contacts`] (pairs of the robot's own links within `self_max`, at most
    /// `max_distance`), skipping the pairs `bounds` prove farther than `max_distance` or their
    /// `need`, and tightening the bounds of the others.
    pub fn contacts_bounded(
        &self,
        ws: &Workspace,
        max_distance: f64,
        self_max: f64,
        bounds: &mut PairBounds,
        out: &mut Vec<LinkContact>,
    ) {
        out.clear();
        bounds.plan(max_distance);
        self.visit(ws, max_distance, self_max, Some(bounds), |c| {
            out.push(c);
            max_distance
        });
    }

    /// [`CollisionChecker::clearance`] without early stop, skipping the pairs `bounds` prove
    /// at least `cap` away, and tightening the bounds of the others.
    pub fn clearance_bounded(&self, ws: &Workspace, cap: f64, bounds: &mut PairBounds) -> f64 {
        let mut best = cap;
        bounds.plan(cap);
        self.visit(ws, cap, f64::INFINITY, Some(bounds), |c| {
            best = best.min(c.distance);
            best
        });
        best
    }

    /// Every link-obstacle and link-link pair closer than `max_distance` at the configuration
    /// last set in `ws`, one contact per pair of shapes.
    pub fn contacts(&self, ws: &Workspace, max_distance: f64, out: &mut Vec<LinkContact>) {
        out.clear();
        self.visit(ws, max_distance, f64::INFINITY, None, |c| {
            out.push(c);
            max_distance
        });
    }

    /// Whether every link keeps `world_m` from the world and `self_m` from the robot's other
    /// links at the configuration last set in `ws` (stops at the first pair closer).
    pub fn keeps(&self, ws: &Workspace, world_m: f64, self_m: f64) -> bool {
        let horizon = world_m.max(self_m) + 1e-4;
        let mut kept = true;
        self.visit(ws, horizon, self_m + 1e-4, None, |c| {
            if c.distance < c.other.pick(world_m, self_m) {
                kept = false;
                f64::NEG_INFINITY
            } else {
                horizon
            }
        });
        kept
    }

    /// The smallest signed distance to the world and to the robot's own links (each `cap` if
    /// none is closer) at the configuration last set in `ws`.
    pub fn clearances(&self, ws: &Workspace, cap: f64) -> Clearances {
        let mut c = Clearances {
            world_m: cap,
            self_m: cap,
        };
        self.visit(ws, cap, f64::INFINITY, None, |k| {
            match k.other {
                Other::Obstacle(_) => c.world_m = c.world_m.min(k.distance),
                Other::Link(_) => c.self_m = c.self_m.min(k.distance),
            }
            cap
        });
        c
    }

    /// The smallest signed distance over all checked pairs, or `cap` if none is closer. Stops
    /// early once a distance below `stop_below` is found.
    pub fn clearance(&self, ws: &Workspace, cap: f64, stop_below: f64) -> f64 {
        let mut best = cap;
        self.visit(ws, cap, f64::INFINITY, None, |c| {
            best = best.min(c.distance);
            if best < stop_below {
                f64::NEG_INFINITY
            } else {
                best
            }
        });
        best
    }

    /// Calls `f` with every contact within the current horizon; `f` returns the new horizon
    /// (`-inf` stops the visit). Pairs of the robot's own links are visited within at most
    /// `self_cap` (`f64::INFINITY`: the same horizon).
    ///
    /// With `bounds` (planned for this visit), pairs it skips are not checked, and each checked
    /// pair's bound becomes the smallest of its shapes' distances (or the horizon they were
    /// found beyond).
    fn visit(
        &self,
        ws: &Workspace,
        max_distance: f64,
        self_cap: f64,
        mut bounds: Option<&mut PairBounds>,
        mut f: impl FnMut(LinkContact) -> f64,
    ) {
        let mut horizon = max_distance;
        let n_obst = self.world.obstacles.len();
        for (ma, &a) in self.moving.iter().enumerate() {
            for (ka, sa) in self.model.links[a].collision.iter().enumerate() {
                let pa = *ws.shape(a, ka);
                let ca = pa.translation.vector;
                let mut parry_a = None;
                for (oi, o) in self.world.obstacles.iter().enumerate() {
                    let pair = ma * n_obst + oi;
                    if bounds.as_ref().is_some_and(|b| b.skips(pair)) {
                        continue;
                    }
                    let gap = o.aabb_distance(&ca) - sa.bounding_radius;
                    let found = if gap > horizon {
                        None
                    } else {
                        let pp = *parry_a.get_or_insert_with(|| to_parry_pose(&pa));
                        if o.shape.as_composite_shape().is_some() {
                            mesh_contact(a, oi, &pp, sa.parry.as_ref(), o, horizon)
                        } else {
                            let core = self.cores[a][ka].as_ref();
                            let mut cold = None;
                            let warm = bounds.as_mut().map_or(&mut cold, |b| &mut b.warm[pair]);
                            let link = Placed {
                                pose: &pp,
                                shape: sa.parry.as_ref(),
                                core,
                            };
                            let obstacle = Placed {
                                pose: &o.pose,
                                shape: o.shape.as_ref(),
                                core: None,
                            };
                            convex_contact(link, obstacle, horizon, warm)
                                .map(|c| to_contact(a, Other::Obstacle(oi), &c))
                        }
                    };
                    if let Some(b) = bounds.as_mut() {
                        b.found(pair, found.map_or(gap.max(horizon), |c| c.distance));
                    }
                    if let Some(mut c) = found {
                        c.pair = pair;
                        horizon = f(c);
                        if horizon == f64::NEG_INFINITY {
                            return;
                        }
                    }
                }
            }
        }
        horizon = horizon.min(self_cap);
        let off = self.moving.len() * n_obst;
        for (p, &(a, b)) in self.self_pairs.iter().enumerate() {
            let pair = off + p;
            if bounds.as_ref().is_some_and(|bd| bd.skips(pair)) {
                continue;
            }
            for (ka, sa) in self.model.links[a].collision.iter().enumerate() {
                let pa = ws.shape(a, ka);
                for (kb, sb) in self.model.links[b].collision.iter().enumerate() {
                    let pb = ws.shape(b, kb);
                    // Bounding spheres farther apart than the horizon (squared: no root).
                    let reach = horizon + sa.bounding_radius + sb.bounding_radius;
                    let apart = (pa.translation.vector - pb.translation.vector).norm_squared();
                    let found = if reach < 0.0 || apart > reach * reach {
                        None
                    } else {
                        let mut cold = None;
                        let warm = bounds.as_mut().map_or(&mut cold, |b| &mut b.warm[pair]);
                        let (ppa, ppb) = (to_parry_pose(pa), to_parry_pose(pb));
                        let one = Placed {
                            pose: &ppa,
                            shape: sa.parry.as_ref(),
                            core: self.cores[a][ka].as_ref(),
                        };
                        let other = Placed {
                            pose: &ppb,
                            shape: sb.parry.as_ref(),
                            core: self.cores[b][kb].as_ref(),
                        };
                        convex_contact(one, other, horizon, warm)
                    };
                    if let Some(bd) = bounds.as_mut() {
                        // Beyond the horizon: at least the bounding spheres' gap.
                        let gap = apart.sqrt() - sa.bounding_radius - sb.bounding_radius;
                        bd.found(pair, found.map_or(gap.max(horizon), |c| c.dist));
                    }
                    if let Some(c) = found {
                        let mut c = to_contact(a, Other::Link(b), &c);
                        c.pair = pair;
                        horizon = f(c).min(self_cap);
                        if horizon == f64::NEG_INFINITY {
                            return;
                        }
                    }
                }
            }
        }
    }

    /// Gradient of `c.distance` with respect to the group's joints at the configuration last set
    /// in `ws`, written into `grad` (length: the group's joints).
    pub fn distance_gradient(&self, ws: &Workspace, c: &LinkContact, grad: &mut [f64]) {
        grad.iter_mut().for_each(|g| *g = 0.0);
        // Moving the link's point along the normal closes the gap; moving the other's opens it.
        self.add_point_jacobian_t(ws, c.link, &c.point_link, &(-c.normal), grad);
        if let Other::Link(b) = c.other {
            self.add_point_jacobian_t(ws, b, &c.point_other, &c.normal, grad);
        }
    }

    /// Jacobian of a point (base frame) fixed to `link`, with respect to the group's joints.
    pub fn point_jacobian(
        &self,
        ws: &Workspace,
        link: usize,
        point: &Vector3<f64>,
    ) -> nalgebra::Matrix3xX<f64> {
        let mut j = nalgebra::Matrix3xX::zeros(self.chain.dof());
        for (inf, moved) in self.influences.iter().zip(&self.moved_by) {
            if moved[link] {
                let col = inf.multiplier * self.joint_velocity_at(ws, inf.joint, point);
                let mut c = j.column_mut(inf.dof);
                c += col;
            }
        }
        j
    }

    /// `grad += J(point)^T * direction` for a point fixed to `link`.
    fn add_point_jacobian_t(
        &self,
        ws: &Workspace,
        link: usize,
        point: &Vector3<f64>,
        dir: &Vector3<f64>,
        grad: &mut [f64],
    ) {
        for (inf, moved) in self.influences.iter().zip(&self.moved_by) {
            if moved[link] {
                grad[inf.dof] += inf.multiplier * dir.dot(&self.joint_velocity_at(ws, inf.joint, point));
            }
        }
    }

    /// Velocity of `point` per unit speed of joint `j`.
    fn joint_velocity_at(&self, ws: &Workspace, j: usize, point: &Vector3<f64>) -> Vector3<f64> {
        let joint = &self.model.joints[j];
        let frame = ws.poses[joint.parent] * joint.parent_from_joint;
        let axis = frame.rotation * joint.axis.into_inner();
        match joint.kind {
            JointKind::Prismatic => axis,
            _ => axis.cross(&(point - frame.translation.vector)),
        }
    }
}

/// A link shape against a triangle mesh: the closest triangle by the mesh's tree (best first,
/// so the cost barely grows with the triangle count), and only when the shapes overlap the
/// penetration query, which then meets few triangles.
fn mesh_contact(
    link: usize,
    oi: usize,
    pose: &parry3d_f64::math::Pose,
    shape: &dyn parry3d_f64::shape::Shape,
    o: &crate::world::Obstacle,
    horizon: f64,
) -> Option<LinkContact> {
    use parry3d_f64::query::{ClosestPoints, closest_points};
    let v = |p: parry3d_f64::math::Vector| Vector3::new(p.x, p.y, p.z);
    match closest_points(pose, shape, &o.pose, o.shape.as_ref(), horizon).ok()? {
        ClosestPoints::WithinMargin(p1, p2) => {
            let (a, b) = (v(p1), v(p2));
            let d = (b - a).norm();
            if d > 1e-9 {
                return Some(LinkContact {
                    link,
                    other: Other::Obstacle(oi),
                    distance: d,
                    point_link: a,
                    point_other: b,
                    normal: (b - a) / d,
                    pair: 0,
                });
            }
            contact(pose, shape, &o.pose, o.shape.as_ref(), 0.0)
                .ok()
                .flatten()
                .map(|c| to_contact(link, Other::Obstacle(oi), &c))
        }
        ClosestPoints::Intersecting => contact(pose, shape, &o.pose, o.shape.as_ref(), 0.0)
            .ok()
            .flatten()
            .map(|c| to_contact(link, Other::Obstacle(oi), &c)),
        ClosestPoints::Disjoint => None,
    }
}

fn to_contact(link: usize, other: Other, c: &parry3d_f64::query::Contact) -> LinkContact {
    let v = |p: parry3d_f64::math::Vector| Vector3::new(p.x, p.y, p.z);
    LinkContact {
        link,
        other,
        distance: c.dist,
        point_link: v(c.point1),
        point_other: v(c.point2),
        normal: v(c.normal1),
        pair: 0,
    }
}

#[cfg(test)]
mod tests {
    use std::path::{Path, PathBuf};

    use approx::assert_relative_eq;
    use nalgebra::Isometry3;

    use super::*;
    use homearm_urdf::{AcmOptions, Robot};

    fn robot() -> Robot {
        let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../config/robot.toml");
        Robot::from_settings(&dir).unwrap()
    }

    /// The right arm's natural configuration and where its tool is there.
    fn natural_tool(r: &Robot) -> (Vec<f64>, Vector3<f64>) {
        let q = r.named_config("right_arm", "natural").unwrap().to_vec();
        let probe = checker(CollisionWorld::default());
        let mut ws = probe.workspace();
        probe.set_configuration(&q, &mut ws);
        let tool = ws.poses[r.model.link_index("right_tool_link").unwrap()]
            .translation
            .vector;
        (q, tool)
    }

    fn checker(world: CollisionWorld) -> CollisionChecker {
        let r = robot();
        let cache = std::env::temp_dir().join("homearm-collision-test-cache");
        let acm =
            AllowedCollisionMatrix::load_or_compute(&r.model, &AcmOptions::default(), Path::new(&cache))
                .unwrap();
        let chain = r.group("right_arm").unwrap();
        CollisionChecker::new(&r.model, &acm, chain, world, &vec![0.0; r.model.dof()])
    }

    /// Along a random walk near obstacles, the bounded queries answer as the plain ones, and
    /// every pair's bound stays at or below its true distance, while many pairs are skipped.
    #[test]
    fn bounded_queries_agree_with_the_plain_ones_and_bounds_hold() {
        let r = robot();
        let (mut q, tool) = natural_tool(&r);
        let mut world = CollisionWorld::default();
        world.add_box(
            "near".into(),
            &Isometry3::translation(tool.x + 0.12, tool.y, tool.z),
            Vector3::new(0.05, 0.3, 0.3),
        );
        world.add_box(
            "table".into(),
            &Isometry3::translation(0.7, 0.0, tool.z - 0.25),
            Vector3::new(0.6, 1.2, 0.04),
        );
        let ch = checker(world);
        let mut ws = ch.workspace();
        let mut bounds = ch.pair_bounds();
        let (mut plain, mut bounded, mut all) = (Vec::new(), Vec::new(), Vec::new());
        let mut seed = 12345u64;
        let mut uniform = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        };
        let (mut skipped, mut running_min) = (0, 1.0f64);
        for step in 0..400 {
            let dq: Vec<f64> = (0..7).map(|_| 0.03 * uniform()).collect();
            if step > 0 {
                let limits = &ch.chain.limits;
                for k in 0..7 {
                    q[k] = (q[k] + dq[k]).clamp(limits[k].lower, limits[k].upper);
                }
                // The clamped step is smaller than dq: the bound stays valid.
                ch.advance_bounds(&mut bounds, &dq);
            }
            ch.set_configuration(&q, &mut ws);
            ch.contacts(&ws, 0.12, &mut plain);
            ch.contacts_bounded(&ws, 0.12, f64::INFINITY, &mut bounds, &mut bounded);
            skipped += bounds.skip.iter().filter(|s| **s).count();
            // The same pairs and distances; GJK warm-started from the pair's last direction
            // (bounded queries) ends a rounding error apart from a cold start.
            let key = |v: &mut Vec<LinkContact>| {
                let mut k: Vec<(usize, i64)> = v
                    .iter()
                    .map(|c| (c.pair, (c.distance * 1e11).round() as i64))
                    .collect();
                k.sort_unstable();
                k
            };
            assert_eq!(key(&mut plain), key(&mut bounded), "step {step}");
            ch.contacts(&ws, 100.0, &mut all);
            for c in &all {
                assert!(
                    c.distance >= bounds.lower_bound(c.pair) - 1e-12,
                    "step {step}: pair {}",
                    c.pair
                );
            }
            let exact = ch.clearance(&ws, running_min, f64::NEG_INFINITY);
            let found = ch.clearance_bounded(&ws, running_min, &mut bounds);
            assert!((found - exact).abs() < 1e-11, "step {step}: {found} vs {exact}");
            running_min = running_min.min(exact).max(0.05);
        }
        assert!(skipped > 400 * ch.pair_count() / 4, "{skipped} skips");
    }

    /// The distance gradient matches finite differences of the distance.
    #[test]
    fn gradient_matches_finite_differences() {
        let r = robot();
        let q = r.named_config("right_arm", "natural").unwrap().to_vec();
        let mut world = CollisionWorld::default();
        // A box in front of the hand, so the closest pair is hand-obstacle.
        let mut ws0 = checker(CollisionWorld::default()).workspace();
        let c0 = checker(CollisionWorld::default());
        c0.set_configuration(&q, &mut ws0);
        let tool = ws0.poses[r.model.link_index("right_tool_link").unwrap()]
            .translation
            .vector;
        world.add_box(
            "b".into(),
            &Isometry3::translation(tool.x + 0.15, tool.y, tool.z),
            Vector3::new(0.05, 0.2, 0.2),
        );
        let ch = checker(world);
        let mut ws = ch.workspace();
        ch.set_configuration(&q, &mut ws);
        let mut cs = Vec::new();
        ch.contacts(&ws, 0.5, &mut cs);
        let c = *cs
            .iter()
            .filter(|c| matches!(c.other, Other::Obstacle(_)))
            .min_by(|a, b| a.distance.total_cmp(&b.distance))
            .unwrap();
        let mut grad = vec![0.0; 7];
        ch.distance_gradient(&ws, &c, &mut grad);
        const H: f64 = 1e-6;
        // Finite differences of the same link-obstacle pair's distance.
        let dist = |q: &[f64]| {
            let mut w = ch.workspace();
            ch.set_configuration(q, &mut w);
            let mut v = Vec::new();
            ch.contacts(&w, 0.5, &mut v);
            v.iter()
                .filter(|x| x.link == c.link && x.other == c.other)
                .map(|x| x.distance)
                .fold(f64::INFINITY, f64::min)
        };
        for k in 0..7 {
            let mut qp = q.clone();
            qp[k] += H;
            let mut qm = q.clone();
            qm[k] -= H;
            let fd = (dist(&qp) - dist(&qm)) / (2.0 * H);
            assert_relative_eq!(grad[k], fd, epsilon = 1e-4);
        }
    }

    /// Clearance is negative inside an obstacle, positive away from it, and agrees with contacts.
    #[test]
    fn clearance_signs() {
        let r = robot();
        let (q, tool) = natural_tool(&r);
        let mut ws = checker(CollisionWorld::default()).workspace();
        let mut inside = CollisionWorld::default();
        inside.add_box(
            "b".into(),
            &Isometry3::translation(tool.x, tool.y, tool.z),
            Vector3::new(0.05, 0.05, 0.05),
        );
        let ch = checker(inside);
        ch.set_configuration(&q, &mut ws);
        assert!(ch.clearance(&ws, 1.0, f64::NEG_INFINITY) < 0.0);
        let mut far = CollisionWorld::default();
        far.add_box(
            "b".into(),
            &Isometry3::translation(3.0, 3.0, 3.0),
            Vector3::new(0.05, 0.05, 0.05),
        );
        let ch = checker(far);
        ch.set_configuration(&q, &mut ws);
        let c = ch.clearance(&ws, 1.0, f64::NEG_INFINITY);
        assert!(c > 0.0, "{c}");
        let mut cs = Vec::new();
        ch.contacts(&ws, 1.0, &mut cs);
        assert_eq!(cs.iter().map(|c| c.distance).fold(1.0, f64::min), c);
    }

    /// The world's and the robot's own clearances, each the smallest of its kind of contact;
    /// `keeps` holds exactly when both requirements are met.
    #[test]
    fn clearances_split_by_kind_and_keeps_agrees() {
        let r = robot();
        let q = r.named_config("right_arm", "natural").unwrap().to_vec();
        let mut w = CollisionWorld::default();
        w.add_box(
            "b".into(),
            &Isometry3::translation(0.6, -0.2, 0.8),
            Vector3::new(0.2, 0.2, 0.05),
        );
        let ch = checker(w);
        let mut ws = ch.workspace();
        ch.set_configuration(&q, &mut ws);
        let c = ch.clearances(&ws, 1.0);
        let mut cs = Vec::new();
        ch.contacts(&ws, 1.0, &mut cs);
        let of = |world: bool| {
            cs.iter()
                .filter(|k| matches!(k.other, Other::Obstacle(_)) == world)
                .map(|k| k.distance)
                .fold(1.0, f64::min)
        };
        assert_eq!((c.world_m, c.self_m), (of(true), of(false)));
        assert!(c.world_m < 1.0 && c.self_m < 1.0, "{c:?}");
        assert_eq!(ch.clearance(&ws, 1.0, f64::NEG_INFINITY), c.world_m.min(c.self_m));
        assert!(ch.keeps(&ws, c.world_m, c.self_m));
        assert!(!ch.keeps(&ws, c.world_m + 1e-3, 0.0));
        assert!(!ch.keeps(&ws, 0.0, c.self_m + 1e-3));
    }
}
