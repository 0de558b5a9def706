//! The service's logic between messages, shared by the process and `homearm replay --service
//! perception`: a depth frame waits for its detections (same source stamp) and is processed when
//! they arrive, or without them when the next frame comes first; the camera pose comes from
//! forward kinematics of the joint state nearest the frame's capture, else from the frame.

use std::collections::VecDeque;

use nalgebra::Isometry3;

use homearm_ipc_types::grasp::{GraspRequest, TargetKind};
use homearm_ipc_types::perception::{ObstacleMesh, SceneEstimate};
use homearm_ipc_types::replay::{ReplayMessage, ReplayService};
use homearm_ipc_types::sim::{DepthFrame, Detections, JointState};
use homearm_ipc_types::{Header, Payload, Source};
use homearm_urdf::{Pose, RobotModel};

use crate::cloud::rigid_pose;
use crate::settings::PerceptionSettings;
use crate::{Estimate, Perception, Status, wire};

/// A joint state is used for a frame's camera pose when stamped within this of its capture.
pub const POSE_MATCH_NS: u64 = 5_000_000;
/// Joint states kept for matching (1 kHz: the last 64 ms).
const JOINT_HISTORY: usize = 64;
/// Detection lists kept for matching.
const DETECTION_HISTORY: usize = 4;

/// The camera's optical frame from joint positions.
#[derive(Debug, Clone)]
pub struct CameraKinematics {
    model: RobotModel,
    camera_link: usize,
    poses: Vec<Pose>,
}

impl CameraKinematics {
    /// The kinematics of `model`, whose camera is the link `camera_link`.
    pub fn new(model: RobotModel, camera_link: &str) -> Result<Self, String> {
        let camera_link = model.require_link(camera_link).map_err(|e| e.to_string())?;
        let poses = vec![Pose::identity(); model.links.len()];
        Ok(Self {
            model,
            camera_link,
            poses,
        })
    }

    /// `base_from_camera` at joint positions `q` (the model's variable order).
    pub fn camera_pose(&mut self, q: &[f64]) -> Option<Isometry3<f64>> {
        if q.len() != self.model.dof() {
            return None;
        }
        self.model.forward_kinematics(q, &mut self.poses);
        Some(homearm_urdf::geometry::to_isometry(&self.poses[self.camera_link]))
    }
}

/// What the service publishes for one frame.
pub struct Outputs {
    pub scene: Box<SceneEstimate>,
    pub mesh: Box<ObstacleMesh>,
}

/// The perception service between messages.
pub struct PerceptionService {
    pub perception: Perception,
    kinematics: CameraKinematics,
    joints: VecDeque<(u64, Vec<f64>)>,
    pending: Option<(Box<DepthFrame>, bool)>,
    /// The last processed frame's buffer, reused for the next copy (a 600 kB allocation saved
    /// per frame).
    spare: Option<Box<DepthFrame>>,
    detections: VecDeque<Box<Detections>>,
    exclude: Option<u32>,
    seq: u64,
    /// The last estimate, for inspection.
    pub last: Option<Estimate>,
}

impl PerceptionService {
    pub fn new(settings: PerceptionSettings, kinematics: CameraKinematics) -> Self {
        Self {
            perception: Perception::new(settings),
            kinematics,
            joints: VecDeque::new(),
            pending: None,
            spare: None,
            detections: VecDeque::new(),
            exclude: None,
            seq: 0,
            last: None,
        }
    }

    pub fn on_joint_state(&mut self, s: &JointState) {
        if self.joints.len() == JOINT_HISTORY {
            self.joints.pop_front();
        }
        let n = (s.len as usize).min(s.position.len());
        self.joints
            .push_back((s.header.stamp_ns, s.position[..n].to_vec()));
    }

    /// A grasp request for an object: that object (a track id) is left out of the meshes from
    /// now on, since the planner must be able to reach it; any other request clears it.
    pub fn on_grasp_request(&mut self, r: &GraspRequest) {
        self.exclude = (r.target_kind == TargetKind::Object as u32).then_some(r.object_id);
    }

    /// A depth frame (`valid`: it passed the wire validation). The frame waiting before it is
    /// processed now, without detections.
    pub fn on_depth(&mut self, f: &DepthFrame, valid: bool, now_ns: u64) -> Option<Outputs> {
        let previous = self.pending.take();
        let mut copy = self.spare.take().unwrap_or_else(DepthFrame::boxed_zeroed);
        *copy = *f;
        self.pending = Some((copy, valid));
        previous.map(|(frame, valid)| self.process_then_keep(frame, valid, None, now_ns))
    }

    /// Processes `frame`, then keeps its buffer for the next copy.
    fn process_then_keep(
        &mut self,
        frame: Box<DepthFrame>,
        valid: bool,
        dets: Option<&[crate::Detection2d]>,
        now_ns: u64,
    ) -> Outputs {
        let out = self.process(&frame, valid, dets, now_ns);
        self.spare = Some(frame);
        out
    }

    /// Detections; the waiting frame they belong to is processed.
    pub fn on_detections(&mut self, d: &Detections, now_ns: u64) -> Option<Outputs> {
        if self.detections.len() == DETECTION_HISTORY {
            self.detections.pop_front();
        }
        let mut copy: Box<Detections> = Detections::boxed_zeroed();
        *copy = *d;
        self.detections.push_back(copy);
        let matches = self
            .pending
            .as_ref()
            .is_some_and(|(f, _)| f.header.source_stamp_ns == d.header.source_stamp_ns);
        if !matches {
            return None;
        }
        let (frame, valid) = self.pending.take().expect("pending frame");
        let dets = wire::detections_of(d);
        Some(self.process_then_keep(frame, valid, Some(&dets), now_ns))
    }

    /// The camera pose of a frame: FK of the joint state nearest its capture, else its own.
    fn camera_pose(&mut self, f: &DepthFrame) -> Option<Isometry3<f64>> {
        let t = f.header.source_stamp_ns;
        let nearest = self
            .joints
            .iter()
            .min_by_key(|(s, _)| s.abs_diff(t))
            .filter(|(s, _)| s.abs_diff(t) <= POSE_MATCH_NS)
            .map(|(_, q)| q.clone());
        nearest
            .and_then(|q| self.kinematics.camera_pose(&q))
            .or_else(|| rigid_pose(&f.base_from_camera_position, &f.base_from_camera_quat))
    }

    fn process(
        &mut self,
        f: &DepthFrame,
        valid: bool,
        dets: Option<&[crate::Detection2d]>,
        now_ns: u64,
    ) -> Outputs {
        let pose = self.camera_pose(f);
        let frame = wire::frame_of(f);
        let est = match (&frame, valid) {
            // Tracks are stamped with the frame's capture time.
            (Some(frame), true) => self.perception.estimate(
                frame,
                pose.as_ref(),
                dets.unwrap_or(&[]),
                f.header.source_stamp_ns,
            ),
            // An invalid message: say why, and let every track miss the frame.
            _ => {
                let status = if frame.is_none() || f.fx <= 0.0 || f.fy <= 0.0 {
                    Status::BadFrameSize
                } else {
                    Status::BadCameraPose
                };
                self.perception.tracker.miss_all();
                Estimate {
                    status,
                    table: None,
                    objects: Vec::new(),
                }
            }
        };
        let mesh = match (&frame, valid) {
            (Some(frame), true) => self.perception.mesh(frame, pose.as_ref(), &est, self.exclude),
            _ => Default::default(),
        };
        self.seq += 1;
        let source_stamp = f.header.source_stamp_ns;
        let mut scene: Box<SceneEstimate> = SceneEstimate::boxed_zeroed();
        wire::fill_scene(&est, &self.perception.tracker, f.header.seq, &mut scene);
        scene.header = Header::answer(Source::Perception, 0, self.seq, now_ns, source_stamp);
        let mut out_mesh: Box<ObstacleMesh> = ObstacleMesh::boxed_zeroed();
        wire::fill_mesh(&mesh, self.seq, self.exclude, &mut out_mesh);
        out_mesh.header = Header::answer(Source::Perception, 0, self.seq, now_ns, source_stamp);
        self.last = Some(est);
        Outputs {
            scene,
            mesh: out_mesh,
        }
    }
}

/// Topics (without prefix) of the service.
const DEPTH: &str = "sim/depth_frame";
const DETECTIONS: &str = "sim/detections";
const JOINTS: &str = "sim/joint_state";
const GRASP: &str = "grasp_ik/request";
const SCENE: &str = "perception/scene";
const MESH: &str = "perception/obstacle_mesh";

impl ReplayService for PerceptionService {
    fn name(&self) -> &'static str {
        "perception"
    }
    fn inputs(&self) -> Vec<&'static str> {
        vec![DEPTH, DETECTIONS, JOINTS, GRASP]
    }
    fn outputs(&self) -> Vec<&'static str> {
        vec![SCENE, MESH]
    }
    fn handle(&mut self, input: &ReplayMessage) -> Result<Vec<ReplayMessage>, String> {
        let bad = |t: &str| format!("{t}: {} bytes are not a message of the topic", input.data.len());
        let out = match input.topic.as_str() {
            DEPTH => {
                let f = DepthFrame::from_bytes(&input.data).ok_or_else(|| bad(DEPTH))?;
                let valid = f.validate().is_ok();
                self.on_depth(&f, valid, input.time_ns)
            }
            DETECTIONS => {
                let d = Detections::from_bytes(&input.data).ok_or_else(|| bad(DETECTIONS))?;
                if d.validate().is_err() {
                    return Ok(Vec::new());
                }
                self.on_detections(&d, input.time_ns)
            }
            JOINTS => {
                let s = JointState::from_bytes(&input.data).ok_or_else(|| bad(JOINTS))?;
                if s.validate().is_ok() {
                    self.on_joint_state(&s);
                }
                None
            }
            GRASP => {
                let r = GraspRequest::from_bytes(&input.data).ok_or_else(|| bad(GRASP))?;
                if r.validate().is_ok() {
                    self.on_grasp_request(&r);
                }
                None
            }
            _ => None,
        };
        Ok(out
            .map(|o| {
                vec![
                    ReplayMessage {
                        topic: SCENE.into(),
                        time_ns: input.time_ns,
                        data: o.scene.as_bytes().to_vec(),
                    },
                    ReplayMessage {
                        topic: MESH.into(),
                        time_ns: input.time_ns,
                        data: o.mesh.as_bytes().to_vec(),
                    },
                ]
            })
            .unwrap_or_default())
    }
}
