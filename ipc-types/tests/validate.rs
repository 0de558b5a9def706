//! `validate()` accepts well-formed payloads and names the field of malformed ones.

use homearm_ipc_types::command::*;
use homearm_ipc_types::grasp::*;
use homearm_ipc_types::perception::*;
use homearm_ipc_types::plan::*;
use homearm_ipc_types::sim::*;
use homearm_ipc_types::system::*;
use homearm_ipc_types::{Label, Payload, ServiceNames};

fn field_of<T: Payload>(p: &T) -> String {
    p.validate().expect_err("must be rejected").field
}

#[test]
fn zeroed_payloads_are_valid_where_zero_means_empty() {
    assert!(JointState::boxed_zeroed().validate().is_ok());
    assert!(JointTrajectory::boxed_zeroed().validate().is_ok());
    assert!(ObstacleMesh::boxed_zeroed().validate().is_ok());
    assert!(Heartbeat::boxed_zeroed().validate().is_ok());
    // A depth frame needs intrinsics and a rigid camera pose.
    assert_eq!(field_of(&*DepthFrame::boxed_zeroed()), "fx/fy");
}

#[test]
fn joint_state_rejects_nan_and_overlong() {
    let mut s = JointState::boxed_zeroed();
    s.len = 3;
    s.velocity[2] = f64::NAN;
    assert_eq!(field_of(&*s), "velocity[2]");
    s.velocity[2] = 0.0;
    s.len = 33;
    assert_eq!(field_of(&*s), "len");
    // Values past len are not looked at.
    s.len = 2;
    assert!(s.validate().is_ok());
}

#[test]
fn depth_frame_checks_the_quaternion_and_size() {
    let mut f = DepthFrame::boxed_zeroed();
    f.fx = 500.0;
    f.fy = 500.0;
    f.width = 640;
    f.height = 480;
    f.base_from_camera_quat = [0.0, 0.0, 0.0, 1.0];
    assert!(f.validate().is_ok());
    f.base_from_camera_quat = [0.0, 0.0, 0.5, 1.0];
    assert_eq!(field_of(&*f), "base_from_camera_quat");
    f.base_from_camera_quat = [0.0, 0.0, 0.0, 1.0];
    f.width = 641;
    assert_eq!(field_of(&*f), "width");
}

#[test]
fn enum_codes_and_boxes() {
    let mut t = JointTrajectory::boxed_zeroed();
    t.group = 99;
    assert_eq!(field_of(&*t), "group");
    let mut d = Detections::boxed_zeroed();
    d.len = 1;
    d.items[0].label = Label::new("bottle");
    d.items[0].u_min = 10.0;
    d.items[0].u_max = 5.0;
    assert_eq!(field_of(&*d), "items[0]");
    let mut h = Heartbeat::boxed_zeroed();
    h.header.source = 42;
    assert_eq!(field_of(&*h), "header.source");
    let mut h = Heartbeat::boxed_zeroed();
    h.answers_planners =
        planner_bit(PlannerKind::TrajOpt as u32) | planner_bit(PlannerKind::Portfolio as u32);
    assert!(h.validate().is_ok());
    h.answers_planners = 1 << (PlannerKind::MAX + 1);
    assert_eq!(field_of(&*h), "answers_planners");
    assert_eq!(planner_bit(PlannerKind::MAX + 1), 0);
    let mut m = ObstacleMesh::boxed_zeroed();
    m.n_vertices = 2;
    m.n_triangles = 1;
    m.triangles[0] = [0, 1, 2];
    assert_eq!(field_of(&*m), "triangles[0]");
}

#[test]
fn success_needs_a_valid_trajectory() {
    let mut r = PlanResult::boxed_zeroed();
    r.outcome = PlanOutcome::Success as u32;
    assert_eq!(field_of(&*r), "valid");
    r.valid = 1;
    assert!(r.validate().is_ok());
    let mut g = GraspRequest::boxed_zeroed();
    g.target_kind = TargetKind::Pose as u32;
    assert_eq!(field_of(&*g), "target_quat");
    let mut s = SceneEstimate::boxed_zeroed();
    s.n_objects = 1;
    assert_eq!(field_of(&*s), "objects[0].quat");
    let mut s = SceneEstimate::boxed_zeroed();
    s.view.width = 640;
    assert_eq!(field_of(&*s), "view.base_from_camera_quat");
    s.view.base_from_camera_quat = [0.0, 0.0, 0.0, 1.0];
    assert_eq!(field_of(&*s), "view", "no focal length");
    s.view = CameraView {
        base_from_camera_quat: [0.0, 0.0, 0.0, 1.0],
        fx: 500.0,
        fy: 500.0,
        height: 480,
        width: 640,
        min_depth_m: 0.5,
        max_depth_m: 0.4,
        ..Default::default()
    };
    assert_eq!(field_of(&*s), "view.min_depth_m");
    s.view.max_depth_m = 2.5;
    assert!(s.validate().is_ok());
    let mut hc = HandCommand::boxed_zeroed();
    hc.mode = 3;
    assert_eq!(field_of(&*hc), "mode");
}

#[test]
fn bytes_round_trip() {
    let mut s = JointState::boxed_zeroed();
    s.len = 18;
    s.position[5] = 1.25;
    s.header.seq = 7;
    let back = JointState::from_bytes(s.as_bytes()).unwrap();
    assert_eq!(back.as_bytes(), s.as_bytes());
    assert!(JointState::from_bytes(&s.as_bytes()[1..]).is_none());
}

#[test]
fn labels_and_fault_text() {
    assert_eq!(Label::new("beer_bottle").as_str(), Some("beer_bottle"));
    let long = "é".repeat(40);
    assert!(Label::new(&long).as_str().unwrap().len() <= Label::CAPACITY);
    let mut f = Fault::boxed_zeroed();
    f.set_text("trajectory rejected: point 3 exceeds the velocity limit of right_j2");
    assert!(f.text().starts_with("trajectory rejected"));
    assert!(f.validate().is_ok());
}

#[test]
fn service_names_live_under_the_prefix() {
    let n = ServiceNames::new("test_1");
    assert_eq!(n.joint_state(), "test_1/sim/joint_state");
    let all = n.all();
    assert!(all.iter().all(|t| t.name.starts_with("test_1/")));
    let mut names: Vec<_> = all.iter().map(|t| t.name.clone()).collect();
    names.sort();
    names.dedup();
    assert_eq!(names.len(), all.len(), "names are unique");
    assert_eq!(
        n.find("joint_state").unwrap().type_name,
        "homearm::JointState::v2"
    );
    assert!(ServiceNames::valid_prefix("homearm-test_3"));
    assert!(!ServiceNames::valid_prefix("a/b") && !ServiceNames::valid_prefix(""));
}

#[test]
fn a_held_object_needs_a_kind_positive_sizes_and_a_rigid_pose() {
    let mut r = PlanRequest::boxed_zeroed();
    assert!(r.validate().is_ok(), "zeroed: nothing held");
    r.held.dimensions[0] = f64::NAN;
    assert!(r.validate().is_ok(), "nothing held: its fields are not looked at");
    r.held.kind = HeldKind::Cylinder as u32;
    assert_eq!(field_of(&*r), "held.dimensions[0]");
    r.held.dimensions = [0.03, -0.12, 0.0];
    assert_eq!(field_of(&*r), "held.dimensions");
    r.held.dimensions = [0.03, 0.12, 0.0];
    assert_eq!(field_of(&*r), "held.tip_from_object_quat");
    r.held.tip_from_object_quat = [0.0, 0.0, 0.0, 1.0];
    assert!(r.validate().is_ok(), "a cylinder's third size is unused");
    r.held.kind = HeldKind::Box as u32;
    assert_eq!(field_of(&*r), "held.dimensions");
    r.held.dimensions[2] = 0.05;
    assert!(r.validate().is_ok());
    r.held.tip_from_object_position[1] = f64::INFINITY;
    assert_eq!(field_of(&*r), "held.tip_from_object_position[1]");
    r.held.tip_from_object_position[1] = 0.0;
    r.held.mass_kg = -0.1;
    assert_eq!(field_of(&*r), "held.mass_kg");
    r.held.mass_kg = 0.3;
    assert!(r.validate().is_ok());
    r.held.kind = 3;
    assert_eq!(field_of(&*r), "held.kind");
    // Grasp requests carry one too, checked the same way.
    let mut g = GraspRequest::boxed_zeroed();
    assert!(g.validate().is_ok());
    g.held = r.held;
    assert_eq!(field_of(&*g), "held.kind");
    g.held.kind = HeldKind::Box as u32;
    assert!(g.validate().is_ok());
    g.held.tip_from_object_quat = [0.0, 0.0, 0.0, 2.0];
    assert_eq!(field_of(&*g), "held.tip_from_object_quat");
}
