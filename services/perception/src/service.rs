//! The service's logic between messages, shared by the process and `homearm replay --service
//! perception`: a depth frame and its detections (same source stamp) are processed together when
//! the second of them arrives, whichever it is; frames are processed in capture order, one left
//! without detections once [`FRAME_SLACK`] later frames wait (or later detections came). The
//! camera pose comes from forward kinematics of the joint state nearest the frame's capture, else
//! from the frame; a grasp request's exclusion applies to frames captured after it was sent.
//!
//! None of this depends on how the depth and detection topics interleave on arrival, which the
//! live process (draining each topic in turn when it wakes) and a recording (in the recorder's
//! order) can see differently: replay gives what the live service gave.

use std::collections::VecDeque;

use nalgebra::Isometry3;

use homearm_ipc_types::grasp::{GraspRequest, TargetKind};
use homearm_ipc_types::perception::{ObstacleMesh, SceneEstimate};
use homearm_ipc_types::replay::{ReplayError, ReplayMessage, ReplayService};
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
/// Frames that may wait for their detections: once more wait, the oldest is processed without.
pub const FRAME_SLACK: usize = 2;
/// Grasp requests' exclusions kept (by send stamp).
const EXCLUDE_HISTORY: usize = 8;

/// The camera's optical frame from joint positions.
#[derive(Debug, Clone)]
pub struct CameraKinematics {
    model: RobotModel,
    camera_link: usize,
    poses: Vec<Pose>,
}

impl CameraKinematics {
    /// The kinematics of `model`, whose camera is the link `camera_link`.
    pub fn new(model: RobotModel, camera_link: &str) -> Result<Self, homearm_urdf::ModelError> {
        let camera_link = model.require_link(camera_link)?;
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
    /// Frames waiting for their detections, oldest first, with whether each passed validation.
    pending: VecDeque<(Box<DepthFrame>, bool)>,
    /// The last processed frame's buffer, reused for the next copy (a 600 kB allocation saved
    /// per frame).
    spare: Option<Box<DepthFrame>>,
    detections: VecDeque<Box<Detections>>,
    /// Each grasp request's send stamp and the object it leaves out of the mesh (none: a request
    /// for anything else clears it).
    excludes: VecDeque<(u64, Option<u32>)>,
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
            pending: VecDeque::new(),
            spare: None,
            detections: VecDeque::new(),
            excludes: VecDeque::new(),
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

    /// A grasp request for an object: that object (a track id) is left out of the meshes of
    /// frames captured after the request was sent, since the planner must be able to reach it;
    /// any other request clears it.
    pub fn on_grasp_request(&mut self, r: &GraspRequest) {
        if self.excludes.len() == EXCLUDE_HISTORY {
            self.excludes.pop_front();
        }
        let object = (r.target_kind == TargetKind::Object as u32).then_some(r.object_id);
        self.excludes.push_back((r.header.stamp_ns, object));
    }

    /// The object left out of the mesh of a frame captured at `capture_ns`.
    fn exclude_at(&self, capture_ns: u64) -> Option<u32> {
        self.excludes
            .iter()
            .rev()
            .find(|(sent, _)| *sent <= capture_ns)
            .and_then(|(_, o)| *o)
    }

    /// A depth frame (`valid`: it passed the wire validation): processed now if its detections
    /// came first; the oldest waiting frame without detections once too many wait.
    pub fn on_depth(&mut self, f: &DepthFrame, valid: bool, now_ns: u64) -> Vec<Outputs> {
        let mut copy = self.spare.take().unwrap_or_else(DepthFrame::boxed_zeroed);
        *copy = *f;
        self.pending.push_back((copy, valid));
        let stamp = f.header.source_stamp_ns;
        let mut out = Vec::new();
        if let Some(k) = self
            .detections
            .iter()
            .rposition(|d| d.header.source_stamp_ns == stamp)
        {
            let d = self.detections[k].clone();
            out.extend(self.process_through(stamp, &d, now_ns));
        }
        while self.pending.len() > FRAME_SLACK {
            let (frame, valid) = self.pending.pop_front().expect("frames wait");
            out.push(self.process_then_keep(frame, valid, None, now_ns));
        }
        out
    }

    /// Processes the waiting frames captured before `stamp` without detections (theirs never
    /// came: detections arrive in frame order), then the frame of `stamp` with `d`.
    fn process_through(&mut self, stamp: u64, d: &Detections, now_ns: u64) -> Vec<Outputs> {
        let mut out = Vec::new();
        while let Some((frame, valid)) = self.pending.pop_front() {
            if frame.header.source_stamp_ns == stamp {
                let dets = wire::detections_of(d);
                out.push(self.process_then_keep(frame, valid, Some(&dets), now_ns));
                break;
            }
            out.push(self.process_then_keep(frame, valid, None, now_ns));
        }
        out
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

    /// Detections: the waiting frame they belong to is processed (and the frames waiting before
    /// it, without detections); kept for a frame still to come otherwise.
    pub fn on_detections(&mut self, d: &Detections, now_ns: u64) -> Vec<Outputs> {
        if self.detections.len() == DETECTION_HISTORY {
            self.detections.pop_front();
        }
        let mut copy: Box<Detections> = Detections::boxed_zeroed();
        *copy = *d;
        self.detections.push_back(copy);
        let stamp = d.header.source_stamp_ns;
        if !self
            .pending
            .iter()
            .any(|(f, _)| f.header.source_stamp_ns == stamp)
        {
            return Vec::new();
        }
        self.process_through(stamp, d, now_ns)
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
        let exclude = self.exclude_at(f.header.source_stamp_ns);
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
            (Some(frame), true) => self.perception.mesh(frame, pose.as_ref(), &est, exclude),
            _ => Default::default(),
        };
        self.seq += 1;
        let source_stamp = f.header.source_stamp_ns;
        let mut scene: Box<SceneEstimate> = SceneEstimate::boxed_zeroed();
        wire::fill_scene(&est, &self.perception.tracker, f.header.seq, &mut scene);
        if let (Some(pose), Some(frame), true) = (&pose, &frame, valid) {
            wire::fill_view(pose, frame, &self.perception.settings.cloud, &mut scene.view);
        }
        scene.header = Header::answer(Source::Perception, 0, self.seq, now_ns, source_stamp);
        let mut out_mesh: Box<ObstacleMesh> = ObstacleMesh::boxed_zeroed();
        wire::fill_mesh(&mesh, self.seq, exclude, &mut out_mesh);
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
    /// Every depth frame received gets an estimate naming it (its source stamp): a frame older
    /// than the newest answered one and unanswered itself never reached the live subscriber
    /// (two large frames fit its buffer; the oldest is dropped when a slow start lets more
    /// wait).
    fn received_live(&self, input: &ReplayMessage, answered: &std::collections::BTreeSet<u64>) -> bool {
        let Some(stamp) = (input.topic == DEPTH)
            .then(|| homearm_ipc_types::Header::read_from(&input.data))
            .flatten()
            .map(|h| h.source_stamp_ns)
        else {
            return true;
        };
        homearm_ipc_types::replay::answered_or_after(stamp, answered)
    }
    fn inputs(&self) -> Vec<&'static str> {
        vec![DEPTH, DETECTIONS, JOINTS, GRASP]
    }
    fn outputs(&self) -> Vec<&'static str> {
        vec![SCENE, MESH]
    }
    fn handle(&mut self, input: &ReplayMessage) -> Result<Vec<ReplayMessage>, ReplayError> {
        let bad = |t: &str| {
            ReplayError::input(
                t,
                format!("{} bytes are not a message of the topic", input.data.len()),
            )
        };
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
                Vec::new()
            }
            GRASP => {
                let r = GraspRequest::from_bytes(&input.data).ok_or_else(|| bad(GRASP))?;
                if r.validate().is_ok() {
                    self.on_grasp_request(&r);
                }
                Vec::new()
            }
            _ => Vec::new(),
        };
        Ok(out
            .into_iter()
            .flat_map(|o| {
                [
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
            .collect())
    }
}
