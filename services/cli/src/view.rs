//! Recordings in the ecosystem's schemas: the channels `homearm export` and `homearm record
//! --view` derive from the `homearm-repr-c` ones, so that Foxglove (and Rerun) show a pick: the
//! robot from its URDF and joint states, the depth image and point cloud, perception's scene,
//! the grasp candidates, each plan's tool path and the services' logs.
//!
//! [`Deriver`] is a plain state machine: repr-c bytes of one topic in, encoded view messages out.
//! Foxglove's schemas come from the `foxglove` crate (protobuf); `/robot_description` and
//! `/joint_states` are ROS 2 messages in CDR (`ros2msg` schemas), which Foxglove's URDF layer
//! and plots and Rerun read.

use std::borrow::Cow;
use std::collections::{BTreeMap, BTreeSet, VecDeque};

use foxglove::Encode;
use foxglove::messages as fm;
use homearm_ipc_types::command::Group;
use homearm_ipc_types::grasp::{GraspStatus, IkGoals};
use homearm_ipc_types::perception::{ObjectKind, ObstacleMesh, SceneEstimate, SceneStatus};
use homearm_ipc_types::plan::{PlanOutcome, PlanRequest, PlanResult};
use homearm_ipc_types::sim::{DepthFrame, JointState};
use homearm_ipc_types::system::{Fault, Heartbeat, ServiceState, Severity};
use homearm_ipc_types::{Payload, Quat, Vec3};
use homearm_urdf::{Pose, Robot};
use nalgebra::{Rotation3, Unit, UnitQuaternion, Vector3};

/// The fastest `/tf` and `/joint_states` are derived (the sim publishes at 1 kHz).
pub const TF_PERIOD_NS: u64 = 10_000_000;
/// The depth camera's optical frame (z forward, x right, y down), a child of the root link.
pub const CAMERA_FRAME: &str = "depth_camera_optical";
/// Every this many pixels along both axes a depth pixel becomes a point of `/camera/points`.
pub const POINT_STEP_PX: usize = 4;
/// Plan requests remembered for their results (a pool answers within a few).
const REMEMBERED_REQUESTS: usize = 16;

/// One derived channel.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum View {
    RobotDescription,
    Tf,
    JointStates,
    Depth,
    Points,
    Scene,
    Grasps,
    Plan,
    Log,
}

/// A channel's schema and message encoding, as MCAP and the Foxglove protocol name them.
#[derive(Debug, Clone)]
pub struct ViewSchema {
    pub name: String,
    pub encoding: String,
    pub data: Cow<'static, [u8]>,
    pub message_encoding: String,
}

const STRING_MSG: &str = "string data\n";
const JOINT_STATE_MSG: &str = "std_msgs/Header header\nstring[] name\nfloat64[] position\n\
float64[] velocity\nfloat64[] effort\n\
================================================================================\n\
MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n\
================================================================================\n\
MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n";

fn protobuf<T: Encode>() -> ViewSchema {
    let s = T::get_schema().expect("foxglove's messages carry their schema");
    ViewSchema {
        name: s.name,
        encoding: s.encoding,
        data: s.data,
        message_encoding: T::get_message_encoding(),
    }
}

fn ros2(name: &str, text: &'static str) -> ViewSchema {
    ViewSchema {
        name: name.to_string(),
        encoding: "ros2msg".to_string(),
        data: Cow::Borrowed(text.as_bytes()),
        message_encoding: "cdr".to_string(),
    }
}

impl View {
    pub const ALL: [View; 9] = [
        View::RobotDescription,
        View::Tf,
        View::JointStates,
        View::Depth,
        View::Points,
        View::Scene,
        View::Grasps,
        View::Plan,
        View::Log,
    ];

    pub fn topic(self) -> &'static str {
        match self {
            View::RobotDescription => "/robot_description",
            View::Tf => "/tf",
            View::JointStates => "/joint_states",
            View::Depth => "/camera/depth",
            View::Points => "/camera/points",
            View::Scene => "/perception/scene",
            View::Grasps => "/grasp/candidates",
            View::Plan => "/plan",
            View::Log => "/log",
        }
    }

    pub fn schema(self) -> ViewSchema {
        match self {
            View::RobotDescription => ros2("std_msgs/msg/String", STRING_MSG),
            View::JointStates => ros2("sensor_msgs/msg/JointState", JOINT_STATE_MSG),
            View::Tf => protobuf::<fm::FrameTransforms>(),
            View::Depth => protobuf::<fm::RawImage>(),
            View::Points => protobuf::<fm::PointCloud>(),
            View::Scene | View::Grasps | View::Plan => protobuf::<fm::SceneUpdate>(),
            View::Log => protobuf::<fm::Log>(),
        }
    }
}

/// One derived message: its channel, its stamp (the source message's, on the system's clock)
/// and its encoded bytes.
#[derive(Debug, Clone)]
pub struct ViewMessage {
    pub view: View,
    pub stamp_ns: u64,
    pub data: Vec<u8>,
}

/// Why a message could not be derived from.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DeriveError {
    #[error(
        "joint states of a robot model with fingerprint {found:#x}, but the configured robot's is \
         {expected:#x} (export with the --config the recording was made with)"
    )]
    OtherRobot { found: u64, expected: u64 },
}

/// What a plan result needs of its request: the group and the rest of the robot.
struct PlanContext {
    request_id: u64,
    group: u32,
    robot: Vec<f64>,
}

/// Derives the view channels from a stream of repr-c messages (see the module doc).
pub struct Deriver {
    robot: Robot,
    fingerprint: u64,
    urdf_text: String,
    described: bool,
    next_tf_ns: u64,
    last_q: Option<Vec<f64>>,
    camera: Option<fm::FrameTransform>,
    requests: VecDeque<PlanContext>,
    scene_ids: BTreeSet<String>,
    /// Each service's last (pid, state): a new process or state is a log line.
    service_states: BTreeMap<String, (u32, u32)>,
    /// Messages of known topics left out, by topic and reason (invalid, no request, ...).
    pub skipped: BTreeMap<String, u64>,
    /// Leave out `/camera/depth` and `/camera/points` (the camera's frame still joins `/tf`).
    pub skip_camera: bool,
}

impl Deriver {
    /// A deriver for `robot`, whose URDF's text `/robot_description` carries.
    pub fn new(robot: Robot, urdf_text: String) -> Self {
        let fingerprint =
            homearm_urdf::acm::model_fingerprint(&robot.model, &homearm_urdf::AcmOptions::default());
        Self {
            robot,
            fingerprint,
            urdf_text,
            described: false,
            next_tf_ns: 0,
            last_q: None,
            camera: None,
            requests: VecDeque::new(),
            scene_ids: BTreeSet::new(),
            service_states: BTreeMap::new(),
            skipped: BTreeMap::new(),
            skip_camera: false,
        }
    }

    /// Sends `/robot_description` again with the next message (for viewers that joined late).
    pub fn describe_again(&mut self) {
        self.described = false;
    }

    fn root(&self) -> &str {
        &self.robot.model.links[self.robot.model.root()].name
    }

    /// Counts a message of `topic` left out, and why.
    pub fn note(&mut self, topic: &str, why: &str) {
        *self.skipped.entry(format!("{topic}: {why}")).or_default() += 1;
    }

    /// The view messages `bytes` (a message on `topic`, the name without the system prefix,
    /// `sim/joint_state` say, logged at `log_ns`) makes; topics with no view make none. They are
    /// stamped with the message header's stamp, or `log_ns` where the header has none (a pick's
    /// trace records its requests before they are stamped).
    pub fn derive(
        &mut self,
        topic: &str,
        bytes: &[u8],
        log_ns: u64,
    ) -> Result<Vec<ViewMessage>, DeriveError> {
        let mut out = Vec::new();
        let Some(header) = homearm_ipc_types::Header::read_from(bytes) else {
            return Ok(out);
        };
        let stamp = if header.stamp_ns == 0 {
            log_ns
        } else {
            header.stamp_ns
        };
        if !self.described {
            self.described = true;
            out.push(self.description(stamp));
        }
        match topic {
            "sim/joint_state" => self.joint_state(bytes, stamp, &mut out)?,
            "sim/depth_frame" => self.depth(bytes, stamp, &mut out),
            "perception/scene" => self.scene(bytes, stamp, &mut out),
            "perception/obstacle_mesh" => self.mesh(bytes, stamp, &mut out),
            "grasp_ik/goals" => self.grasps(bytes, stamp, &mut out),
            "planner/request" => self.plan_request(bytes, stamp, &mut out),
            "planner/result" => self.plan_result(bytes, stamp, &mut out),
            "system/fault" => self.fault(bytes, stamp, &mut out),
            "system/heartbeat" => self.heartbeat(bytes, stamp, &mut out),
            _ => {}
        }
        Ok(out)
    }

    /// A valid payload of type `T`, or `None` (counted as skipped).
    fn valid<T: Payload>(&mut self, topic: &str, bytes: &[u8]) -> Option<Box<T>> {
        match T::from_bytes(bytes) {
            Some(m) if m.validate().is_ok() => Some(m),
            _ => {
                self.note(topic, "invalid");
                None
            }
        }
    }

    fn description(&self, stamp: u64) -> ViewMessage {
        #[derive(serde::Serialize)]
        struct RosString<'a> {
            data: &'a str,
        }
        ViewMessage {
            view: View::RobotDescription,
            stamp_ns: stamp,
            data: cdr_le(&RosString {
                data: &self.urdf_text,
            }),
        }
    }

    fn joint_state(
        &mut self,
        bytes: &[u8],
        stamp: u64,
        out: &mut Vec<ViewMessage>,
    ) -> Result<(), DeriveError> {
        let Some(js) = self.valid::<JointState>("sim/joint_state", bytes) else {
            return Ok(());
        };
        if js.model_fingerprint != self.fingerprint {
            return Err(DeriveError::OtherRobot {
                found: js.model_fingerprint,
                expected: self.fingerprint,
            });
        }
        let n = js.len as usize;
        if n != self.robot.model.dof() {
            self.note("sim/joint_state", "length differs from the model's");
            return Ok(());
        }
        self.last_q = Some(js.position[..n].to_vec());
        if stamp < self.next_tf_ns {
            return Ok(());
        }
        self.next_tf_ns = stamp.saturating_add(TF_PERIOD_NS);
        out.push(ViewMessage {
            view: View::Tf,
            stamp_ns: stamp,
            data: encode(&self.transforms(&js.position[..n], stamp)),
        });
        out.push(ViewMessage {
            view: View::JointStates,
            stamp_ns: stamp,
            data: self.ros_joint_state(&js, stamp),
        });
        Ok(())
    }

    /// Every joint's parent-to-child transform at `q` (and the camera's, once seen).
    fn transforms(&self, q: &[f64], stamp: u64) -> fm::FrameTransforms {
        let m = &self.robot.model;
        let mut transforms: Vec<fm::FrameTransform> = m
            .joints
            .iter()
            .enumerate()
            .map(|(j, joint)| {
                let pose = joint.parent_from_joint * joint.motion(m.joint_value(j, q));
                frame_transform(
                    &m.links[joint.parent].name,
                    &m.links[joint.child].name,
                    &pose,
                    stamp,
                )
            })
            .collect();
        if let Some(c) = &self.camera {
            transforms.push(fm::FrameTransform {
                timestamp: Some(timestamp(stamp)),
                ..c.clone()
            });
        }
        fm::FrameTransforms { transforms }
    }

    fn ros_joint_state(&self, js: &JointState, stamp: u64) -> Vec<u8> {
        #[derive(serde::Serialize)]
        struct Time {
            sec: i32,
            nanosec: u32,
        }
        #[derive(serde::Serialize)]
        struct RosJointState<'a> {
            stamp: Time,
            frame_id: &'a str,
            name: Vec<&'a str>,
            position: &'a [f64],
            velocity: &'a [f64],
            effort: &'a [f64],
        }
        let m = &self.robot.model;
        let n = js.len as usize;
        cdr_le(&RosJointState {
            stamp: Time {
                sec: (stamp / 1_000_000_000).min(i32::MAX as u64) as i32,
                nanosec: (stamp % 1_000_000_000) as u32,
            },
            frame_id: self.root(),
            name: m.variables.iter().map(|&j| m.joints[j].name.as_str()).collect(),
            position: &js.position[..n],
            velocity: &js.velocity[..n],
            effort: &js.effort[..n],
        })
    }

    fn depth(&mut self, bytes: &[u8], stamp: u64, out: &mut Vec<ViewMessage>) {
        let Some(f) = self.valid::<DepthFrame>("sim/depth_frame", bytes) else {
            return;
        };
        let camera_pose = pose_of(&f.base_from_camera_position, &f.base_from_camera_quat);
        let root = self.root().to_string();
        self.camera = Some(frame_transform(&root, CAMERA_FRAME, &camera_pose, stamp));
        if self.last_q.is_none() {
            // No joint state yet: the camera's frame on its own, so the image has a place.
            let transforms = vec![self.camera.clone().expect("just set")];
            out.push(ViewMessage {
                view: View::Tf,
                stamp_ns: stamp,
                data: encode(&fm::FrameTransforms { transforms }),
            });
        }
        if self.skip_camera {
            return;
        }
        let (w, h) = (f.width as usize, f.height as usize);
        let pixels = &f.depth_mm[..w * h];
        let data: Vec<u8> = pixels.iter().flat_map(|d| d.to_le_bytes()).collect();
        out.push(ViewMessage {
            view: View::Depth,
            stamp_ns: stamp,
            data: encode(&fm::RawImage {
                timestamp: Some(timestamp(stamp)),
                frame_id: CAMERA_FRAME.into(),
                width: f.width,
                height: f.height,
                encoding: "16UC1".into(),
                step: f.width * 2,
                data: data.into(),
            }),
        });
        out.push(ViewMessage {
            view: View::Points,
            stamp_ns: stamp,
            data: encode(&point_cloud(&f, &root, &camera_pose, stamp)),
        });
    }

    fn scene(&mut self, bytes: &[u8], stamp: u64, out: &mut Vec<ViewMessage>) {
        let Some(s) = self.valid::<SceneEstimate>("perception/scene", bytes) else {
            return;
        };
        let mut entities = Vec::new();
        if s.status == SceneStatus::Ok as u32 {
            entities.push(self.entity("table", stamp, |e| e.cubes.push(table_cube(&s))));
        }
        for o in &s.objects[..s.n_objects as usize] {
            let label = o.label.as_str().unwrap_or("").to_string();
            let pose = to_fm_pose(&pose_of(&o.position, &o.quat));
            let tint = color(0.2, 0.6, 1.0, 0.8);
            let id = format!("object-{}", o.id);
            entities.push(self.entity(&id, stamp, |e| {
                if o.kind == ObjectKind::Cylinder as u32 {
                    let d = 2.0 * o.dimensions[0];
                    e.cylinders.push(fm::CylinderPrimitive {
                        pose: Some(pose),
                        size: Some(vector(d, d, o.dimensions[1])),
                        bottom_scale: 1.0,
                        top_scale: 1.0,
                        color: Some(tint),
                    });
                } else {
                    e.cubes.push(fm::CubePrimitive {
                        pose: Some(pose),
                        size: Some(vector(o.dimensions[0], o.dimensions[1], o.dimensions[2])),
                        color: Some(tint),
                    });
                }
                let above = o.position[2] + o.dimensions[if o.kind == 0 { 1 } else { 2 }] / 2.0 + 0.03;
                e.texts.push(fm::TextPrimitive {
                    pose: Some(to_fm_pose(&pose_of(
                        &[o.position[0], o.position[1], above],
                        &IDENTITY,
                    ))),
                    billboard: true,
                    font_size: 14.0,
                    scale_invariant: true,
                    color: Some(color(1.0, 1.0, 1.0, 1.0)),
                    text: format!("{} #{}", if label.is_empty() { "object" } else { &label }, o.id),
                });
                e.metadata = vec![
                    kv("track_id", o.id.to_string()),
                    kv("label", label.clone()),
                    kv("kind", if o.kind == 0 { "cylinder" } else { "box" }.into()),
                    kv("fit_quality", format!("{:.3}", o.fit_quality)),
                ];
            }));
        }
        let now: BTreeSet<String> = entities.iter().map(|e| e.id.clone()).collect();
        let deletions = self
            .scene_ids
            .difference(&now)
            .map(|id| deletion(id, stamp, false))
            .collect();
        self.scene_ids = now;
        out.push(scene_update(View::Scene, stamp, deletions, entities));
    }

    /// An entity in the root link's frame, filled by `fill`.
    fn entity(&self, id: &str, stamp: u64, fill: impl FnOnce(&mut fm::SceneEntity)) -> fm::SceneEntity {
        let mut e = fm::SceneEntity {
            timestamp: Some(timestamp(stamp)),
            frame_id: self.root().to_string(),
            id: id.to_string(),
            ..Default::default()
        };
        fill(&mut e);
        e
    }

    fn mesh(&mut self, bytes: &[u8], stamp: u64, out: &mut Vec<ViewMessage>) {
        let Some(m) = self.valid::<ObstacleMesh>("perception/obstacle_mesh", bytes) else {
            return;
        };
        let points = m.vertices[..m.n_vertices as usize]
            .iter()
            .map(|v| fm::Point3 {
                x: v[0] as f64,
                y: v[1] as f64,
                z: v[2] as f64,
            })
            .collect();
        let indices = m.triangles[..m.n_triangles as usize]
            .iter()
            .flatten()
            .copied()
            .collect();
        let e = self.entity("obstacles", stamp, |e| {
            e.triangles.push(fm::TriangleListPrimitive {
                pose: Some(to_fm_pose(&Pose::identity())),
                points,
                color: Some(color(0.7, 0.7, 0.7, 0.5)),
                colors: vec![],
                indices,
            })
        });
        out.push(scene_update(View::Scene, stamp, vec![], vec![e]));
    }

    fn grasps(&mut self, bytes: &[u8], stamp: u64, out: &mut Vec<ViewMessage>) {
        let Some(g) = self.valid::<IkGoals>("grasp_ik/goals", bytes) else {
            return;
        };
        let ok = g.status == GraspStatus::Ok as u32;
        let goals = if ok {
            &g.goals[..g.n_goals as usize]
        } else {
            &[][..]
        };
        let n = goals.len().max(1) as f64;
        // The arrow's +x along the tool's z (the approach), ending at the grasp point.
        let x_to_z = Rotation3::from_axis_angle(&Vector3::y_axis(), -std::f64::consts::FRAC_PI_2);
        let e = self.entity("grasp_candidates", stamp, |e| {
            for (rank, goal) in goals.iter().enumerate() {
                let tool = pose_of(&goal.grasp_position, &goal.grasp_quat);
                let length = 0.12;
                let start = tool.translation.vector - tool.rotation * Vector3::z() * length;
                let arrow = Pose::from_parts(start.into(), tool.rotation * x_to_z);
                let fade = 1.0 - rank as f64 / n;
                e.arrows.push(fm::ArrowPrimitive {
                    pose: Some(to_fm_pose(&arrow)),
                    shaft_length: length * 0.75,
                    shaft_diameter: 0.006,
                    head_length: length * 0.25,
                    head_diameter: 0.016,
                    color: Some(color(1.0 - fade, 0.9 * fade + 0.1, 0.1, 0.9)),
                });
            }
            e.metadata = vec![
                kv("request_id", g.request_id.to_string()),
                kv("status", GraspStatus::describe(g.status).to_string()),
                kv("goals", goals.len().to_string()),
            ];
        });
        out.push(scene_update(View::Grasps, stamp, vec![], vec![e]));
    }

    fn plan_request(&mut self, bytes: &[u8], stamp: u64, out: &mut Vec<ViewMessage>) {
        let Some(r) = self.valid::<PlanRequest>("planner/request", bytes) else {
            return;
        };
        if self.requests.len() == REMEMBERED_REQUESTS {
            self.requests.pop_front();
        }
        self.requests.push_back(PlanContext {
            request_id: r.request_id,
            group: r.group,
            robot: r.robot[..r.n_robot as usize].to_vec(),
        });
        // A new request: the last one's plans go.
        out.push(scene_update(
            View::Plan,
            stamp,
            vec![deletion("", stamp, true)],
            vec![],
        ));
    }

    fn plan_result(&mut self, bytes: &[u8], stamp: u64, out: &mut Vec<ViewMessage>) {
        let Some(r) = self.valid::<PlanResult>("planner/result", bytes) else {
            return;
        };
        // Valid results carry a known code (validate checked it).
        let outcome = homearm_planner::Outcome::from_code(r.outcome).map_or("unknown outcome", |o| o.name());
        if r.outcome != PlanOutcome::Success as u32 || r.n_points == 0 {
            let text = format!(
                "plan request {}: {outcome} (planner {}, seed {})",
                r.request_id, r.planner, r.seed
            );
            out.push(log(stamp, fm::log::Level::Warning, "planner", text));
            return;
        }
        let Some(path) = self.tool_path(&r) else {
            self.note("planner/result", "no request of the same id, or another robot");
            return;
        };
        let id = format!("plan-{}-{}", r.planner, r.seed);
        let goal = *path.last().expect("n_points > 0");
        let e = self.entity(&id, stamp, |e| {
            e.lines.push(fm::LinePrimitive {
                r#type: fm::line_primitive::Type::LineStrip as i32,
                pose: Some(to_fm_pose(&Pose::identity())),
                thickness: 4.0,
                scale_invariant: true,
                points: path
                    .iter()
                    .map(|p| fm::Point3 {
                        x: p.translation.x,
                        y: p.translation.y,
                        z: p.translation.z,
                    })
                    .collect(),
                color: Some(color(1.0, 0.5, 0.0, 1.0)),
                colors: vec![],
                indices: vec![],
            });
            e.cubes.push(fm::CubePrimitive {
                pose: Some(to_fm_pose(&goal)),
                size: Some(vector(0.02, 0.02, 0.05)),
                color: Some(color(1.0, 0.5, 0.0, 0.8)),
            });
            e.metadata = vec![
                kv("request_id", r.request_id.to_string()),
                kv("planner", r.planner.to_string()),
                kv("seed", r.seed.to_string()),
                kv("plan_ms", format!("{:.3}", r.plan_ns as f64 / 1e6)),
                kv("points", r.n_points.to_string()),
            ];
        });
        out.push(scene_update(View::Plan, stamp, vec![], vec![e]));
    }

    /// The tool (the group's tip link) pose at each point of a successful plan, in the root
    /// frame; `None` when the request is unknown or does not fit the robot.
    fn tool_path(&self, r: &PlanResult) -> Option<Vec<Pose>> {
        let ctx = self
            .requests
            .iter()
            .rev()
            .find(|c| c.request_id == r.request_id)?;
        let chain = self.robot.groups.get(Group::from_code(ctx.group)?.name())?;
        let m = &self.robot.model;
        let mut q = if ctx.robot.len() == m.dof() {
            ctx.robot.clone()
        } else {
            self.last_q.clone()?
        };
        if chain.dof() != r.n_joints as usize {
            return None;
        }
        let mut poses = vec![Pose::identity(); m.links.len()];
        let path = r.positions[..r.n_points as usize]
            .iter()
            .map(|p| {
                chain.scatter(&p[..chain.dof()], &mut q);
                m.forward_kinematics(&q, &mut poses);
                poses[chain.tip]
            })
            .collect();
        Some(path)
    }

    fn fault(&mut self, bytes: &[u8], stamp: u64, out: &mut Vec<ViewMessage>) {
        let Some(f) = self.valid::<Fault>("system/fault", bytes) else {
            return;
        };
        let level = match f.severity {
            s if s == Severity::Info as u32 => fm::log::Level::Info,
            s if s == Severity::Warning as u32 => fm::log::Level::Warning,
            _ => fm::log::Level::Error,
        };
        let origin = f.origin.as_str().unwrap_or("?").to_string();
        let text = format!("fault {}: {}", f.code, f.text());
        out.push(log(stamp, level, &origin, text));
    }

    /// A Log line when a service is first heard, changes state, or runs as a new process.
    fn heartbeat(&mut self, bytes: &[u8], stamp: u64, out: &mut Vec<ViewMessage>) {
        let Some(h) = self.valid::<Heartbeat>("system/heartbeat", bytes) else {
            return;
        };
        let name = h.name.as_str().unwrap_or("?").to_string();
        if self.service_states.insert(name.clone(), (h.pid, h.state)) == Some((h.pid, h.state)) {
            return;
        }
        let state = match h.state {
            s if s == ServiceState::Starting as u32 => "starting",
            s if s == ServiceState::Running as u32 => "running",
            _ => "stopping",
        };
        let text = format!("{name} (pid {}): {state}", h.pid);
        out.push(log(stamp, fm::log::Level::Info, &name, text));
    }
}

const IDENTITY: Quat = [0.0, 0.0, 0.0, 1.0];

fn encode<T: Encode>(m: &T) -> Vec<u8> {
    let mut buf = Vec::with_capacity(m.encoded_len().unwrap_or(256));
    m.encode(&mut buf).expect("a Vec grows to fit");
    buf
}

/// A ROS 2 message in CDR, little endian, with its encapsulation header.
fn cdr_le<T: serde::Serialize>(m: &T) -> Vec<u8> {
    cdr::serialize::<_, _, cdr::CdrLe>(m, cdr::Infinite).expect("plain structs serialise")
}

fn timestamp(ns: u64) -> fm::Timestamp {
    fm::Timestamp::new(
        (ns / 1_000_000_000).min(u32::MAX as u64) as u32,
        (ns % 1_000_000_000) as u32,
    )
}

fn vector(x: f64, y: f64, z: f64) -> fm::Vector3 {
    fm::Vector3 { x, y, z }
}

fn color(r: f64, g: f64, b: f64, a: f64) -> fm::Color {
    fm::Color { r, g, b, a }
}

fn kv(key: &str, value: String) -> fm::KeyValuePair {
    fm::KeyValuePair {
        key: key.to_string(),
        value,
    }
}

fn pose_of(p: &Vec3, q: &Quat) -> Pose {
    let i = crate::picture::isometry(p, q);
    Pose::from_parts(i.translation, i.rotation.to_rotation_matrix())
}

fn fm_quat(r: &Rotation3<f64>) -> fm::Quaternion {
    let q = UnitQuaternion::from_rotation_matrix(r);
    fm::Quaternion {
        x: q.i,
        y: q.j,
        z: q.k,
        w: q.w,
    }
}

fn to_fm_pose(p: &Pose) -> fm::Pose {
    let t = p.translation.vector;
    fm::Pose {
        position: Some(vector(t.x, t.y, t.z)),
        orientation: Some(fm_quat(&p.rotation)),
    }
}

fn frame_transform(parent: &str, child: &str, p: &Pose, stamp: u64) -> fm::FrameTransform {
    let t = p.translation.vector;
    fm::FrameTransform {
        timestamp: Some(timestamp(stamp)),
        parent_frame_id: parent.to_string(),
        child_frame_id: child.to_string(),
        translation: Some(vector(t.x, t.y, t.z)),
        rotation: Some(fm_quat(&p.rotation)),
    }
}

/// The table as a thin slab whose top is the fitted plane, over the plane's extent.
fn table_cube(s: &SceneEstimate) -> fm::CubePrimitive {
    const THICKNESS: f64 = 0.02;
    let t = &s.table;
    let n = Unit::new_normalize(Vector3::new(t.normal[0], t.normal[1], t.normal[2]));
    let (x, y) = (
        (t.extent_min_xy[0] + t.extent_max_xy[0]) / 2.0,
        (t.extent_min_xy[1] + t.extent_max_xy[1]) / 2.0,
    );
    let z = if n.z.abs() > 1e-6 {
        (t.offset - n.x * x - n.y * y) / n.z
    } else {
        0.0
    };
    let centre = Vector3::new(x, y, z) - n.into_inner() * THICKNESS / 2.0;
    let rotation = Rotation3::rotation_between(&Vector3::z(), &n).unwrap_or_else(Rotation3::identity);
    fm::CubePrimitive {
        pose: Some(to_fm_pose(&Pose::from_parts(centre.into(), rotation))),
        size: Some(vector(
            t.extent_max_xy[0] - t.extent_min_xy[0],
            t.extent_max_xy[1] - t.extent_min_xy[1],
            THICKNESS,
        )),
        color: Some(color(0.6, 0.45, 0.3, 0.6)),
    }
}

/// Every [`POINT_STEP_PX`]-th valid pixel as a point in the camera's optical frame, placed in
/// the root link's frame by the cloud's pose (the camera's at the frame's capture), so that the
/// cloud stands where it was seen whatever `/tf` holds at that instant.
fn point_cloud(f: &DepthFrame, root: &str, base_from_camera: &Pose, stamp: u64) -> fm::PointCloud {
    let (w, h) = (f.width as usize, f.height as usize);
    let mut data = Vec::with_capacity((w / POINT_STEP_PX + 1) * (h / POINT_STEP_PX + 1) * 12);
    for v in (0..h).step_by(POINT_STEP_PX) {
        for u in (0..w).step_by(POINT_STEP_PX) {
            let d = f.depth_mm[v * w + u];
            if d == 0 {
                continue;
            }
            let z = d as f64 / 1000.0;
            let x = (u as f64 - f.cx) * z / f.fx;
            let y = (v as f64 - f.cy) * z / f.fy;
            for c in [x, y, z] {
                data.extend_from_slice(&(c as f32).to_le_bytes());
            }
        }
    }
    let field = |name: &str, offset| fm::PackedElementField {
        name: name.into(),
        offset,
        r#type: fm::packed_element_field::NumericType::Float32 as i32,
    };
    fm::PointCloud {
        timestamp: Some(timestamp(stamp)),
        frame_id: root.into(),
        pose: Some(to_fm_pose(base_from_camera)),
        point_stride: 12,
        fields: vec![field("x", 0), field("y", 4), field("z", 8)],
        data: data.into(),
    }
}

fn deletion(id: &str, stamp: u64, all: bool) -> fm::SceneEntityDeletion {
    let kind = if all {
        fm::scene_entity_deletion::Type::All
    } else {
        fm::scene_entity_deletion::Type::MatchingId
    };
    fm::SceneEntityDeletion {
        timestamp: Some(timestamp(stamp)),
        r#type: kind as i32,
        id: id.to_string(),
    }
}

fn scene_update(
    view: View,
    stamp: u64,
    deletions: Vec<fm::SceneEntityDeletion>,
    entities: Vec<fm::SceneEntity>,
) -> ViewMessage {
    ViewMessage {
        view,
        stamp_ns: stamp,
        data: encode(&fm::SceneUpdate { deletions, entities }),
    }
}

fn log(stamp: u64, level: fm::log::Level, name: &str, message: String) -> ViewMessage {
    ViewMessage {
        view: View::Log,
        stamp_ns: stamp,
        data: encode(&fm::Log {
            timestamp: Some(timestamp(stamp)),
            level: level as i32,
            message,
            name: name.to_string(),
            file: String::new(),
            line: 0,
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn deriver() -> Deriver {
        let robot = Robot::from_settings(&homearm_test_support::config_dir().join("robot.toml")).unwrap();
        Deriver::new(robot, "<robot/>".into())
    }

    fn joint_state(d: &Deriver, stamp: u64) -> Box<JointState> {
        let mut js = JointState::boxed_zeroed();
        js.header.stamp_ns = stamp;
        js.model_fingerprint = d.fingerprint;
        js.len = d.robot.model.dof() as u32;
        js
    }

    #[test]
    fn tf_follows_joint_states_at_most_every_period_after_one_description() {
        let mut d = deriver();
        let mut views = Vec::new();
        for ms in 1..=25u64 {
            let js = joint_state(&d, ms * 1_000_000);
            views.extend(d.derive("sim/joint_state", js.as_bytes(), 0).unwrap());
        }
        let count = |v: View| views.iter().filter(|m| m.view == v).count();
        assert_eq!(count(View::RobotDescription), 1);
        // 1, 11 and 21 ms.
        assert_eq!(count(View::Tf), 3);
        assert_eq!(count(View::JointStates), 3);
        let tf = <fm::FrameTransforms as prost::Message>::decode(&views[1].data[..]).unwrap();
        assert_eq!(tf.transforms.len(), d.robot.model.links.len() - 1);
    }

    #[test]
    fn invalid_messages_are_counted_and_other_robots_refused() {
        let mut d = deriver();
        let mut js = joint_state(&d, 5);
        js.len = 1000;
        assert!(d.derive("sim/joint_state", js.as_bytes(), 0).unwrap().len() == 1);
        assert_eq!(d.skipped["sim/joint_state: invalid"], 1);
        let mut js = joint_state(&d, 6);
        js.model_fingerprint ^= 1;
        assert!(matches!(
            d.derive("sim/joint_state", js.as_bytes(), 0),
            Err(DeriveError::OtherRobot { .. })
        ));
        // Topics without a view make nothing; an unstamped message takes its log time.
        assert!(d.derive("tool/ping", &[0u8; 64], 9).unwrap().is_empty());
        let mut f = Fault::boxed_zeroed();
        f.origin = homearm_ipc_types::Label::new("sim");
        f.set_text("hot");
        let logs = d.derive("system/fault", f.as_bytes(), 77).unwrap();
        assert_eq!(logs[0].stamp_ns, 77);
        let log = <fm::Log as prost::Message>::decode(&logs[0].data[..]).unwrap();
        assert_eq!((log.name.as_str(), log.message.as_str()), ("sim", "fault 0: hot"));
    }
}
