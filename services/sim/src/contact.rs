//! The sim with physics on: the physics world stepped every millisecond behind the joints,
//! objects held only by opposed finger contacts and slipping when friction cannot hold them,
//! and collision faults when a robot link runs into fixed geometry or into itself.

use nalgebra::Vector3;
use parry3d_f64::query::contact;

use homearm_ipc_types::sim::ExecutionState;
use homearm_urdf::AllowedCollisionMatrix;
use homearm_urdf::geometry::{to_isometry, to_parry_pose};

use crate::physics::{Body, LinkContact, Physics, PhysicsParams};
use crate::world;
use crate::{G, Sim, SimFault, fault};

/// A held object's recent motion, for the slip test.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct GripMotion {
    /// The object's position one and two milliseconds ago (`None` until known).
    last: [Option<Vector3<f64>>; 2],
    /// Its acceleration, low-pass filtered (the 300 Hz velocity loop steps torques), m/s^2.
    accel: Vector3<f64>,
}

/// Time constant of the slip test's acceleration filter, s.
const SLIP_FILTER_S: f64 = 0.01;

/// The thumb's and a finger's contact normals on a held object are at least this opposed
/// (cosine of the angle between them; -0.5: more than 120 degrees apart).
const OPPOSED_COS: f64 = -0.5;

/// A finger contact is looked for this far from the finger (the finger stops one step before
/// it would enter the object), m.
const TOUCH_REACH_M: f64 = 0.003;

impl GripMotion {
    /// Takes the object's position this millisecond; returns its velocity (m/s).
    fn update(&mut self, p: Vector3<f64>, dt: f64) -> Vector3<f64> {
        let v = self.last[0].map_or(Vector3::zeros(), |p1| (p - p1) / dt);
        if let [Some(p1), Some(p2)] = self.last {
            let a = (p - 2.0 * p1 + p2) / (dt * dt);
            let k = dt / (SLIP_FILTER_S + dt);
            self.accel += (a - self.accel) * k;
        }
        self.last = [Some(p), self.last[0]];
        v
    }

    fn velocity(&self, dt: f64) -> Vector3<f64> {
        match self.last {
            [Some(p), Some(p1)] => (p - p1) / dt,
            _ => Vector3::zeros(),
        }
    }
}

impl Sim {
    /// Turns physics on with `params` (rebuilding its world at the current state), or off
    /// (`None`: kinematic objects, as before physics). `acm` says which of the robot's own link
    /// pairs may touch; without it self-contacts raise no fault.
    pub fn set_physics(&mut self, params: Option<PhysicsParams>, acm: Option<AllowedCollisionMatrix>) {
        self.physics = params.map(|p| {
            let hand_links = [self.hands[0].hand_link, self.hands[1].hand_link];
            let mut ph = Physics::new(
                &self.robot.model,
                &self.poses,
                &self.scene,
                &self.objects,
                p,
                acm,
                hand_links,
            );
            for h in &self.hands {
                if let Some((id, _)) = h.holding
                    && let Some(i) = self.objects.iter().position(|o| o.id == id)
                {
                    ph.grip(i, h.hand_link);
                }
            }
            ph
        });
        self.touching.clear();
        self.grip_motion = [GripMotion::default(); 2];
    }

    /// Collision faults raised since start.
    pub fn collision_faults(&self) -> u64 {
        self.collision_faults
    }

    /// One millisecond of physics after the joints moved: links driven to their poses (each
    /// finger at its own closure), held objects carried (or slipping), contacts checked.
    pub(crate) fn step_physics(&mut self) {
        let Some(mut ph) = self.physics.take() else { return };
        let mut poses = self.poses.clone();
        for h in 0..2 {
            for f in 0..3 {
                let [p, d] = self.finger_poses(h, f);
                let [lp, ld] = self.hands[h].finger_links[f];
                (poses[lp], poses[ld]) = (p, d);
            }
        }
        ph.drive_links(&poses);
        for h in 0..2 {
            self.carry_or_slip(&mut ph, h);
        }
        let mut contacts = std::mem::take(&mut self.contacts);
        ph.step(&mut self.objects, &mut contacts);
        self.physics = Some(ph);
        self.raise_collisions(&contacts);
        self.contacts = contacts;
    }

    /// A held object follows the hand unless the hand accelerates it beyond what the grip's
    /// friction holds (two opposed contacts, each pressing with the grip force): then it slips
    /// out of the hand, moving as the hand did.
    fn carry_or_slip(&mut self, ph: &mut Physics, h: usize) {
        let Some((id, hand_from_object)) = self.hands[h].holding else {
            self.grip_motion[h] = GripMotion::default();
            return;
        };
        let Some(i) = self.objects.iter().position(|o| o.id == id) else {
            return;
        };
        let pose = to_isometry(&self.poses[self.hands[h].hand_link]) * hand_from_object;
        let velocity = self.grip_motion[h].update(pose.translation.vector, 1e-3);
        let needed = ph.mass(i) * (self.grip_motion[h].accel - G).norm();
        let holds = 2.0 * ph.params.friction * ph.params.grip_force_n;
        if needed > holds {
            self.hands[h].holding = None;
            ph.release(i, &velocity);
            self.grip_motion[h] = GripMotion::default();
            self.faults.push(SimFault {
                code: fault::SLIPPED,
                text: format!(
                    "object {id} slipped from the {} hand: {needed:.1} N needed, the grip holds {holds:.1} N",
                    ["right", "left"][h]
                ),
            });
        } else {
            ph.carry(i, &pose);
        }
    }

    /// Lets the object in hand `h` go (physics on): it falls from where it is, moving as the
    /// hand did.
    pub(crate) fn release_held(&mut self, h: usize, id: u32) {
        let v = self.grip_motion[h].velocity(1e-3);
        self.grip_motion[h] = GripMotion::default();
        if let (Some(ph), Some(i)) = (
            self.physics.as_mut(),
            self.objects.iter().position(|o| o.id == id),
        ) {
            ph.release(i, &v);
        }
    }

    /// Starts holding object `id` in hand `h` once its thumb and a finger touch it from opposite
    /// sides (physics on; without physics enclosing is enough).
    pub(crate) fn try_grip(&mut self, h: usize, id: u32) {
        let Some(i) = self.objects.iter().position(|o| o.id == id) else {
            return;
        };
        if self.physics.is_some() && !self.opposed(h, i) {
            return;
        }
        let base_from_hand = to_isometry(&self.poses[self.hands[h].hand_link]);
        let hand_from_object = base_from_hand.inverse() * self.objects[i].base_from_object;
        self.hands[h].holding = Some((id, hand_from_object));
        let hand_link = self.hands[h].hand_link;
        if let Some(ph) = self.physics.as_mut() {
            ph.grip(i, hand_link);
        }
    }

    /// Whether the thumb and a finger that stopped on object `i` press it from opposite sides:
    /// the object's surface normals where they touch it point away from each other (within
    /// [`OPPOSED_COS`]).
    fn opposed(&self, h: usize, i: usize) -> bool {
        let id = Some(self.objects[i].id);
        let Some(thumb) = self.touch_normal(h, 2, i) else {
            return false;
        };
        (0..2).any(|f| {
            self.hands[h].contact[f] == id
                && self
                    .touch_normal(h, f, i)
                    .is_some_and(|n| n.dot(&thumb) < OPPOSED_COS)
        })
    }

    /// The object's outward surface normal where finger `f` of hand `h` touches object `i`
    /// (at its nearest point), if within reach.
    fn touch_normal(&self, h: usize, f: usize, i: usize) -> Option<Vector3<f64>> {
        let (op, s) = world::object_parry(&self.objects[i]);
        let poses = self.finger_poses(h, f);
        let mut best: Option<(f64, Vector3<f64>)> = None;
        for (k, &l) in self.hands[h].finger_links[f].iter().enumerate() {
            for c in &self.robot.model.links[l].collision {
                let p = to_parry_pose(&(poses[k] * c.link_from_shape));
                if let Ok(Some(ct)) = contact(&p, c.parry.as_ref(), &op, s.as_ref(), TOUCH_REACH_M)
                    && best.is_none_or(|b| ct.dist < b.0)
                {
                    let n = ct.normal2;
                    best = Some((ct.dist, Vector3::new(n.x, n.y, n.z)));
                }
            }
        }
        best.map(|b| b.1)
    }

    /// A fault for every robot link newly in contact with fixed geometry or its own body (or
    /// deeper by the fault depth than when it last faulted): the trajectory is aborted and the
    /// arm holds where it is.
    fn raise_collisions(&mut self, contacts: &[LinkContact]) {
        let step = self.physics.as_ref().map_or(0.001, |p| p.params.fault_depth_m);
        let mut touching = Vec::with_capacity(contacts.len());
        for c in contacts {
            let before = self
                .touching
                .iter()
                .find(|t: &&(usize, Body, f64)| (t.0, t.1) == (c.link, c.other))
                .map(|t| t.2);
            let faulted = match before {
                Some(d) if c.depth_m < d + step => d,
                _ => {
                    self.collision_fault(c);
                    c.depth_m
                }
            };
            touching.push((c.link, c.other, faulted));
        }
        self.touching = touching;
    }

    fn collision_fault(&mut self, c: &LinkContact) {
        self.collision_faults += 1;
        let links = &self.robot.model.links;
        let link = links[c.link].name.clone();
        let other = match c.other {
            Body::Fixed(i) => self.scene.boxes[i].0.clone(),
            Body::Floor => "the floor".into(),
            Body::Link(l) => format!("the robot's {}", links[l].name),
            Body::Object(i) => format!("object {}", self.objects[i].id),
        };
        let what = match self.traj.take() {
            Some(t) => {
                self.last_state = ExecutionState::Aborted;
                format!("trajectory {} aborted, holding", t.id)
            }
            None => "holding".into(),
        };
        self.hold_here();
        self.faults.push(SimFault {
            code: fault::COLLISION,
            text: format!(
                "collision: {link} with {other} (depth {:.1} mm, impulse {:.3} N s): {what}",
                c.depth_m * 1e3,
                c.impulse_ns
            ),
        });
    }
}
