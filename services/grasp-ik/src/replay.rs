//! The grasp/IK service's logic as a replayable service: recorded grasp requests (and joint
//! states, for the robot's configuration, and scene estimates, for the objects) in, ranked IK
//! goals out.

use homearm_ipc_types::grasp::{GraspRequest, IkGoals, TargetKind};
use homearm_ipc_types::perception::{OBJECT_TOO_CLOSE, SceneEstimate};
use homearm_ipc_types::replay::{ReplayError, ReplayMessage, ReplayService};
use homearm_ipc_types::sim::JointState;
use homearm_ipc_types::{Header, Payload, Source};
use homearm_scene::Scene;
use homearm_scene::perceived::Estimates;

use crate::request::Grasper;

/// The service's state between messages: the robot's last known configuration, and the scene
/// file with perception's last usable estimates (the scene file's objects until one arrives,
/// then those of the estimate a request names, under their track ids).
pub struct GraspReplay {
    grasper: Grasper,
    base_scene: Scene,
    estimates: Estimates,
    q: Vec<f64>,
    seq: u64,
}

impl GraspReplay {
    pub fn new(grasper: Grasper, scene: Scene) -> Result<Self, homearm_urdf::ModelError> {
        let q = grasper.robot.default_configuration()?;
        Ok(Self {
            grasper,
            base_scene: scene,
            estimates: Estimates::default(),
            q,
            seq: 0,
        })
    }

    /// Takes the configuration from a joint state of this robot (others are ignored).
    pub fn observe(&mut self, s: &JointState) {
        let n = self.q.len();
        if s.len as usize == n {
            self.q.copy_from_slice(&s.position[..n]);
        }
    }

    /// Keeps a usable scene estimate (others are ignored); its scenes are built when a request
    /// comes, not for every frame.
    pub fn observe_scene(&mut self, e: &SceneEstimate) {
        self.estimates.observe(e);
    }

    /// The scene a request is answered in: the obstacles as the planner pool sees them (objects
    /// cut by the sensor's minimum range grown upward, so goals are free in the planner's world
    /// too), with the target (`object`) as estimated, a cut one made as tall as puts its grasp
    /// just below the top seen. Not the tables' unseen parts, which only the planners take as
    /// occupied (`homearm_scene::perceived::planning_scene`).
    fn scene_for(&self, object: Option<u32>, scene_seq: u64) -> Scene {
        use homearm_scene::perceived::with_perceived_objects;
        let Some(e) = self.estimates.named(scene_seq) else {
            return self.base_scene.clone();
        };
        let mut scene = with_perceived_objects(&self.base_scene, e, true).expect("kept only when usable");
        let n = (e.n_objects as usize).min(e.objects.len());
        let target = object.and_then(|id| e.objects[..n].iter().find(|o| o.id == id));
        if let Some(t) = target {
            let estimated =
                with_perceived_objects(&self.base_scene, e, false).expect("kept only when usable");
            if let (Some(seen), Some(slot)) = (
                estimated.object(t.id),
                scene.objects.iter_mut().find(|o| o.id == t.id),
            ) {
                *slot = if t.flags & OBJECT_TOO_CLOSE != 0 {
                    grasp_height_within_seen(seen, &self.grasper.options.grasp)
                } else {
                    seen.clone()
                };
            }
        }
        scene
    }

    /// Answers a request as the service does, header included (sequence, source, source stamp).
    pub fn answer(&mut self, r: &GraspRequest, stamp_ns: u64) -> Box<IkGoals> {
        let mut out = IkGoals::boxed_zeroed();
        let target = (r.target_kind == TargetKind::Object as u32).then_some(r.object_id);
        let scene = self.scene_for(target, r.scene_seq);
        // The robot as the request says, else as the latest joint state has it.
        let n = r.n_robot as usize;
        let q = if n == self.q.len() {
            &r.robot[..n]
        } else {
            &self.q[..]
        };
        crate::wire::answer(&self.grasper, &scene, r, q, &mut out);
        self.seq += 1;
        out.header = Header::answer(Source::GraspIk, 0, self.seq, stamp_ns, r.header.stamp_ns);
        out
    }
}

/// How far below the top of a cut object's seen part its grasp goes, metres.
const CUT_GRASP_BELOW_TOP_M: f64 = 0.01;

/// A target whose top the sensor did not see (nearer than its minimum range), made as tall as
/// puts the heuristic's grasp height just below the top of the part seen: the object is at
/// least that tall, and the heuristic's share of the seen height alone can put the hand so low
/// that it hits the table. The bottom stays where it was seen.
pub fn grasp_height_within_seen(
    t: &homearm_scene::PlacedObject,
    o: &crate::grasp::GraspOptions,
) -> homearm_scene::PlacedObject {
    let k = match t.kind {
        homearm_scene::ObjectKind::Cylinder => 1,
        homearm_scene::ObjectKind::Box => 2,
    };
    let seen = t.dimensions[k];
    let grasp = (seen - CUT_GRASP_BELOW_TOP_M).max(seen * o.grasp_height_fraction);
    let height = (grasp / o.grasp_height_fraction.max(1e-6)).max(seen);
    let mut out = t.clone();
    out.dimensions[k] = height;
    out.base_from_object.translation.vector.z += (height - seen) / 2.0;
    out
}

impl ReplayService for GraspReplay {
    fn name(&self) -> &'static str {
        "grasp-ik"
    }
    fn inputs(&self) -> Vec<&'static str> {
        vec!["grasp_ik/request", "sim/joint_state", "perception/scene"]
    }
    fn outputs(&self) -> Vec<&'static str> {
        vec!["grasp_ik/goals"]
    }
    fn handle(&mut self, input: &ReplayMessage) -> Result<Vec<ReplayMessage>, ReplayError> {
        if input.topic == "sim/joint_state" {
            if let Some(s) = JointState::from_bytes(&input.data).filter(|s| s.validate().is_ok()) {
                self.observe(&s);
            }
            return Ok(Vec::new());
        }
        if input.topic == "perception/scene" {
            if let Some(e) = SceneEstimate::from_bytes(&input.data).filter(|e| e.validate().is_ok()) {
                self.observe_scene(&e);
            }
            return Ok(Vec::new());
        }
        // Invalid requests are dropped at the service's edge, as live.
        let Some(r) = GraspRequest::from_bytes(&input.data).filter(|r| r.validate().is_ok()) else {
            return Ok(Vec::new());
        };
        let out = self.answer(&r, input.time_ns);
        Ok(vec![ReplayMessage {
            topic: "grasp_ik/goals".into(),
            time_ns: input.time_ns,
            data: out.as_bytes().to_vec(),
        }])
    }
}
