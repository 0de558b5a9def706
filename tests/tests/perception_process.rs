//! The perception service as a process: frames the sim library renders are published (with
//! joint states, so the camera pose comes from forward kinematics), bad frames among them; the
//! scene estimates say what was found or why nothing was; and the recorded run replays byte for
//! byte through `homearm replay --service perception --check`.

use homearm_test_support::repo;
use std::time::{Duration, Instant};

use homearm_e2e::{Scratch, homearm, unique_prefix, wait_for};
use homearm_ipc_types::Source;
use homearm_ipc_types::perception::{ObstacleMesh, SceneEstimate, SceneStatus};
use homearm_ipc_types::sim::{DEPTH_HEIGHT, DEPTH_WIDTH, DepthFrame, Detections, JointState};
use homearm_ipc_types::{Label, Payload};
use homearm_runtime::{IpcConfig, Runtime};
use serde_json::Value;

const WATCHDOG: Duration = Duration::from_secs(60);

/// What to publish for one frame.
enum Kind {
    Good,
    /// Claims more pixels than a frame holds.
    TooWide,
    /// A non-unit quaternion and no joint state near its stamp.
    BentPose,
    /// Every pixel invalid.
    Dark,
}

#[test]
fn perception_process_estimates_and_replays_byte_for_byte() {
    let prefix = unique_prefix("percep");
    let dir = Scratch::new(&prefix);
    let config = repo().join("config");
    let system = dir.0.join("system.toml");
    std::fs::write(
        &system,
        format!(
            "[ipc]\nprefix = \"{prefix}\"\n[supervisor]\nstate_dir = \"state\"\n\
             [[process]]\nname = \"perception\"\nbinary = \"homearm-perception\"\nargs = [\"--config\", {:?}]\n",
            config.display().to_string()
        ),
    )
    .unwrap();
    let system = system.to_str().unwrap();
    assert!(homearm(&["up", "--detach", "--system", system]).status.success());
    wait_for("perception alive", WATCHDOG, || {
        let out = homearm(&["status", "--system", system, "--json"]);
        let v: Value = serde_json::from_slice(&out.stdout).ok()?;
        (v["services"][0]["alive"] == true).then_some(())
    });

    // The frames: the default scene from the sim's start pose, as the sim renders it.
    let robot = homearm_urdf::Robot::from_settings(&config.join("robot.toml")).unwrap();
    let q0 = robot.default_configuration().unwrap();
    let scene = homearm_scene::Scene::load(&config.join("scenes/kitchen_table.toml")).unwrap();
    let sim = homearm_sim::Sim::new(robot, scene, homearm_sim::SimParams::default(), &q0, 1).unwrap();
    let plan = [
        Kind::Good,
        Kind::Good,
        Kind::TooWide,
        Kind::Good,
        Kind::BentPose,
        Kind::Dark,
        Kind::Good,
    ];
    let rt = Runtime::new(&IpcConfig::new(&prefix), "perception-test", Source::Tool, 0).unwrap();
    let joints = rt.publisher::<JointState>(&rt.names.joint_state()).unwrap();
    let depth = rt.publisher::<DepthFrame>(&rt.names.depth_frame()).unwrap();
    let dets = rt.publisher::<Detections>(&rt.names.detections()).unwrap();
    let mut ids = vec![0u8; DEPTH_WIDTH * DEPTH_HEIGHT];
    let mut send = |k: usize| {
        let kind = &plan[k];
        if !matches!(kind, Kind::BentPose) {
            joints
                .publish(&rt.clock, 0, |m| {
                    m.len = q0.len() as u32;
                    m.position[..q0.len()].copy_from_slice(&q0);
                })
                .unwrap();
        }
        // Captured now; the bent-pose frame a second later than any joint state.
        let stamp = rt.clock.now_ns()
            + if matches!(kind, Kind::BentPose) {
                1_000_000_000
            } else {
                0
            };
        let job = sim.render_job(stamp, k as u64);
        let mut d: Box<Detections> = Detections::boxed_zeroed();
        depth
            .publish(&rt.clock, stamp, |f| {
                let header = f.header;
                homearm_sim::camera::render_into(
                    &job,
                    &homearm_sim::camera::CameraParams::default(),
                    &homearm_sim::camera::DetectorParams::default(),
                    &mut ids,
                    f,
                    &mut d,
                    k as u64,
                );
                f.header = header;
                match kind {
                    Kind::Good => {}
                    Kind::TooWide => f.width = 2 * DEPTH_WIDTH as u32,
                    Kind::BentPose => f.base_from_camera_quat = [0.0, 0.0, 0.0, 1.5],
                    Kind::Dark => f.depth_mm.fill(0),
                }
            })
            .unwrap();
        dets.publish(&rt.clock, stamp, |m| {
            m.frame_seq = d.frame_seq;
            m.len = d.len;
            m.items = d.items;
            if !matches!(kind, Kind::Good) {
                m.len = 1;
                m.items[0].label = Label::new("cup");
            }
        })
        .unwrap();
    };

    let file = dir.0.join("perception.mcap");
    let topics = [
        "sim/joint_state",
        "sim/depth_frame",
        "sim/detections",
        "perception/scene",
        "perception/obstacle_mesh",
    ]
    .map(String::from);
    let (mut next, mut scenes, mut meshes) = (0usize, Vec::new(), 0usize);
    let t0 = Instant::now();
    homearm_cli::recording::record(&IpcConfig::new(&prefix), &file, &topics, None, |m| {
        // One frame at a time: the next once the last one's scene and mesh are recorded.
        if let Some((topic, bytes)) = m {
            if topic.ends_with("perception/scene") {
                scenes.push(*SceneEstimate::from_bytes(bytes).expect("a scene estimate"));
            }
            if topic.ends_with("perception/obstacle_mesh") {
                let mesh = ObstacleMesh::from_bytes(bytes).expect("a mesh");
                assert!(homearm_ipc_types::Payload::validate(&*mesh).is_ok());
                meshes += 1;
            }
        }
        if next == scenes.len() && next == meshes && next < plan.len() {
            send(next);
            next += 1;
        }
        if t0.elapsed() > WATCHDOG {
            panic!("watchdog: {} of {} scene estimates", scenes.len(), plan.len());
        }
        scenes.len() == plan.len() && meshes == plan.len()
    })
    .unwrap();

    let statuses: Vec<u32> = scenes.iter().map(|s| s.status).collect();
    let want = [
        SceneStatus::Ok,
        SceneStatus::Ok,
        SceneStatus::BadFrameSize,
        SceneStatus::Ok,
        SceneStatus::BadCameraPose,
        SceneStatus::NoValidDepth,
        SceneStatus::Ok,
    ]
    .map(|s| s as u32);
    assert_eq!(statuses, want);
    let labelled = |s: &SceneEstimate| {
        let mut v: Vec<(u32, String)> = s.objects[..s.n_objects as usize]
            .iter()
            .map(|o| (o.id, o.label.as_str().unwrap_or("").to_string()))
            .collect();
        v.sort();
        v
    };
    let first = labelled(&scenes[0]);
    assert_eq!(first.len(), 4, "{first:?}");
    for l in ["bottle", "can", "cereal_box", "cup"] {
        assert!(first.iter().any(|(_, x)| x == l), "{l} in {first:?}");
    }
    for (k, s) in scenes.iter().enumerate() {
        if s.status == SceneStatus::Ok as u32 {
            // The same objects under the same ids, across the bad frames too.
            assert_eq!(labelled(s), first, "frame {k}");
        } else {
            assert_eq!(s.n_objects, 0, "frame {k}: no stale objects");
        }
    }
    let report = homearm_e2e::replay_matches(&file, "perception", &config);
    assert_eq!(report["produced"]["perception/scene"], plan.len());
    assert_eq!(report["produced"]["perception/obstacle_mesh"], plan.len());
    drop((joints, depth, dets, rt));
    assert!(homearm(&["down", "--system", system]).status.success());
}
