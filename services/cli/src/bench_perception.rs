//! `homearm bench perception`: the perception pipeline on frames the simulator renders of
//! generated cluttered scenes (its camera model, noise and detector), timed per frame on one
//! core and scored against the scenes' ground truth.

use std::path::Path;
use std::time::Instant;

use serde_json::{Value, json};

use homearm_ipc_types::Payload;
use homearm_ipc_types::sim::{DEPTH_HEIGHT, DEPTH_WIDTH, DepthFrame, Detections};
use homearm_perception::eval::{Truth, score, truths_of};
use homearm_perception::settings::PerceptionSettings;
use homearm_perception::{OBJECT_AT_FRAME_EDGE, OBJECT_TOO_CLOSE, Perception, Status, wire};
use homearm_sim::camera::{CameraParams, DetectorParams, render_into};

use crate::InputError;

/// What one run measures.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Options {
    pub scenes: usize,
    pub seed: u64,
    /// Objects per generated scene.
    pub objects: usize,
    /// Frames rendered and processed per scene.
    pub frames: usize,
}

/// An object counts as visible in a frame with at least this many pixels (the clusters' 40
/// points at pixel stride 2 need 160).
const MIN_VISIBLE_PIXELS: usize = 200;
/// Estimates match true objects within this horizontal distance, metres.
const MATCH_RADIUS_M: f64 = 0.05;

fn median(v: &mut [f64]) -> Option<f64> {
    quantile(v, 0.5)
}

fn quantile(v: &mut [f64], q: f64) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    Some(v[((v.len() - 1) as f64 * q).round() as usize])
}

/// Runs the benchmark; `progress` is called after each scene.
pub fn perception(config_dir: &Path, o: &Options, mut progress: impl FnMut()) -> Result<Value, InputError> {
    if o.scenes == 0 || o.frames == 0 || o.objects == 0 {
        return Err(InputError(
            "--scenes, --frames and --objects must be at least 1".into(),
        ));
    }
    let robot = homearm_urdf::Robot::from_settings(&config_dir.join("robot.toml"))
        .map_err(|e| InputError(e.to_string()))?;
    let settings = PerceptionSettings::load(&config_dir.join("perception.toml"))
        .map_err(|e| InputError(e.to_string()))?;
    let q0 = robot
        .default_configuration()
        .map_err(|e| InputError(e.to_string()))?;
    let cam = CameraParams::default();
    let detector = DetectorParams::default();
    let mut ids = vec![0u8; DEPTH_WIDTH * DEPTH_HEIGHT];
    let mut depth: Box<DepthFrame> = DepthFrame::boxed_zeroed();
    let mut dets: Box<Detections> = Detections::boxed_zeroed();
    let (mut frame_ms, mut estimate_ms, mut mesh_ms) = (Vec::new(), Vec::new(), Vec::new());
    let (mut center_mm, mut center_full_mm, mut radius_mm, mut height_mm) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let (mut visible, mut found, mut false_positives, mut shape_ok, mut label_ok, mut cut) =
        (0, 0, 0, 0, 0, 0);
    let (mut not_ok, mut triangles, mut in_view, mut false_positives_cut, mut too_close) =
        (0, Vec::new(), 0, 0, 0);
    for i in 0..o.scenes {
        let scene_seed = o.seed.wrapping_add(i as u64);
        let scene = homearm_scene::generate(scene_seed, o.objects).map_err(|e| InputError(e.to_string()))?;
        let truth = truths_of(&scene);
        let sim = homearm_sim::Sim::new(
            robot.clone(),
            scene,
            homearm_sim::SimParams::default(),
            &q0,
            scene_seed,
        )
        .map_err(InputError)?;
        let mut p = Perception::new(settings);
        for k in 0..o.frames {
            let stamp_ns = (k as u64 + 1) * 33_333_333;
            let job = sim.render_job(stamp_ns, scene_seed.wrapping_mul(1000).wrapping_add(k as u64));
            render_into(
                &job,
                &cam,
                &detector,
                &mut ids,
                &mut depth,
                &mut dets,
                k as u64 + 1,
            );
            // The objects enough of which the camera sees.
            let mut pixels = vec![0usize; job.shapes.len()];
            for &s in ids.iter().filter(|&&s| s > 0) {
                pixels[s as usize - 1] += 1;
            }
            let seen: Vec<Truth> = truth
                .iter()
                .filter(|t| {
                    job.shapes
                        .iter()
                        .zip(&pixels)
                        .any(|(s, &n)| s.object == Some(t.id) && n >= MIN_VISIBLE_PIXELS)
                })
                .cloned()
                .collect();
            in_view += seen.len();
            let t0 = Instant::now();
            let frame =
                wire::frame_of(&depth).ok_or_else(|| InputError("rendered frame too large".into()))?;
            let pose = homearm_perception::cloud::rigid_pose(
                &depth.base_from_camera_position,
                &depth.base_from_camera_quat,
            );
            let est = p.estimate(&frame, pose.as_ref(), &wire::detections_of(&dets), stamp_ns);
            let t1 = Instant::now();
            let mesh = p.mesh(&frame, pose.as_ref(), &est, None);
            let t2 = Instant::now();
            estimate_ms.push((t1 - t0).as_secs_f64() * 1e3);
            mesh_ms.push((t2 - t1).as_secs_f64() * 1e3);
            frame_ms.push((t2 - t0).as_secs_f64() * 1e3);
            triangles.push(mesh.triangles.len() as f64);
            if est.status != Status::Ok {
                not_ok += 1;
            }
            let s = score(&seen, &est.objects, MATCH_RADIUS_M);
            visible += seen.len();
            found += s.matches.len();
            // Estimates of nothing in the scene (not merely of nothing visible).
            let all = score(&truth, &est.objects, MATCH_RADIUS_M);
            false_positives += all.false_positives;
            false_positives_cut += est
                .objects
                .iter()
                .filter(|e| e.flags != 0 && !all.matches.iter().any(|m| m.estimate_id == e.id))
                .count();
            for m in &s.matches {
                let e = est
                    .objects
                    .iter()
                    .find(|x| x.id == m.estimate_id)
                    .expect("matched estimate");
                center_mm.push(m.center_err_m * 1e3);
                shape_ok += m.shape_ok as usize;
                label_ok += m.label_ok as usize;
                if let Some(r) = m.radius_err_m {
                    radius_mm.push(r * 1e3);
                }
                if e.flags & (OBJECT_TOO_CLOSE | OBJECT_AT_FRAME_EDGE) == 0 {
                    center_full_mm.push(m.center_err_m * 1e3);
                    height_mm.push(m.height_err_m * 1e3);
                } else {
                    cut += 1;
                    too_close += (e.flags & OBJECT_TOO_CLOSE != 0) as usize;
                }
            }
        }
        progress();
    }
    let frames = o.scenes * o.frames;
    let mut within_16 = frame_ms.iter().filter(|&&t| t <= 16.0).count() as f64;
    within_16 /= frames as f64;
    Ok(json!({
        "frames": frames,
        "scenes": o.scenes,
        "objects_per_scene": o.objects,
        "seed": o.seed,
        "median_ms": median(&mut frame_ms),
        "p99_ms": quantile(&mut frame_ms, 0.99),
        "max_ms": quantile(&mut frame_ms, 1.0),
        "share_within_16ms": within_16,
        "stages_ms": {
            "estimate_median": median(&mut estimate_ms),
            "mesh_median": median(&mut mesh_ms),
        },
        "objects": visible,
        "objects_in_scenes": frames * o.objects,
        "objects_in_view": in_view,
        "found": found,
        "found_rate": if visible == 0 { 0.0 } else { found as f64 / visible as f64 },
        "center_err_mm_median": median(&mut center_mm),
        "center_err_mm_p95": quantile(&mut center_mm, 0.95),
        "center_err_mm_median_fully_seen": median(&mut center_full_mm),
        "radius_err_mm_median": median(&mut radius_mm),
        "radius_err_mm_p95": quantile(&mut radius_mm, 0.95),
        "height_err_mm_median_fully_seen": median(&mut height_mm),
        "cut_objects": cut,
        "cut_too_close": too_close,
        "shape_accuracy": if found == 0 { 0.0 } else { shape_ok as f64 / found as f64 },
        "label_accuracy": if found == 0 { 0.0 } else { label_ok as f64 / found as f64 },
        "false_positives": false_positives,
        "false_positives_flagged_cut": false_positives_cut,
        "frames_without_table": not_ok,
        "mesh_triangles_median": median(&mut triangles),
        "protocol": {
            "start": "hang",
            "neck_rad": homearm_urdf::DEFAULT_NECK_RAD,
            "visible_min_pixels": MIN_VISIBLE_PIXELS,
            "match_radius_m": MATCH_RADIUS_M,
        },
    }))
}
