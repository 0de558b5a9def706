//! `homearm pick`: the adapter between the running processes and the pick policy
//! ([`homearm_pick`]). It subscribes to what the policy reads, feeds it each message it waits
//! for, publishes the commands it returns, and (with `--record`) writes the trace the policy's
//! replay reads.

use std::path::{Path, PathBuf};
use std::time::Duration;

use homearm_ipc_types::command::{HandCommand, JointTrajectory};
use homearm_ipc_types::grasp::{GraspRequest, IkGoals};
use homearm_ipc_types::perception::SceneEstimate;
use homearm_ipc_types::plan::{PlanRequest, PlanResult, PlannerKind, PoolRace};
use homearm_ipc_types::sim::{Arm, GroundTruth, HandRange, JointState, TrajectoryStatus};
use homearm_ipc_types::{Payload, Source};
use homearm_pick::replay::{PICK_START_TYPE, PICK_TICK_TYPE, START_TOPIC, Sequencer, TICK_TOPIC};
use homearm_pick::{Command, Event, Input, Kind, PickModel, PickPolicy, PickStart, input_topic};
use homearm_runtime::{Publisher, Runtime, RuntimeError, Subscriber};

pub use homearm_pick::{PickOutcome, PickReport, STAGES, TargetChoice, parse_arm, select_targets};

use crate::InputError;
use crate::lifecycle::LifecycleError;
use crate::plan_cli::PlannerChoice;
use crate::plan_pool::pool_members;
use crate::recording::{Recorded, write_recording};
use crate::system::System;

impl From<homearm_pick::BadOption> for InputError {
    fn from(e: homearm_pick::BadOption) -> Self {
        InputError(e.0)
    }
}

/// Options of one pick.
#[derive(Debug, Clone)]
pub struct PickOptions {
    pub target: TargetChoice,
    /// Planning time allowed.
    pub deadline: Duration,
    /// The arm to pick with; `None`: the right, else the left when the right has no reachable
    /// grasp.
    pub arm: Option<Arm>,
    /// Where to write the pick's trace (what `homearm replay FILE --service pick` reads).
    pub trace: Option<PathBuf>,
    /// Told each stage (one of [`STAGES`]) as the pick enters it (the chaos bench kills a
    /// service at a stage).
    pub stages: Option<std::sync::mpsc::Sender<&'static str>>,
    /// Where to set the object down after the lift (`--place-at`), base frame.
    pub place_at: Option<[f64; 3]>,
    /// Or on a free spot of this top (`--place-on`).
    pub place_on: Option<homearm_scene::Top>,
    /// Or into this bin (`--place-into`).
    pub place_into: Option<homearm_scene::Bin>,
    /// Footprints in the bin already taken (x, y, z, radius; base frame): a tidy's earlier drops.
    pub bin_taken: Vec<[f64; 4]>,
    /// With `place_into`: the top to set the object down on nearer the bin when the arm holding
    /// it does not reach the bin (a tidy's relay to the other arm).
    pub relay_on: Option<homearm_scene::Top>,
}

/// `--place-into NAME`: that bin of `scene` (the system's).
pub fn parse_place_into(name: &str, scene: &Path) -> Result<homearm_scene::Bin, crate::InputError> {
    let s = homearm_scene::Scene::load(scene).map_err(|e| crate::InputError(e.to_string()))?;
    let bins = s.bins();
    bins.iter()
        .find(|b| b.floor.name == name)
        .cloned()
        .ok_or_else(|| {
            let names: Vec<&str> = bins.iter().map(|b| b.floor.name.as_str()).collect();
            crate::InputError(format!(
                "--place-into '{name}': {} has no bin of that name; accepted: {}",
                scene.display(),
                if names.is_empty() {
                    "none (the scene has no bin)".to_string()
                } else {
                    names.join(", ")
                }
            ))
        })
}

/// `--place-on NAME`: the top of that table or counter of `scene` (the system's).
pub fn parse_place_on(name: &str, scene: &Path) -> Result<homearm_scene::Top, crate::InputError> {
    let s = homearm_scene::Scene::load(scene).map_err(|e| crate::InputError(e.to_string()))?;
    let tops = s.tops();
    tops.iter().find(|t| t.name == name).cloned().ok_or_else(|| {
        let names: Vec<&str> = tops.iter().map(|t| t.name.as_str()).collect();
        crate::InputError(format!(
            "--place-on '{name}': {} has no table or counter of that name; accepted: {}",
            scene.display(),
            names.join(", ")
        ))
    })
}

/// `--place-at x,y,z`: the spot (base frame, metres) the placed object's bottom centre should
/// rest on.
pub fn parse_place_at(text: &str) -> Result<[f64; 3], crate::InputError> {
    let v = crate::problems_cli::parse_values("--place-at", text)?;
    <[f64; 3]>::try_from(v.as_slice()).map_err(|_| {
        crate::InputError(format!(
            "--place-at '{text}': accepted three numbers x,y,z (metres, the robot's base frame), got {}",
            v.len()
        ))
    })
}

/// The ports of one pick.
struct Ports {
    rt: Runtime,
    trajectories: Publisher<JointTrajectory>,
    hands: Publisher<HandCommand>,
    grasps: Publisher<GraspRequest>,
    plans: Publisher<PlanRequest>,
    joints: Subscriber<JointState>,
    status: Subscriber<TrajectoryStatus>,
    range: Subscriber<HandRange>,
    truth: Subscriber<GroundTruth>,
    scenes: Subscriber<SceneEstimate>,
    goals: Subscriber<IkGoals>,
    results: Subscriber<PlanResult>,
    races: Subscriber<PoolRace>,
    /// The sim's step costs seen in its joint states' stamps (a real-time sim stamps each with
    /// its step's start as the source), ns.
    step_ns: std::cell::RefCell<Vec<u64>>,
}

impl Ports {
    fn new(system: &System) -> Result<Self, RuntimeError> {
        let rt = Runtime::new(
            &system.config.ipc,
            &format!("pick-{}", std::process::id()),
            Source::Tool,
            0,
        )?;
        let n = rt.names.clone();
        Ok(Self {
            trajectories: rt.publisher(&n.joint_trajectory())?,
            hands: rt.publisher(&n.hand_command())?,
            grasps: rt.publisher(&n.grasp_request())?,
            plans: rt.publisher(&n.plan_request())?,
            joints: rt.subscriber(&n.joint_state())?,
            status: rt.subscriber(&n.trajectory_status())?,
            range: rt.subscriber(&n.hand_range())?,
            truth: rt.subscriber(&n.ground_truth())?,
            scenes: rt.subscriber(&n.scene_estimate())?,
            goals: rt.subscriber(&n.ik_goals())?,
            results: rt.subscriber(&n.plan_result())?,
            races: rt.subscriber(&n.pool_race())?,
            step_ns: Default::default(),
            rt,
        })
    }

    fn publish(&self, c: &Command) -> Result<(), RuntimeError> {
        let clock = &self.rt.clock;
        match c {
            Command::Trajectory(m) => self.trajectories.publish_copy(clock, m),
            Command::Hand(m) => self.hands.publish_copy(clock, m),
            Command::Grasp(m) => self.grasps.publish_copy(clock, m),
            Command::Plan(m) => self.plans.publish_copy(clock, m),
        }
    }

    /// Every message received since the last call, of the kinds in `mask` (the rest are
    /// dropped: the policy waits for inputs that come after it asked).
    fn drain(&self, mask: u32, out: &mut Vec<Input>) -> Result<(), RuntimeError> {
        fn take<T: Payload + Copy>(
            s: &Subscriber<T>,
            keep: bool,
            out: &mut Vec<Input>,
            wrap: fn(Box<T>) -> Input,
        ) -> Result<(), RuntimeError> {
            s.receive(|m| {
                if keep {
                    let mut b = T::boxed_zeroed();
                    *b = *m;
                    out.push(wrap(b));
                }
            })
            .map(|_| ())
        }
        let keep = Kind::Joints.in_mask(mask);
        let mut steps = self.step_ns.borrow_mut();
        self.joints
            .receive(|m| {
                let h = m.header;
                if h.source_stamp_ns != 0 && h.source_stamp_ns < h.stamp_ns {
                    steps.push(h.stamp_ns - h.source_stamp_ns);
                }
                if keep {
                    out.push(Input::Joints(Box::new(*m)));
                }
            })
            .map(|_| ())?;
        take(&self.status, Kind::Status.in_mask(mask), out, Input::Status)?;
        take(&self.range, Kind::Range.in_mask(mask), out, Input::Range)?;
        take(&self.truth, Kind::Truth.in_mask(mask), out, Input::Truth)?;
        take(&self.scenes, Kind::Scene.in_mask(mask), out, Input::Scene)?;
        take(&self.goals, Kind::Goals.in_mask(mask), out, Input::Goals)?;
        take(
            &self.results,
            Kind::PlanResult.in_mask(mask),
            out,
            Input::PlanResult,
        )?;
        take(&self.races, Kind::PoolRace.in_mask(mask), out, Input::PoolRace)
    }
}

/// The trace of one pick: its start, the inputs it took, and what it published.
struct Trace {
    prefix: String,
    messages: Vec<Recorded>,
    seq: Sequencer,
}

impl Trace {
    fn push(&mut self, topic: &str, type_name: &str, now_ns: u64, data: Vec<u8>) {
        self.messages.push(Recorded {
            topic: format!("{}/{topic}", self.prefix),
            type_name: type_name.to_string(),
            log_time: now_ns,
            publish_time: now_ns,
            data,
        });
    }

    fn input(&mut self, now_ns: u64, input: &Input) {
        match (input.kind(), input.message()) {
            (Some(k), Some((name, bytes))) => self.push(input_topic(k), name, now_ns, bytes.to_vec()),
            _ => self.push(TICK_TOPIC, PICK_TICK_TYPE, now_ns, Vec::new()),
        }
    }

    fn command(&mut self, now_ns: u64, c: &Command) {
        let mut c = c.clone();
        self.seq.stamp(&mut c);
        self.push(c.topic(), c.type_name(), now_ns, c.bytes().to_vec());
    }
}

/// The pool members of `system` that answer TrajOpt requests, by their `--seed` names.
fn trajopt_members(system: &System, model: &PickModel) -> Vec<String> {
    let kind = PlannerKind::TrajOpt as u32;
    let members = pool_members(system, &model.settings, kind, PlannerChoice::TrajOpt).unwrap_or_default();
    members
        .into_iter()
        .map(|(_, m)| m.seed_name().to_string())
        .collect()
}

/// Why a pick could not run (how a pick that ran ended is its report's outcome).
#[derive(Debug, thiserror::Error)]
pub enum PickError {
    #[error(transparent)]
    Model(#[from] homearm_pick::ModelError),
    #[error(transparent)]
    Runtime(#[from] RuntimeError),
    #[error("the pick's trace: {0}")]
    Trace(#[from] crate::recording::RecordingError),
}

/// Runs one pick on a running system.
pub fn pick(system: &System, config_dir: &Path, o: &PickOptions) -> Result<PickReport, PickError> {
    let model = PickModel::load(config_dir)?;
    let start = PickStart {
        target: o.target.clone(),
        arm: o.arm,
        deadline_ms: o.deadline.as_millis() as u64,
        members: trajopt_members(system, &model),
        id_base: (std::process::id() as u64) << 32,
        place_at: o.place_at,
        place_on: o.place_on.clone(),
        place_into: o.place_into.clone(),
        bin_taken: o.bin_taken.clone(),
        relay_on: o.relay_on.clone(),
    };
    let ports = Ports::new(system)?;
    let mut trace = o.trace.as_ref().map(|_| Trace {
        prefix: system.config.ipc.prefix.clone(),
        messages: Vec::new(),
        seq: Sequencer::default(),
    });
    let now = ports.rt.clock.now_ns();
    if let Some(t) = trace.as_mut() {
        let json = serde_json::to_vec(&start).expect("a pick start serialises");
        t.push(START_TOPIC, PICK_START_TYPE, now, json);
    }
    let (mut policy, mut out) = PickPolicy::new(model, start, now);
    let mut report = drive(&ports, &mut policy, &mut out, &mut trace, o.stages.as_ref())?;
    report.sim_step_us = homearm_pick::StepCost::of(&ports.step_ns.borrow());
    if let (Some(path), Some(t)) = (&o.trace, &trace) {
        write_recording(path, &t.messages)?;
    }
    Ok(report)
}

/// Feeds the policy what it waits for and publishes what it sends, until it reports.
fn drive(
    ports: &Ports,
    policy: &mut PickPolicy,
    out: &mut Vec<Command>,
    trace: &mut Option<Trace>,
    stages: Option<&std::sync::mpsc::Sender<&'static str>>,
) -> Result<PickReport, RuntimeError> {
    let mut inputs = Vec::new();
    let mut stage = "";
    loop {
        if let Some(tx) = stages
            && policy.stage() != stage
        {
            stage = policy.stage();
            let _ = tx.send(stage);
        }
        let now = ports.rt.clock.now_ns();
        for c in out.drain(..) {
            ports.publish(&c)?;
            if let Some(t) = trace.as_mut() {
                t.command(now, &c);
            }
        }
        if let Some(r) = policy.report() {
            return Ok(r.clone());
        }
        let _ = ports.rt.node().wait(Duration::from_micros(200));
        let wants = policy.wants().map_or(0, |w| w.mask);
        ports.drain(wants, &mut inputs)?;
        if inputs.is_empty()
            && policy
                .wants()
                .is_some_and(|w| ports.rt.clock.now_ns() >= w.until_ns)
        {
            inputs.push(Input::Tick);
        }
        for input in inputs.drain(..) {
            let now_ns = ports.rt.clock.now_ns();
            if let Some(t) = trace.as_mut() {
                t.input(now_ns, &input);
            }
            out.extend(policy.step(Event { now_ns, input }));
        }
    }
}

/// Time allowed for a system this command starts to come up.
const STARTUP: Duration = Duration::from_secs(30);

/// `homearm pick`: attaches to the running system, or starts it (on `scene` when given) and
/// stops it afterwards.
pub fn pick_with_system(
    system: &System,
    config_dir: &Path,
    scene: Option<&Path>,
    o: &PickOptions,
) -> Result<PickReport, LifecycleError> {
    on_system(system, scene, |sys| {
        pick(sys, config_dir, o).map_err(|e| LifecycleError::Failed(e.to_string()))
    })
}

/// Runs `f` on the running system, or on one it starts (on `scene` when given) and stops after.
pub fn on_system<T>(
    system: &System,
    scene: Option<&Path>,
    f: impl FnOnce(&System) -> Result<T, LifecycleError>,
) -> Result<T, LifecycleError> {
    let running = crate::lifecycle::running_supervisor(system).is_some();
    if let Some(s) = scene {
        homearm_scene::Scene::load(s).map_err(|e| LifecycleError::Input(InputError(e.to_string())))?;
        if running {
            return Err(LifecycleError::Input(InputError(format!(
                "--scene {}: a system already runs for prefix '{}' on its own scene; `homearm down` first, or drop --scene",
                s.display(),
                system.config.ipc.prefix
            ))));
        }
    }
    let sys = match scene {
        Some(s) => crate::system::with_scene(system, s).map_err(LifecycleError::Input)?,
        None => system.clone(),
    };
    if !running {
        crate::lifecycle::up_detached(&sys, STARTUP)?;
    }
    let r = f(&sys);
    if !running {
        crate::lifecycle::down(&sys, Duration::from_secs(10))?;
    }
    r
}

/// The scene file a system's sim runs on (its `--scene` argument, relative to the services'
/// configuration folder), if it names one.
pub fn system_scene(system: &System) -> Option<PathBuf> {
    system.config.processes.iter().find_map(|p| {
        let k = p.args.iter().position(|a| a == "--scene")?;
        p.args.get(k + 1).map(|s| system.config_dir.join(s))
    })
}

/// The valid messages of type `T` on `topic` (name without the prefix) in `trace`, with their
/// index in it.
fn on_topic<'a, T: Payload>(
    trace: &'a [Recorded],
    topic: &'a str,
) -> impl Iterator<Item = (usize, Box<T>)> + 'a {
    trace
        .iter()
        .enumerate()
        .filter(move |(_, r)| crate::recording::strip_prefix(&r.topic) == topic)
        .filter_map(|(i, r)| {
            T::from_bytes(&r.data)
                .filter(|m| m.validate().is_ok())
                .map(|m| (i, m))
        })
}

/// `homearm pick --plot`: from the pick's trace, the objects where they truly were (the sim's
/// first ground truth, sized as in `scene`) and as perception saw them before the executed plan,
/// the arm at that plan's start and end, its tool path and the grasp pose; the stage timeline.
pub fn picture(
    trace: &[Recorded],
    robot: &homearm_urdf::Robot,
    scene: Option<&homearm_scene::Scene>,
    report: &PickReport,
) -> crate::picture::Picture {
    use crate::picture::{self, Item, isometry, solid_of};
    let mut pic = picture::Picture {
        title: format!(
            "homearm pick: {}{}, lifted {:.1} cm",
            report.outcome.name(),
            report
                .object
                .map(|o| format!(", {} (track {})", o.label.as_str().unwrap_or("object"), o.id))
                .unwrap_or_default(),
            report.lifted_m * 100.0
        ),
        ..Default::default()
    };
    if let Some(s) = scene {
        let (statics, mut objects) = picture::scene_items(s);
        if let Some((_, gt)) = on_topic::<GroundTruth>(trace, "sim/ground_truth").next() {
            for (item, o) in objects.iter_mut().zip(&s.objects) {
                if let Some(k) = gt.ids[..gt.n_objects as usize].iter().position(|&id| id == o.id) {
                    let pose = isometry(&gt.positions[k], &gt.quats[k]);
                    item.solid = solid_of(o.kind == homearm_scene::ObjectKind::Cylinder, pose, &o.dimensions);
                }
            }
        }
        pic.statics = statics;
        pic.objects = objects;
    }
    pic.timeline = STAGES
        .iter()
        .filter_map(|s| report.stages_ms.get(s).map(|ms| (s.to_string(), *ms)))
        .collect();
    let executed = on_topic::<PlanResult>(trace, "planner/result")
        .filter(|(_, r)| r.outcome == 0 && r.valid == 1)
        .last();
    let Some((_, result)) = executed else {
        return pic;
    };
    let Some((at, request)) = on_topic::<PlanRequest>(trace, "planner/request")
        .filter(|(_, q)| q.request_id == result.request_id)
        .last()
    else {
        return pic;
    };
    if let Some((_, est)) = on_topic::<SceneEstimate>(trace, "perception/scene")
        .filter(|(i, _)| *i < at)
        .last()
    {
        pic.perceived = est.objects[..est.n_objects as usize]
            .iter()
            .map(|o| Item {
                label: String::new(),
                solid: solid_of(o.kind == 0, isometry(&o.position, &o.quat), &o.dimensions),
            })
            .collect();
    }
    let (n, goal) = (request.n_joints as usize, result.goal_index as usize);
    // The grasp pose of the goal reached, as grasp/IK gave it.
    pic.grasp = on_topic::<IkGoals>(trace, "grasp_ik/goals")
        .filter(|(i, _)| *i < at)
        .flat_map(|(_, g)| g.goals[..g.n_goals as usize].to_vec())
        .filter(|g| goal < request.n_goals as usize && g.q[..n] == request.goals[goal][..n])
        .last()
        .map(|g| {
            let pose = isometry(&g.grasp_position, &g.grasp_quat);
            (pose.translation.vector, pose.rotation * nalgebra::Vector3::z())
        });
    let chain =
        homearm_ipc_types::command::Group::from_code(request.group).and_then(|g| robot.groups.get(g.name()));
    if let Some(chain) = chain
        && request.n_robot as usize == robot.model.dof()
    {
        let points: Vec<Vec<f64>> = result.positions[..result.n_points as usize]
            .iter()
            .map(|p| p[..n].to_vec())
            .collect();
        let q_base = &request.robot[..request.n_robot as usize];
        picture::add_motion(
            &mut pic,
            &robot.model,
            chain,
            q_base,
            &request.start[..n],
            &points,
        );
    }
    pic
}
