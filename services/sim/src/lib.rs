//! The hardware simulator as a library: `Sim::step_ms` advances the robot by one millisecond
//! (40 torque-loop substeps, the 300 Hz velocity loop, trajectory tracking), commands are checked
//! and executed or rejected with a fault, the hand closes until contact and carries what it
//! encloses, and sensors (joint state, range sensors, depth camera, detections) are produced on
//! request. No IPC and no wall clock: the service binary and the tests drive it.

pub mod camera;
pub mod checkpoint;
mod contact;
pub mod joint;
pub mod physics;
pub mod service;
pub mod settings;
pub mod world;

use nalgebra::{Isometry3, Vector3};
use parry3d_f64::query::intersection_test;

use homearm_ipc_types::command::{Group, HandMode, JointTrajectory, MAX_TRAJ_JOINTS};
use homearm_ipc_types::sim::{Arm, ExecutionState, JointState as JointStateMsg, MAX_JOINTS};
use homearm_scene::{PlacedObject, Scene};
use homearm_urdf::geometry::{to_isometry, to_parry_pose};
use homearm_urdf::{Chain, Pose, Robot};

use joint::{JointParams, JointState};
use world::WorldShape;

/// Simulator settings, each with its default.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimParams {
    /// Torque-loop substeps per millisecond. Default 40 (40 kHz, as the paper's drivers).
    pub substeps_per_ms: u32,
    /// Velocity loop rate. Default 300 Hz (the paper's).
    pub velocity_loop_hz: f64,
    /// Velocity loop bandwidth. Default 25 Hz.
    pub velocity_bandwidth_hz: f64,
    /// Position gain of trajectory tracking, 1/s. Default 25.
    pub position_gain: f64,
    /// Trajectory acceleration limit, rad/s^2. Default 8.
    pub accel_limit: f64,
    /// A trajectory must start within this of the current position, rad. Default 0.05.
    pub start_tolerance: f64,
    /// Abort when the tracking error exceeds this, rad. Default 0.25.
    pub max_tracking_error: f64,
    /// A trajectory ending with a joint faster than this trips the watchdog, rad/s. Default 0.02.
    pub end_speed_tolerance: f64,
    /// Finger closing speed, rad/s. Default 1.5.
    pub finger_speed: f64,
    /// Range sensor noise: sigma = a + b * range. Default 1 mm + 1%.
    pub range_noise_a: f64,
    pub range_noise_b: f64,
    /// Range sensors' reach, m. Default 0.6.
    pub range_max_m: f64,
}

impl Default for SimParams {
    fn default() -> Self {
        Self {
            substeps_per_ms: 40,
            velocity_loop_hz: 300.0,
            velocity_bandwidth_hz: 25.0,
            position_gain: 25.0,
            accel_limit: 8.0,
            start_tolerance: 0.05,
            max_tracking_error: 0.25,
            end_speed_tolerance: 0.02,
            finger_speed: 1.5,
            range_noise_a: 0.001,
            range_noise_b: 0.01,
            range_max_m: 0.6,
        }
    }
}

/// A reason the simulator raised a fault.
#[derive(Debug, Clone, PartialEq)]
pub struct SimFault {
    pub code: u32,
    pub text: String,
}

/// Fault codes.
pub mod fault {
    pub const REJECTED_TRAJECTORY: u32 = 1;
    pub const WATCHDOG: u32 = 2;
    pub const TRACKING: u32 = 3;
    pub const CLUTCH: u32 = 4;
    pub const INVALID_MESSAGE: u32 = 5;
    /// A robot link ran into fixed geometry or its own body (physics on): the arm holds.
    pub const COLLISION: u32 = 6;
    /// A held object slipped out of the hand (physics on).
    pub const SLIPPED: u32 = 7;
}

struct ActiveTrajectory {
    id: u64,
    vars: Vec<usize>,
    names: Vec<String>,
    t: Vec<f64>,
    q: Vec<Vec<f64>>,
    qd: Vec<Vec<f64>>,
    started_ns: u64,
    max_error: f64,
}

/// One hand: the actuated closure and each finger's own closure (underactuation: a finger stops
/// on contact while the others go on).
#[derive(Debug, Clone)]
struct Hand {
    target: f64,
    fingers: [f64; 3],
    blocked: [bool; 3],
    /// The object each blocked finger stopped on.
    contact: [Option<u32>; 3],
    holding: Option<(u32, Isometry3<f64>)>,
    /// Finger link indices (proximal, distal) of fingers a, b, thumb, and the hand link.
    finger_links: [[usize; 2]; 3],
    /// The joints (proximal, distal) of each finger.
    finger_joints: [[usize; 2]; 3],
    hand_link: usize,
    closure_vars: [usize; 3],
}

/// With physics a finger touches an object this close to it, m.
pub const FINGER_TOUCH_M: f64 = 0.001;

/// Finger closure when open (splayed) and fully closed, rad.
pub const FINGER_OPEN: f64 = -0.5;
pub const FINGER_CLOSED: f64 = 1.4;

/// The simulated robot in its scene.
pub struct Sim {
    pub robot: Robot,
    pub params: SimParams,
    pub scene: Scene,
    /// Objects' current poses (they move when carried).
    pub objects: Vec<PlacedObject>,
    joints: Vec<Option<(JointParams, JointState)>>,
    setpoint: Vec<f64>,
    vel_ref: Vec<f64>,
    tau_cmd: Vec<f64>,
    integral: Vec<f64>,
    gravity: Vec<f64>,
    poses: Vec<Pose>,
    time_ns: u64,
    next_velocity_loop_ns: u64,
    traj: Option<ActiveTrajectory>,
    last_state: ExecutionState,
    last_traj_id: u64,
    progress: f64,
    hands: [Hand; 2],
    faults: Vec<SimFault>,
    clutch_reported: Vec<bool>,
    rng: rand_chacha::ChaCha8Rng,
    /// The robot model's fingerprint, published in joint states.
    pub model_fingerprint: u64,
    /// Rigid-body physics of the objects (`None`: kinematic objects).
    physics: Option<physics::Physics>,
    /// The robot links' contacts of the last step (reused buffer).
    contacts: Vec<physics::LinkContact>,
    /// Link contacts that faulted and persist: link, other body, depth when it faulted.
    touching: Vec<(usize, physics::Body, f64)>,
    collision_faults: u64,
    grip_motion: [contact::GripMotion; 2],
}

const G: Vector3<f64> = Vector3::new(0.0, 0.0, -9.81);

/// A fingerprint of a scene's content (its file as parsed), for checkpoints.
pub fn scene_fingerprint(scene: &Scene) -> u64 {
    let text = serde_json::to_vec(&scene.file).unwrap_or_default();
    homearm_urdf::acm::fnv1a(&text, homearm_urdf::acm::FNV_OFFSET)
}

/// Why a simulator could not be built.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error("initial configuration has {given} values; the model has {dof}")]
    InitialConfiguration { given: usize, dof: usize },
    /// A link or joint the hands need is missing from the model.
    #[error(transparent)]
    Model(#[from] homearm_urdf::ModelError),
    #[error("{0}: a finger joint without a variable (neither actuated nor mimicking one)")]
    Finger(String),
}

impl Sim {
    /// A simulator of `robot` in `scene`, starting at `q0` (model variables), seeded for noise.
    pub fn new(
        robot: Robot,
        scene: Scene,
        params: SimParams,
        q0: &[f64],
        seed: u64,
    ) -> Result<Self, SimError> {
        use rand::SeedableRng;
        let m = &robot.model;
        if q0.len() != m.dof() {
            return Err(SimError::InitialConfiguration {
                given: q0.len(),
                dof: m.dof(),
            });
        }
        let mut joints = Vec::new();
        for (v, &j) in m.variables.iter().enumerate() {
            let jt = &m.joints[j];
            let l = jt.limits;
            let is_finger = jt.name.contains("finger");
            if is_finger {
                joints.push(None);
                continue;
            }
            let (lo, hi) = if l.lower.is_finite() {
                (l.lower, l.upper)
            } else {
                (-1e9, 1e9)
            };
            let p = JointParams::from_limits(l.effort.max(1.0), l.velocity.max(0.1), lo, hi);
            let q = q0[v].clamp(lo, hi);
            joints.push(Some((
                p,
                JointState {
                    q,
                    qd: 0.0,
                    tau: 0.0,
                    slipping: false,
                },
            )));
        }
        let hand = |side: &str| -> Result<Hand, SimError> {
            let link = |n: &str| m.require_link(&format!("{side}_{n}"));
            let joint = |n: &str| m.require_joint(&format!("{side}_{n}"));
            let var = |n: &str| -> Result<usize, SimError> {
                let j = m.require_joint(&format!("{side}_{n}"))?;
                m.joints[j]
                    .variable
                    .or(m.joints[j].mimic.and_then(|mm| m.joints[mm.leader].variable))
                    .ok_or_else(|| SimError::Finger(m.joints[j].name.clone()))
            };
            Ok(Hand {
                target: FINGER_OPEN,
                fingers: [FINGER_OPEN; 3],
                blocked: [false; 3],
                contact: [None; 3],
                holding: None,
                finger_links: [
                    [link("finger_a_proximal_link")?, link("finger_a_distal_link")?],
                    [link("finger_b_proximal_link")?, link("finger_b_distal_link")?],
                    [
                        link("finger_thumb_proximal_link")?,
                        link("finger_thumb_distal_link")?,
                    ],
                ],
                finger_joints: [
                    [joint("finger_a_proximal_joint")?, joint("finger_a_distal_joint")?],
                    [joint("finger_b_proximal_joint")?, joint("finger_b_distal_joint")?],
                    [
                        joint("finger_thumb_proximal_joint")?,
                        joint("finger_thumb_distal_joint")?,
                    ],
                ],
                hand_link: link("hand_link")?,
                closure_vars: [
                    var("finger_a_proximal_joint")?,
                    var("finger_b_proximal_joint")?,
                    var("finger_thumb_proximal_joint")?,
                ],
            })
        };
        let hands = [hand("right")?, hand("left")?];
        let n = m.dof();
        let fingerprint = homearm_urdf::acm::model_fingerprint(m, &homearm_urdf::AcmOptions::default());
        let objects = scene.objects.clone();
        let mut sim = Self {
            joints,
            setpoint: q0.to_vec(),
            vel_ref: vec![0.0; n],
            tau_cmd: vec![0.0; n],
            integral: vec![0.0; n],
            gravity: vec![0.0; n],
            poses: vec![Pose::identity(); m.links.len()],
            time_ns: 0,
            next_velocity_loop_ns: 0,
            traj: None,
            last_state: ExecutionState::Idle,
            last_traj_id: 0,
            progress: 0.0,
            hands,
            faults: Vec::new(),
            clutch_reported: vec![false; n],
            rng: rand_chacha::ChaCha8Rng::seed_from_u64(seed),
            model_fingerprint: fingerprint,
            objects,
            scene,
            params,
            robot,
            physics: None,
            contacts: Vec::new(),
            touching: Vec::new(),
            collision_faults: 0,
            grip_motion: Default::default(),
        };
        for h in 0..2 {
            sim.apply_fingers(h);
        }
        sim.update_kinematics();
        sim.set_physics(Some(physics::PhysicsParams::default()), None);
        // Start holding: the gravity feed-forward carries the arm from the first step.
        sim.tau_cmd.clone_from(&sim.gravity);
        Ok(sim)
    }

    /// The state a restarted sim resumes from (see [`checkpoint`]).
    pub fn snapshot(&self) -> checkpoint::SimState {
        use checkpoint::{HandSnapshot, ObjectSnapshot, pose_array};
        let hand = |h: &Hand| HandSnapshot {
            target: h.target,
            fingers: h.fingers,
            blocked: h.blocked,
            contact: h.contact,
            holding: h.holding.map(|(id, p)| (id, pose_array(&p))),
        };
        checkpoint::SimState {
            model_fingerprint: self.model_fingerprint,
            scene_fingerprint: scene_fingerprint(&self.scene),
            time_ns: self.time_ns,
            q: self.q(),
            qd: (0..self.joints.len())
                .map(|v| self.joints[v].as_ref().map_or(0.0, |(_, s)| s.qd))
                .collect(),
            hands: [hand(&self.hands[0]), hand(&self.hands[1])],
            objects: self
                .objects
                .iter()
                .map(|o| ObjectSnapshot {
                    id: o.id,
                    pose: pose_array(&o.base_from_object),
                })
                .collect(),
        }
    }

    /// Goes on from a snapshot of a sim of the same model and scene: joints where they were
    /// (holding there, no trajectory running), the hands as they were (a held object stays
    /// held), the objects where they were. Nothing changes when the state does not fit.
    pub fn resume(&mut self, s: &checkpoint::SimState) -> Result<(), checkpoint::CheckpointError> {
        use checkpoint::{CheckpointError::Mismatch, array_pose};
        if s.model_fingerprint != self.model_fingerprint {
            return Err(Mismatch("it is of another robot model".into()));
        }
        if s.scene_fingerprint != scene_fingerprint(&self.scene) {
            return Err(Mismatch("it is of another scene".into()));
        }
        let n = self.joints.len();
        if s.q.len() != n || s.qd.len() != n || s.q.iter().chain(&s.qd).any(|v| !v.is_finite()) {
            return Err(Mismatch(format!(
                "{n} finite joint positions and velocities expected"
            )));
        }
        let mut poses = Vec::new();
        for o in &self.objects {
            let pose = s
                .objects
                .iter()
                .find(|x| x.id == o.id)
                .and_then(|x| array_pose(&x.pose))
                .ok_or_else(|| Mismatch(format!("object {} has no valid pose", o.id)))?;
            poses.push(pose);
        }
        let mut hands = self.hands.clone();
        for (h, snap) in hands.iter_mut().zip(&s.hands) {
            let holding = match snap.holding {
                Some((id, p)) => Some((
                    id,
                    array_pose(&p).ok_or_else(|| Mismatch("a held object's pose".into()))?,
                )),
                None => None,
            };
            (h.target, h.fingers, h.blocked, h.contact, h.holding) =
                (snap.target, snap.fingers, snap.blocked, snap.contact, holding);
        }
        for (o, p) in self.objects.iter_mut().zip(poses) {
            o.base_from_object = p;
        }
        self.hands = hands;
        for v in 0..n {
            self.setpoint[v] = s.q[v];
            if let Some((p, j)) = &mut self.joints[v] {
                (j.q, j.qd) = (s.q[v].clamp(p.lower, p.upper), s.qd[v]);
            }
        }
        self.traj = None;
        self.integral.fill(0.0);
        self.vel_ref.fill(0.0);
        for h in 0..2 {
            self.apply_fingers(h);
        }
        self.update_kinematics();
        self.tau_cmd.clone_from(&self.gravity);
        // The physics world again, its objects at rest where they were.
        if let Some(ph) = self.physics.take() {
            let (params, acm) = ph.into_parts();
            self.set_physics(Some(params), acm);
        }
        Ok(())
    }

    /// Sim time since start, nanoseconds.
    pub fn time_ns(&self) -> u64 {
        self.time_ns
    }

    /// The full configuration (model variables).
    pub fn q(&self) -> Vec<f64> {
        (0..self.robot.model.dof()).map(|v| self.position(v)).collect()
    }

    fn position(&self, v: usize) -> f64 {
        match &self.joints[v] {
            Some((_, s)) => s.q,
            None => self.setpoint[v],
        }
    }

    /// Faults raised since the last call.
    pub fn take_faults(&mut self) -> Vec<SimFault> {
        std::mem::take(&mut self.faults)
    }

    /// The torque each joint (configuration variable) must hold against gravity now: the
    /// robot's links and what its hands hold.
    pub fn gravity_load(&self) -> &[f64] {
        &self.gravity
    }

    /// Link poses (base frame) at the current state.
    pub fn link_poses(&self) -> &[Pose] {
        &self.poses
    }

    fn update_kinematics(&mut self) {
        let q = self.q();
        self.robot.model.forward_kinematics(&q, &mut self.poses);
        self.gravity = self.robot.model.gravity_torques(&self.poses, &G);
        // Carried objects follow the hand, and weigh on its arm.
        for h in 0..2 {
            if let Some((id, hand_from_object)) = self.hands[h].holding {
                let link = self.hands[h].hand_link;
                let base_from_hand = to_isometry(&self.poses[link]);
                let Some(k) = self.objects.iter().position(|o| o.id == id) else {
                    continue;
                };
                self.objects[k].base_from_object = base_from_hand * hand_from_object;
                let at = self.objects[k].base_from_object.translation.vector;
                let weight = G * self.object_mass(k);
                let load = self
                    .robot
                    .model
                    .point_load_torques(&self.poses, link, &at, &weight);
                for (g, t) in self.gravity.iter_mut().zip(load) {
                    *g += t;
                }
            }
        }
    }

    /// Object `k`'s mass: its rigid body's with physics, else its volume at its label's
    /// default density.
    fn object_mass(&self, k: usize) -> f64 {
        if let Some(ph) = &self.physics {
            return ph.mass(k);
        }
        let o = &self.objects[k];
        let d = o.dimensions;
        let volume = match o.kind {
            homearm_scene::ObjectKind::Cylinder => std::f64::consts::PI * d[0] * d[0] * d[1],
            homearm_scene::ObjectKind::Box => d[0] * d[1] * d[2],
        };
        physics::PhysicsParams::default().density(&o.label) * volume
    }

    /// A smooth move of `group` from where the sim is to `to` (the group's joint values) in
    /// `duration` s: 50 points of a smoothstep, at rest at both ends (scripted commands of
    /// tests and `homearm bench sim`). `None` when the robot has no such group.
    pub fn smooth_move(
        &self,
        group: Group,
        to: &[f64],
        duration: f64,
        id: u64,
    ) -> Option<Box<JointTrajectory>> {
        use homearm_ipc_types::Payload;
        let chain = self.robot.group(group.name()).ok()?;
        let from = chain.gather(&self.q());
        let mut t = JointTrajectory::boxed_zeroed();
        t.group = group as u32;
        t.trajectory_id = id;
        t.n_joints = chain.dof() as u32;
        let n = 50;
        t.n_points = n as u32;
        for i in 0..n {
            let u = i as f64 / (n - 1) as f64;
            let (p, dp) = (3.0 * u * u - 2.0 * u * u * u, (6.0 * u - 6.0 * u * u) / duration);
            t.time_s[i] = u * duration;
            for k in 0..chain.dof().min(to.len()) {
                t.positions[i][k] = from[k] + (to[k] - from[k]) * p;
                t.velocities[i][k] = (to[k] - from[k]) * dp;
            }
        }
        Some(t)
    }

    /// Checks a trajectory command against the group, limits, timing and the current state;
    /// on success it starts executing (replacing any running one), else the robot holds and a
    /// fault says why.
    pub fn command_trajectory(&mut self, t: &JointTrajectory) -> Result<(), SimFault> {
        let reject = |text: String| SimFault {
            code: fault::REJECTED_TRAJECTORY,
            text,
        };
        let r = self.check_trajectory(t).map_err(reject);
        match r {
            Ok(active) => {
                self.traj = Some(active);
                self.last_traj_id = t.trajectory_id;
                self.last_state = ExecutionState::Executing;
                self.progress = 0.0;
                Ok(())
            }
            Err(f) => {
                self.last_traj_id = t.trajectory_id;
                self.last_state = ExecutionState::Rejected;
                self.hold_here();
                self.faults.push(f.clone());
                Err(f)
            }
        }
    }

    fn check_trajectory(&self, t: &JointTrajectory) -> Result<ActiveTrajectory, String> {
        let group = Group::from_code(t.group).ok_or(format!("group code {} is unknown", t.group))?;
        let chain: &Chain = self.robot.group(group.name()).map_err(|e| e.to_string())?;
        let (nj, np) = (t.n_joints as usize, t.n_points as usize);
        if nj != chain.dof() || nj > MAX_TRAJ_JOINTS {
            return Err(format!(
                "group {} has {} joints; the trajectory has {nj}",
                group.name(),
                chain.dof()
            ));
        }
        if np < 2 {
            return Err(format!("{np} points: a trajectory needs at least 2"));
        }
        let times = &t.time_s[..np];
        if times
            .iter()
            .chain(t.positions[..np].iter().flat_map(|p| &p[..nj]))
            .chain(t.velocities[..np].iter().flat_map(|p| &p[..nj]))
            .any(|v| !v.is_finite())
        {
            return Err("non-finite numbers (NaN or infinity)".into());
        }
        if times[0] < 0.0 {
            return Err(format!("time_s[0] = {} is negative", times[0]));
        }
        if let Some(i) = (1..np).find(|&i| times[i] <= times[i - 1]) {
            return Err(format!(
                "times are not increasing at point {i} ({} after {})",
                times[i],
                times[i - 1]
            ));
        }
        let m = &self.robot.model;
        let vars = &chain.model_variables;
        let names = &chain.joint_names;
        for k in 0..nj {
            let here = self.position(vars[k]);
            if (t.positions[0][k] - here).abs() > self.params.start_tolerance {
                return Err(format!(
                    "starts {:.3} rad away from the current position of {} (accepted within {})",
                    (t.positions[0][k] - here).abs(),
                    names[k],
                    self.params.start_tolerance
                ));
            }
        }
        for (k, name) in names.iter().enumerate() {
            let l = chain.limits[k];
            let vmax = m.joints[chain.joints[k]].limits.velocity;
            for i in 0..np {
                let q = t.positions[i][k];
                if q < l.lower - 1e-9 || q > l.upper + 1e-9 {
                    return Err(format!(
                        "point {i}: {} = {q:.4} rad is outside its limits [{:.4}, {:.4}]",
                        name, l.lower, l.upper
                    ));
                }
                let v = t.velocities[i][k];
                if v.abs() > vmax * 1.01 {
                    return Err(format!(
                        "point {i}: {} velocity {v:.3} rad/s exceeds its limit {vmax:.3}",
                        name
                    ));
                }
                if i > 0 {
                    let dt = times[i] - times[i - 1];
                    let dq = (t.positions[i][k] - t.positions[i - 1][k]) / dt;
                    if dq.abs() > vmax * 1.05 {
                        return Err(format!(
                            "segment {i}: {} moves at {dq:.3} rad/s, above its limit {vmax:.3}",
                            name
                        ));
                    }
                    let a = (v - t.velocities[i - 1][k]) / dt;
                    if a.abs() > self.params.accel_limit * 1.01 {
                        return Err(format!(
                            "segment {i}: {} accelerates at {a:.2} rad/s^2, above {:.2}",
                            name, self.params.accel_limit
                        ));
                    }
                }
            }
        }
        Ok(ActiveTrajectory {
            id: t.trajectory_id,
            vars: vars.clone(),
            names: names.clone(),
            t: times.to_vec(),
            q: t.positions[..np].iter().map(|p| p[..nj].to_vec()).collect(),
            qd: t.velocities[..np].iter().map(|p| p[..nj].to_vec()).collect(),
            started_ns: self.time_ns,
            max_error: 0.0,
        })
    }

    fn hold_here(&mut self) {
        for v in 0..self.setpoint.len() {
            if self.joints[v].is_some() {
                self.setpoint[v] = self.position(v);
            }
            self.vel_ref[v] = 0.0;
        }
    }

    /// Hand command: open, close until contact, or hold.
    pub fn command_hand(&mut self, arm: Arm, mode: HandMode, closure_rad: f64) {
        let h = &mut self.hands[arm as usize];
        match mode {
            HandMode::Open => {
                h.target = closure_rad.clamp(FINGER_OPEN, FINGER_CLOSED).min(0.0);
                h.blocked = [false; 3];
                h.contact = [None; 3];
                if let Some((id, _)) = h.holding.take() {
                    if self.physics.is_some() {
                        self.release_held(arm as usize, id);
                    } else {
                        self.drop_objects();
                    }
                }
            }
            HandMode::Close => h.target = closure_rad.clamp(FINGER_OPEN, FINGER_CLOSED),
            HandMode::Hold => h.target = h.fingers.iter().copied().fold(f64::MIN, f64::max),
        }
    }

    /// Released objects fall onto the surface under them (or the floor), upright.
    fn drop_objects(&mut self) {
        let held: Vec<u32> = self.hands.iter().filter_map(|h| h.holding.map(|x| x.0)).collect();
        let scene_objects = self.scene.objects.clone();
        for o in self.objects.iter_mut().filter(|o| !held.contains(&o.id)) {
            let original = scene_objects.iter().find(|s| s.id == o.id).expect("same objects");
            let t = o.base_from_object.translation.vector;
            let half_h = if o.kind == homearm_scene::ObjectKind::Cylinder {
                o.dimensions[1] / 2.0
            } else {
                o.dimensions[2] / 2.0
            };
            let resting = (t.z - original.base_from_object.translation.z).abs() < 1e-9;
            if resting {
                continue;
            }
            let support = self
                .scene
                .boxes
                .iter()
                .filter(|(_, b)| {
                    let local = b.base_from_box.inverse() * nalgebra::Point3::from(t);
                    local.x.abs() <= b.half_extents.x
                        && local.y.abs() <= b.half_extents.y
                        && b.base_from_box.translation.z + b.half_extents.z <= t.z
                })
                .map(|(_, b)| b.base_from_box.translation.z + b.half_extents.z)
                .fold(0.0, f64::max);
            let yaw = o.base_from_object.rotation.euler_angles().2;
            o.base_from_object = Isometry3::from_parts(
                nalgebra::Translation3::new(t.x, t.y, support + half_h),
                nalgebra::UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
            );
        }
    }

    /// Publishes the actuated closure (finger a's) as the hand joint's position.
    fn apply_fingers(&mut self, h: usize) {
        let v = self.hands[h].closure_vars[0];
        self.setpoint[v] = self.hands[h].fingers[0];
    }

    /// Poses of finger `f`'s two links at its own closure: the URDF couples the fingers to one
    /// actuated joint, the simulator lets each stop on its own.
    fn finger_poses(&self, h: usize, f: usize) -> [Pose; 2] {
        let m = &self.robot.model;
        let hand = &self.hands[h];
        let [pj, dj] = hand.finger_joints[f];
        let c = hand.fingers[f];
        let prox = self.poses[hand.hand_link] * m.joints[pj].parent_from_joint * m.joints[pj].motion(c);
        let ratio = m.joints[dj].mimic.map(|mm| mm.multiplier).unwrap_or(1.0);
        let dist = prox * m.joints[dj].parent_from_joint * m.joints[dj].motion(ratio * c);
        [prox, dist]
    }

    /// Whether finger `f` of hand `h` touches object `o` at the current link poses: overlaps it
    /// (kinematic objects), or comes within [`FINGER_TOUCH_M`] of it (physics: the solver keeps
    /// the finger from entering it).
    fn finger_touches(&self, h: usize, f: usize, o: &PlacedObject) -> bool {
        let (op, shape) = world::object_parry(o);
        let poses = self.finger_poses(h, f);
        let physics = self.physics.is_some();
        self.hands[h].finger_links[f].iter().enumerate().any(|(k, &l)| {
            self.robot.model.links[l].collision.iter().any(|c| {
                let p = to_parry_pose(&(poses[k] * c.link_from_shape));
                if physics {
                    parry3d_f64::query::distance(&p, c.parry.as_ref(), &op, shape.as_ref())
                        .is_ok_and(|d| d.distance <= FINGER_TOUCH_M)
                } else {
                    intersection_test(&p, c.parry.as_ref(), &op, shape.as_ref()).is_ok_and(|r| r.intersecting)
                }
            })
        })
    }

    fn step_hands(&mut self, dt: f64) {
        for h in 0..2 {
            for f in 0..3 {
                if self.hands[h].blocked[f] {
                    continue;
                }
                let cur = self.hands[h].fingers[f];
                let tgt = self.hands[h].target;
                let step = (tgt - cur).clamp(-self.params.finger_speed * dt, self.params.finger_speed * dt);
                if step == 0.0 {
                    continue;
                }
                if step > 0.0 {
                    // Kinematic objects: a finger that already overlaps an object before this
                    // step (nothing stops the hand entering one) passes through it: only
                    // surfaces it moves into stop it. With physics no finger is ever inside an
                    // object, and one it touches stops it (closing on, it would squeeze the
                    // object against the others and the solver would shoot it away).
                    let before: Vec<u32> = self
                        .objects
                        .iter()
                        .filter(|o| self.physics.is_none() && self.finger_touches(h, f, o))
                        .map(|o| o.id)
                        .collect();
                    self.hands[h].fingers[f] = cur + step;
                    let touched = self
                        .objects
                        .iter()
                        .find(|o| !before.contains(&o.id) && self.finger_touches(h, f, o))
                        .map(|o| o.id);
                    if let Some(id) = touched {
                        // Stop at contact: this finger waits, the others go on (underactuation).
                        self.hands[h].fingers[f] = cur;
                        self.hands[h].blocked[f] = true;
                        self.hands[h].contact[f] = Some(id);
                    }
                } else {
                    self.hands[h].fingers[f] = cur + step;
                }
            }
            // Enclosed: the thumb and at least one opposing finger stopped on the same object.
            let hand = &self.hands[h];
            let thumb = hand.contact[2];
            if let Some(id) = thumb
                && hand.holding.is_none()
                && (hand.contact[0] == thumb || hand.contact[1] == thumb)
            {
                self.try_grip(h, id);
            }
        }
    }

    /// Evaluates the active trajectory at sim time: positions and velocities of its joints
    /// (cubic Hermite between points), and whether it has ended.
    fn sample(traj: &ActiveTrajectory, t: f64) -> (Vec<f64>, Vec<f64>, bool) {
        let n = traj.t.len();
        if t >= traj.t[n - 1] {
            return (traj.q[n - 1].clone(), traj.qd[n - 1].clone(), true);
        }
        if t <= traj.t[0] {
            return (traj.q[0].clone(), vec![0.0; traj.q[0].len()], false);
        }
        let i = traj.t.partition_point(|&x| x <= t) - 1;
        let (t0, t1) = (traj.t[i], traj.t[i + 1]);
        let h = t1 - t0;
        let s = (t - t0) / h;
        let (q, qd) = (0..traj.q[i].len())
            .map(|k| {
                homearm_ipc_types::command::hermite(
                    traj.q[i][k],
                    traj.q[i + 1][k],
                    traj.qd[i][k],
                    traj.qd[i + 1][k],
                    h,
                    s,
                )
            })
            .unzip();
        (q, qd, false)
    }

    /// The 300 Hz loop: trajectory references, then velocity PI with gravity feed-forward.
    fn velocity_loop(&mut self, dt: f64) {
        let mut finished = false;
        if let Some(traj) = &mut self.traj {
            let t = (self.time_ns - traj.started_ns) as f64 * 1e-9;
            let (q, qd, ended) = Self::sample(traj, t);
            let mut worst = (0.0, String::new());
            for (k, &v) in traj.vars.iter().enumerate() {
                self.setpoint[v] = q[k];
                self.vel_ref[v] = qd[k];
                let e = match &self.joints[v] {
                    Some((_, s)) => (q[k] - s.q).abs(),
                    None => 0.0,
                };
                if e > worst.0 {
                    worst = (e, traj.names[k].clone());
                }
            }
            traj.max_error = traj.max_error.max(worst.0);
            let total = traj.t[traj.t.len() - 1];
            self.progress = (t / total).clamp(0.0, 1.0);
            if worst.0 > self.params.max_tracking_error {
                self.faults.push(SimFault {
                    code: fault::TRACKING,
                    text: format!(
                        "tracking error {:.3} rad on {} exceeds {}: aborted, holding",
                        worst.0, worst.1, self.params.max_tracking_error
                    ),
                });
                self.last_state = ExecutionState::Aborted;
                finished = true;
            } else if ended {
                let fast = traj
                    .vars
                    .iter()
                    .zip(&qd)
                    .find(|(_, v)| v.abs() > self.params.end_speed_tolerance);
                if let Some((_, v)) = fast {
                    self.faults.push(SimFault {
                        code: fault::WATCHDOG,
                        text: format!(
                            "trajectory {} ended while moving ({v:.3} rad/s): commands stopped, holding",
                            traj.id
                        ),
                    });
                    self.last_state = ExecutionState::Aborted;
                } else {
                    self.last_state = ExecutionState::Succeeded;
                }
                finished = true;
            }
        }
        if finished {
            self.traj = None;
            self.hold_here();
        }
        let kp = self.params.position_gain;
        let wv = std::f64::consts::TAU * self.params.velocity_bandwidth_hz;
        for v in 0..self.setpoint.len() {
            let Some((p, s)) = &self.joints[v] else { continue };
            let vmax = p.speed_unloaded;
            let v_ref = (self.vel_ref[v] + kp * (self.setpoint[v] - s.q)).clamp(-vmax, vmax);
            let err = v_ref - s.qd;
            self.integral[v] = (self.integral[v] + err * dt).clamp(-0.5, 0.5);
            let kv = p.inertia_kgm2 * wv;
            let ki = kv * wv / 4.0;
            self.tau_cmd[v] = (self.gravity[v] + kv * err + ki * self.integral[v])
                .clamp(-p.torque_limit_nm, p.torque_limit_nm);
        }
    }

    /// Advances the simulation by one millisecond.
    pub fn step_ms(&mut self) {
        let sub = self.params.substeps_per_ms.max(1);
        let dt = 1e-3 / sub as f64;
        let period_ns = (1e9 / self.params.velocity_loop_hz) as u64;
        for _ in 0..sub {
            if self.time_ns >= self.next_velocity_loop_ns {
                self.velocity_loop(period_ns as f64 * 1e-9);
                self.next_velocity_loop_ns += period_ns;
            }
            for v in 0..self.joints.len() {
                let g = self.gravity[v];
                let tau = self.tau_cmd[v];
                if let Some((p, s)) = &mut self.joints[v] {
                    joint::step(p, s, tau, -g, dt);
                    if s.slipping && !self.clutch_reported[v] {
                        self.clutch_reported[v] = true;
                        let name = self.robot.model.joints[self.robot.model.variables[v]]
                            .name
                            .clone();
                        self.faults.push(SimFault {
                            code: fault::CLUTCH,
                            text: format!("{name}: overload, the slip clutch slipped"),
                        });
                    }
                }
            }
            self.time_ns += (dt * 1e9).round() as u64;
        }
        self.update_kinematics();
        self.step_hands(1e-3);
        for h in 0..2 {
            self.apply_fingers(h);
        }
        self.step_physics();
    }

    /// Fills a joint-state message (positions, velocities, efforts of every variable).
    pub fn fill_joint_state(&self, m: &mut JointStateMsg) {
        let n = self.robot.model.dof().min(MAX_JOINTS);
        m.len = n as u32;
        m.model_fingerprint = self.model_fingerprint;
        for v in 0..n {
            let (q, qd, tau) = match &self.joints[v] {
                Some((_, s)) => (s.q, s.qd, s.tau),
                None => (self.setpoint[v], 0.0, 0.0),
            };
            m.position[v] = q;
            m.velocity[v] = qd;
            m.effort[v] = tau;
        }
    }

    /// `(trajectory id, state, progress, max tracking error)` of the current or last trajectory.
    pub fn execution(&self) -> (u64, ExecutionState, f64, f64) {
        (
            self.last_traj_id,
            self.last_state,
            self.progress,
            self.traj.as_ref().map(|t| t.max_error).unwrap_or(0.0),
        )
    }

    /// The world's shapes at the current object poses (carried objects where the hand is).
    pub fn world_shapes(&self) -> Vec<WorldShape> {
        let mut s: Vec<WorldShape> = world::shapes_of(&self.scene)
            .into_iter()
            .filter(|w| w.object.is_none())
            .collect();
        s.extend(
            self.objects
                .iter()
                .map(|o| WorldShape::object(o.id, o.kind, o.dimensions, o.base_from_object)),
        );
        s
    }

    /// Palm and bottom-of-hand range readings of a hand: `(palm, bottom)`, each `None` when
    /// nothing is within reach. Noise from the simulator's seeded generator.
    pub fn range_readings(&mut self, arm: Arm) -> (Option<f64>, Option<f64>) {
        use rand::Rng;
        let side = if arm == Arm::Right { "right" } else { "left" };
        let shapes = self.world_shapes();
        let mut read = |link: &str| -> Option<f64> {
            let l = self.robot.model.link_index(&format!("{side}_{link}"))?;
            let p = self.poses[l];
            let dir = p.rotation * Vector3::z();
            let (t, _, _) = world::cast_all(&shapes, &p.translation.vector, &dir, self.params.range_max_m)?;
            let sigma = self.params.range_noise_a + self.params.range_noise_b * t;
            let (a, b): (f64, f64) = (self.rng.random::<f64>().max(1e-12), self.rng.random::<f64>());
            let g = (-2.0 * a.ln()).sqrt() * (std::f64::consts::TAU * b).cos();
            Some((t + g * sigma).max(0.0))
        };
        (read("palm_range_link"), read("bottom_range_link"))
    }

    /// Finger closure (the actuated joint's) of a hand, and whether it holds an object.
    pub fn hand_state(&self, arm: Arm) -> (f64, Option<u32>) {
        let h = &self.hands[arm as usize];
        (h.fingers[0], h.holding.map(|x| x.0))
    }

    /// Each finger's closure (a, b, thumb) and whether it has stopped on contact.
    pub fn fingers(&self, arm: Arm) -> ([f64; 3], [bool; 3]) {
        let h = &self.hands[arm as usize];
        (h.fingers, h.blocked)
    }

    /// The camera's optical frame in the base frame (from the waist and neck joints).
    pub fn camera_pose(&self) -> Isometry3<f64> {
        let l = self
            .robot
            .model
            .link_index("camera_optical_frame")
            .expect("the robot has a camera");
        let p = self.poses[l];
        to_isometry(&p)
    }

    /// What the camera needs to render a frame now: its pose, the world's shapes with their
    /// labels, the capture stamp and the noise seed.
    pub fn render_job(&self, stamp_ns: u64, seed: u64) -> camera::RenderJob {
        let shapes = self.world_shapes();
        let labels = shapes
            .iter()
            .map(|s| {
                s.object
                    .and_then(|id| self.objects.iter().find(|o| o.id == id))
                    .map(|o| o.label.clone())
                    .unwrap_or_default()
            })
            .collect();
        camera::RenderJob {
            base_from_camera: self.camera_pose(),
            shapes,
            labels,
            stamp_ns,
            seed,
        }
    }

    /// The true object poses and what each hand holds, as the sim publishes them.
    pub fn fill_ground_truth(&self, m: &mut homearm_ipc_types::sim::GroundTruth) {
        use homearm_ipc_types::sim::MAX_TRUTH_OBJECTS;
        let n = self.objects.len().min(MAX_TRUTH_OBJECTS);
        m.n_objects = n as u32;
        for (k, o) in self.objects.iter().take(n).enumerate() {
            let t = o.base_from_object.translation.vector;
            let q = o.base_from_object.rotation;
            m.ids[k] = o.id;
            m.positions[k] = [t.x, t.y, t.z];
            m.quats[k] = [q.i, q.j, q.k, q.w];
        }
        for arm in [Arm::Right, Arm::Left] {
            m.held[arm as usize] = self.hand_state(arm).1.unwrap_or(0);
        }
    }

    /// Ground truth of an object's pose.
    pub fn object_pose(&self, id: u32) -> Option<Isometry3<f64>> {
        self.objects
            .iter()
            .find(|o| o.id == id)
            .map(|o| o.base_from_object)
    }
}
