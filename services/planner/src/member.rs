//! One pool member's logic: a plan request in, its result out. The `homearm-planner` process
//! and `homearm replay --service planner-SEED` both run it.

use std::collections::BTreeMap;
use std::time::Duration;

use homearm_collision::CollisionWorld;
use homearm_ipc_types::command::Group;
use homearm_ipc_types::perception::SceneEstimate;
use homearm_ipc_types::plan::{HeldObject, PlanRequest, PlanResult, SCENE_FILE};
use homearm_ipc_types::replay::{ReplayError, ReplayMessage, ReplayService};
use homearm_ipc_types::{Header, Payload, Source};
use homearm_scene::Scene;
use homearm_scene::perceived::Estimates;
use homearm_urdf::{AcmOptions, AllowedCollisionMatrix, Robot};

use crate::plan::{Method, Planner, PlannerError};
use crate::settings::PlannerSettings;
use crate::termination::Termination;
use crate::wire;
use homearm_collision::held::{HELD_LINK, Held, holding, without_held};

/// A pool member: its method, and a pre-loaded planner per group it has seen.
pub struct PoolMember {
    robot: Robot,
    acm: AllowedCollisionMatrix,
    settings: PlannerSettings,
    scene: Scene,
    /// The latest usable scene estimates; a request's scene is built when it comes, not for
    /// every frame.
    estimates: Estimates,
    pub method: Method,
    /// Index of the seed in the settings (the number of seeds for BiRRT).
    pub seed_index: u32,
    /// The robot outside the planned group when a request does not give it: both arms hanging,
    /// the neck at the table.
    q_default: Vec<f64>,
    planners: BTreeMap<u32, Planner>,
    /// The planner of the last request with a held object: its group, the held object's wire
    /// fields (Debug: exact), and the planner with the object fixed to the hand.
    holding: Option<(u32, String, Planner)>,
    seq: u64,
}

impl PoolMember {
    /// The member for `seed` (a TrajOpt seed of the settings, or `birrt`), warm for the right arm.
    pub fn new(
        robot: Robot,
        settings: PlannerSettings,
        scene: Scene,
        seed: &str,
        cache_dir: &std::path::Path,
    ) -> Result<Self, PlannerError> {
        let method = Method::from_seed_name(seed);
        if method != Method::BiRrt && settings.seed(seed).is_none() {
            let names: Vec<&str> = settings.seeds.iter().map(|s| s.name.as_str()).collect();
            return Err(PlannerError::UnknownSeed {
                given: seed.to_string(),
                accepted: names.join(", "),
            });
        }
        let seed_index = settings
            .seeds
            .iter()
            .position(|s| s.name == seed)
            .unwrap_or(settings.seeds.len()) as u32;
        let acm = AllowedCollisionMatrix::load_or_compute(&robot.model, &AcmOptions::default(), cache_dir)?;
        let q_default = robot.default_configuration()?;
        let mut m = Self {
            robot,
            acm,
            settings,
            scene,
            estimates: Estimates::default(),
            method,
            seed_index,
            q_default,
            planners: BTreeMap::new(),
            holding: None,
            seq: 0,
        };
        m.planner(Group::RightArm)?;
        Ok(m)
    }

    fn planner(&mut self, group: Group) -> Result<&mut Planner, PlannerError> {
        if let std::collections::btree_map::Entry::Vacant(e) = self.planners.entry(group as u32) {
            e.insert(Planner::new(
                &self.robot,
                &self.acm,
                group.name(),
                CollisionWorld::from_scene(&self.scene, None),
                &self.q_default,
                self.settings.clone(),
            )?);
        }
        Ok(self.planners.get_mut(&(group as u32)).expect("inserted"))
    }

    /// The planner for `group` with `held` in its hand (`None`: the group's own planner).
    fn planner_holding(
        &mut self,
        group: Group,
        held: Option<(&Held, &HeldObject)>,
    ) -> Result<&mut Planner, PlannerError> {
        let Some((held, wire)) = held else {
            return self.planner(group);
        };
        let key = format!("{wire:?}");
        let cached = matches!(&self.holding, Some((g, k, _)) if *g == group as u32 && *k == key);
        if !cached {
            let (robot, acm) = holding(&self.robot, &self.acm, group.name(), held)?;
            let p = Planner::new(
                &robot,
                &acm,
                group.name(),
                CollisionWorld::from_scene(&self.scene, None),
                &self.q_default,
                self.settings.clone(),
            )?;
            self.holding = Some((group as u32, key, p));
        }
        Ok(&mut self.holding.as_mut().expect("set").2)
    }

    /// The planner codes this member answers, as its heartbeats announce them.
    pub fn answers_mask(&self) -> u32 {
        wire::answers_mask(&self.method, &self.settings)
    }

    /// The state of a freshly started member: nothing answered yet, and of the estimates only
    /// `latest` (the one its subscriber's history hands a new process), if usable.
    /// Planners are made anew: what they carry from one plan to the next (distance bounds, GJK's
    /// warm directions) starts empty in a new process.
    pub fn restart(&mut self, latest: Option<&SceneEstimate>) {
        self.seq = 0;
        self.estimates.clear();
        self.planners.clear();
        self.holding = None;
        if let Some(e) = latest {
            self.observe_scene(e);
        }
    }

    /// Takes the objects of a usable scene estimate (others are ignored).
    pub fn observe_scene(&mut self, e: &SceneEstimate) {
        self.estimates.observe(e);
    }

    /// The estimate a request plans in: none for [`SCENE_FILE`]; the one with sequence number
    /// `scene_seq` (the newest such, should perception have restarted), else the latest.
    fn estimate_for(&self, scene_seq: u64) -> Option<&SceneEstimate> {
        match scene_seq {
            SCENE_FILE => None,
            seq => self.estimates.named(seq),
        }
    }

    /// The member's result for a (validated) request, header included but for the send stamp and
    /// pid; `None` when the request is for another planner, or its group cannot be planned.
    pub fn answer(
        &mut self,
        r: &PlanRequest,
        stamp_ns: u64,
    ) -> Result<Option<Box<PlanResult>>, PlannerError> {
        if !wire::answers(&self.method, r.planner, &self.settings) {
            return Ok(None);
        }
        let group = Group::from_code(r.group).unwrap_or(Group::RightArm);
        let term = Termination::after(Duration::from_nanos(r.deadline_ns.max(1)));
        // The rest of the robot as the request says, else both arms hanging.
        let q_default = if r.n_robot as usize == self.q_default.len() {
            r.robot[..r.n_robot as usize].to_vec()
        } else {
            self.q_default.clone()
        };
        let method = self.method.clone();
        // Perception's objects, with cut ones grown and the unseen table as columns (what members
        // plan in), and as seen.
        let perceived = self.estimate_for(r.scene_seq).and_then(|e| {
            use homearm_scene::perceived::{planning_scene, with_perceived_objects};
            Some((
                planning_scene(&self.scene, e)?,
                with_perceived_objects(&self.scene, e, false)?,
            ))
        });
        let file_scene = self.scene.clone();
        let held = Held::from_wire(&r.held);
        let p = self.planner_holding(group, held.as_ref().map(|h| (h, &r.held)))?;
        let (start, goals) = wire::request_states(r);
        let mut q_base = q_default;
        if start.len() == p.checker.chain.dof() {
            p.checker.chain.scatter(&start, &mut q_base);
        }
        p.set_base(&q_base);
        // A held object is left out of the world where it is at the start (in the hand).
        let held_at_start = held
            .as_ref()
            .and_then(|h| Some((h, p.link_pose_at(&start, HELD_LINK)?)));
        let strip = |mut s: Scene| {
            if let Some((h, pose)) = &held_at_start {
                without_held(&mut s, h, pose);
            }
            s
        };
        let scene = match perceived {
            Some((grown, seen)) => p.ungrow_around(&start, &goals, &strip(grown), &strip(seen)),
            None => strip(file_scene),
        };
        // The target is in the world too: the open hand must not touch it before the grasp
        // (grasp-ik's goals keep clear of it).
        p.set_world(CollisionWorld::from_scene(&scene, None))?;
        let plan = p.plan(&start, &goals, &method, &term);
        let mut out = PlanResult::boxed_zeroed();
        wire::fill_result(&plan, r.request_id, self.seed_index, &mut out);
        self.seq += 1;
        out.header = Header::answer(
            Source::Planner,
            self.seed_index,
            self.seq,
            stamp_ns,
            r.header.stamp_ns,
        );
        Ok(Some(out))
    }
}

/// `homearm replay --service planner-SEED`: the member's logic on recorded requests. Planning
/// times (`plan_ns`, the stage profile's times; not its QP count) are not part of the output
/// contract and are not compared; only this member's
/// recorded results (by the header's instance) are.
pub struct PlannerReplay {
    pub member: PoolMember,
    name: &'static str,
    /// The last scene estimate seen, usable or not (what a restarted member's subscriber gets).
    last_scene: Option<Box<SceneEstimate>>,
}

impl PlannerReplay {
    pub fn new(member: PoolMember) -> Self {
        let name: &'static str = Box::leak(format!("planner-{}", member.method.seed_name()).into_boxed_str());
        Self {
            member,
            name,
            last_scene: None,
        }
    }
}

/// Byte ranges of the times in a `PlanResult`: `plan_ns` and the profile's times.
fn time_ranges() -> [std::ops::Range<usize>; 2] {
    use homearm_ipc_types::plan::StageProfile;
    let plan = std::mem::offset_of!(PlanResult, plan_ns);
    let profile = std::mem::offset_of!(PlanResult, profile);
    [
        plan..plan + 8,
        profile..profile + std::mem::offset_of!(StageProfile, qps),
    ]
}

impl ReplayService for PlannerReplay {
    fn name(&self) -> &'static str {
        self.name
    }
    fn inputs(&self) -> Vec<&'static str> {
        vec!["planner/request", "perception/scene"]
    }
    fn outputs(&self) -> Vec<&'static str> {
        vec!["planner/result"]
    }
    fn handle(&mut self, input: &ReplayMessage) -> Result<Vec<ReplayMessage>, ReplayError> {
        if input.topic == "perception/scene" {
            if let Some(e) = SceneEstimate::from_bytes(&input.data).filter(|e| e.validate().is_ok()) {
                self.member.observe_scene(&e);
                self.last_scene = Some(e);
            }
            return Ok(Vec::new());
        }
        // Invalid requests are dropped at the service's edge, as live.
        let Some(r) = PlanRequest::from_bytes(&input.data).filter(|r| r.validate().is_ok()) else {
            return Ok(Vec::new());
        };
        Ok(self
            .member
            .answer(&r, input.time_ns)
            .map_err(|e| ReplayError::Service {
                service: self.name().to_string(),
                why: e.to_string(),
            })?
            .map(|out| ReplayMessage {
                topic: "planner/result".into(),
                time_ns: input.time_ns,
                data: out.as_bytes().to_vec(),
            })
            .into_iter()
            .collect())
    }
    fn restart(&mut self) -> Result<(), ReplayError> {
        self.member.restart(self.last_scene.as_deref());
        Ok(())
    }
    fn owns(&self, _topic: &str, data: &[u8]) -> bool {
        PlanResult::from_bytes(data).is_some_and(|r| r.header.instance == self.member.seed_index)
    }
    fn normalize(&self, _topic: &str, data: &mut [u8]) {
        if data.len() == std::mem::size_of::<PlanResult>() {
            for r in time_ranges() {
                data[r].fill(0);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use homearm_ipc_types::perception::SceneStatus;
    use homearm_ipc_types::plan::{LATEST_SCENE, PlanOutcome, PlannerKind};
    use homearm_scene::perceived::{CUT_EXTRA_HEIGHT_M, KEPT_ESTIMATES};
    use std::path::Path;

    fn config(file: &str) -> std::path::PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../config")
            .join(file)
    }

    /// A right-arm request from hang to wing, with `robot` around the arm when given.
    fn request(m: &PoolMember, robot: Option<&[f64]>) -> Box<PlanRequest> {
        let chain = m.robot.group("right_arm").unwrap();
        let mut r = PlanRequest::boxed_zeroed();
        r.request_id = 1;
        r.deadline_ns = 5_000_000_000;
        r.scene_seq = SCENE_FILE;
        r.group = Group::RightArm as u32;
        r.planner = PlannerKind::TrajOpt as u32;
        r.target_object_id = homearm_ipc_types::perception::NO_OBJECT;
        r.n_joints = chain.dof() as u32;
        r.start[..7].copy_from_slice(m.robot.named_config("right_arm", "hang").unwrap());
        r.n_goals = 1;
        r.goals[0][..7].copy_from_slice(m.robot.named_config("right_arm", "wing").unwrap());
        if let Some(q) = robot {
            r.n_robot = q.len() as u32;
            r.robot[..q.len()].copy_from_slice(q);
        }
        r
    }

    /// The request's configuration of the rest of the robot is the one planned around: the same
    /// arm move succeeds with the robot the member assumes, and its goal (wing) is in collision
    /// with the table once the request says the waist is bent fully forward.
    #[test]
    fn requests_place_the_rest_of_the_robot() {
        let robot = Robot::from_settings(&config("robot.toml")).unwrap();
        let settings = PlannerSettings::load(&config("planner.toml")).unwrap();
        let scene = Scene::load(&config("scenes/kitchen_table.toml")).unwrap();
        let cache = std::env::temp_dir().join(format!("homearm-member-test-{}", std::process::id()));
        let mut m = PoolMember::new(robot.clone(), settings, scene, "straight", &cache).unwrap();
        let outcome = |m: &mut PoolMember, r: &PlanRequest| {
            let out = m.answer(r, 0).unwrap().expect("a TrajOpt member answers TrajOpt");
            out.outcome
        };
        let default = m.q_default.clone();
        let r = request(&m, Some(&default));
        let unset = request(&m, None);
        assert_eq!(outcome(&mut m, &r), outcome(&mut m, &unset));
        assert_eq!(
            outcome(&mut m, &r),
            homearm_ipc_types::plan::PlanOutcome::Success as u32
        );
        let mut bent = default.clone();
        let waist = robot.model.require_joint("waist_joint").unwrap();
        let upper = robot.model.joints[waist].limits.upper;
        robot.group("torso").unwrap().scatter(&[upper], &mut bent);
        let r = request(&m, Some(&bent));
        assert_eq!(
            outcome(&mut m, &r),
            homearm_ipc_types::plan::PlanOutcome::GoalInCollision as u32
        );
        let _ = std::fs::remove_dir_all(cache);
    }

    /// A request's held object is planned with: hang to wing succeeds with nothing held and
    /// with a small box in the hand; a held board 1.2 m long is in collision where it hangs.
    /// The member keeps one holding planner, made anew when the held object changes.
    #[test]
    fn requests_plan_with_the_held_object() {
        use homearm_ipc_types::plan::HeldKind;
        let robot = Robot::from_settings(&config("robot.toml")).unwrap();
        let settings = PlannerSettings::load(&config("planner.toml")).unwrap();
        let scene = Scene::load(&config("scenes/kitchen_table.toml")).unwrap();
        let cache = std::env::temp_dir().join(format!("homearm-member-held-{}", std::process::id()));
        let mut m = PoolMember::new(robot, settings, scene, "straight", &cache).unwrap();
        let mut r = request(&m, None);
        let mut outcome = |r: &PlanRequest| m.answer(r, 0).unwrap().expect("answers").outcome;
        assert_eq!(outcome(&r), PlanOutcome::Success as u32);
        r.held.kind = HeldKind::Box as u32;
        r.held.object_id = homearm_ipc_types::perception::NO_OBJECT;
        r.held.tip_from_object_quat = [0.0, 0.0, 0.0, 1.0];
        r.held.dimensions = [0.04, 0.04, 0.04];
        assert!(r.validate().is_ok());
        assert_eq!(outcome(&r), PlanOutcome::Success as u32);
        r.held.dimensions = [1.2, 0.04, 0.04];
        assert_eq!(outcome(&r), PlanOutcome::StartInCollision as u32);
        let _ = std::fs::remove_dir_all(cache);
    }

    /// A cut object grown over where the arm starts (the grown part is only assumed) is planned
    /// around at its seen size; seen that tall, the same request starts in collision.
    #[test]
    fn a_grown_cut_object_around_the_start_is_taken_as_seen() {
        let robot = Robot::from_settings(&config("robot.toml")).unwrap();
        let settings = PlannerSettings::load(&config("planner.toml")).unwrap();
        let scene = Scene::load(&config("scenes/kitchen_table.toml")).unwrap();
        let cache = std::env::temp_dir().join(format!("homearm-member-grown-{}", std::process::id()));
        let mut m = PoolMember::new(robot.clone(), settings, scene.clone(), "straight", &cache).unwrap();
        let mut r = request(&m, None);
        r.scene_seq = 7;
        // The hanging hand's origin; a seen stub 8 cm under it, grown 15 cm up around it.
        let hand = {
            let p = m.planner(Group::RightArm).unwrap();
            let mut ws = p.checker.workspace();
            p.checker
                .set_configuration(robot.named_config("right_arm", "hang").unwrap(), &mut ws);
            ws.poses[p.ee_link].translation.vector
        };
        // Perception saw 10 cm of a stub whose bottom is 18 cm under the hand and flags it cut:
        // members grow it 15 cm, around the hand.
        let mut e = SceneEstimate::boxed_zeroed();
        e.status = SceneStatus::Ok as u32;
        e.n_objects = 1;
        let o = &mut e.objects[0];
        o.id = 42;
        o.kind = homearm_ipc_types::perception::ObjectKind::Cylinder as u32;
        o.position = [hand.x, hand.y, hand.z - 0.13];
        o.quat = [0.0, 0.0, 0.0, 1.0];
        o.dimensions = [0.03, 0.1, 0.0];
        o.flags = homearm_ipc_types::perception::OBJECT_TOO_CLOSE;
        let outcome = |m: &mut PoolMember| m.answer(&r, 0).unwrap().expect("answers").outcome;
        m.observe_scene(&e);
        assert_eq!(outcome(&mut m), PlanOutcome::Success as u32);
        // Seen as tall as the grown one, the same stub is where the arm starts.
        e.objects[0].dimensions[1] = 0.1 + CUT_EXTRA_HEIGHT_M;
        e.objects[0].position[2] += CUT_EXTRA_HEIGHT_M / 2.0;
        e.objects[0].flags = 0;
        m.observe_scene(&e);
        assert_eq!(outcome(&mut m), PlanOutcome::StartInCollision as u32);
        let _ = std::fs::remove_dir_all(cache);
    }

    /// The view of our robot's camera at its default configuration (waist upright, neck at its
    /// default tilt), as perception reports it.
    fn robot_view(robot: &Robot) -> homearm_ipc_types::perception::CameraView {
        let q = robot.default_configuration().unwrap();
        let mut poses = vec![homearm_urdf::Pose::identity(); robot.model.links.len()];
        robot.model.forward_kinematics(&q, &mut poses);
        let camera = robot.model.require_link("camera_optical_frame").unwrap();
        homearm_scene::perceived::r200_view(&homearm_urdf::geometry::to_isometry(&poses[camera]))
    }

    /// The camera does not see the table's right side, over which the hand stands at wing: the
    /// column assumed there is lowered under the hand where the arm starts or must end (hang to
    /// wing plans), and kept at full height where the arm neither starts nor ends.
    #[test]
    fn unseen_columns_are_lowered_where_the_arm_starts_or_ends() {
        use homearm_scene::perceived::{UNSEEN_HEIGHT_M, planning_scene, with_perceived_objects};
        let robot = Robot::from_settings(&config("robot.toml")).unwrap();
        let settings = PlannerSettings::load(&config("planner.toml")).unwrap();
        let scene = Scene::load(&config("scenes/kitchen_table.toml")).unwrap();
        let cache = std::env::temp_dir().join(format!("homearm-member-unseen-{}", std::process::id()));
        let mut m = PoolMember::new(robot.clone(), settings, scene.clone(), "straight", &cache).unwrap();
        let mut e = SceneEstimate::boxed_zeroed();
        e.status = SceneStatus::Ok as u32;
        e.view = robot_view(&robot);
        let hang = robot.named_config("right_arm", "hang").unwrap().to_vec();
        let wing = robot.named_config("right_arm", "wing").unwrap().to_vec();
        let grown = planning_scene(&scene, &e).unwrap();
        let seen = with_perceived_objects(&scene, &e, false).unwrap();
        let p = m.planner(Group::RightArm).unwrap();
        let full = Scene {
            boxes: Vec::new(),
            ..grown.clone()
        };
        assert!(
            !p.touched(&wing, &full).is_empty(),
            "at wing the hand is over an unseen side"
        );
        assert!(p.touched(&hang, &full).is_empty());
        let from_hang = p.ungrow_around(&hang, &[], &grown, &seen);
        assert_eq!(from_hang.unseen, grown.unseen, "nothing where the arm hangs");
        let to_wing = p.ungrow_around(&hang, std::slice::from_ref(&wing), &grown, &seen);
        let lowered = Scene {
            boxes: Vec::new(),
            ..to_wing.clone()
        };
        assert!(p.touched(&wing, &lowered).is_empty());
        let low: Vec<_> = to_wing
            .unseen
            .iter()
            .filter(|(_, b)| b.half_extents.z < UNSEEN_HEIGHT_M / 2.0)
            .collect();
        assert!(
            !low.is_empty() && low.len() < to_wing.unseen.len(),
            "only those under the hand"
        );
        for (_, b) in &to_wing.unseen {
            let bottom = b.base_from_box.translation.z - b.half_extents.z;
            assert!(
                (bottom - 0.74).abs() < 1e-9,
                "lowered columns still stand on the table"
            );
        }
        let mut r = request(&m, None);
        r.scene_seq = 7;
        m.observe_scene(&e);
        let out = m.answer(&r, 0).unwrap().expect("answers");
        assert_eq!(out.outcome, PlanOutcome::Success as u32);
        let _ = std::fs::remove_dir_all(cache);
    }

    /// A request names the estimate its goals came from: the member plans among that one's
    /// objects, though a later one has arrived; a request naming one it no longer holds, or
    /// none, plans in the latest; the scene file's requests in neither.
    #[test]
    fn a_request_plans_in_the_estimate_it_names() {
        let robot = Robot::from_settings(&config("robot.toml")).unwrap();
        let settings = PlannerSettings::load(&config("planner.toml")).unwrap();
        let scene = Scene::load(&config("scenes/kitchen_table.toml")).unwrap();
        let cache = std::env::temp_dir().join(format!("homearm-member-pinned-{}", std::process::id()));
        let mut m = PoolMember::new(robot, settings, scene, "straight", &cache).unwrap();
        let estimate = |seq: u64| {
            let mut e = SceneEstimate::boxed_zeroed();
            e.header.seq = seq;
            e.status = SceneStatus::Ok as u32;
            e
        };
        for seq in 1..=(KEPT_ESTIMATES as u64 + 3) {
            m.observe_scene(&estimate(seq));
        }
        let latest = KEPT_ESTIMATES as u64 + 3;
        let named = |m: &PoolMember, s: u64| m.estimate_for(s).map(|e| e.header.seq);
        assert_eq!(named(&m, 10), Some(10));
        assert_eq!(named(&m, LATEST_SCENE), Some(latest));
        assert_eq!(named(&m, 2), Some(latest), "dropped: the oldest go first");
        assert_eq!(named(&m, SCENE_FILE), None);
        m.restart(None);
        assert_eq!(named(&m, 10), None);
        let _ = std::fs::remove_dir_all(cache);
    }
}
