//! Conversions at the IPC edge: wire frames and detections in, scene estimates and meshes out.

use homearm_ipc_types::Label;
use homearm_ipc_types::perception::{
    CameraView, MAX_MESH_TRIANGLES, MAX_MESH_VERTICES, MAX_OBJECTS, MAX_TRACK_HISTORY, NO_OBJECT, ObjectKind,
    ObstacleMesh, SceneEstimate, SceneStatus,
};
use homearm_ipc_types::sim::{DEPTH_HEIGHT, DEPTH_WIDTH, DepthFrame, Detections, MAX_DETECTIONS};

use nalgebra::Isometry3;

use crate::cloud::Frame;
use crate::fit::Shape;
use crate::mesh::Mesh;
use crate::settings::CloudSettings;
use crate::track::Tracker;
use crate::{Detection2d, Estimate, Status};

/// The frame a wire depth frame holds; `None` when its claimed size exceeds the capacity.
pub fn frame_of(m: &DepthFrame) -> Option<Frame<'_>> {
    let (w, h) = (m.width as usize, m.height as usize);
    (w <= DEPTH_WIDTH && h <= DEPTH_HEIGHT).then(|| Frame {
        width: w,
        height: h,
        fx: m.fx,
        fy: m.fy,
        cx: m.cx,
        cy: m.cy,
        depth_mm: &m.depth_mm[..w * h],
    })
}

/// The valid detections of a wire list (labels that are not UTF-8 are skipped).
pub fn detections_of(m: &Detections) -> Vec<Detection2d> {
    let n = (m.len as usize).min(MAX_DETECTIONS);
    m.items[..n]
        .iter()
        .filter_map(|d| {
            Some(Detection2d {
                label: d.label.as_str()?.to_string(),
                pixel_box: [d.u_min as f64, d.v_min as f64, d.u_max as f64, d.v_max as f64],
                score: d.score as f64,
            })
        })
        .collect()
}

pub fn status_code(s: Status) -> u32 {
    (match s {
        Status::Ok => SceneStatus::Ok,
        Status::NoTable => SceneStatus::NoTable,
        Status::NoValidDepth => SceneStatus::NoValidDepth,
        Status::BadFrameSize => SceneStatus::BadFrameSize,
        Status::BadCameraPose => SceneStatus::BadCameraPose,
    }) as u32
}

/// Fills everything of a scene estimate but its header: status, table, this frame's objects
/// (at most [`MAX_OBJECTS`]) and the live tracks.
pub fn fill_scene(est: &Estimate, tracker: &Tracker, depth_frame_seq: u64, out: &mut SceneEstimate) {
    out.depth_frame_seq = depth_frame_seq;
    out.status = status_code(est.status);
    out.table = Default::default();
    if let Some(t) = &est.table {
        out.table.normal = t.plane.normal.into();
        out.table.offset = t.plane.offset;
        out.table.extent_min_xy = t.extent_min_xy;
        out.table.extent_max_xy = t.extent_max_xy;
    }
    let n = est.objects.len().min(MAX_OBJECTS);
    out.n_objects = n as u32;
    for (slot, o) in out.objects.iter_mut().zip(&est.objects) {
        let q = o.orientation;
        slot.id = o.id;
        slot.kind = match o.shape {
            Shape::Cylinder => ObjectKind::Cylinder,
            Shape::Box => ObjectKind::Box,
        } as u32;
        slot.label = Label::new(o.label.as_ref().map(|l| l.0.as_str()).unwrap_or(""));
        slot.label_score = o.label.as_ref().map(|l| l.1).unwrap_or(0.0);
        slot.position = o.position.into();
        slot.quat = [q.i, q.j, q.k, q.w];
        slot.dimensions = o.dimensions;
        slot.fit_quality = o.fit_quality;
        slot.flags = o.flags;
    }
    for slot in out.objects[n..].iter_mut() {
        *slot = Default::default();
    }
    let nt = tracker.tracks.len().min(MAX_OBJECTS);
    out.n_tracks = nt as u32;
    for (slot, t) in out.tracks.iter_mut().zip(&tracker.tracks) {
        slot.id = t.id;
        slot.label = Label::new(t.label().map(|l| l.0).unwrap_or(""));
        let h = t.history.len().min(MAX_TRACK_HISTORY);
        slot.len = h as u32;
        slot.positions = [[0.0; 3]; MAX_TRACK_HISTORY];
        slot.stamps_ns = [0; MAX_TRACK_HISTORY];
        for (k, (p, s)) in t.history.iter().skip(t.history.len() - h).enumerate() {
            slot.positions[k] = (*p).into();
            slot.stamps_ns[k] = *s;
        }
    }
    for slot in out.tracks[nt..].iter_mut() {
        slot.id = 0;
        slot.len = 0;
        slot.label = Label::default();
        slot.positions = [[0.0; 3]; MAX_TRACK_HISTORY];
        slot.stamps_ns = [0; MAX_TRACK_HISTORY];
    }
}

/// The view a frame was seen from: `pose`, the frame's intrinsics and size, and the depth range
/// the cloud keeps (the sensor's minimum to the cloud's maximum).
pub fn fill_view(pose: &Isometry3<f64>, frame: &Frame, s: &CloudSettings, out: &mut CameraView) {
    let q = pose.rotation;
    *out = CameraView {
        base_from_camera_position: pose.translation.vector.into(),
        base_from_camera_quat: [q.i, q.j, q.k, q.w],
        fx: frame.fx,
        fy: frame.fy,
        cx: frame.cx,
        cy: frame.cy,
        min_depth_m: s.sensor_min_depth_m,
        max_depth_m: s.max_depth_m,
        width: frame.width as u32,
        height: frame.height as u32,
    };
}

/// Fills everything of a mesh message but its header; triangles past the capacities are cut.
pub fn fill_mesh(mesh: &Mesh, scene_seq: u64, excluded: Option<u32>, out: &mut ObstacleMesh) {
    out.scene_seq = scene_seq;
    out.excluded_object_id = excluded.unwrap_or(NO_OBJECT);
    // Vertices are numbered in order of first use, so a prefix of the triangles uses a prefix
    // of the vertices.
    let nt = mesh
        .triangles
        .iter()
        .take(MAX_MESH_TRIANGLES)
        .take_while(|t| t.iter().all(|&i| (i as usize) < MAX_MESH_VERTICES))
        .count();
    let nv = mesh.vertices.len().min(MAX_MESH_VERTICES);
    out.n_triangles = nt as u32;
    out.n_vertices = nv as u32;
    out.vertices[..nv].copy_from_slice(&mesh.vertices[..nv]);
    out.vertices[nv..].fill([0.0; 3]);
    out.triangles[..nt].copy_from_slice(&mesh.triangles[..nt]);
    out.triangles[nt..].fill([0; 3]);
}
