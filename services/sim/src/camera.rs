//! The R200-like depth camera: 640x480 millimetres by ray casting the world from the camera's
//! optical frame, with depth-squared noise, grazing-angle dropouts and a 0.5-4 m valid range; and
//! the simulated 2D detector working from the same render (which pixels saw which object).

use nalgebra::{Isometry3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use homearm_ipc_types::Label;
use homearm_ipc_types::sim::{DEPTH_HEIGHT, DEPTH_WIDTH, DepthFrame, Detections, MAX_DETECTIONS};

use crate::world::{PreparedShape, WorldShape};

/// Camera model and noise settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraParams {
    pub width: usize,
    pub height: usize,
    /// Horizontal and vertical field of view, degrees.
    pub hfov_deg: f64,
    pub vfov_deg: f64,
    pub min_range_m: f64,
    pub max_range_m: f64,
    /// Depth noise standard deviation `k * z^2` (z in metres), metres.
    pub noise_k: f64,
    /// Surfaces seen at a grazing angle (|cos| below this) give no depth.
    pub grazing_cos: f64,
    /// Share of pixels that drop out at random.
    pub random_dropout: f64,
}

impl Default for CameraParams {
    /// R200-like: 59 x 46 degrees, 0.5-4 m, 2.5 mm noise at 1 m growing with z^2.
    fn default() -> Self {
        Self {
            width: DEPTH_WIDTH,
            height: DEPTH_HEIGHT,
            hfov_deg: 59.0,
            vfov_deg: 46.0,
            min_range_m: 0.5,
            max_range_m: 4.0,
            noise_k: 0.0025,
            grazing_cos: 0.12,
            random_dropout: 0.002,
        }
    }
}

impl CameraParams {
    /// Pinhole intrinsics `(fx, fy, cx, cy)` in pixels.
    pub fn intrinsics(&self) -> (f64, f64, f64, f64) {
        let fx = (self.width as f64 / 2.0) / (self.hfov_deg.to_radians() / 2.0).tan();
        let fy = (self.height as f64 / 2.0) / (self.vfov_deg.to_radians() / 2.0).tan();
        (
            fx,
            fy,
            (self.width as f64 - 1.0) / 2.0,
            (self.height as f64 - 1.0) / 2.0,
        )
    }
}

/// Standard normal samples, drawn once: per-pixel noise then costs a table lookup, not a
/// logarithm and a cosine.
fn normal_table() -> &'static [f32] {
    static TABLE: std::sync::OnceLock<Vec<f32>> = std::sync::OnceLock::new();
    TABLE.get_or_init(|| {
        let mut rng = ChaCha8Rng::seed_from_u64(0x6e6f697365);
        (0..NORMAL_TABLE_LEN / 2)
            .flat_map(|_| {
                let (a, b): (f64, f64) = (rng.random::<f64>().max(1e-12), rng.random::<f64>());
                let r = (-2.0 * a.ln()).sqrt();
                let (s, c) = (std::f64::consts::TAU * b).sin_cos();
                [(r * c) as f32, (r * s) as f32]
            })
            .collect()
    })
}

const NORMAL_TABLE_LEN: usize = 1 << 16;

/// SplitMix64: a fast, seedable generator for per-pixel decisions (64 bits per pixel).
#[inline]
fn splitmix(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9e37_79b9_7f4a_7c15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// Side of the square tiles used to cull shapes per pixel.
const TILE: usize = 16;

/// Renders depth (mm, 0 = invalid) into `depth_mm` and, per pixel, the index + 1 of the object
/// seen (0: none or static geometry) into `object_of_pixel`. Deterministic for a given `seed`.
pub fn render(
    p: &CameraParams,
    base_from_camera: &Isometry3<f64>,
    shapes: &[WorldShape],
    seed: u64,
    depth_mm: &mut [u16],
    object_of_pixel: &mut [u8],
) {
    let (fx, fy, cx, cy) = p.intrinsics();
    let (w, h) = (p.width, p.height);
    let cam_from_base = base_from_camera.inverse();
    let tiles_x = w.div_ceil(TILE);
    let tiles_y = h.div_ceil(TILE);
    let mut tile_shapes: Vec<Vec<usize>> = vec![Vec::new(); tiles_x * tiles_y];
    for (i, s) in shapes.iter().enumerate() {
        let c = cam_from_base * nalgebra::Point3::from(s.base_from_shape.translation.vector);
        let r = s.bounding_radius;
        if c.z + r < p.min_range_m * 0.5 {
            continue;
        }
        // Screen rectangle of the shape's box corners (the whole image if a corner is behind
        // or at the camera).
        let corners = s.corners().map(|k| cam_from_base * nalgebra::Point3::from(k));
        let (u0, u1, v0, v1) = if corners.iter().any(|k| k.z <= 0.05) {
            (0.0, w as f64, 0.0, h as f64)
        } else {
            let us = corners.iter().map(|k| fx * k.x / k.z + cx);
            let vs = corners.iter().map(|k| fy * k.y / k.z + cy);
            let (ulo, uhi) = us.fold((f64::MAX, f64::MIN), |(a, b), x| (a.min(x), b.max(x)));
            let (vlo, vhi) = vs.fold((f64::MAX, f64::MIN), |(a, b), x| (a.min(x), b.max(x)));
            (ulo - 1.0, uhi + 1.0, vlo - 1.0, vhi + 1.0)
        };
        if u1 < 0.0 || v1 < 0.0 || u0 > w as f64 || v0 > h as f64 {
            continue;
        }
        let tx0 = (u0.max(0.0) as usize / TILE).min(tiles_x - 1);
        let tx1 = (u1.min(w as f64 - 1.0).max(0.0) as usize / TILE).min(tiles_x - 1);
        let ty0 = (v0.max(0.0) as usize / TILE).min(tiles_y - 1);
        let ty1 = (v1.min(h as f64 - 1.0).max(0.0) as usize / TILE).min(tiles_y - 1);
        for ty in ty0..=ty1 {
            for tx in tx0..=tx1 {
                tile_shapes[ty * tiles_x + tx].push(i);
            }
        }
    }
    let mut state = seed;
    let normals = normal_table();
    let dropout_threshold = (p.random_dropout * u32::MAX as f64) as u64;
    let origin = base_from_camera.translation.vector;
    let rot = base_from_camera.rotation.to_rotation_matrix();
    let prepared: Vec<PreparedShape> = shapes
        .iter()
        .enumerate()
        .map(|(i, s)| PreparedShape::new(i, s, &origin))
        .collect();
    let mut local: Vec<PreparedShape> = Vec::with_capacity(shapes.len());
    for ty in 0..tiles_y {
        for tx in 0..tiles_x {
            local.clear();
            local.extend(tile_shapes[ty * tiles_x + tx].iter().map(|&i| prepared[i]));
            // Nearest first, so the first hits shorten the search for the others.
            local.sort_by(|a, b| {
                let da = (shapes[a.index].base_from_shape.translation.vector - origin).norm()
                    - shapes[a.index].bounding_radius;
                let db = (shapes[b.index].base_from_shape.translation.vector - origin).norm()
                    - shapes[b.index].bounding_radius;
                da.total_cmp(&db)
            });
            for v in ty * TILE..((ty + 1) * TILE).min(h) {
                for u in tx * TILE..((tx + 1) * TILE).min(w) {
                    let k = v * w + u;
                    let d_cam = Vector3::new((u as f64 - cx) / fx, (v as f64 - cy) / fy, 1.0);
                    let norm = d_cam.norm();
                    let dir = rot * (d_cam / norm);
                    depth_mm[k] = 0;
                    object_of_pixel[k] = 0;
                    let mut best: Option<(f64, Vector3<f64>, usize)> = None;
                    for ps in &local {
                        let limit = best.map(|b| b.0).unwrap_or(p.max_range_m * norm);
                        if let Some((t, n)) = ps.cast(&origin, &dir, limit)
                            && t < limit
                        {
                            best = Some((t, n, ps.index));
                        }
                    }
                    let Some((t, n, si)) = best else { continue };
                    let z = t / norm;
                    if shapes[si].object.is_some() {
                        object_of_pixel[k] = (si + 1).min(255) as u8;
                    }
                    let cos = n.dot(&dir).abs();
                    let r = splitmix(&mut state);
                    if z < p.min_range_m
                        || z > p.max_range_m
                        || cos < p.grazing_cos
                        || (r >> 32) < dropout_threshold
                    {
                        continue;
                    }
                    // Gaussian noise with sigma = k z^2.
                    let g = normals[(r as usize) & (NORMAL_TABLE_LEN - 1)] as f64;
                    let zn = z + g * p.noise_k * z * z;
                    if (p.min_range_m..=p.max_range_m).contains(&zn) {
                        depth_mm[k] = (zn * 1000.0).round() as u16;
                    }
                }
            }
        }
    }
}

/// One simulated detection: the object index (into the shapes), or `None` for a false positive.
#[derive(Debug, Clone, PartialEq)]
pub struct SimDetection {
    pub shape: Option<usize>,
    pub label: String,
    pub u_min: f32,
    pub v_min: f32,
    pub u_max: f32,
    pub v_max: f32,
    pub score: f32,
}

/// Detector settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DetectorParams {
    /// Chance that a visible object is not detected.
    pub miss_rate: f64,
    /// Expected false positives per frame.
    pub false_positive_rate: f64,
    /// An object needs this many visible pixels to be detectable.
    pub min_pixels: usize,
}

impl Default for DetectorParams {
    fn default() -> Self {
        Self {
            miss_rate: 0.03,
            false_positive_rate: 0.05,
            min_pixels: 60,
        }
    }
}

/// Detections from a render's object-of-pixel buffer: each visible object's pixel bounding box,
/// with misses and false positives drawn from `seed`.
pub fn detect(
    p: &DetectorParams,
    width: usize,
    object_of_pixel: &[u8],
    labels: &dyn Fn(usize) -> String,
    false_labels: &[&str],
    seed: u64,
) -> Vec<SimDetection> {
    let mut boxes: std::collections::BTreeMap<u8, (usize, usize, usize, usize, usize)> = Default::default();
    for (k, &o) in object_of_pixel.iter().enumerate() {
        if o == 0 {
            continue;
        }
        let (u, v) = (k % width, k / width);
        let e = boxes.entry(o).or_insert((u, v, u, v, 0));
        e.0 = e.0.min(u);
        e.1 = e.1.min(v);
        e.2 = e.2.max(u);
        e.3 = e.3.max(v);
        e.4 += 1;
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut out = Vec::new();
    for (o, (u0, v0, u1, v1, n)) in boxes {
        if n < p.min_pixels || rng.random::<f64>() < p.miss_rate {
            continue;
        }
        let idx = o as usize - 1;
        out.push(SimDetection {
            shape: Some(idx),
            label: labels(idx),
            u_min: u0 as f32,
            v_min: v0 as f32,
            u_max: u1 as f32 + 1.0,
            v_max: v1 as f32 + 1.0,
            score: rng.random_range(0.7..0.99),
        });
    }
    let height = object_of_pixel.len() / width.max(1);
    if !false_labels.is_empty() && rng.random::<f64>() < p.false_positive_rate {
        let (u, v) = (
            rng.random_range(0..width - 40) as f32,
            rng.random_range(0..height - 40) as f32,
        );
        let (bw, bh) = (rng.random_range(20.0..80.0f32), rng.random_range(20.0..80.0f32));
        out.push(SimDetection {
            shape: None,
            label: false_labels[rng.random_range(0..false_labels.len())].to_string(),
            u_min: u,
            v_min: v,
            u_max: (u + bw).min(width as f32),
            v_max: (v + bh).min(height as f32),
            score: rng.random_range(0.3..0.7),
        });
    }
    out
}

/// What the camera thread needs for one frame.
pub struct RenderJob {
    pub base_from_camera: nalgebra::Isometry3<f64>,
    pub shapes: Vec<WorldShape>,
    /// Label of each shape (empty for static geometry).
    pub labels: Vec<String>,
    pub stamp_ns: u64,
    pub seed: u64,
}

/// Renders a frame into a depth message and a detection message, as the sim publishes them;
/// `ids` is a scratch buffer of one byte per pixel.
pub fn render_into(
    job: &RenderJob,
    cam: &CameraParams,
    detector: &DetectorParams,
    ids: &mut [u8],
    depth: &mut DepthFrame,
    dets: &mut Detections,
    frame_seq: u64,
) {
    let (fx, fy, cx, cy) = cam.intrinsics();
    depth.fx = fx;
    depth.fy = fy;
    depth.cx = cx;
    depth.cy = cy;
    depth.width = DEPTH_WIDTH as u32;
    depth.height = DEPTH_HEIGHT as u32;
    let t = job.base_from_camera.translation.vector;
    let q = job.base_from_camera.rotation;
    depth.base_from_camera_position = [t.x, t.y, t.z];
    depth.base_from_camera_quat = [q.i, q.j, q.k, q.w];
    render(
        cam,
        &job.base_from_camera,
        &job.shapes,
        job.seed,
        &mut depth.depth_mm,
        ids,
    );
    let found = detect(
        detector,
        cam.width,
        ids,
        &|i| job.labels[i].clone(),
        &["bottle", "cup", "can"],
        job.seed ^ 0x5eed,
    );
    dets.frame_seq = frame_seq;
    dets.len = found.len().min(MAX_DETECTIONS) as u32;
    for (k, d) in found.iter().take(MAX_DETECTIONS).enumerate() {
        let it = &mut dets.items[k];
        it.label = Label::new(&d.label);
        it.u_min = d.u_min;
        it.v_min = d.v_min;
        it.u_max = d.u_max;
        it.v_max = d.v_max;
        it.score = d.score;
        it._pad = 0;
    }
}
