//! Collision geometry: URDF primitives kept as primitives, OBJ/STL meshes turned into convex hulls.

use std::path::PathBuf;

use nalgebra::{Isometry3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use parry3d_f64::math as pm;
use parry3d_f64::shape::SharedShape;

use crate::Pose;

/// The collision primitive of one `<collision>` element, in its own frame.
#[derive(Debug, Clone)]
pub enum Geometry {
    Sphere {
        radius: f64,
    },
    /// A box centred on its frame.
    Box {
        half_extents: Vector3<f64>,
    },
    /// A capsule along z: the end-sphere centres at `±half_length`.
    Capsule {
        radius: f64,
        half_length: f64,
    },
    /// A cylinder along z, from `-half_length` to `half_length`.
    Cylinder {
        radius: f64,
        half_length: f64,
    },
    /// The convex hull of a mesh's (scaled) vertices.
    ConvexHull {
        points: Vec<Point3<f64>>,
        mesh: PathBuf,
    },
}

/// One collision shape of a link.
#[derive(Clone)]
pub struct CollisionShape {
    /// The shape's frame in the link frame (the URDF `<collision><origin>`).
    pub link_from_shape: Pose,
    pub geometry: Geometry,
    /// The same shape for parry's queries.
    pub parry: SharedShape,
    /// Radius of a sphere about the shape's frame origin that contains it (broad phase).
    pub bounding_radius: f64,
}

impl std::fmt::Debug for CollisionShape {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CollisionShape")
            .field("link_from_shape", &self.link_from_shape)
            .field("geometry", &self.geometry)
            .field("bounding_radius", &self.bounding_radius)
            .finish()
    }
}

/// A pose with its rotation as a unit quaternion (nalgebra's `Isometry3`).
pub fn to_isometry(pose: &Pose) -> Isometry3<f64> {
    Isometry3::from_parts(
        pose.translation,
        UnitQuaternion::from_rotation_matrix(&pose.rotation),
    )
}

/// A quaternion pose in parry's math types.
pub fn isometry_to_parry(i: &Isometry3<f64>) -> pm::Pose {
    let t = i.translation.vector;
    let q = i.rotation;
    pm::Pose::from_parts(
        pm::Vector::new(t.x, t.y, t.z),
        pm::Rotation::from_xyzw(q.i, q.j, q.k, q.w),
    )
}

/// A pose in parry's math types.
pub fn to_parry_pose(pose: &Pose) -> pm::Pose {
    isometry_to_parry(&to_isometry(pose))
}

/// A point in parry's math types.
pub fn to_parry_vector(v: &Vector3<f64>) -> pm::Vector {
    pm::Vector::new(v.x, v.y, v.z)
}

impl CollisionShape {
    /// A stable description of the geometry for fingerprints (hull points summarised).
    pub fn geometry_key(&self) -> String {
        match &self.geometry {
            Geometry::ConvexHull { points, mesh } => {
                format!("hull({},{},max{MAX_HULL_VERTICES})", mesh.display(), points.len())
            }
            g => format!("{g:?}"),
        }
    }

    /// Builds the parry shape and bounding radius for `geometry` placed at `link_from_shape`.
    pub fn new(link_from_shape: Pose, geometry: Geometry) -> Option<Self> {
        let (parry, bounding_radius) = match &geometry {
            Geometry::Sphere { radius } => (SharedShape::ball(*radius), *radius),
            Geometry::Box { half_extents: h } => (SharedShape::cuboid(h.x, h.y, h.z), h.norm()),
            Geometry::Capsule { radius, half_length } => (
                SharedShape::capsule_z(*half_length, *radius),
                half_length + radius,
            ),
            Geometry::Cylinder { radius, half_length } => (
                SharedShape::cylinder(*half_length, *radius),
                (radius * radius + half_length * half_length).sqrt(),
            ),
            Geometry::ConvexHull { points, .. } => {
                let pts: Vec<pm::Vector> = points.iter().map(|p| pm::Vector::new(p.x, p.y, p.z)).collect();
                let (shape, border) = bounded_hull(&pts)?;
                let r = points.iter().map(|p| p.coords.norm()).fold(0.0, f64::max);
                (shape, r + border)
            }
        };
        // parry's cylinder is along y; ours (URDF's) along z.
        let link_from_shape_parry = match geometry {
            Geometry::Cylinder { .. } => {
                link_from_shape
                    * Pose::from_parts(
                        Translation3::identity(),
                        Rotation3::from_axis_angle(&Vector3::x_axis(), std::f64::consts::FRAC_PI_2),
                    )
            }
            _ => link_from_shape,
        };
        Some(Self {
            link_from_shape: link_from_shape_parry,
            geometry,
            parry,
            bounding_radius,
        })
    }
}

/// A mesh's hull keeps at most this many vertices: a collision query's support function scans
/// every vertex, and the Panda's hulls have hundreds.
pub const MAX_HULL_VERTICES: usize = 48;

/// The convex hull of `points` with at most [`MAX_HULL_VERTICES`] vertices, and the border by
/// which it is rounded: the hull of a subset of the hull's vertices (each next one the vertex
/// farthest outside the hull of those chosen), dilated by the largest distance of any vertex
/// outside it. It contains the exact hull, so a state free for it is free for the mesh; it is
/// larger by at most the border (a few millimetres).
pub fn bounded_hull(points: &[pm::Vector]) -> Option<(SharedShape, f64)> {
    use parry3d_f64::query::PointQuery;
    use parry3d_f64::shape::ConvexPolyhedron;
    let full = ConvexPolyhedron::from_convex_hull(points)?;
    let verts = full.points().to_vec();
    if verts.len() <= MAX_HULL_VERTICES {
        return Some((SharedShape::new(full), 0.0));
    }
    // Start from the extremes along the axes (a first hull with volume), then refine.
    let mut chosen: Vec<usize> = Vec::new();
    for axis in 0..3 {
        for sign in [-1.0, 1.0] {
            let best = (0..verts.len())
                .max_by(|&a, &b| (sign * verts[a][axis]).total_cmp(&(sign * verts[b][axis])))?;
            if !chosen.contains(&best) {
                chosen.push(best);
            }
        }
    }
    let outside = |hull: &ConvexPolyhedron| -> (usize, f64) {
        (0..verts.len())
            .map(|i| (i, hull.distance_to_local_point(verts[i], true)))
            .max_by(|a, b| a.1.total_cmp(&b.1))
            .unwrap_or((0, 0.0))
    };
    let hull_of =
        |c: &[usize]| ConvexPolyhedron::from_convex_hull(&c.iter().map(|&i| verts[i]).collect::<Vec<_>>());
    let mut hull = hull_of(&chosen);
    while chosen.len() < MAX_HULL_VERTICES {
        let Some(h) = &hull else { break };
        let (far, d) = outside(h);
        if d <= 1e-9 {
            break;
        }
        chosen.push(far);
        hull = hull_of(&chosen);
    }
    match hull {
        // A flat subset (no volume yet): the exact hull.
        None => Some((SharedShape::new(full), 0.0)),
        Some(h) => {
            let border = outside(&h).1;
            let pts: Vec<pm::Vector> = h.points().to_vec();
            Some((SharedShape::round_convex_hull(&pts, border)?, border))
        }
    }
}
