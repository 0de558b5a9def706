//! Depth perception (the paper's section IV-A): depth frame and camera pose -> point cloud in
//! the base frame -> voxel grid -> RANSAC table plane -> Euclidean clusters of what stands on it
//! -> a cylinder or box per cluster -> labels from the 2D detections -> tracks with stable ids;
//! and the obstacle mesh of everything in graspable range, decimated to a triangle budget.
//!
//! Plain functions over plain inputs: the service (`main.rs`), the replay contract
//! ([`service::PerceptionService`]) and `homearm bench perception` run the same code.

pub mod cloud;
pub mod cluster;
pub mod eval;
pub mod fit;
pub mod mesh;
pub mod plane;
pub mod service;
pub mod settings;
pub mod track;
pub mod wire;

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

pub use homearm_ipc_types::perception::{OBJECT_AT_FRAME_EDGE, OBJECT_TOO_CLOSE};

use crate::cloud::{Cloud, Frame, FrameProblem, VoxelGrid};
use crate::fit::{Shape, TableFrame};
use crate::plane::Table;
use crate::settings::PerceptionSettings;
use crate::track::{Observation, Tracker};

pub use settings::SettingsError;

/// The link of the depth camera's optical frame (z forward, x right, y down).
pub const CAMERA_LINK: &str = "camera_optical_frame";

/// How usable an estimate is (the wire's `SceneStatus`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Status {
    Ok,
    NoTable,
    NoValidDepth,
    BadFrameSize,
    BadCameraPose,
}

/// One 2D detection: label, pixel box `[u_min, v_min, u_max, v_max]`, score.
#[derive(Debug, Clone, PartialEq)]
pub struct Detection2d {
    pub label: String,
    pub pixel_box: [f64; 4],
    pub score: f64,
}

/// An object of one frame, with its track's id and label.
#[derive(Debug, Clone, PartialEq)]
pub struct Object {
    pub id: u32,
    pub shape: Shape,
    /// Centre (not the bottom), base frame.
    pub position: Vector3<f64>,
    /// z along the table's normal; a box's x along its first side.
    pub orientation: UnitQuaternion<f64>,
    /// Cylinder `[radius, height, 0]`; box `[x, y, z]` full sides.
    pub dimensions: [f64; 3],
    pub fit_quality: f64,
    /// The track's label and its mean detection score.
    pub label: Option<(String, f64)>,
    /// Pixel box of the cluster's points `[u_min, v_min, u_max, v_max]`.
    pub pixel_box: [f64; 4],
    /// Points of the cluster.
    pub points: usize,
    /// [`OBJECT_TOO_CLOSE`] and [`OBJECT_AT_FRAME_EDGE`] bits: dimensions may be lower bounds.
    pub flags: u32,
}

impl Object {
    /// The object's box (a cylinder's bounding box), grown by `margin` on every side.
    pub fn exclusion(&self, margin: f64) -> mesh::Exclusion {
        let d = self.dimensions;
        let half = match self.shape {
            Shape::Cylinder => Vector3::new(d[0], d[0], d[1] / 2.0),
            Shape::Box => Vector3::new(d[0] / 2.0, d[1] / 2.0, d[2] / 2.0),
        };
        mesh::Exclusion {
            base_from_box: Isometry3::from_parts(Translation3::from(self.position), self.orientation),
            half_extents: half.add_scalar(margin),
        }
    }
}

/// What one frame gives.
#[derive(Debug, Clone, PartialEq)]
pub struct Estimate {
    pub status: Status,
    pub table: Option<Table>,
    /// Objects seen in this frame only (none unless `status` is `Ok`), by track id.
    pub objects: Vec<Object>,
}

/// The pipeline with its state (tracks) and reused buffers.
#[derive(Debug, Clone)]
pub struct Perception {
    pub settings: PerceptionSettings,
    pub tracker: Tracker,
    cloud: Cloud,
}

impl Perception {
    pub fn new(settings: PerceptionSettings) -> Self {
        Self {
            tracker: Tracker::new(settings.track, homearm_ipc_types::perception::MAX_TRACK_HISTORY),
            settings,
            cloud: Cloud::default(),
        }
    }

    /// Estimates the scene of one frame. `base_from_camera` is `None` when the pose given was
    /// not a rigid transform. A frame without objects (any status but `Ok`) counts as a miss for
    /// every track.
    pub fn estimate(
        &mut self,
        frame: &Frame<'_>,
        base_from_camera: Option<&Isometry3<f64>>,
        detections: &[Detection2d],
        stamp_ns: u64,
    ) -> Estimate {
        let out = self.objects_of(frame, base_from_camera, detections);
        let (status, table, found) = match out {
            Ok((table, found)) => (Status::Ok, Some(table), found),
            Err((status, table)) => (status, table, Vec::new()),
        };
        let obs: Vec<Observation> = found
            .iter()
            .map(|o| Observation {
                shape: o.shape,
                position: o.position,
                label: o.label.clone(),
            })
            .collect();
        let ids = self.tracker.update(&obs, stamp_ns);
        let mut objects: Vec<Object> = found
            .into_iter()
            .zip(ids)
            .map(|(mut o, id)| {
                o.id = id;
                let track = self.tracker.get(id).expect("updated track");
                o.label = track.label().map(|(l, s)| (l.to_string(), s));
                o
            })
            .collect();
        objects.sort_by_key(|o| o.id);
        Estimate {
            status,
            table,
            objects,
        }
    }

    /// The stages up to the fits; objects carry no id yet.
    #[allow(clippy::type_complexity)]
    fn objects_of(
        &mut self,
        frame: &Frame<'_>,
        base_from_camera: Option<&Isometry3<f64>>,
        detections: &[Detection2d],
    ) -> Result<(Table, Vec<Object>), (Status, Option<Table>)> {
        let s = self.settings;
        let pose = base_from_camera.ok_or((Status::BadCameraPose, None))?;
        cloud::unproject(frame, pose, &s.cloud, &mut self.cloud).map_err(|p| {
            let status = match p {
                FrameProblem::BadSize => Status::BadFrameSize,
                FrameProblem::NoValidDepth => Status::NoValidDepth,
            };
            (status, None)
        })?;
        let grid = VoxelGrid::build(&self.cloud.points, s.cloud.voxel_m);
        let table = plane::find_table(&grid.centroids, &s.plane).ok_or((Status::NoTable, None))?;
        let tf = TableFrame::of(&table.plane);
        let k = &s.cluster;
        let margin = 2.0 * s.cloud.voxel_m;
        let keep: Vec<bool> = grid
            .centroids
            .iter()
            .map(|c| {
                let h = table.plane.height(c);
                h >= k.min_height_m
                    && h <= k.max_height_m
                    && c.x >= table.extent_min_xy[0] - margin
                    && c.x <= table.extent_max_xy[0] + margin
                    && c.y >= table.extent_min_xy[1] - margin
                    && c.y <= table.extent_max_xy[1] + margin
            })
            .collect();
        let clusters = cluster::clusters(&grid, &keep, k.tolerance_m, k.min_points, k.max_points);
        let mut cluster_of_voxel = vec![u32::MAX; grid.len()];
        for (ci, members) in clusters.iter().enumerate() {
            for &v in members {
                cluster_of_voxel[v as usize] = ci as u32;
            }
        }
        let mut local: Vec<Vec<[f64; 3]>> = vec![Vec::new(); clusters.len()];
        let mut boxes = vec![[f64::MAX, f64::MAX, f64::MIN, f64::MIN]; clusters.len()];
        let mut nearest_mm = vec![u16::MAX; clusters.len()];
        for (i, p) in self.cloud.points.iter().enumerate() {
            let ci = cluster_of_voxel[grid.point_voxel[i] as usize];
            if ci == u32::MAX {
                continue;
            }
            let l = tf.local(p);
            if l[2] < k.min_height_m {
                continue;
            }
            local[ci as usize].push(l);
            let px = self.cloud.pixels[i] as usize;
            let (u, v) = ((px % frame.width) as f64, (px / frame.width) as f64);
            let b = &mut boxes[ci as usize];
            *b = [b[0].min(u), b[1].min(v), b[2].max(u + 1.0), b[3].max(v + 1.0)];
            let n = &mut nearest_mm[ci as usize];
            *n = (*n).min(frame.depth_mm[px]);
        }
        let too_close_mm = (s.cloud.sensor_min_depth_m + NEAR_RANGE_MARGIN_M) * 1000.0;
        let edge = s.cloud.pixel_stride as f64;
        let (w, h) = (frame.width as f64, frame.height as f64);
        let mut found = Vec::new();
        for ((pts, pixel_box), nearest) in local.iter().zip(boxes).zip(nearest_mm) {
            let Some(f) = fit::fit_object(pts, k.surface_tol_m) else {
                continue;
            };
            let position = tf.base(&[f.center_xy[0], f.center_xy[1], f.height / 2.0]);
            let dimensions = match f.shape {
                Shape::Cylinder => [f.radius, f.height, 0.0],
                Shape::Box => [f.sides[0], f.sides[1], f.height],
            };
            found.push(Object {
                id: 0,
                shape: f.shape,
                position,
                orientation: tf.orientation(f.yaw),
                dimensions,
                fit_quality: f.quality,
                label: None,
                pixel_box,
                points: pts.len(),
                flags: if (nearest as f64) < too_close_mm {
                    OBJECT_TOO_CLOSE
                } else {
                    0
                } | if pixel_box[0] < edge
                    || pixel_box[1] < edge
                    || pixel_box[2] > w - edge
                    || pixel_box[3] > h - edge
                {
                    OBJECT_AT_FRAME_EDGE
                } else {
                    0
                },
            });
        }
        label_objects(&mut found, detections, s.track.min_iou);
        Ok((table, found))
    }

    /// The obstacle mesh of a frame, leaving out the box of the object `exclude` (a track id of
    /// `estimate`) when given; empty unless the estimate's status is `Ok` or `NoTable`.
    pub fn mesh(
        &self,
        frame: &Frame<'_>,
        base_from_camera: Option<&Isometry3<f64>>,
        estimate: &Estimate,
        exclude: Option<u32>,
    ) -> mesh::Mesh {
        let Some(pose) = base_from_camera else {
            return mesh::Mesh::default();
        };
        if !matches!(estimate.status, Status::Ok | Status::NoTable) {
            return mesh::Mesh::default();
        }
        let cut = exclude
            .and_then(|id| estimate.objects.iter().find(|o| o.id == id))
            .map(|o| o.exclusion(self.settings.mesh.exclude_margin_m));
        mesh::obstacle_mesh(frame, pose, &self.settings.mesh, cut.as_ref())
    }
}

/// An object with points this close to the sensor's minimum range may reach into it.
const NEAR_RANGE_MARGIN_M: f64 = 0.03;

/// Intersection over union of two pixel boxes.
pub fn iou(a: &[f64; 4], b: &[f64; 4]) -> f64 {
    let w = (a[2].min(b[2]) - a[0].max(b[0])).max(0.0);
    let h = (a[3].min(b[3]) - a[1].max(b[1])).max(0.0);
    let inter = w * h;
    let area = |r: &[f64; 4]| (r[2] - r[0]).max(0.0) * (r[3] - r[1]).max(0.0);
    let union = area(a) + area(b) - inter;
    if union <= 0.0 { 0.0 } else { inter / union }
}

/// Gives each object the label of the detection overlapping its pixel box best (at least
/// `min_iou`), each detection at most once, best overlaps first.
fn label_objects(objects: &mut [Object], detections: &[Detection2d], min_iou: f64) {
    let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
    for (i, o) in objects.iter().enumerate() {
        for (j, d) in detections.iter().enumerate() {
            let v = iou(&o.pixel_box, &d.pixel_box);
            if v >= min_iou {
                pairs.push((v, i, j));
            }
        }
    }
    pairs.sort_by(|a, b| b.0.total_cmp(&a.0));
    let mut used = vec![false; detections.len()];
    for (_, i, j) in pairs {
        if objects[i].label.is_none() && !used[j] {
            used[j] = true;
            objects[i].label = Some((detections[j].label.clone(), detections[j].score));
        }
    }
}
