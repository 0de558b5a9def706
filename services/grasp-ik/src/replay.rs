//! The grasp/IK service's logic as a replayable service: recorded grasp requests (and joint
//! states, for the robot's configuration, and scene estimates, for the objects) in, ranked IK
//! goals out.

use homearm_ipc_types::grasp::{GraspRequest, IkGoals};
use homearm_ipc_types::perception::SceneEstimate;
use homearm_ipc_types::replay::{ReplayMessage, ReplayService};
use homearm_ipc_types::sim::JointState;
use homearm_ipc_types::{Header, Payload, Source};
use homearm_scene::Scene;

use crate::request::Grasper;

/// Both arms hanging, the neck looking at the table: the configuration assumed until a joint
/// state says otherwise (the simulator starts there).
pub fn default_configuration(robot: &homearm_urdf::Robot) -> Result<Vec<f64>, String> {
    robot
        .both_arms_at("hang", homearm_urdf::DEFAULT_NECK_RAD)
        .map_err(|e| e.to_string())
}

/// The service's state between messages: the robot's last known configuration, and the scene
/// (the scene file's objects until a usable scene estimate arrives, then perception's, under
/// their track ids).
pub struct GraspReplay {
    grasper: Grasper,
    base_scene: Scene,
    scene: Scene,
    q: Vec<f64>,
    seq: u64,
}

impl GraspReplay {
    pub fn new(grasper: Grasper, scene: Scene) -> Result<Self, String> {
        let q = default_configuration(&grasper.robot)?;
        Ok(Self {
            grasper,
            base_scene: scene.clone(),
            scene,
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

    /// Takes the objects of a usable scene estimate (others are ignored).
    pub fn observe_scene(&mut self, e: &SceneEstimate) {
        if let Some(s) = homearm_perception::scene::with_perceived_objects(&self.base_scene, e, false) {
            self.scene = s;
        }
    }

    /// Answers a request as the service does, header included (sequence, source, source stamp).
    pub fn answer(&mut self, r: &GraspRequest, stamp_ns: u64) -> Box<IkGoals> {
        let mut out = IkGoals::boxed_zeroed();
        crate::wire::answer(&self.grasper, &self.scene, r, &self.q, &mut out);
        self.seq += 1;
        out.header = Header::answer(Source::GraspIk, 0, self.seq, stamp_ns, r.header.stamp_ns);
        out
    }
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
    fn handle(&mut self, input: &ReplayMessage) -> Result<Vec<ReplayMessage>, String> {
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
