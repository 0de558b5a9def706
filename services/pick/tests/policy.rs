//! The pick policy's decisions, each branch driven directly: a scripted world answers its
//! commands (the sim executes every trajectory at once, grasp-ik and the pool answer as each
//! test says) and gives it the inputs it waits for. No processes, no IPC.

use std::collections::VecDeque;

use homearm_ipc_types::Payload;
use homearm_ipc_types::command::{Group, HandMode};
use homearm_ipc_types::grasp::{GraspRequest, GraspStatus, IkGoals};
use homearm_ipc_types::perception::{ObjectEstimate, ObjectKind, SceneEstimate, SceneStatus};
use homearm_ipc_types::plan::{PlanRequest, PlanResult, PlannerKind, PoolRace};
use homearm_ipc_types::sim::{Arm, ExecutionState, GroundTruth, HandRange, JointState, TrajectoryStatus};
use homearm_ipc_types::wire::Label;
use homearm_pick::{
    Command, Event, Input, Kind, PickModel, PickOutcome, PickPolicy, PickReport, PickStart, TargetChoice,
};
use homearm_planner::Outcome;
use homearm_urdf::Robot;

const TABLE_Z: f64 = 0.8;
const PLANNER_PID: u32 = 4242;

type GraspScript = Box<dyn FnMut(&GraspRequest, &Robot) -> Box<IkGoals>>;

/// The rest of the system as the policy sees it.
struct World {
    robot: Robot,
    /// The whole configuration (model joint order).
    q: Vec<f64>,
    now: u64,
    commands: Vec<Command>,
    queued: VecDeque<Input>,
    objects: Vec<ObjectEstimate>,
    scenes: bool,
    /// Estimates given so far (each one's header sequence number is its count), and per plan
    /// request the scene it named and the estimate given last before it.
    scenes_given: u64,
    plan_scenes: Vec<(u64, u64)>,
    grasp: GraspScript,
    /// The outcome of each plan request in turn (then Success).
    plans: VecDeque<Outcome>,
    /// Whether each closing of the hand holds the object (then true).
    holds: VecDeque<bool>,
    closure: f64,
    holding: bool,
    /// The hand commanded last, the group moved last, and the tool's height when the hand
    /// closed on the object.
    arm: Arm,
    group: Group,
    grasp_z: f64,
    /// The sim process's pid (and start epoch) in its messages' headers; the trajectory
    /// command (counted from 1) on which the sim dies and a new one starts, and when.
    sim_pid: u32,
    restart_on_trajectory: Option<usize>,
    trajectories: usize,
    restarted_ns: Option<u64>,
    /// The sim dies and a new one, resumed from its checkpoint (the arm where it was), starts
    /// as the first grasp request goes out (the arm at rest), or as the first plan request
    /// goes out (the pick reads no sim message until it moves).
    restart_on_first_grasp: bool,
    restart_on_first_plan: bool,
}

impl World {
    /// A message's header as the sim process of now sends it.
    fn stamp_as_sim(&self, h: &mut homearm_ipc_types::Header) {
        (h.publisher_pid, h.epoch, h.stamp_ns) = (self.sim_pid, self.sim_pid * 10, self.now);
    }
}

fn model() -> PickModel {
    PickModel::load(&homearm_test_support::config_dir()).expect("the repository's config loads")
}

fn bottle() -> ObjectEstimate {
    let mut e = SceneEstimate::boxed_zeroed();
    let o = &mut e.objects[0];
    o.id = 2;
    o.kind = ObjectKind::Cylinder as u32;
    o.label = Label::new("bottle");
    o.position = [0.58, -0.2, 0.84];
    o.quat = [0.0, 0.0, 0.0, 1.0];
    o.dimensions = [0.035, 0.19, 0.0];
    *o
}

/// A grasp pose quaternion (x, y, z, w) whose approach (z axis) tilts `tilt_deg` below
/// horizontal: a turn about y by 90 degrees plus the tilt.
fn approach_quat(tilt_deg: f64) -> [f64; 4] {
    let half = (90.0 + tilt_deg).to_radians() / 2.0;
    [0.0, half.sin(), 0.0, half.cos()]
}

/// The group's configuration with its tool at a grasp in front of its shoulder (table height,
/// approaching forward, tilted down by `tilt_deg`), solved from ready.
fn grasp_q(robot: &Robot, group: Group, tilt_deg: f64) -> Vec<f64> {
    let chain = robot.group(group.name()).unwrap().clone();
    let ready = robot.named_config(group.name(), "wing").unwrap().to_vec();
    let side = if matches!(group, Group::LeftArm | Group::LeftArmWithTorso) {
        1.0
    } else {
        -1.0
    };
    let tilt = tilt_deg.to_radians();
    let rotation = nalgebra::Rotation3::from_axis_angle(
        &nalgebra::Vector3::y_axis(),
        std::f64::consts::FRAC_PI_2 + tilt,
    );
    let target = homearm_urdf::Pose::from_parts(nalgebra::Translation3::new(0.5, side * 0.2, 0.9), rotation);
    let mut ik = homearm_grasp_ik::ik::IkSolver::new(chain, homearm_grasp_ik::ik::IkOptions::default());
    ik.solve(&target, &ready).expect("the test grasp is reachable")
}

/// Goals of the requested group, one per (grasp index, tilt).
fn goals(r: &GraspRequest, robot: &Robot, poses: &[(u32, f64)]) -> Box<IkGoals> {
    let group = group_of(r.arm, r.with_torso == 1);
    let mut g = IkGoals::boxed_zeroed();
    g.request_id = r.request_id;
    g.status = GraspStatus::Ok as u32;
    g.n_goals = poses.len() as u32;
    for (k, &(index, tilt)) in poses.iter().enumerate() {
        let q = grasp_q(robot, group, tilt);
        let goal = &mut g.goals[k];
        goal.q[..q.len()].copy_from_slice(&q);
        goal.n_joints = q.len() as u32;
        goal.grasp_index = index;
        goal.grasp_position = r.target_position;
        goal.grasp_quat = approach_quat(tilt);
    }
    g
}

fn group_of(arm: u32, torso: bool) -> Group {
    match (arm == Arm::Left as u32, torso) {
        (false, false) => Group::RightArm,
        (true, false) => Group::LeftArm,
        (false, true) => Group::RightArmWithTorso,
        (true, true) => Group::LeftArmWithTorso,
    }
}

impl World {
    fn new() -> Self {
        let robot = model().robot;
        let q = robot.default_configuration().unwrap();
        Self {
            robot,
            q,
            now: 1_000_000_000,
            commands: Vec::new(),
            queued: VecDeque::new(),
            objects: vec![bottle()],
            scenes: true,
            scenes_given: 0,
            plan_scenes: Vec::new(),
            grasp: Box::new(|r, robot| goals(r, robot, &[(0, 0.0)])),
            plans: VecDeque::new(),
            holds: VecDeque::new(),
            closure: homearm_sim::FINGER_OPEN,
            holding: false,
            arm: Arm::Right,
            group: Group::RightArm,
            grasp_z: 0.0,
            sim_pid: 100,
            restart_on_trajectory: None,
            trajectories: 0,
            restarted_ns: None,
            restart_on_first_grasp: false,
            restart_on_first_plan: false,
        }
    }

    fn tool_z(&self) -> f64 {
        let chain = self.robot.group(self.group.name()).unwrap();
        chain.fk(&chain.gather(&self.q)).translation.z
    }

    /// Executes, grasps and plans as each command asks.
    fn answer(&mut self, c: Command) {
        match &c {
            Command::Trajectory(_) if self.restart_on_trajectory == Some(self.trajectories + 1) => {
                // The sim dies as it starts the move; the new one stands at hang and reports
                // being idle.
                self.trajectories += 1;
                self.sim_pid += 1;
                self.restarted_ns = Some(self.now);
                self.q = self.robot.default_configuration().unwrap();
                let mut s = TrajectoryStatus::boxed_zeroed();
                s.state = ExecutionState::Idle as u32;
                self.stamp_as_sim(&mut s.header);
                self.queued.push_back(Input::Status(s));
            }
            Command::Trajectory(t) => {
                self.trajectories += 1;
                self.group = Group::from_code(t.group).unwrap();
                let chain = self.robot.group(self.group.name()).unwrap();
                let last = &t.positions[t.n_points as usize - 1];
                chain.scatter(&last[..t.n_joints as usize], &mut self.q);
                let mut s = TrajectoryStatus::boxed_zeroed();
                s.trajectory_id = t.trajectory_id;
                s.state = ExecutionState::Succeeded as u32;
                self.stamp_as_sim(&mut s.header);
                self.queued.push_back(Input::Status(s));
            }
            Command::Hand(h) if h.mode == HandMode::Open as u32 => {
                self.arm = if h.arm == Arm::Left as u32 {
                    Arm::Left
                } else {
                    Arm::Right
                };
                (self.closure, self.holding) = (homearm_sim::FINGER_OPEN, false);
            }
            Command::Hand(h) => {
                self.arm = if h.arm == Arm::Left as u32 {
                    Arm::Left
                } else {
                    Arm::Right
                };
                self.holding = self.holds.pop_front().unwrap_or(true);
                self.closure = if self.holding {
                    0.6
                } else {
                    homearm_sim::FINGER_CLOSED
                };
                self.grasp_z = self.tool_z();
            }
            Command::Grasp(r) => {
                if std::mem::take(&mut self.restart_on_first_grasp) {
                    self.sim_pid += 1;
                    self.restarted_ns = Some(self.now);
                }
                let g = (self.grasp)(r, &self.robot);
                self.queued.push_back(Input::Goals(g));
            }
            Command::Plan(r) => {
                if std::mem::take(&mut self.restart_on_first_plan) {
                    self.sim_pid += 1;
                    self.restarted_ns = Some(self.now);
                }
                self.plan(r)
            }
        }
        self.commands.push(c);
    }

    fn plan(&mut self, r: &PlanRequest) {
        // Plans to ready (no target object) always succeed; `plans` scripts the others.
        let outcome = if r.target_object_id == u32::MAX {
            Outcome::Success
        } else {
            self.plan_scenes.push((r.scene_seq, self.scenes_given));
            self.plans.pop_front().unwrap_or(Outcome::Success)
        };
        let mut res = PlanResult::boxed_zeroed();
        res.header.publisher_pid = PLANNER_PID;
        res.request_id = r.request_id;
        res.planner = PlannerKind::TrajOpt as u32;
        res.outcome = outcome.code();
        res.goal_index = u32::MAX;
        if outcome == Outcome::Success {
            let n = r.n_joints as usize;
            res.goal_index = 0;
            res.n_joints = n as u32;
            res.n_points = 2;
            res.time_s[1] = 1.0;
            res.positions[0][..n].copy_from_slice(&r.start[..n]);
            res.positions[1][..n].copy_from_slice(&r.goals[0][..n]);
            let mut race = PoolRace::boxed_zeroed();
            race.request_id = r.request_id;
            race.winner_pid = PLANNER_PID;
            self.queued.push_back(Input::PlanResult(res));
            self.queued.push_back(Input::PoolRace(race));
        } else {
            self.queued.push_back(Input::PlanResult(res));
        }
    }

    /// The input the policy waits for: a queued answer, else what the sim and perception
    /// publish all the time, else time passing to the end of its wait.
    fn input(&mut self, mask: u32, until_ns: u64) -> Input {
        if let Some(k) = self
            .queued
            .iter()
            .position(|i| i.kind().is_some_and(|k| k.in_mask(mask)))
        {
            return self.queued.remove(k).unwrap();
        }
        if Kind::Joints.in_mask(mask) {
            let mut s = JointState::boxed_zeroed();
            s.len = self.q.len() as u32;
            s.position[..self.q.len()].copy_from_slice(&self.q);
            self.stamp_as_sim(&mut s.header);
            return Input::Joints(s);
        }
        if Kind::Range.in_mask(mask) {
            let mut r = HandRange::boxed_zeroed();
            // Both hands read alike: the one picking is what the policy looks at.
            r.closure_rad = [self.closure; 2];
            r.holding = [self.holding as u8, self.holding as u8, 0, 0];
            r.valid = [1, 0, 1, 0];
            // The tool point on the bottle's axis: the palm reads the distance to its surface.
            r.palm_m = [homearm_grasp_ik::grasp::PALM_TO_TOOL_M - bottle().dimensions[0]; 2];
            self.stamp_as_sim(&mut r.header);
            return Input::Range(r);
        }
        if Kind::Scene.in_mask(mask) && self.scenes {
            let mut e = SceneEstimate::boxed_zeroed();
            self.scenes_given += 1;
            e.header.seq = self.scenes_given;
            e.header.source_stamp_ns = self.now;
            e.status = SceneStatus::Ok as u32;
            e.n_objects = self.objects.len() as u32;
            e.objects[..self.objects.len()].copy_from_slice(&self.objects);
            return Input::Scene(e);
        }
        if Kind::Truth.in_mask(mask) {
            let mut g = GroundTruth::boxed_zeroed();
            g.n_objects = 1;
            g.ids[0] = 7;
            let rise = if self.holding {
                self.tool_z() - self.grasp_z
            } else {
                0.0
            };
            g.positions[0] = [0.58, -0.2, TABLE_Z + rise];
            g.held[self.arm as usize] = if self.holding { 7 } else { 0 };
            self.stamp_as_sim(&mut g.header);
            return Input::Truth(g);
        }
        self.now = self.now.max(until_ns);
        Input::Tick
    }

    /// Runs a pick to its end.
    fn pick(&mut self, target: TargetChoice, arm: Option<Arm>) -> PickReport {
        let start = PickStart {
            target,
            arm,
            deadline_ms: 500,
            members: vec!["wing".into()],
            id_base: 1 << 32,
            place_at: None,
            place_on: None,
            place_into: None,
            bin_taken: Vec::new(),
            relay_on: None,
        };
        let (mut policy, out) = PickPolicy::new(model(), start, self.now);
        out.into_iter().for_each(|c| self.answer(c));
        for _ in 0..100_000 {
            if let Some(r) = policy.report() {
                return r.clone();
            }
            let w = policy.wants().expect("a pick not done waits for something");
            self.now += 1_000_000;
            let input = self.input(w.mask, w.until_ns);
            let out = policy.step(Event {
                now_ns: self.now,
                input,
            });
            out.into_iter().for_each(|c| self.answer(c));
        }
        panic!("the pick did not end in 100000 inputs");
    }

    fn grasp_requests(&self) -> Vec<&GraspRequest> {
        self.commands
            .iter()
            .filter_map(|c| match c {
                Command::Grasp(r) => Some(&**r),
                _ => None,
            })
            .collect()
    }

    fn plan_requests(&self) -> Vec<&PlanRequest> {
        self.commands
            .iter()
            .filter_map(|c| match c {
                Command::Plan(r) => Some(&**r),
                _ => None,
            })
            .collect()
    }

    /// The plan requests to a grasp of an object (not to ready).
    fn grasp_plans(&self) -> Vec<&PlanRequest> {
        self.plan_requests()
            .into_iter()
            .filter(|r| r.target_object_id != u32::MAX)
            .collect()
    }

    /// Where the first plan request comes among the commands, and how many trajectories came
    /// before it.
    fn trajectories_before_first_plan(&self) -> usize {
        self.commands
            .iter()
            .take_while(|c| !matches!(c, Command::Plan(_)))
            .filter(|c| matches!(c, Command::Trajectory(_)))
            .count()
    }
}

#[test]
fn a_pick_as_planned_plans_the_way_from_hang_to_ready_and_lifts() {
    let mut w = World::new();
    let r = w.pick(TargetChoice::Nearest, None);
    assert_eq!(r.outcome, PickOutcome::Success, "{}", r.detail);
    assert!((r.lifted_m - 0.1).abs() < 0.02, "lifted {}", r.lifted_m);
    assert_eq!(r.object.map(|o| o.id), Some(2));
    // From hang the pool plans the way to ready (straight, the fingers may sweep the table).
    assert_eq!(w.trajectories_before_first_plan(), 0);
    assert_eq!((w.grasp_requests().len(), w.plan_requests().len()), (2, 2));
    let ready = w.plan_requests()[0];
    assert_eq!((ready.target_object_id, ready.n_goals), (u32::MAX, 1));
    assert_eq!(w.plan_requests()[1].target_object_id, 2);
}

#[test]
fn an_arm_already_at_ready_does_not_move_before_the_plan() {
    let mut w = World::new();
    let chain = w.robot.group(Group::RightArm.name()).unwrap().clone();
    let ready = w
        .robot
        .named_config(Group::RightArm.name(), "wing")
        .unwrap()
        .to_vec();
    chain.scatter(&ready, &mut w.q);
    let r = w.pick(TargetChoice::Nearest, None);
    assert_eq!(r.outcome, PickOutcome::Success, "{}", r.detail);
    assert_eq!(w.trajectories_before_first_plan(), 0);
}

#[test]
fn a_goal_in_collision_is_planned_again_once_from_fresh_goals() {
    let mut w = World::new();
    w.plans = VecDeque::from([Outcome::GoalInCollision]);
    let r = w.pick(TargetChoice::Nearest, None);
    assert_eq!(r.outcome, PickOutcome::Success, "{}", r.detail);
    // The survey's, the one from ready, and the fresh one after the collision.
    assert_eq!((w.grasp_requests().len(), w.grasp_plans().len()), (3, 2));
    // Each plan names the estimate pick perceived last (its goals came from there), not
    // whichever the members happen to hold latest: the second a fresher one than the first.
    assert_eq!(w.plan_scenes.len(), 2);
    for &(named, given) in &w.plan_scenes {
        assert!(given > 0);
        assert_eq!(named, given);
    }
    assert!(w.plan_scenes[1].0 > w.plan_scenes[0].0);

    let mut w = World::new();
    w.plans = VecDeque::from([Outcome::GoalInCollision, Outcome::GoalInCollision]);
    let r = w.pick(TargetChoice::Nearest, None);
    assert_eq!(r.outcome, PickOutcome::PlanningFailed);
    assert!(r.detail.starts_with("GoalInCollision"), "{}", r.detail);
    assert_eq!(
        w.grasp_plans().len(),
        2,
        "asked again only once; at ready already, no plan back"
    );
    assert_eq!(w.plan_requests().len(), 3, "and the one from hang to ready");
    assert!(r.returned_to_ready);
}

#[test]
fn a_missed_grasp_backs_off_and_plans_to_another_approach_angle() {
    let mut w = World::new();
    w.grasp = Box::new(|r, robot| goals(r, robot, &[(0, 0.0), (1, 0.0)]));
    w.holds = VecDeque::from([false]);
    let r = w.pick(TargetChoice::Nearest, None);
    assert_eq!(r.outcome, PickOutcome::Success, "{}", r.detail);
    let plans = w.grasp_plans();
    assert_eq!(plans.len(), 2);
    assert_eq!(
        (plans[0].n_goals, plans[1].n_goals),
        (2, 1),
        "the missed angle's goals dropped"
    );

    let mut w = World::new();
    w.grasp = Box::new(|r, robot| goals(r, robot, &[(0, 0.0), (1, 0.0)]));
    w.holds = VecDeque::from([false, false]);
    let r = w.pick(TargetChoice::Nearest, None);
    assert_eq!(r.outcome, PickOutcome::GraspMissed);
    assert!(r.detail.contains("fully closed"), "{}", r.detail);
    // Away from ready and hang, the way back is planned: to ready, the one goal.
    let plans = w.plan_requests();
    assert_eq!(plans.len(), 4, "to ready from hang, two grasps, back to ready");
    assert_eq!((plans[3].n_goals, plans[3].target_object_id), (1, u32::MAX));
    assert!(r.returned_to_ready);
}

#[test]
fn a_steep_grasp_is_taken_only_when_no_gentler_one_reaches() {
    // The right arm alone reaches only from steeply above; with the waist, gently.
    let steep_alone = |r: &GraspRequest, robot: &Robot| {
        let tilt = if r.with_torso == 1 { 0.0 } else { 40.0 };
        goals(r, robot, &[(0, tilt)])
    };
    let mut w = World::new();
    w.grasp = Box::new(steep_alone);
    let r = w.pick(TargetChoice::Nearest, Some(Arm::Right));
    assert_eq!(r.outcome, PickOutcome::Success, "{}", r.detail);
    assert!(r.torso, "the gentle grasp with the waist is taken");
    assert_eq!(w.grasp_requests().last().unwrap().with_torso, 1);

    // Steep either way: the first steep answer (the arm alone) is the last resort taken.
    let mut w = World::new();
    w.grasp = Box::new(|r, robot| goals(r, robot, &[(0, 40.0)]));
    let r = w.pick(TargetChoice::Nearest, Some(Arm::Right));
    assert_eq!(r.outcome, PickOutcome::Success, "{}", r.detail);
    assert!(!r.torso);
    // Asked: the arm alone and with the waist (both steep), then again from ready.
    let asked: Vec<u32> = w.grasp_requests().iter().map(|r| r.with_torso).collect();
    assert_eq!(asked, [0, 1, 0]);
}

#[test]
fn the_left_arm_picks_when_the_right_reaches_no_grasp() {
    let mut w = World::new();
    w.grasp = Box::new(|r, robot| {
        if r.arm == Arm::Right as u32 {
            let mut g = IkGoals::boxed_zeroed();
            g.request_id = r.request_id;
            g.status = GraspStatus::NoIkSolution as u32;
            g
        } else {
            goals(r, robot, &[(0, 0.0)])
        }
    });
    let r = w.pick(TargetChoice::Nearest, None);
    assert_eq!(
        (r.outcome, r.arm, r.torso),
        (PickOutcome::Success, Arm::Left, false),
        "{}",
        r.detail
    );
    assert_eq!(w.plan_requests()[0].group, Group::LeftArm as u32, "to ready");
    assert_eq!(w.grasp_plans()[0].group, Group::LeftArm as u32);
    // Asked: right, left in the survey; the left again from ready.
    let arms: Vec<u32> = w.grasp_requests().iter().map(|r| r.arm).collect();
    assert_eq!(arms, [Arm::Right as u32, Arm::Left as u32, Arm::Left as u32]);
}

#[test]
fn no_estimate_is_perception_failed_and_an_unknown_label_object_not_found() {
    let mut w = World::new();
    w.scenes = false;
    let r = w.pick(TargetChoice::Nearest, None);
    assert_eq!(r.outcome, PickOutcome::PerceptionFailed);
    assert_eq!(r.detail, "no scene estimate from perception");
    assert!(w.grasp_plans().is_empty());

    let mut w = World::new();
    let r = w.pick(TargetChoice::Label("jar".into()), None);
    assert_eq!(r.outcome, PickOutcome::ObjectNotFound);
    assert!(r.detail.contains("no object labelled 'jar'"), "{}", r.detail);
}

#[test]
fn grasp_ik_not_answering_is_no_reachable_grasp() {
    let mut w = World::new();
    w.grasp = Box::new(|_, _| {
        let mut g = IkGoals::boxed_zeroed();
        g.request_id = 0;
        g
    });
    let r = w.pick(TargetChoice::Nearest, Some(Arm::Right));
    assert_eq!(r.outcome, PickOutcome::NoReachableGrasp);
    assert!(r.detail.contains("grasp-ik did not answer"), "{}", r.detail);
}

/// The sim restarting as it starts the planned move ends the pick at the new sim's first
/// message (not at the trajectory's timeout) as HardwareRestarted, and the arm then goes to
/// ready on the new sim as after any failure.
#[test]
fn a_sim_restart_mid_trajectory_ends_the_pick_at_once_and_returns_to_ready() {
    let mut w = World::new();
    // The first trajectory is the move to ready, the second the planned one.
    w.restart_on_trajectory = Some(2);
    let r = w.pick(TargetChoice::Nearest, None);
    assert_eq!(r.outcome, PickOutcome::HardwareRestarted, "{}", r.detail);
    assert!(
        r.detail.starts_with(
            "the sim restarted: its messages came from pid 101 (epoch 1010) instead of pid 100 (epoch 1000)"
        ),
        "{}",
        r.detail
    );
    assert!(r.returned_to_ready, "{}", r.detail);
    // Ended (including the move back to ready) within a few inputs of 1 ms, far from the
    // planned move's timeout (its duration plus 3 s).
    let after_ms = (w.now - w.restarted_ns.unwrap()) as f64 / 1e6;
    assert!(after_ms < 100.0, "ended {after_ms} ms after the restart");
    assert_eq!(w.trajectories, 3, "the planned move, then the move to ready");
    assert!(!r.stages_ms.contains_key("execute"));
}

/// A sim restarting while the arm is at rest (here as grasp-ik is asked) cuts no move short:
/// the new sim resumed from its checkpoint, the pick goes on and lifts, and counts it.
#[test]
fn a_sim_restart_at_rest_is_taken_in_stride() {
    let mut w = World::new();
    w.restart_on_first_grasp = true;
    let r = w.pick(TargetChoice::Nearest, None);
    assert!(w.restarted_ns.is_some() && w.sim_pid == 101);
    assert_eq!(r.outcome, PickOutcome::Success, "{}", r.detail);
    assert_eq!(r.sim_restarts_at_rest, 1);
}

/// A sim restarting while the pick waits for its plan is seen before the planned move goes
/// out (the pick waits for a fresh joint state first): the move goes to the new sim, the pick
/// lifts.
#[test]
fn a_sim_restart_while_planning_is_seen_before_the_move() {
    let mut w = World::new();
    w.restart_on_first_plan = true;
    let r = w.pick(TargetChoice::Nearest, None);
    assert_eq!(w.sim_pid, 101);
    assert_eq!(r.outcome, PickOutcome::Success, "{}", r.detail);
    assert_eq!(r.sim_restarts_at_rest, 1);
}

/// The same sim process all along (the same pid and epoch in every header) is no restart.
#[test]
fn the_same_sim_process_throughout_is_no_restart() {
    let mut w = World::new();
    let r = w.pick(TargetChoice::Nearest, None);
    assert_eq!(r.outcome, PickOutcome::Success, "{}", r.detail);
    assert_eq!(w.sim_pid, 100);
}
