//! `homearm bench perception`: the perception pipeline on frames the simulator renders of
//! generated cluttered scenes (its camera model, noise and detector), timed per frame on one
//! core and scored against the scenes' ground truth.

use std::path::Path;
use std::time::Instant;

use std::fmt;

use serde::Serialize;

use homearm_ipc_types::Payload;
use homearm_ipc_types::sim::{DEPTH_HEIGHT, DEPTH_WIDTH, DepthFrame, Detections};
use homearm_perception::eval::{Truth, score, truths_of};
use homearm_perception::settings::PerceptionSettings;
use homearm_perception::{OBJECT_AT_FRAME_EDGE, OBJECT_TOO_CLOSE, Perception, Status, wire};
use homearm_sim::camera::{CameraParams, DetectorParams, render_into};

use crate::InputError;
use crate::report::or_dash;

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
    v.sort_by(f64::total_cmp);
    crate::report::quantile(v, q)
}

/// What the benchmark accumulates over frames.
#[derive(Default)]
struct Tally {
    frame_ms: Vec<f64>,
    estimate_ms: Vec<f64>,
    mesh_ms: Vec<f64>,
    center_mm: Vec<f64>,
    center_full_mm: Vec<f64>,
    radius_mm: Vec<f64>,
    height_mm: Vec<f64>,
    triangles: Vec<f64>,
    visible: usize,
    found: usize,
    false_positives: usize,
    false_positives_cut: usize,
    shape_ok: usize,
    label_ok: usize,
    cut: usize,
    too_close: usize,
    not_ok: usize,
    in_view: usize,
}

impl Tally {
    /// Scores one frame's estimate against the objects the camera sees (`seen`) and all objects
    /// of the scene (`truth`).
    fn add(&mut self, seen: &[Truth], truth: &[Truth], est: &homearm_perception::Estimate) {
        if est.status != Status::Ok {
            self.not_ok += 1;
        }
        self.in_view += seen.len();
        let s = score(seen, &est.objects, MATCH_RADIUS_M);
        self.visible += seen.len();
        self.found += s.matches.len();
        // Estimates of nothing in the scene (not merely of nothing visible).
        let all = score(truth, &est.objects, MATCH_RADIUS_M);
        self.false_positives += all.false_positives;
        self.false_positives_cut += est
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
            self.center_mm.push(m.center_err_m * 1e3);
            self.shape_ok += m.shape_ok as usize;
            self.label_ok += m.label_ok as usize;
            if let Some(r) = m.radius_err_m {
                self.radius_mm.push(r * 1e3);
            }
            if e.flags & (OBJECT_TOO_CLOSE | OBJECT_AT_FRAME_EDGE) == 0 {
                self.center_full_mm.push(m.center_err_m * 1e3);
                self.height_mm.push(m.height_err_m * 1e3);
            } else {
                self.cut += 1;
                self.too_close += (e.flags & OBJECT_TOO_CLOSE != 0) as usize;
            }
        }
    }

    fn report(mut self, o: &Options) -> PerceptionReport {
        let frames = o.scenes * o.frames;
        let within_16 = self.frame_ms.iter().filter(|&&t| t <= 16.0).count() as f64 / frames as f64;
        let rate = |n: usize, d: usize| if d == 0 { 0.0 } else { n as f64 / d as f64 };
        PerceptionReport {
            frames,
            scenes: o.scenes,
            objects_per_scene: o.objects,
            seed: o.seed,
            median_ms: median(&mut self.frame_ms),
            p99_ms: quantile(&mut self.frame_ms, 0.99),
            max_ms: quantile(&mut self.frame_ms, 1.0),
            share_within_16ms: within_16,
            stages_ms: StageMedians {
                estimate_median: median(&mut self.estimate_ms),
                mesh_median: median(&mut self.mesh_ms),
            },
            objects: self.visible,
            objects_in_scenes: frames * o.objects,
            objects_in_view: self.in_view,
            found: self.found,
            found_rate: rate(self.found, self.visible),
            center_err_mm_median: median(&mut self.center_mm),
            center_err_mm_p95: quantile(&mut self.center_mm, 0.95),
            center_err_mm_median_fully_seen: median(&mut self.center_full_mm),
            radius_err_mm_median: median(&mut self.radius_mm),
            radius_err_mm_p95: quantile(&mut self.radius_mm, 0.95),
            height_err_mm_median_fully_seen: median(&mut self.height_mm),
            cut_objects: self.cut,
            cut_too_close: self.too_close,
            shape_accuracy: rate(self.shape_ok, self.found),
            label_accuracy: rate(self.label_ok, self.found),
            false_positives: self.false_positives,
            false_positives_flagged_cut: self.false_positives_cut,
            frames_without_table: self.not_ok,
            mesh_triangles_median: median(&mut self.triangles),
            protocol: PerceptionProtocol {
                start: "hang",
                neck_rad: homearm_urdf::DEFAULT_NECK_RAD,
                visible_min_pixels: MIN_VISIBLE_PIXELS,
                match_radius_m: MATCH_RADIUS_M,
            },
        }
    }
}

/// `homearm bench perception`: time per frame, detection rate and estimate errors against the
/// generated scenes' ground truth.
#[derive(Debug, Clone, Serialize)]
pub struct PerceptionReport {
    pub frames: usize,
    pub scenes: usize,
    pub objects_per_scene: usize,
    pub seed: u64,
    /// Time per frame (one core): estimate plus obstacle mesh.
    pub median_ms: Option<f64>,
    pub p99_ms: Option<f64>,
    pub max_ms: Option<f64>,
    pub share_within_16ms: f64,
    pub stages_ms: StageMedians,
    /// Visible objects, summed over frames.
    pub objects: usize,
    pub objects_in_scenes: usize,
    pub objects_in_view: usize,
    pub found: usize,
    pub found_rate: f64,
    pub center_err_mm_median: Option<f64>,
    pub center_err_mm_p95: Option<f64>,
    pub center_err_mm_median_fully_seen: Option<f64>,
    pub radius_err_mm_median: Option<f64>,
    pub radius_err_mm_p95: Option<f64>,
    pub height_err_mm_median_fully_seen: Option<f64>,
    pub cut_objects: usize,
    pub cut_too_close: usize,
    pub shape_accuracy: f64,
    pub label_accuracy: f64,
    pub false_positives: usize,
    pub false_positives_flagged_cut: usize,
    pub frames_without_table: usize,
    pub mesh_triangles_median: Option<f64>,
    pub protocol: PerceptionProtocol,
}

#[derive(Debug, Clone, Copy, Serialize)]
pub struct StageMedians {
    pub estimate_median: Option<f64>,
    pub mesh_median: Option<f64>,
}

#[derive(Debug, Clone, Copy, Serialize)]
pub struct PerceptionProtocol {
    pub start: &'static str,
    pub neck_rad: f64,
    pub visible_min_pixels: usize,
    pub match_radius_m: f64,
}

impl fmt::Display for PerceptionReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let mm = |v: Option<f64>| or_dash(v, 1, " mm");
        writeln!(
            f,
            "{} frames: median {}, p99 {} per frame; found {:.1}% of {} visible objects; \
             centre error median {} ({} fully seen), radius {}, height {}; {} false positives",
            self.frames,
            or_dash(self.median_ms, 2, " ms"),
            or_dash(self.p99_ms, 2, " ms"),
            self.found_rate * 100.0,
            self.objects,
            mm(self.center_err_mm_median),
            mm(self.center_err_mm_median_fully_seen),
            mm(self.radius_err_mm_median),
            mm(self.height_err_mm_median_fully_seen),
            self.false_positives
        )
    }
}

/// The objects of `truth` of which the rendered frame (`ids`, per pixel the shape it shows)
/// holds enough pixels.
fn visible_truths(job: &homearm_sim::camera::RenderJob, ids: &[u8], truth: &[Truth]) -> Vec<Truth> {
    let mut pixels = vec![0usize; job.shapes.len()];
    for &s in ids.iter().filter(|&&s| s > 0) {
        pixels[s as usize - 1] += 1;
    }
    truth
        .iter()
        .filter(|t| {
            job.shapes
                .iter()
                .zip(&pixels)
                .any(|(s, &n)| s.object == Some(t.id) && n >= MIN_VISIBLE_PIXELS)
        })
        .cloned()
        .collect()
}

/// Runs the benchmark; `progress` is called after each scene.
pub fn perception(
    config_dir: &Path,
    o: &Options,
    mut progress: impl FnMut(),
) -> Result<PerceptionReport, InputError> {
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
    let mut tally = Tally::default();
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
        )?;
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
            let seen = visible_truths(&job, &ids, &truth);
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
            tally.estimate_ms.push((t1 - t0).as_secs_f64() * 1e3);
            tally.mesh_ms.push((t2 - t1).as_secs_f64() * 1e3);
            tally.frame_ms.push((t2 - t0).as_secs_f64() * 1e3);
            tally.triangles.push(mesh.triangles.len() as f64);
            tally.add(&seen, &truth, &est);
        }
        progress();
    }
    Ok(tally.report(o))
}
