//! Rigid-body physics of the sim's world, on rapier3d-f64 (built on parry, our collision
//! library): the scene's objects are dynamic bodies (mass from size and a density per label),
//! its tables, shelves and walls and the floor fixed, the robot's links kinematic bodies that
//! follow the simulated joint positions every millisecond (fingers included). An object in a
//! hand's grip follows the hand as a kinematic body until it is released or slips.
//!
//! Contacts of a robot link with fixed geometry, and with its own body where the
//! allowed-collision matrix does not allow it, are reported as [`LinkContact`]s for the sim to
//! raise collision faults. No IPC, no clock: [`Physics::step`] advances one millisecond.

use std::collections::BTreeMap;

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rapier3d_f64::prelude::*;

use homearm_scene::{PlacedObject, Scene};
use homearm_urdf::geometry::{isometry_to_parry, to_parry_pose};
use homearm_urdf::{AllowedCollisionMatrix, Pose as LinkPose, RobotModel};

/// The physics settings (`[sim]` of config/sim.toml), each with its default.
#[derive(Debug, Clone, PartialEq)]
pub struct PhysicsParams {
    /// Density of an object by its label, kg/m^3 (its mass: density times its volume).
    pub density_kg_m3: BTreeMap<String, f64>,
    /// Density of labels not listed, kg/m^3.
    pub default_density_kg_m3: f64,
    /// Friction coefficient of every contact (rapier averages the two colliders').
    pub friction: f64,
    pub restitution: f64,
    /// Normal force each of the thumb and the opposing finger press a held object with, N.
    pub grip_force_n: f64,
    /// A robot link this deep in fixed geometry raises a collision fault, m.
    pub fault_depth_m: f64,
    /// A robot link this deep in another of its own links raises a collision fault, m.
    pub self_fault_depth_m: f64,
}

impl Default for PhysicsParams {
    fn default() -> Self {
        let density = [
            ("bottle", 500.0),
            ("can", 900.0),
            ("cup", 300.0),
            ("jar", 700.0),
            ("glass", 400.0),
            ("cereal_box", 150.0),
            ("tea_box", 200.0),
        ];
        Self {
            density_kg_m3: density.iter().map(|(l, d)| (l.to_string(), *d)).collect(),
            default_density_kg_m3: 400.0,
            friction: 0.7,
            restitution: 0.1,
            grip_force_n: 15.0,
            fault_depth_m: 0.001,
            self_fault_depth_m: 0.003,
        }
    }
}

impl PhysicsParams {
    /// An object's density by its label.
    pub fn density(&self, label: &str) -> f64 {
        self.density_kg_m3
            .get(label)
            .copied()
            .unwrap_or(self.default_density_kg_m3)
    }
}

/// What a collider belongs to, kept in its `user_data`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Body {
    /// A robot link (model link index).
    Link(usize),
    /// An object (index into the sim's object list).
    Object(usize),
    /// A static box of the scene (index into `Scene::boxes`).
    Fixed(usize),
    Floor,
}

impl Body {
    fn encode(self) -> u128 {
        let (kind, i) = match self {
            Body::Link(i) => (1u128, i),
            Body::Object(i) => (2, i),
            Body::Fixed(i) => (3, i),
            Body::Floor => (4, 0),
        };
        (kind << 64) | i as u128
    }

    fn decode(d: u128) -> Option<Self> {
        let i = (d & u64::MAX as u128) as usize;
        match d >> 64 {
            1 => Some(Body::Link(i)),
            2 => Some(Body::Object(i)),
            3 => Some(Body::Fixed(i)),
            4 => Some(Body::Floor),
            _ => None,
        }
    }
}

/// A robot link in contact with fixed geometry or with another link of the robot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinkContact {
    pub link: usize,
    /// Fixed geometry, the floor, or another link.
    pub other: Body,
    /// Penetration depth, m (positive).
    pub depth_m: f64,
    /// The link's momentum into the contact (its mass times its approach speed along the
    /// contact normal), N s: kinematic bodies are not stopped by the solver, so this is the
    /// impulse the contact would have to take to stop the link.
    pub impulse_ns: f64,
}

/// Which pairs the solver and the contact report see (rapier's pair filter).
struct Hooks {
    acm: Option<AllowedCollisionMatrix>,
    /// Per object: the hand link it is held by (its contacts with that hand are not solved).
    held_by: Vec<Option<usize>>,
    /// Per link: the hand link it belongs to (fingers, palm), if any.
    hand_of: Vec<Option<usize>>,
}

impl Hooks {
    /// Whether links `x` and `y` may touch: the matrix says so, or both are of one hand (the
    /// fingers fold into the palm as the hand closes on nothing; the matrix is sampled over
    /// the arms, the fingers open).
    fn allowed(&self, x: usize, y: usize) -> bool {
        let same_hand = self.hand_of[x].is_some() && self.hand_of[x] == self.hand_of[y];
        same_hand || self.acm.as_ref().is_none_or(|acm| acm.is_allowed(x, y))
    }
}

impl PhysicsHooks for Hooks {
    fn filter_contact_pair(&self, c: &PairFilterContext) -> Option<SolverFlags> {
        let a = Body::decode(c.colliders[c.collider1].user_data)?;
        let b = Body::decode(c.colliders[c.collider2].user_data)?;
        match (a, b) {
            (Body::Link(x), Body::Link(y)) => (!self.allowed(x, y)).then_some(SolverFlags::empty()),
            (Body::Link(l), Body::Object(o)) | (Body::Object(o), Body::Link(l)) => {
                let held = self.held_by.get(o).copied().flatten();
                match held {
                    Some(hand) if self.hand_of.get(l).copied().flatten() == Some(hand) => None,
                    _ => Some(SolverFlags::COMPUTE_RIGID_IMPULSES),
                }
            }
            (Body::Link(_), _) | (_, Body::Link(_)) => Some(SolverFlags::empty()),
            _ => Some(SolverFlags::COMPUTE_RIGID_IMPULSES),
        }
    }
}

/// The physics world of one sim.
pub struct Physics {
    world: PhysicsWorld,
    pub params: PhysicsParams,
    /// Each object's body, by index of the sim's objects.
    objects: Vec<RigidBodyHandle>,
    /// Kinematic bodies of the links that move with the joints: (link index, body).
    links: Vec<(usize, RigidBodyHandle)>,
    /// Link masses, kg, by link index.
    link_mass: Vec<f64>,
    hooks: Hooks,
}

/// Half the floor slab's thickness (it is 20 times as wide), m.
const FLOOR_HALF_M: f64 = 0.5;

/// The speed at which the solver pushes penetrating bodies apart, at most, m/s.
const MAX_CORRECTIVE_M_S: f64 = 0.5;

/// How far apart two colliders get contacts before they touch, m (rapier's default, 2 cm, is
/// set for 60 Hz steps: at 1 kHz a body moves 2 mm in a step only at 2 m/s). A third off the
/// step's cost (`homearm bench sim`).
const PREDICTION_M: f64 = 0.002;

/// Gravity in the base frame (z up).
const GRAVITY: Vector3<f64> = Vector3::new(0.0, 0.0, -9.81);

fn to_iso(p: &rapier3d_f64::math::Pose) -> Isometry3<f64> {
    let (t, q) = (p.translation, p.rotation);
    Isometry3::from_parts(
        Translation3::new(t.x, t.y, t.z),
        UnitQuaternion::new_normalize(nalgebra::Quaternion::new(q.w, q.x, q.y, q.z)),
    )
}

fn vec(v: &Vector3<f64>) -> Vector {
    Vector::new(v.x, v.y, v.z)
}

impl Physics {
    /// The world of `scene` with its objects at `objects`' poses and the robot's links at
    /// `poses`. `acm` (when given) says which of the robot's own link pairs may touch; without
    /// it self-contacts are not reported.
    pub fn new(
        model: &RobotModel,
        poses: &[LinkPose],
        scene: &Scene,
        objects: &[PlacedObject],
        params: PhysicsParams,
        acm: Option<AllowedCollisionMatrix>,
        hand_links: [usize; 2],
    ) -> Self {
        let mut world = PhysicsWorld::new();
        world.gravity = vec(&GRAVITY);
        world.integration_parameters.dt = 1e-3;
        // Penetration is pushed out at most this fast, m/s (rapier's default, 3 m/s, shoots an
        // object squeezed between a finger and the table across the room).
        world.integration_parameters.normalized_max_corrective_velocity = MAX_CORRECTIVE_M_S;
        world.integration_parameters.normalized_prediction_distance = PREDICTION_M;
        let fixed = |b: Body, shape: SharedShape| {
            ColliderBuilder::new(shape)
                .user_data(b.encode())
                .friction(params.friction)
                .restitution(params.restitution)
        };
        for (i, (_, b)) in scene.boxes.iter().enumerate() {
            let h = b.half_extents;
            let c = fixed(Body::Fixed(i), SharedShape::cuboid(h.x, h.y, h.z))
                .position(isometry_to_parry(&b.base_from_box));
            world.colliders.insert(c);
        }
        // The floor: the scene frame's z = 0, as a slab (a cylinder on a halfspace never comes to
        // rest in rapier: it wobbles on a one-point manifold).
        let floor_pose = scene.world_from_base.inverse() * Isometry3::translation(0.0, 0.0, -FLOOR_HALF_M);
        let wide = FLOOR_HALF_M * 20.0;
        let floor = fixed(Body::Floor, SharedShape::cuboid(wide, wide, FLOOR_HALF_M))
            .position(isometry_to_parry(&floor_pose));
        world.colliders.insert(floor);
        let mut objects_h = Vec::new();
        for (i, o) in objects.iter().enumerate() {
            let (shape, local) = crate::world::object_collider(o);
            let density = params.density(&o.label);
            let body = RigidBodyBuilder::dynamic()
                .pose(isometry_to_parry(&o.base_from_object))
                .can_sleep(true);
            let c = ColliderBuilder::new(shape)
                .position(isometry_to_parry(&local))
                .density(density)
                .friction(params.friction)
                .restitution(params.restitution)
                .user_data(Body::Object(i).encode());
            objects_h.push(world.insert(body, c).0);
        }
        let moving = moving_links(model);
        let mut links = Vec::new();
        let kinds = ActiveCollisionTypes::default()
            | ActiveCollisionTypes::KINEMATIC_FIXED
            | ActiveCollisionTypes::KINEMATIC_KINEMATIC;
        for (l, link) in model.links.iter().enumerate() {
            if link.collision.is_empty() {
                continue;
            }
            let body = if moving[l] {
                RigidBodyBuilder::kinematic_position_based()
            } else {
                RigidBodyBuilder::fixed()
            }
            .pose(to_parry_pose(&poses[l]));
            let h = world.bodies.insert(body);
            for s in &link.collision {
                let c = ColliderBuilder::new(s.parry.clone())
                    .position(to_parry_pose(&s.link_from_shape))
                    .friction(params.friction)
                    .restitution(params.restitution)
                    .active_collision_types(kinds)
                    .active_hooks(ActiveHooks::FILTER_CONTACT_PAIRS)
                    .density(0.0)
                    .user_data(Body::Link(l).encode());
                world.colliders.insert_with_parent(c, h, &mut world.bodies);
            }
            if moving[l] {
                links.push((l, h));
            }
        }
        let hand_of = (0..model.links.len())
            .map(|l| {
                hand_links
                    .iter()
                    .copied()
                    .find(|&h| l == h || model.path(h, l).is_ok())
            })
            .collect();
        let link_mass = model.links.iter().map(|l| l.mass).collect();
        Self {
            world,
            params,
            objects: objects_h,
            links,
            link_mass,
            hooks: Hooks {
                acm,
                held_by: vec![None; objects.len()],
                hand_of,
            },
        }
    }

    /// An object's mass, kg.
    pub fn mass(&self, object: usize) -> f64 {
        self.world.bodies[self.objects[object]].mass()
    }

    /// Moves the robot's links to `poses` over the next step (kinematic targets).
    pub fn drive_links(&mut self, poses: &[LinkPose]) {
        for &(l, h) in &self.links {
            drive(&mut self.world.bodies[h], to_parry_pose(&poses[l]));
        }
    }

    /// Holds object `object` in the hand `hand_link` (it follows kinematic targets from now).
    pub fn grip(&mut self, object: usize, hand_link: usize) {
        self.hooks.held_by[object] = Some(hand_link);
        let b = &mut self.world.bodies[self.objects[object]];
        b.set_body_type(RigidBodyType::KinematicPositionBased, true);
    }

    /// Lets a held object go: a dynamic body again, moving with `velocity` (the hand's), m/s.
    pub fn release(&mut self, object: usize, velocity: &Vector3<f64>) {
        self.hooks.held_by[object] = None;
        let b = &mut self.world.bodies[self.objects[object]];
        b.set_body_type(RigidBodyType::Dynamic, true);
        b.set_linvel(vec(velocity), true);
        b.set_angvel(Vector::ZERO, true);
    }

    /// The next pose of a held object.
    pub fn carry(&mut self, object: usize, pose: &Isometry3<f64>) {
        drive(
            &mut self.world.bodies[self.objects[object]],
            isometry_to_parry(pose),
        );
    }

    /// The settings and the allowed-collision matrix it was built with.
    pub fn into_parts(self) -> (PhysicsParams, Option<AllowedCollisionMatrix>) {
        (self.params, self.hooks.acm)
    }

    /// Advances one millisecond; writes the objects' new poses into `objects` and lists the
    /// robot links' contacts with fixed geometry and with the robot itself deeper than the
    /// fault depth.
    pub fn step(&mut self, objects: &mut [PlacedObject], contacts: &mut Vec<LinkContact>) {
        let before: Vec<Vector> = self
            .links
            .iter()
            .map(|&(_, h)| self.world.bodies[h].translation())
            .collect();
        self.world.step_with_events(&self.hooks, &());
        for (o, &h) in objects.iter_mut().zip(&self.objects) {
            o.base_from_object = to_iso(self.world.bodies[h].position());
        }
        contacts.clear();
        let dt = self.world.integration_parameters.dt;
        for pair in self.world.narrow_phase.contact_pairs() {
            let (c1, c2) = (
                &self.world.colliders[pair.collider1],
                &self.world.colliders[pair.collider2],
            );
            let (Some(a), Some(b)) = (Body::decode(c1.user_data), Body::decode(c2.user_data)) else {
                continue;
            };
            let (link, other, flip) = match (a, b) {
                // Pushing objects is what the robot may do.
                (Body::Link(_), Body::Object(_)) | (Body::Object(_), Body::Link(_)) => continue,
                (Body::Link(l), o) => (l, o, false),
                (o, Body::Link(l)) => (l, o, true),
                _ => continue,
            };
            if let Body::Link(o) = other
                && self.hooks.allowed(link, o)
            {
                continue;
            }
            let Some((manifold, deepest)) = pair.find_deepest_contact() else {
                continue;
            };
            let depth = -deepest.dist;
            let limit = match other {
                Body::Link(_) => self.params.self_fault_depth_m,
                _ => self.params.fault_depth_m,
            };
            if depth < limit {
                continue;
            }
            let n = if flip {
                -manifold.data.normal
            } else {
                manifold.data.normal
            };
            let speed = self
                .links
                .iter()
                .position(|&(l, _)| l == link)
                .map(|k| {
                    let now = self.world.bodies[self.links[k].1].translation();
                    ((now - before[k]) / dt).dot(n).max(0.0)
                })
                .unwrap_or(0.0);
            contacts.push(LinkContact {
                link,
                other,
                depth_m: depth,
                impulse_ns: self.link_mass[link] * speed,
            });
        }
        contacts.sort_by_key(|c| (c.link, c.other));
        contacts.dedup_by(|x, y| (x.link, x.other) == (y.link, y.other));
    }
}

/// Sets a kinematic body's next pose, its quaternion on the same side of the double cover as
/// the current one: rapier takes the body's angular velocity from the quaternion difference,
/// and a sign flip (the same rotation; nalgebra's conversion from a rotation matrix flips it at
/// times) reads as a half-turn in one millisecond, which shot objects across the room.
fn drive(b: &mut RigidBody, mut next: rapier3d_f64::math::Pose) {
    if b.position().rotation.dot(next.rotation) < 0.0 {
        next.rotation = -next.rotation;
    }
    b.set_next_kinematic_position(next);
}

/// Links whose pose depends on some joint variable (the others are fixed to the base).
fn moving_links(model: &RobotModel) -> Vec<bool> {
    let mut moving = vec![false; model.links.len()];
    for (l, m) in moving.iter_mut().enumerate() {
        *m = model.path_to_root(l).iter().any(|&j| {
            let jt = &model.joints[j];
            jt.is_movable() && (jt.variable.is_some() || jt.mimic.is_some())
        });
    }
    moving
}
