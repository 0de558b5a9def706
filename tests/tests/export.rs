//! Recordings in Foxglove's schemas: `homearm export` of the golden recordings and `homearm
//! record --view` of a running sim and perception, decoded back (protobuf, CDR) and checked
//! against the repr-c messages they come from and the robot model.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use foxglove::messages as fm;
use homearm_e2e::{Scratch, homearm, repo, unique_prefix};
use homearm_ipc_types::Payload;
use homearm_ipc_types::grasp::IkGoals;
use homearm_ipc_types::perception::SceneEstimate;
use homearm_ipc_types::plan::{PlanRequest, PlanResult};
use homearm_ipc_types::sim::JointState;
use homearm_urdf::{Pose, Robot};
use prost::Message as _;
use serde_json::Value;

/// Every message of a recording: (topic, stamp, bytes), in order; the stamp of a repr-c message
/// is its header's, of a view message its publish time (which is the source's header stamp),
/// of a pick trace's tick (empty: nothing came while the policy waited) its log time.
fn messages(file: &Path) -> Vec<(String, u64, Vec<u8>)> {
    let bytes = std::fs::read(file).unwrap();
    mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(|m| {
            let m = m.unwrap();
            let stamp = if m.channel.topic.starts_with('/') {
                m.publish_time
            } else if homearm_cli::recording::strip_prefix(&m.channel.topic)
                == homearm_pick::replay::TICK_TOPIC
            {
                assert!(m.data.is_empty(), "a tick is empty");
                m.log_time
            } else {
                homearm_ipc_types::Header::read_from(&m.data)
                    .unwrap_or_else(|| panic!("{}: {} bytes, no header", m.channel.topic, m.data.len()))
                    .stamp_ns
            };
            (m.channel.topic.clone(), stamp, m.data.into_owned())
        })
        .collect()
}

/// The messages on a view topic (`/tf`) or a repr-c one by its name without the prefix.
fn on<'a>(all: &'a [(String, u64, Vec<u8>)], topic: &'a str) -> impl Iterator<Item = (u64, &'a [u8])> + 'a {
    all.iter()
        .filter(move |(t, _, _)| {
            t == topic || (!t.starts_with('/') && homearm_cli::recording::strip_prefix(t) == topic)
        })
        .map(|(_, s, d)| (*s, d.as_slice()))
}

fn robot() -> Robot {
    Robot::from_settings(&repo().join("config/robot.toml")).unwrap()
}

/// The planner member's golden recording there is (the members that answered the recorded
/// pick's race: straight, wing or both).
fn planner_golden() -> String {
    let mut names: Vec<String> = std::fs::read_dir(repo().join("tests/golden"))
        .unwrap()
        .filter_map(|e| {
            e.ok()?
                .path()
                .file_stem()
                .map(|s| s.to_string_lossy().to_string())
        })
        .filter(|n| n.starts_with("planner-"))
        .collect();
    names.sort();
    names
        .into_iter()
        .next()
        .expect("a planner member's golden recording")
}

fn export(golden: &str, dir: &Path) -> PathBuf {
    let out = dir.join(format!("{golden}-view.mcap"));
    let input = repo().join(format!("tests/golden/{golden}.mcap"));
    let o = homearm(&[
        "export",
        input.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!(v["copied"].as_u64().unwrap() > 0, "{v}");
    out
}

fn pose(t: &fm::FrameTransform) -> Pose {
    let (p, q) = (t.translation.unwrap(), t.rotation.unwrap());
    let q = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q.w, q.x, q.y, q.z));
    Pose::from_parts(
        nalgebra::Vector3::new(p.x, p.y, p.z).into(),
        q.to_rotation_matrix(),
    )
}

/// Every `/tf` holds each non-root URDF link once (as a child frame), at most 100 Hz; composed
/// from the root, the transforms give the links' poses of the joint state of the same stamp.
/// Returns how many `/tf` messages there were.
fn check_tf(all: &[(String, u64, Vec<u8>)], robot: &Robot) -> usize {
    let m = &robot.model;
    let links: BTreeSet<&str> = m.links.iter().skip(1).map(|l| l.name.as_str()).collect();
    let states: BTreeMap<u64, &[u8]> = on(all, "sim/joint_state").collect();
    let (mut n, mut last) = (0, None::<u64>);
    for (stamp, data) in on(all, "/tf") {
        let tf = fm::FrameTransforms::decode(data).unwrap();
        let children: BTreeSet<&str> = tf
            .transforms
            .iter()
            .map(|t| t.child_frame_id.as_str())
            .filter(|c| *c != homearm_cli::view::CAMERA_FRAME)
            .collect();
        if children.is_empty() && n == 0 {
            // A depth frame before the view's first joint state: the camera's frame alone, so
            // the image has a place (view.rs). Seen live under load.
            continue;
        }
        assert_eq!(children, links, "every link at every /tf");
        if let Some(l) = last {
            assert!(stamp - l >= homearm_cli::view::TF_PERIOD_NS, "at most 100 Hz");
        }
        last = Some(stamp);
        let js = JointState::from_bytes(states[&stamp]).unwrap();
        let poses = m.link_poses(&js.position[..js.len as usize]);
        let by_child: BTreeMap<&str, &fm::FrameTransform> = tf
            .transforms
            .iter()
            .map(|t| (t.child_frame_id.as_str(), t))
            .collect();
        for (i, link) in m.links.iter().enumerate().skip(1) {
            // Compose root -> link through the parents the transforms name.
            let (mut p, mut name) = (Pose::identity(), link.name.as_str());
            while let Some(t) = by_child.get(name) {
                p = pose(t) * p;
                name = &t.parent_frame_id;
            }
            assert_eq!(name, m.links[0].name);
            let d = (p.translation.vector - poses[i].translation.vector).norm();
            assert!(d < 1e-9, "{}: {d} m from forward kinematics", link.name);
        }
        n += 1;
    }
    n
}

#[derive(serde::Deserialize)]
struct RosString {
    data: String,
}

#[derive(serde::Deserialize)]
struct Time {
    _sec: i32,
    _nanosec: u32,
}

#[derive(serde::Deserialize)]
struct RosJointState {
    _stamp: Time,
    _frame_id: String,
    name: Vec<String>,
    position: Vec<f64>,
    _velocity: Vec<f64>,
    _effort: Vec<f64>,
}

#[test]
fn exported_sim_recording_has_the_robot_description_tf_and_joint_states() {
    let prefix = unique_prefix("expsim");
    let dir = Scratch::new(&prefix);
    let robot = robot();
    let all = messages(&export("sim", &dir.0));
    let description: Vec<_> = on(&all, "/robot_description").collect();
    assert_eq!(description.len(), 1);
    let text: RosString = cdr::deserialize(description[0].1).unwrap();
    assert_eq!(text.data, std::fs::read_to_string(&robot.model.source).unwrap());
    let joint_states = on(&all, "sim/joint_state").count();
    let tfs = check_tf(&all, &robot);
    // 1 kHz joint states down to 100 Hz.
    assert!(
        tfs > 0 && tfs * 9 <= joint_states && tfs * 11 >= joint_states,
        "{tfs} of {joint_states}"
    );
    let states: BTreeMap<u64, &[u8]> = on(&all, "sim/joint_state").collect();
    let mut n = 0;
    for (stamp, data) in on(&all, "/joint_states") {
        let js: RosJointState = cdr::deserialize(data).unwrap();
        let rec = JointState::from_bytes(states[&stamp]).unwrap();
        assert_eq!(js.position, rec.position[..rec.len as usize]);
        let m = &robot.model;
        let names: Vec<&str> = m.variables.iter().map(|&j| m.joints[j].name.as_str()).collect();
        assert_eq!(js.name, names);
        n += 1;
    }
    assert_eq!(n, tfs);
}

#[test]
fn exported_perception_recording_shows_the_camera_and_the_estimated_scene() {
    let prefix = unique_prefix("expperc");
    let dir = Scratch::new(&prefix);
    let file = export("perception", &dir.0);
    let all = messages(&file);
    let depth: Vec<_> = on(&all, "/camera/depth").collect();
    assert_eq!(depth.len(), on(&all, "sim/depth_frame").count());
    for (_, d) in &depth {
        let img = fm::RawImage::decode(*d).unwrap();
        assert_eq!(img.encoding, "16UC1");
        assert_eq!(img.data.len(), (img.width * img.height * 2) as usize);
        assert_eq!(img.frame_id, homearm_cli::view::CAMERA_FRAME);
    }
    for (_, d) in on(&all, "/camera/points") {
        let pc = fm::PointCloud::decode(d).unwrap();
        assert_eq!(pc.point_stride, 12);
        assert!(!pc.data.is_empty() && pc.data.len() % 12 == 0);
    }
    check_tf(&all, &robot());
    // The cloud, placed by its pose (the camera's), lies where perception found the table: the
    // frame conventions (optical: x right, y down, z forward) and the pose are right.
    let table = on(&all, "perception/scene")
        .map(|(_, d)| SceneEstimate::from_bytes(d).unwrap())
        .find(|e| e.status == 0)
        .unwrap()
        .table;
    let (_, first) = on(&all, "/camera/points").next().unwrap();
    let pc = fm::PointCloud::decode(first).unwrap();
    assert_eq!(pc.frame_id, robot().model.links[0].name);
    let p = pc.pose.unwrap();
    let base_from_camera = pose(&fm::FrameTransform {
        translation: p.position,
        rotation: p.orientation,
        ..Default::default()
    });
    let f = |b: &[u8]| f32::from_le_bytes(b.try_into().unwrap()) as f64;
    let n = nalgebra::Vector3::from(table.normal);
    let on_table = pc
        .data
        .chunks(12)
        .filter(|c| {
            let p = base_from_camera * nalgebra::Point3::new(f(&c[0..4]), f(&c[4..8]), f(&c[8..12]));
            (n.dot(&p.coords) - table.offset).abs() < 0.01
        })
        .count();
    let share = on_table as f64 / (pc.data.len() / 12) as f64;
    assert!(share > 0.2, "{:.1}% of the points on the table", share * 100.0);

    // Each estimate's objects are the update's entities, with their shapes and poses.
    let updates: Vec<(u64, fm::SceneUpdate)> = on(&all, "/perception/scene")
        .map(|(s, d)| (s, fm::SceneUpdate::decode(d).unwrap()))
        .collect();
    let mut checked = 0;
    for (stamp, data) in on(&all, "perception/scene") {
        let est = SceneEstimate::from_bytes(data).unwrap();
        let (_, up) = updates
            .iter()
            .find(|(s, u)| *s == stamp && !u.entities.iter().any(|e| e.id == "obstacles"))
            .unwrap();
        for o in &est.objects[..est.n_objects as usize] {
            let e = up
                .entities
                .iter()
                .find(|e| e.id == format!("object-{}", o.id))
                .unwrap();
            let p = if o.kind == 0 {
                let c = e.cylinders[0];
                let s = c.size.unwrap();
                assert!((s.x - 2.0 * o.dimensions[0]).abs() < 1e-12 && (s.z - o.dimensions[1]).abs() < 1e-12);
                c.pose.unwrap().position.unwrap()
            } else {
                e.cubes[0].pose.unwrap().position.unwrap()
            };
            assert!((p.x - o.position[0]).abs() < 1e-12 && (p.z - o.position[2]).abs() < 1e-12);
            assert!(
                e.metadata
                    .iter()
                    .any(|kv| kv.key == "track_id" && kv.value == o.id.to_string())
            );
            checked += 1;
        }
    }
    assert!(checked > 0, "no object checked");
    // The obstacle mesh as one triangle list.
    assert!(updates.iter().any(|(_, u)| {
        u.entities
            .iter()
            .any(|e| e.id == "obstacles" && !e.triangles[0].indices.is_empty())
    }));

    // The export is still a recording: perception replays clean from it.
    let o = homearm(&[
        "replay",
        file.to_str().unwrap(),
        "--service",
        "perception",
        "--check",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = homearm(&["latency", file.to_str().unwrap(), "--json"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

#[test]
fn exported_plans_and_grasps_show_one_point_per_sample_and_one_arrow_per_goal() {
    let prefix = unique_prefix("expplan");
    let dir = Scratch::new(&prefix);
    let robot = robot();
    let all = messages(&export(&planner_golden(), &dir.0));
    let req = PlanRequest::from_bytes(on(&all, "planner/request").next().unwrap().1).unwrap();
    let (stamp, data) = on(&all, "planner/result").next().unwrap();
    let res = PlanResult::from_bytes(data).unwrap();
    assert_eq!(res.outcome, 0, "the golden plan succeeds");
    let (_, up) = on(&all, "/plan")
        .map(|(s, d)| (s, fm::SceneUpdate::decode(d).unwrap()))
        .find(|(s, u)| *s == stamp && !u.entities.is_empty())
        .unwrap();
    let line = &up.entities[0].lines[0];
    assert_eq!(
        line.points.len(),
        res.n_points as usize,
        "a point per trajectory sample"
    );
    // The last point is the goal's tool pose, by forward kinematics of the whole robot.
    let group = homearm_ipc_types::command::Group::from_code(req.group).unwrap();
    let chain = &robot.groups[group.name()];
    let mut q = req.robot[..req.n_robot as usize].to_vec();
    chain.scatter(&res.positions[res.n_points as usize - 1][..chain.dof()], &mut q);
    let tip = robot.model.link_poses(&q)[chain.tip].translation.vector;
    let last = line.points.last().unwrap();
    assert!((nalgebra::Vector3::new(last.x, last.y, last.z) - tip).norm() < 1e-9);

    let all = messages(&export("pick", &dir.0));
    let mut checked = 0;
    for (stamp, data) in on(&all, "grasp_ik/goals") {
        let g = IkGoals::from_bytes(data).unwrap();
        let (_, d) = on(&all, "/grasp/candidates").find(|(s, _)| *s == stamp).unwrap();
        let up = fm::SceneUpdate::decode(d).unwrap();
        let expected = if g.status == 0 { g.n_goals as usize } else { 0 };
        assert_eq!(up.entities[0].arrows.len(), expected);
        checked += expected;
    }
    assert!(checked > 0);
}

#[test]
fn export_refuses_bad_input_and_writes_nothing() {
    let prefix = unique_prefix("expbad");
    let dir = Scratch::new(&prefix);
    let golden = repo().join("tests/golden/sim.mcap");
    let out = dir.0.join("out.mcap");
    let run = |input: &Path, out: &Path| {
        let o = homearm(&["export", input.to_str().unwrap(), "--out", out.to_str().unwrap()]);
        (o.status.code(), String::from_utf8_lossy(&o.stderr).to_string())
    };
    let nothing_written = || {
        assert!(!out.exists());
        assert!(!dir.0.join("out.mcap.partial").exists());
    };
    // Truncated.
    let bytes = std::fs::read(&golden).unwrap();
    let cut = dir.0.join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let (code, err) = run(&cut, &out);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("cut.mcap") && err.lines().count() == 1, "{err}");
    nothing_written();
    // Missing.
    let (code, _) = run(&dir.0.join("none.mcap"), &out);
    assert_eq!(code, Some(2));
    nothing_written();
    // The output is the input, or not an .mcap.
    let (code, err) = run(&golden, &golden);
    assert_eq!(code, Some(2), "{err}");
    let (code, err) = run(&golden, &dir.0.join("out.txt"));
    assert_eq!(code, Some(2), "{err}");
    // Joint states of another robot model.
    let mut rec = homearm_cli::recording::read_recording(&golden).unwrap();
    for m in rec.iter_mut().filter(|m| m.topic.ends_with("sim/joint_state")) {
        let mut js = JointState::from_bytes(&m.data).unwrap();
        js.model_fingerprint ^= 1;
        m.data = js.as_bytes().to_vec();
    }
    let other = dir.0.join("other.mcap");
    homearm_cli::recording::write_recording(&other, &rec).unwrap();
    let (code, err) = run(&other, &out);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("fingerprint") && err.contains("other.mcap"), "{err}");
    nothing_written();
}

#[test]
fn record_view_writes_the_views_live() {
    let prefix = unique_prefix("recview");
    let dir = Scratch::new(&prefix);
    let config = repo().join("config").display().to_string();
    let system = homearm_e2e::sim_and_perception_system(&dir.0, &prefix);
    let system = system.as_str();
    let o = homearm(&["up", "--detach", "--system", system]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let file = dir.0.join("view.mcap");
    let o = homearm(&[
        "--config",
        &config,
        "record",
        "--system",
        system,
        "--out",
        file.to_str().unwrap(),
        "--duration",
        "1.5",
        "--view",
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: Value = serde_json::from_slice(&o.stdout).unwrap();
    for topic in [
        "/robot_description",
        "/tf",
        "/joint_states",
        "/camera/depth",
        "/camera/points",
        "/perception/scene",
    ] {
        assert!(v["views"][topic].as_u64().unwrap_or(0) > 0, "{topic}: {v}");
    }
    let all = messages(&file);
    assert!(check_tf(&all, &robot()) > 10);
    // Once a depth frame is in, /tf carries the camera's frame.
    let first_depth = all.iter().position(|(t, _, _)| t == "/camera/depth").unwrap();
    let with_camera: Vec<bool> = on(&all[first_depth..], "/tf")
        .map(|(_, d)| {
            let tf = fm::FrameTransforms::decode(d).unwrap();
            tf.transforms
                .iter()
                .any(|t| t.child_frame_id == homearm_cli::view::CAMERA_FRAME)
        })
        .collect();
    assert!(!with_camera.is_empty() && with_camera.iter().all(|c| *c));
    assert!(homearm(&["down", "--system", system]).status.success());
}
