//! Perception's outputs: the scene estimate (table plane, objects, tracks) and the obstacle mesh.

use iceoryx2::prelude::ZeroCopySend;

use crate::header::Header;
use crate::wire::{Label, Quat, Vec3, payload};

/// How usable a scene estimate is.
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SceneStatus {
    Ok = 0,
    /// No table plane in view: objects are not estimated.
    NoTable = 1,
    /// Every depth pixel was invalid.
    NoValidDepth = 2,
    /// The depth frame's size is not the expected one.
    BadFrameSize = 3,
    /// The camera pose is not a rigid transform.
    BadCameraPose = 4,
}

impl SceneStatus {
    pub const MAX: u32 = 4;
}

/// Shape of a fitted primitive.
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ObjectKind {
    /// `dimensions = [radius, height, 0]`, axis along the pose's z.
    Cylinder = 0,
    /// `dimensions = [x, y, z]` full side lengths in the pose's frame.
    Box = 1,
}

impl ObjectKind {
    pub const MAX: u32 = 1;
}

/// Capacity of objects and tracks in a scene estimate.
pub const MAX_OBJECTS: usize = 32;
/// Capacity of a track's position history.
pub const MAX_TRACK_HISTORY: usize = 16;

/// The supporting plane: points `p` with `normal . p = offset`, within an extent in the base xy.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, ZeroCopySend)]
#[type_name("homearm::TablePlane::v1")]
pub struct TablePlane {
    pub normal: Vec3,
    pub offset: f64,
    pub extent_min_xy: [f64; 2],
    pub extent_max_xy: [f64; 2],
}

/// One object: a primitive fit with a pose in the base frame, labelled when a detection matched.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, ZeroCopySend)]
#[type_name("homearm::ObjectEstimate::v2")]
pub struct ObjectEstimate {
    /// Stable track id.
    pub id: u32,
    /// An [`ObjectKind`] code.
    pub kind: u32,
    pub label: Label,
    pub position: Vec3,
    pub quat: Quat,
    pub dimensions: Vec3,
    /// Fit quality in [0, 1] (share of the cluster's points on the primitive's surface).
    pub fit_quality: f64,
    /// Detection score of the label, 0 when unlabelled.
    pub label_score: f64,
    /// [`OBJECT_TOO_CLOSE`] and [`OBJECT_AT_FRAME_EDGE`] bits: parts of the object may be
    /// unseen, so its dimensions are lower bounds.
    pub flags: u32,
    pub _pad: u32,
}

/// Part of the object is nearer than the depth sensor's minimum range (no depth there).
pub const OBJECT_TOO_CLOSE: u32 = 1;
/// The object touches the image border.
pub const OBJECT_AT_FRAME_EDGE: u32 = 2;

/// A track: an object's position over time.
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("homearm::Track::v1")]
pub struct Track {
    pub id: u32,
    pub len: u32,
    pub label: Label,
    pub positions: [Vec3; MAX_TRACK_HISTORY],
    pub stamps_ns: [u64; MAX_TRACK_HISTORY],
}

/// Where the frame was seen from and what the sensor covers: the camera pose, its pinhole
/// intrinsics and the depth range perception uses. Planners treat table regions outside it as
/// unknown (perhaps occupied). `width == 0`: not known (nothing is assumed unseen).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, ZeroCopySend)]
#[type_name("homearm::CameraView::v1")]
pub struct CameraView {
    pub base_from_camera_position: Vec3,
    pub base_from_camera_quat: Quat,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    /// Depth (along the optical axis) seen: from the sensor's minimum to perception's maximum.
    pub min_depth_m: f64,
    pub max_depth_m: f64,
    pub width: u32,
    pub height: u32,
}

/// What perception knows of the scene after one depth frame.
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("homearm::SceneEstimate::v4")]
pub struct SceneEstimate {
    pub header: Header,
    /// Sequence number of the depth frame this estimate comes from.
    pub depth_frame_seq: u64,
    /// A [`SceneStatus`] code.
    pub status: u32,
    pub n_objects: u32,
    pub n_tracks: u32,
    pub _pad: u32,
    pub table: TablePlane,
    pub view: CameraView,
    pub objects: [ObjectEstimate; MAX_OBJECTS],
    pub tracks: [Track; MAX_OBJECTS],
}

payload!(SceneEstimate, "homearm::SceneEstimate::v4", |s, c| {
    c.code("status", s.status, SceneStatus::MAX)?;
    let n = c.len("n_objects", s.n_objects, MAX_OBJECTS)?;
    let nt = c.len("n_tracks", s.n_tracks, MAX_OBJECTS)?;
    let t = &s.table;
    c.finite(
        "table",
        &[
            t.offset,
            t.extent_min_xy[0],
            t.extent_min_xy[1],
            t.extent_max_xy[0],
            t.extent_max_xy[1],
        ],
    )?;
    c.finite("table.normal", &t.normal)?;
    let v = &s.view;
    if v.width > 0 {
        c.finite("view.base_from_camera_position", &v.base_from_camera_position)?;
        c.unit_quat("view.base_from_camera_quat", &v.base_from_camera_quat)?;
        c.finite("view", &[v.fx, v.fy, v.cx, v.cy, v.min_depth_m, v.max_depth_m])?;
        if v.fx <= 0.0 || v.fy <= 0.0 || v.height == 0 {
            return Err(c.err("view", "focal lengths and image size must be positive"));
        }
        if !(0.0 <= v.min_depth_m && v.min_depth_m < v.max_depth_m) {
            return Err(c.err("view.min_depth_m", "0 <= min_depth_m < max_depth_m"));
        }
    }
    for (i, o) in s.objects[..n].iter().enumerate() {
        let f = format!("objects[{i}]");
        c.code(&format!("{f}.kind"), o.kind, ObjectKind::MAX)?;
        c.label(&format!("{f}.label"), &o.label)?;
        c.finite(&format!("{f}.position"), &o.position)?;
        c.unit_quat(&format!("{f}.quat"), &o.quat)?;
        c.finite(&format!("{f}.dimensions"), &o.dimensions)?;
        if o.dimensions.iter().any(|d| *d < 0.0) {
            return Err(c.err(format!("{f}.dimensions"), "dimensions must be >= 0"));
        }
        c.finite(&format!("{f}.fit_quality"), &[o.fit_quality, o.label_score])?;
        if o.flags & !(OBJECT_TOO_CLOSE | OBJECT_AT_FRAME_EDGE) != 0 {
            return Err(c.err(format!("{f}.flags"), format!("unknown bits in {:#x}", o.flags)));
        }
    }
    for (i, tr) in s.tracks[..nt].iter().enumerate() {
        let h = c.len(&format!("tracks[{i}].len"), tr.len, MAX_TRACK_HISTORY)?;
        c.label(&format!("tracks[{i}].label"), &tr.label)?;
        for (k, p) in tr.positions[..h].iter().enumerate() {
            c.finite(&format!("tracks[{i}].positions[{k}]"), p)?;
        }
    }
    Ok(())
});

/// Capacities of the decimated obstacle mesh (the perception triangle budget is at most this).
pub const MAX_MESH_VERTICES: usize = 32_768;
pub const MAX_MESH_TRIANGLES: usize = 65_536;

/// Sentinel of `excluded_object_id`: nothing left out.
pub const NO_OBJECT: u32 = u32::MAX;

/// The obstacle mesh of everything within graspable range, base frame, metres.
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("homearm::ObstacleMesh::v2")]
pub struct ObstacleMesh {
    pub header: Header,
    /// Sequence number of the scene estimate the mesh belongs to.
    pub scene_seq: u64,
    /// The object left out of the mesh (the grasp target), or [`NO_OBJECT`].
    pub excluded_object_id: u32,
    pub n_vertices: u32,
    pub n_triangles: u32,
    pub _pad: u32,
    pub vertices: [[f32; 3]; MAX_MESH_VERTICES],
    pub triangles: [[u32; 3]; MAX_MESH_TRIANGLES],
}

payload!(ObstacleMesh, "homearm::ObstacleMesh::v2", |s, c| {
    let nv = c.len("n_vertices", s.n_vertices, MAX_MESH_VERTICES)?;
    let nt = c.len("n_triangles", s.n_triangles, MAX_MESH_TRIANGLES)?;
    for (i, v) in s.vertices[..nv].iter().enumerate() {
        c.finite_f32(&format!("vertices[{i}]"), v)?;
    }
    for (i, t) in s.triangles[..nt].iter().enumerate() {
        if t.iter().any(|&k| k as usize >= nv) {
            return Err(c.err(
                format!("triangles[{i}]"),
                format!("indexes a vertex >= n_vertices {nv}"),
            ));
        }
    }
    Ok(())
});
