//! The pipeline on frames the simulator renders (its camera model, noise and detector), scored
//! against the scene's ground truth.

use homearm_ipc_types::Payload;
use homearm_ipc_types::sim::{DEPTH_HEIGHT, DEPTH_WIDTH, DepthFrame, Detections};
use homearm_perception::eval::{score, truths_of};
use homearm_perception::settings::PerceptionSettings;
use homearm_perception::{Perception, Status, wire};
use homearm_sim::camera::{CameraParams, DetectorParams, render_into};

fn config() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config")
}

/// Renders `frames` frames of a scene from the sim's start pose.
fn frames(scene: &homearm_scene::Scene, frames: u64) -> Vec<(Box<DepthFrame>, Box<Detections>)> {
    let dir = config();
    let robot = homearm_urdf::Robot::from_settings(&dir.join("robot.toml")).unwrap();
    let q0 = robot.default_configuration().unwrap();
    let sim = homearm_sim::Sim::new(robot, scene.clone(), homearm_sim::SimParams::default(), &q0, 1).unwrap();
    let mut ids = vec![0u8; DEPTH_WIDTH * DEPTH_HEIGHT];
    (1..=frames)
        .map(|k| {
            let job = sim.render_job(k * 33_333_333, k);
            let mut depth = DepthFrame::boxed_zeroed();
            let mut dets = Detections::boxed_zeroed();
            let det = DetectorParams::default();
            render_into(
                &job,
                &CameraParams::default(),
                &det,
                &mut ids,
                &mut depth,
                &mut dets,
                k,
            );
            // As the sim's publishers stamp them: both with the capture time.
            depth.header.source_stamp_ns = job.stamp_ns;
            dets.header.source_stamp_ns = job.stamp_ns;
            (depth, dets)
        })
        .collect()
}

/// Tolerances of the targets (with the sim's depth noise).
const CENTER_TOL_M: f64 = 0.01;
const RADIUS_TOL_M: f64 = 0.005;
const HEIGHT_TOL_M: f64 = 0.01;

fn settings() -> PerceptionSettings {
    PerceptionSettings::load(&config().join("perception.toml")).unwrap()
}

fn pose_of(d: &DepthFrame) -> Option<nalgebra::Isometry3<f64>> {
    homearm_perception::cloud::rigid_pose(&d.base_from_camera_position, &d.base_from_camera_quat)
}

/// The default scene from the sim's start pose: every object found, labelled, its shape right;
/// fully seen ones within the targets; the bottle (whose top is nearer than the R200's 0.5 m)
/// and the cereal box (cut by the image's top edge) flagged; ids stable over frames.
#[test]
fn kitchen_table_objects_within_tolerance() {
    let scene = homearm_scene::Scene::load(&config().join("scenes/kitchen_table.toml")).unwrap();
    let mut p = Perception::new(settings());
    let truth = truths_of(&scene);
    let mut ids_first: Option<Vec<(u32, u32)>> = None;
    for (k, (depth, dets)) in frames(&scene, 3).iter().enumerate() {
        let frame = wire::frame_of(depth).unwrap();
        let est = p.estimate(
            &frame,
            pose_of(depth).as_ref(),
            &wire::detections_of(dets),
            k as u64,
        );
        assert_eq!(est.status, Status::Ok);
        let table = est.table.as_ref().unwrap();
        assert!(
            (table.plane.offset / table.plane.normal.z - 0.74).abs() < 0.005,
            "{:?}",
            table.plane
        );
        let s = score(&truth, &est.objects, 0.05);
        assert!(s.missed.is_empty(), "frame {k}: missed {:?}", s.missed);
        assert_eq!(s.false_positives, 0);
        for m in &s.matches {
            let o = est.objects.iter().find(|o| o.id == m.estimate_id).unwrap();
            assert!(m.shape_ok && m.label_ok, "frame {k}: {m:?} {o:?}");
            if let Some(r) = m.radius_err_m {
                assert!(r < RADIUS_TOL_M, "frame {k}: {m:?}");
            }
            let cut = match m.truth_id {
                1 => homearm_perception::OBJECT_TOO_CLOSE,
                3 => homearm_perception::OBJECT_AT_FRAME_EDGE,
                _ => 0,
            };
            assert_eq!(o.flags & cut, cut, "frame {k}: {o:?}");
            if o.flags == 0 {
                assert!(
                    m.center_err_m < CENTER_TOL_M && m.height_err_m < HEIGHT_TOL_M,
                    "frame {k}: {m:?}"
                );
            }
        }
        let mut ids: Vec<(u32, u32)> = s.matches.iter().map(|m| (m.truth_id, m.estimate_id)).collect();
        ids.sort();
        match &ids_first {
            None => ids_first = Some(ids),
            Some(first) => assert_eq!(first, &ids, "ids changed in frame {k}"),
        }
    }
    assert_eq!(p.tracker.tracks.len(), 4);
    assert!(p.tracker.tracks.iter().all(|t| t.history.len() == 3));
}

/// Bad frames give their status and no objects, and never present the last frame's objects as
/// fresh; the next good frame continues the tracks.
#[test]
fn bad_frames_give_a_status_and_no_objects() {
    let scene = homearm_scene::Scene::load(&config().join("scenes/kitchen_table.toml")).unwrap();
    let mut p = Perception::new(settings());
    let rendered = frames(&scene, 1);
    let (depth, dets) = &rendered[0];
    let pose = pose_of(depth);
    let good = wire::frame_of(depth).unwrap();
    let first = p.estimate(&good, pose.as_ref(), &wire::detections_of(dets), 0);
    assert_eq!(first.objects.len(), 4);
    let small = homearm_perception::cloud::Frame {
        width: 320,
        height: 240,
        depth_mm: &depth.depth_mm[..320 * 240],
        ..good
    };
    let dark = vec![0u16; DEPTH_WIDTH * DEPTH_HEIGHT];
    let invalid = homearm_perception::cloud::Frame {
        depth_mm: &dark,
        ..good
    };
    // Looking up at the ceiling: depth everywhere, but no table.
    let wall = vec![2000u16; DEPTH_WIDTH * DEPTH_HEIGHT];
    let no_table = homearm_perception::cloud::Frame {
        depth_mm: &wall,
        ..good
    };
    let bent = homearm_perception::cloud::rigid_pose(&depth.base_from_camera_position, &[0.0, 0.0, 0.0, 1.5]);
    assert!(bent.is_none());
    for (frame, pose, want) in [
        (&small, pose, Status::BadFrameSize),
        (&invalid, pose, Status::NoValidDepth),
        (&no_table, pose, Status::NoTable),
        (&good, bent, Status::BadCameraPose),
    ] {
        let est = p.estimate(frame, pose.as_ref(), &[], 1);
        assert_eq!(est.status, want);
        assert!(est.objects.is_empty());
    }
    // Four missed frames, within max_missed: the same ids continue.
    let again = p.estimate(&good, pose.as_ref(), &wire::detections_of(dets), 2);
    let ids = |e: &homearm_perception::Estimate| e.objects.iter().map(|o| o.id).collect::<Vec<_>>();
    assert_eq!(ids(&again), ids(&first));
}

/// The mesh keeps to its budget, stays within graspable range, and leaves out the requested
/// object's box only.
#[test]
fn obstacle_mesh_budget_and_exclusion() {
    let scene = homearm_scene::Scene::load(&config().join("scenes/kitchen_table.toml")).unwrap();
    let s = settings();
    let mut p = Perception::new(s);
    let rendered = frames(&scene, 1);
    let (depth, dets) = &rendered[0];
    let pose = pose_of(depth);
    let frame = wire::frame_of(depth).unwrap();
    let est = p.estimate(&frame, pose.as_ref(), &wire::detections_of(dets), 0);
    let full = p.mesh(&frame, pose.as_ref(), &est, None);
    assert!(
        full.triangles.len() <= s.mesh.triangle_budget && full.triangles.len() > s.mesh.triangle_budget / 2
    );
    assert!(
        full.vertices
            .iter()
            .all(|v| (v[0] as f64).hypot(v[1] as f64) <= s.mesh.range_m + 1e-3)
    );
    let can = est
        .objects
        .iter()
        .find(|o| o.label.as_ref().is_some_and(|l| l.0 == "can"))
        .unwrap();
    let cut = can.exclusion(s.mesh.exclude_margin_m);
    let inside = |m: &homearm_perception::mesh::Mesh| {
        m.vertices
            .iter()
            .filter(|v| cut.contains(&nalgebra::Vector3::new(v[0] as f64, v[1] as f64, v[2] as f64)))
            .count()
    };
    assert!(inside(&full) > 0);
    let without = p.mesh(&frame, pose.as_ref(), &est, Some(can.id));
    assert_eq!(inside(&without), 0);
    assert!(without.triangles.len() <= s.mesh.triangle_budget);
}

/// `depth` and `dets` as captured at `stamp_ns` (frames of a run never share a capture stamp).
fn restamped(depth: &DepthFrame, dets: &Detections, stamp_ns: u64) -> (Box<DepthFrame>, Box<Detections>) {
    let (mut f, mut d) = (DepthFrame::boxed_zeroed(), Detections::boxed_zeroed());
    (*f, *d) = (*depth, *dets);
    f.header.source_stamp_ns = stamp_ns;
    d.header.source_stamp_ns = stamp_ns;
    (f, d)
}

fn service() -> homearm_perception::service::PerceptionService {
    use homearm_perception::service::{CameraKinematics, PerceptionService};
    let robot = homearm_urdf::Robot::from_settings(&config().join("robot.toml")).unwrap();
    let k = CameraKinematics::new(robot.model, homearm_perception::CAMERA_LINK).unwrap();
    PerceptionService::new(settings(), k)
}

/// The service's edge: a frame claiming more pixels than the message holds, or a pose that is
/// not rigid, fails the wire validation; the service still answers, with the status saying why.
#[test]
fn service_answers_invalid_frames_with_their_status() {
    use homearm_ipc_types::perception::SceneStatus;
    let mut svc = service();
    let scene = homearm_scene::Scene::load(&config().join("scenes/kitchen_table.toml")).unwrap();
    let (depth, dets) = frames(&scene, 1).remove(0);
    let mut wide = depth.clone();
    wide.width = 2 * DEPTH_WIDTH as u32;
    let mut bent = depth.clone();
    bent.base_from_camera_quat = [0.0, 0.0, 0.0, 1.5];
    for (k, (frame, want)) in [
        (&wide, SceneStatus::BadFrameSize),
        (&bent, SceneStatus::BadCameraPose),
    ]
    .into_iter()
    .enumerate()
    {
        let (frame, dets) = restamped(frame, &dets, 1000 + k as u64);
        let valid = homearm_ipc_types::Payload::validate(&*frame).is_ok();
        assert!(!valid);
        assert!(
            svc.on_depth(&frame, valid, 5).is_empty(),
            "waits for its detections"
        );
        let out = svc.on_detections(&dets, 6);
        assert_eq!(out.len(), 1, "answered");
        assert_eq!(out[0].scene.status, want as u32);
        assert_eq!(out[0].scene.n_objects, 0);
        assert_eq!(out[0].mesh.n_triangles, 0);
        assert_eq!(
            out[0].scene.view.width, 0,
            "an invalid frame says nothing of the view"
        );
    }
    // Frames whose detections never come: the oldest is processed, without detections, once
    // FRAME_SLACK later frames wait.
    use homearm_perception::service::FRAME_SLACK;
    for k in 0..FRAME_SLACK as u64 {
        let (f, _) = restamped(&depth, &dets, 2000 + k);
        assert!(svc.on_depth(&f, true, 7).is_empty());
    }
    let (f, _) = restamped(&depth, &dets, 3000);
    let out = svc.on_depth(&f, true, 8);
    assert_eq!(out.len(), 1, "the first frame, without detections");
    assert_eq!(out[0].scene.status, SceneStatus::Ok as u32);
    assert_eq!(out[0].scene.n_objects, 4);
    // The estimate says where it was seen from: the frame's camera and the cloud's depth range.
    let v = out[0].scene.view;
    assert_eq!((v.width, v.height), (f.width, f.height));
    assert_eq!([v.fx, v.fy, v.cx, v.cy], [f.fx, f.fy, f.cx, f.cy]);
    let pose = pose_of(&f).unwrap();
    let at = nalgebra::Vector3::from(v.base_from_camera_position);
    assert!((at - pose.translation.vector).norm() < 1e-9);
    assert_eq!([v.min_depth_m, v.max_depth_m], [0.5, 2.5]);
    assert!(homearm_ipc_types::Payload::validate(&*out[0].scene).is_ok());
}

/// The outputs do not depend on how the depth and detection topics interleave on arrival (the
/// live process and a recording can see them differently): frames are processed in order, each
/// with its detections, whichever of the two comes first.
#[test]
fn outputs_do_not_depend_on_how_frames_and_detections_interleave() {
    let scene = homearm_scene::Scene::load(&config().join("scenes/kitchen_table.toml")).unwrap();
    let rendered = frames(&scene, 3);
    enum In<'a> {
        Depth(&'a DepthFrame),
        Dets(&'a Detections),
    }
    let run = |order: &[In]| -> Vec<Vec<u8>> {
        let mut svc = service();
        let mut out = Vec::new();
        for m in order {
            let o = match m {
                In::Depth(f) => svc.on_depth(f, true, 0),
                In::Dets(d) => svc.on_detections(d, 0),
            };
            out.extend(o.iter().map(|o| [o.scene.as_bytes(), o.mesh.as_bytes()].concat()));
        }
        out
    };
    let [(f0, d0), (f1, d1), (f2, d2)] = [&rendered[0], &rendered[1], &rendered[2]];
    let same = |got: &[Vec<u8>], want: &[Vec<u8>], what: &str| {
        assert_eq!(got.len(), want.len(), "{what}");
        for (k, (g, w)) in got.iter().zip(want).enumerate() {
            let first = g.iter().zip(w).position(|(a, b)| a != b);
            assert_eq!(first, None, "{what}: output {k} differs from byte {first:?}");
        }
    };
    let ordered = [
        In::Depth(f0),
        In::Dets(d0),
        In::Depth(f1),
        In::Dets(d1),
        In::Depth(f2),
        In::Dets(d2),
    ];
    let in_order = run(&ordered);
    assert_eq!(in_order.len(), 3);
    same(&run(&ordered), &in_order, "the same order twice");
    // The live process drains depth before detections when both wait.
    let depth_first = [
        In::Depth(f0),
        In::Depth(f1),
        In::Dets(d0),
        In::Depth(f2),
        In::Dets(d1),
        In::Dets(d2),
    ];
    same(&run(&depth_first), &in_order, "depth first");
    let dets_first = [
        In::Dets(d0),
        In::Depth(f0),
        In::Dets(d1),
        In::Depth(f1),
        In::Dets(d2),
        In::Depth(f2),
    ];
    same(&run(&dets_first), &in_order, "detections first");
}
