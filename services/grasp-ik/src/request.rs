//! A whole grasp request (Algorithm 2, lines 1-7): the heuristic's grasp poses for a target, IK
//! solutions for each, collision-filtered, ranked by the weighted distance to the natural
//! configuration (or shuffled, for the paper's natural-versus-random experiment).

use std::path::Path;

use nalgebra::Vector3;
use rand::SeedableRng;
use rand::seq::SliceRandom;

use homearm_scene::{ObjectKind, Scene};
use homearm_urdf::{AcmOptions, AllowedCollisionMatrix, Chain, ModelError, Pose, Robot};

use crate::collision::{SceneCollider, hits_self};
use crate::grasp::{GraspOptions, GraspPose, box_grasps, cylinder_grasps};
use crate::ik::{IkOptions, IkSolver, weighted_distance};

/// Which arm.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    Right,
    Left,
}

impl Side {
    pub fn group(self) -> &'static str {
        match self {
            Side::Right => "right_arm",
            Side::Left => "left_arm",
        }
    }
    /// The arm's group, or the arm with the waist (8 joints, the waist first).
    pub fn group_with(self, torso: bool) -> &'static str {
        match (self, torso) {
            (Side::Right, false) => "right_arm",
            (Side::Left, false) => "left_arm",
            (Side::Right, true) => "right_arm_with_torso",
            (Side::Left, true) => "left_arm_with_torso",
        }
    }
    fn prefix(self) -> &'static str {
        match self {
            Side::Right => "right",
            Side::Left => "left",
        }
    }
}

/// How goals are ordered.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GoalChoice {
    Natural,
    /// Seeded shuffle.
    Random(u64),
}

/// Why a request has no answer.
#[derive(Debug, Clone, PartialEq)]
pub enum GraspFailure {
    UnknownObject(u32),
    /// The target is not standing on a table-like surface.
    NotOnTable(String),
    InvalidTarget(String),
    /// Grasp poses exist but no collision-free IK solution reaches any.
    NoIkSolution,
}

impl std::fmt::Display for GraspFailure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            GraspFailure::UnknownObject(id) => write!(f, "object {id} is not in the scene"),
            GraspFailure::NotOnTable(m) => write!(f, "the target is not on a table: {m}"),
            GraspFailure::InvalidTarget(m) => write!(f, "invalid target: {m}"),
            GraspFailure::NoIkSolution => write!(f, "no collision-free IK solution for any grasp pose"),
        }
    }
}

/// One IK goal.
#[derive(Debug, Clone, PartialEq)]
pub struct Goal {
    /// Joint values of the arm group.
    pub q: Vec<f64>,
    pub weighted_distance: f64,
}

/// One grasp pose with its goals.
#[derive(Debug, Clone, PartialEq)]
pub struct Candidate {
    pub grasp: GraspPose,
    pub goals: Vec<Goal>,
}

/// The answer to a grasp request: candidates in heuristic order, goals sorted within each.
#[derive(Debug, Clone, PartialEq)]
pub struct Answer {
    pub theta_best: f64,
    pub candidates: Vec<Candidate>,
}

impl Answer {
    /// The best `n` goals over all grasp poses, sorted by weighted distance (Algorithm 2, line
    /// 7), ties in heuristic order: the order the planner tries them.
    pub fn ranked_goals(&self, n: usize) -> Vec<(usize, &Goal)> {
        let mut all: Vec<(usize, &Goal)> = self
            .candidates
            .iter()
            .enumerate()
            .flat_map(|(i, c)| c.goals.iter().map(move |g| (i, g)))
            .collect();
        all.sort_by(|a, b| {
            a.1.weighted_distance
                .total_cmp(&b.1.weighted_distance)
                .then(a.0.cmp(&b.0))
        });
        all.truncate(n);
        all
    }
}

/// Settings of a grasp request, each with its default.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RequestOptions {
    pub grasp: GraspOptions,
    pub ik: IkOptions,
    /// IK solutions kept per grasp pose.
    pub solutions_per_grasp: usize,
    /// IK starts per grasp pose (natural and wing first, then random).
    pub attempts_per_grasp: usize,
    /// Keep only goals from which the tool can advance by the standoff along its z (the final
    /// approach a pick servos) in local IK steps (the paper's protocol, the default, plans to
    /// every pre-grasp goal).
    pub require_approach: bool,
    /// When no grasp with the heuristic's approach has a goal, the same grasps again with the
    /// approach tilted down by this much, degrees (reaching far, low objects from above), then
    /// by twice this much, and so on, [`RequestOptions::tilted_approach_tries`] times; 0: never
    /// (the paper's protocol, the default).
    pub tilted_approach_deg: f64,
    /// How many tilted tries (each tilted `tilted_approach_deg` more than the last).
    pub tilted_approach_tries: u32,
}

impl Default for RequestOptions {
    fn default() -> Self {
        Self {
            grasp: GraspOptions::default(),
            ik: IkOptions {
                max_attempts: 1,
                ..IkOptions::default()
            },
            solutions_per_grasp: 8,
            attempts_per_grasp: 10,
            require_approach: false,
            tilted_approach_deg: 0.0,
            tilted_approach_tries: 1,
        }
    }
}

/// Everything a grasp request needs that does not change between requests.
pub struct Grasper {
    pub robot: Robot,
    pub acm: AllowedCollisionMatrix,
    pub options: RequestOptions,
}

/// Step of the approach check, metres (the pick's Cartesian moves step 1 cm too).
const APPROACH_STEP_M: f64 = 0.01;
/// The approach a goal must allow beyond the standoff: the palm-servoed approach may go further
/// (the estimate is a little off), and the arm tracks its plan within a few millimetres; a goal
/// at the very edge of the arm's reach fails there.
const APPROACH_MARGIN_M: f64 = 0.02;

/// How much further back along its approach a grasp pose is tried again when the open hand
/// does not keep clear of the target at the standoff, m.
const BACK_OFF_M: [f64; 2] = [0.015, 0.03];

/// The grasp poses (each with its index) and how far each is backed off: all at the standoff
/// first, then (with a target to keep clear of) each backed off by [`BACK_OFF_M`], tried only
/// for poses without a goal yet.
fn backed_off(grasps: Vec<GraspPose>, target: bool) -> Vec<(usize, GraspPose, f64)> {
    let backs = if target { &BACK_OFF_M[..] } else { &[] };
    let mut out: Vec<(usize, GraspPose, f64)> = grasps
        .iter()
        .enumerate()
        .map(|(i, g)| (i, g.clone(), 0.0))
        .collect();
    for &b in backs {
        out.extend(grasps.iter().enumerate().map(|(i, g)| {
            let mut g = g.clone();
            let axis = g.base_from_tool.rotation * Vector3::z();
            g.base_from_tool.translation.vector -= axis * b;
            (i, g, b)
        }));
    }
    out
}

/// A goal's open hand keeps this clear of the target, m: the planners plan with the target in
/// their world, and a finger that ends in it would push it before the grasp.
pub const TARGET_CLEARANCE_M: f64 = 0.003;

/// The checks an IK solution of a grasp pose passes to be a goal, with their scratch state.
struct GoalChecks<'a> {
    model: &'a homearm_urdf::RobotModel,
    acm: &'a AllowedCollisionMatrix,
    chain: &'a Chain,
    /// The scene but the target.
    collider: SceneCollider,
    /// The target alone, when there is one.
    target: Option<SceneCollider>,
    /// The links the chain moves.
    links: Vec<usize>,
    approach: IkSolver,
    q: Vec<f64>,
    poses: Vec<Pose>,
}

impl GoalChecks<'_> {
    /// Forward kinematics of the chain at `qa` (the rest of the robot as held).
    fn place(&mut self, qa: &[f64]) {
        self.chain.scatter(qa, &mut self.q);
        self.model.forward_kinematics(&self.q, &mut self.poses);
    }

    /// Off the scene but the target, and off the robot's own body.
    fn clear(&self) -> bool {
        !self.collider.hits_scene(self.model, &self.poses, &self.links)
            && !hits_self(self.model, self.acm, &self.poses, &self.links)
    }

    /// The arm at `qa` is clear, and the open hand keeps [`TARGET_CLEARANCE_M`] from the target.
    fn goal_clear(&mut self, qa: &[f64]) -> bool {
        self.place(qa);
        self.clear()
            && self
                .target
                .as_ref()
                .is_none_or(|t| t.clear_of(self.model, &self.poses, &self.links, TARGET_CLEARANCE_M))
    }

    /// The tool can advance `approach_m` along its z from `tool` (at `qa`) in IK steps of
    /// [`APPROACH_STEP_M`], and each step of the approach the pick makes (the last
    /// [`APPROACH_MARGIN_M`] is for reach only) is clear but for the target (the close goes on
    /// from its end).
    fn approach_clear(&mut self, tool: &Pose, qa: &[f64], approach_m: f64) -> bool {
        let axis = tool.rotation * Vector3::z();
        let steps = (approach_m / APPROACH_STEP_M).ceil() as usize;
        let mut here = qa.to_vec();
        (1..=steps).all(|k| {
            let advance = approach_m * k as f64 / steps as f64;
            let mut target = *tool;
            target.translation.vector += axis * advance;
            let Some(next) = self.approach.descend(&target, here.clone()) else {
                return false;
            };
            here = next;
            if advance > approach_m - APPROACH_MARGIN_M + 1e-9 {
                return true;
            }
            self.place(&here);
            self.clear()
        })
    }
}

impl Grasper {
    /// Loads the allowed-collision matrix from `cache_dir` (computing it once if needed).
    pub fn new(robot: Robot, options: RequestOptions, cache_dir: &Path) -> Result<Self, ModelError> {
        let acm = AllowedCollisionMatrix::load_or_compute(&robot.model, &AcmOptions::default(), cache_dir)?;
        Ok(Self { robot, acm, options })
    }

    /// Joint 3's position (the upper-arm centre) in the arm's ready (wing) configuration.
    pub fn joint3_in_wing(&self, side: Side, q_full: &[f64]) -> Result<Vector3<f64>, ModelError> {
        let m = &self.robot.model;
        let chain = self.robot.group(side.group())?;
        let mut q = q_full.to_vec();
        chain.scatter(self.robot.named_config(side.group(), "wing")?, &mut q);
        let poses = m.link_poses(&q);
        let j3 = m.require_joint(&format!("{}_j3", side.prefix()))?;
        Ok((poses[m.joints[j3].parent] * m.joints[j3].parent_from_joint)
            .translation
            .vector)
    }

    /// Links moved by the arm group: everything below its first joint.
    fn moving_links(&self, chain: &Chain) -> Vec<usize> {
        let m = &self.robot.model;
        let first = m.joints[chain.joints[0]].child;
        (0..m.links.len())
            .filter(|&l| l == first || m.path(first, l).is_ok())
            .collect()
    }

    /// Grasp poses, IK goals, filtering and ranking for object `object` of `scene`, with the rest
    /// of the robot at `q_full` (model variables).
    pub fn request(
        &self,
        scene: &Scene,
        object: u32,
        side: Side,
        choice: GoalChoice,
        q_full: &[f64],
    ) -> Result<Answer, GraspFailure> {
        self.request_with(scene, object, side, false, choice, q_full)
    }

    /// [`Grasper::request`], with `torso`: goals for the arm with the waist (8 joints, the waist
    /// first), which reach further; the heuristic's angles still come from the arm's joint 3 in
    /// wing.
    pub fn request_with(
        &self,
        scene: &Scene,
        object: u32,
        side: Side,
        torso: bool,
        choice: GoalChoice,
        q_full: &[f64],
    ) -> Result<Answer, GraspFailure> {
        let o = scene.object(object).ok_or(GraspFailure::UnknownObject(object))?;
        let surface = scene.file.surfaces.iter().find(|s| s.name == o.surface);
        if !surface.is_some_and(|s| {
            matches!(
                s.kind,
                homearm_scene::SurfaceKind::Table
                    | homearm_scene::SurfaceKind::Counter
                    | homearm_scene::SurfaceKind::Shelf
            )
        }) {
            return Err(GraspFailure::NotOnTable(format!(
                "object {object} stands on '{}'",
                o.surface
            )));
        }
        let group = side.group_with(torso);
        let chain = self
            .robot
            .group(group)
            .map_err(|e| GraspFailure::InvalidTarget(e.to_string()))?;
        let j3 = self
            .joint3_in_wing(side, q_full)
            .map_err(|e| GraspFailure::InvalidTarget(e.to_string()))?;
        let mut go = self.options.grasp;
        if side == Side::Left {
            go.wrist_offset_deg = -go.wrist_offset_deg;
        }
        let mut answer = self.object_grasps(scene, o, group, chain, &j3, go, choice, q_full);
        let level = go.approach_elevation_deg;
        for k in 1..=self.options.tilted_approach_tries {
            let tilt = self.options.tilted_approach_deg * f64::from(k);
            if tilt <= level || !matches!(answer, Err(GraspFailure::NoIkSolution)) {
                break;
            }
            go.approach_elevation_deg = tilt;
            answer = self.object_grasps(scene, o, group, chain, &j3, go, choice, q_full);
        }
        answer
    }

    /// The heuristic's grasps of object `o` with options `go`, and their goals.
    #[allow(clippy::too_many_arguments)]
    fn object_grasps(
        &self,
        scene: &Scene,
        o: &homearm_scene::PlacedObject,
        group: &str,
        chain: &Chain,
        j3: &Vector3<f64>,
        go: crate::grasp::GraspOptions,
        choice: GoalChoice,
        q_full: &[f64],
    ) -> Result<Answer, GraspFailure> {
        let object = o.id;
        let c = o.base_from_object.translation.vector;
        let (theta_best, grasps) = match o.kind {
            ObjectKind::Cylinder => {
                if !crate::grasp::cylinder_fits_open_hand(o.dimensions[0]) {
                    return Err(GraspFailure::InvalidTarget(format!(
                        "object {object} is a cylinder {:.0} mm across: wider than the open hand",
                        o.dimensions[0] * 2e3
                    )));
                }
                let bottom = c - Vector3::z() * (o.dimensions[1] / 2.0);
                cylinder_grasps(j3, &bottom, o.dimensions[1], &go)
            }
            ObjectKind::Box => {
                let width = o.dimensions[0].min(o.dimensions[1]);
                if crate::grasp::box_grasp_depth(width).is_none() {
                    return Err(GraspFailure::InvalidTarget(format!(
                        "object {object} is a box {:.0} mm across its narrow side: wider than the open hand",
                        width * 1e3
                    )));
                }
                let bottom = c - Vector3::z() * (o.dimensions[2] / 2.0);
                let yaw = o.base_from_object.rotation.euler_angles().2;
                box_grasps(j3, &bottom, yaw, o.dimensions, &go)
            }
        };
        self.solve(
            scene,
            Some(object),
            group,
            chain,
            theta_best,
            grasps,
            choice,
            q_full,
            if self.options.require_approach {
                go.standoff_m + APPROACH_MARGIN_M
            } else {
                0.0
            },
        )
    }

    /// IK goals for a given tool pose (a pose target: no heuristic), ranked the same way.
    pub fn request_pose(
        &self,
        scene: &Scene,
        pose: &Pose,
        side: Side,
        choice: GoalChoice,
        q_full: &[f64],
    ) -> Result<Answer, GraspFailure> {
        let chain = self
            .robot
            .group(side.group())
            .map_err(|e| GraspFailure::InvalidTarget(e.to_string()))?;
        let z = pose.rotation * Vector3::z();
        let theta = z.y.atan2(z.x);
        let grasps = vec![GraspPose {
            theta_rad: theta,
            base_from_tool: *pose,
        }];
        self.solve(
            scene,
            None,
            side.group(),
            chain,
            theta,
            grasps,
            choice,
            q_full,
            0.0,
        )
    }

    #[allow(clippy::too_many_arguments)]
    /// `approach_m`: the distance the tool must be able to advance along its z from each goal.
    fn solve(
        &self,
        scene: &Scene,
        exclude: Option<u32>,
        group: &str,
        chain: &Chain,
        theta_best: f64,
        grasps: Vec<GraspPose>,
        choice: GoalChoice,
        q_full: &[f64],
        approach_m: f64,
    ) -> Result<Answer, GraspFailure> {
        let m = &self.robot.model;
        let mut chain = chain.clone();
        chain.set_held(m, q_full);
        let natural = self
            .robot
            .named_config(group, "natural")
            .map_err(|e| GraspFailure::InvalidTarget(e.to_string()))?
            .to_vec();
        let wing = self
            .robot
            .named_config(group, "wing")
            .map_err(|e| GraspFailure::InvalidTarget(e.to_string()))?
            .to_vec();
        let weights = homearm_urdf::joint_weights(m, &chain);
        let mut checks = GoalChecks {
            model: m,
            acm: &self.acm,
            chain: &chain,
            collider: SceneCollider::new(scene, exclude),
            // The target itself: the open hand at a goal keeps clear of it (the plan ends
            // there; the servoed approach and the close go on from it).
            target: exclude.map(|id| SceneCollider::object_only(scene, id)),
            links: self.moving_links(&chain),
            // The final approach (the standoff, along the tool's z) must be reachable from a
            // goal in small local steps, or the servoed approach that follows the plan cannot
            // finish.
            approach: IkSolver::new(chain.clone(), self.options.ik),
            q: q_full.to_vec(),
            poses: vec![Pose::identity(); m.links.len()],
        };
        let mut solver = IkSolver::new(chain.clone(), self.options.ik);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(match choice {
            GoalChoice::Random(s) => s,
            GoalChoice::Natural => 0,
        });
        let mut candidates = Vec::new();
        let mut found = vec![false; grasps.len()];
        for (i, g, back) in backed_off(grasps, checks.target.is_some()) {
            if back > 0.0 && found[i] {
                continue;
            }
            // A goal backed off further from the target has that much further to approach.
            let approach_m = if approach_m > 0.0 { approach_m + back } else { 0.0 };
            let sols = solver.solve_many(
                &g.base_from_tool,
                &[natural.clone(), wing.clone()],
                self.options.solutions_per_grasp,
                self.options.attempts_per_grasp,
                |qa| checks.goal_clear(qa) && checks.approach_clear(&g.base_from_tool, qa, approach_m),
            );
            let mut goals: Vec<Goal> = sols
                .into_iter()
                .map(|q| Goal {
                    weighted_distance: weighted_distance(&q, &natural, &weights),
                    q,
                })
                .collect();
            match choice {
                GoalChoice::Natural => {
                    goals.sort_by(|a, b| a.weighted_distance.total_cmp(&b.weighted_distance))
                }
                GoalChoice::Random(_) => goals.shuffle(&mut rng),
            }
            found[i] |= !goals.is_empty();
            if back == 0.0 || !goals.is_empty() {
                candidates.push(Candidate { grasp: g, goals });
            }
        }
        if candidates.iter().all(|c| c.goals.is_empty()) {
            return Err(GraspFailure::NoIkSolution);
        }
        Ok(Answer {
            theta_best,
            candidates,
        })
    }
}
