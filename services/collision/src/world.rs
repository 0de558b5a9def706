//! Obstacles in the robot's base frame.

use nalgebra::{Isometry3, Point3, Vector3};
use parry3d_f64::bounding_volume::Aabb;
use parry3d_f64::math as pm;
use parry3d_f64::shape::{Cuboid, Cylinder, SharedShape, TriMesh};

use homearm_scene::{ObjectKind, Scene};
use homearm_urdf::geometry::isometry_to_parry;

/// Why an obstacle cannot be added.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WorldError {
    /// A mesh with a non-finite vertex, an index out of range, or no triangles.
    #[error("obstacle mesh '{name}': {message}")]
    BadMesh { name: String, message: String },
    /// A barrier with non-positive or non-finite sizes.
    #[error("barrier '{name}': {message}")]
    BadBarrier { name: String, message: String },
}

/// A virtual wall (config): an oriented box the planner must keep out of.
#[derive(Debug, Clone, PartialEq)]
pub struct Barrier {
    pub name: String,
    /// Centre in the base frame, metres.
    pub center: [f64; 3],
    /// Full sizes along x, y, z, metres.
    pub size: [f64; 3],
    /// Rotation about z, degrees.
    pub yaw_deg: f64,
}

/// One obstacle: a parry shape at a pose, with its axis-aligned bounds for the broad phase.
#[derive(Clone)]
pub struct Obstacle {
    pub name: String,
    pub shape: SharedShape,
    pub pose: pm::Pose,
    /// Bounds in the base frame.
    pub aabb_min: Vector3<f64>,
    pub aabb_max: Vector3<f64>,
    /// Triangles, for meshes (0 for primitives).
    pub triangles: usize,
}

impl std::fmt::Debug for Obstacle {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Obstacle")
            .field("name", &self.name)
            .field("aabb_min", &self.aabb_min)
            .field("aabb_max", &self.aabb_max)
            .field("triangles", &self.triangles)
            .finish()
    }
}

impl Obstacle {
    fn new(name: String, shape: SharedShape, pose: pm::Pose, triangles: usize) -> Self {
        let aabb: Aabb = shape.compute_aabb(&pose);
        Self {
            name,
            shape,
            pose,
            aabb_min: Vector3::new(aabb.mins.x, aabb.mins.y, aabb.mins.z),
            aabb_max: Vector3::new(aabb.maxs.x, aabb.maxs.y, aabb.maxs.z),
            triangles,
        }
    }

    /// Distance from `p` to the obstacle's bounds (0 inside).
    pub fn aabb_distance(&self, p: &Vector3<f64>) -> f64 {
        let d = (self.aabb_min - p)
            .sup(&(p - self.aabb_max))
            .sup(&Vector3::zeros());
        d.norm()
    }
}

/// Every obstacle the planner avoids.
#[derive(Debug, Clone, Default)]
pub struct CollisionWorld {
    pub obstacles: Vec<Obstacle>,
}

fn cuboid(half: Vector3<f64>) -> SharedShape {
    SharedShape::new(Cuboid::new(pm::Vector::new(half.x, half.y, half.z)))
}

impl CollisionWorld {
    /// The scene's surfaces and objects, without object `exclude` (the grasp target).
    pub fn from_scene(scene: &Scene, exclude: Option<u32>) -> Self {
        let mut w = Self::default();
        for (i, (name, b)) in scene.boxes.iter().enumerate() {
            w.add_box(format!("{name}#{i}"), &b.base_from_box, b.half_extents);
        }
        for (name, b) in &scene.unseen {
            w.add_box(format!("unseen {name}"), &b.base_from_box, b.half_extents);
        }
        for o in scene.objects.iter().filter(|o| Some(o.id) != exclude) {
            let name = format!("object {} ({})", o.id, o.label);
            match o.kind {
                ObjectKind::Cylinder => {
                    w.add_cylinder(name, &o.base_from_object, o.dimensions[0], o.dimensions[1])
                }
                ObjectKind::Box => w.add_box(name, &o.base_from_object, Vector3::from(o.dimensions) / 2.0),
            }
        }
        w
    }

    /// An oriented box with half extents `half`.
    pub fn add_box(&mut self, name: String, base_from_box: &Isometry3<f64>, half: Vector3<f64>) {
        self.obstacles.push(Obstacle::new(
            name,
            cuboid(half),
            isometry_to_parry(base_from_box),
            0,
        ));
    }

    /// A cylinder whose axis is the z axis of `base_from_cylinder`, centred on its origin.
    pub fn add_cylinder(
        &mut self,
        name: String,
        base_from_cylinder: &Isometry3<f64>,
        radius: f64,
        height: f64,
    ) {
        // parry's cylinders stand along y.
        let pose = base_from_cylinder * Isometry3::rotation(Vector3::x() * std::f64::consts::FRAC_PI_2);
        self.obstacles.push(Obstacle::new(
            name,
            SharedShape::new(Cylinder::new(height / 2.0, radius)),
            isometry_to_parry(&pose),
            0,
        ));
    }

    /// A sphere of `radius` centred at `center`.
    pub fn add_sphere(&mut self, name: String, center: &Vector3<f64>, radius: f64) {
        let pose = Isometry3::translation(center.x, center.y, center.z);
        self.obstacles.push(Obstacle::new(
            name,
            SharedShape::new(parry3d_f64::shape::Ball::new(radius)),
            isometry_to_parry(&pose),
            0,
        ));
    }

    /// Virtual walls from config.
    pub fn add_barriers(&mut self, barriers: &[Barrier]) -> Result<(), WorldError> {
        for b in barriers {
            let bad = |message: String| WorldError::BadBarrier {
                name: b.name.clone(),
                message,
            };
            if b.center.iter().chain(&b.size).any(|v| !v.is_finite()) || !b.yaw_deg.is_finite() {
                return Err(bad("non-finite numbers".into()));
            }
            if b.size.iter().any(|&s| s <= 0.0) {
                return Err(bad(format!("size {:?}: every size must be above 0 m", b.size)));
            }
            let pose = Isometry3::new(Vector3::from(b.center), Vector3::z() * b.yaw_deg.to_radians());
            self.add_box(format!("barrier {}", b.name), &pose, Vector3::from(b.size) / 2.0);
        }
        Ok(())
    }

    /// A triangle mesh as convex pieces: the triangles grouped by the cubic cell (side `cell_m`)
    /// their centroid falls in, each group replaced by the convex hull of its vertices (thickened
    /// by [`MESH_PIECE_THICKNESS_M`] behind the group's mean normal, so flat groups stay solid).
    /// A piece lies within the hull of its own triangles: exact on flat faces, filling
    /// concavities smaller than a cell. The number of pieces follows the surface area, not the
    /// triangle count, so queries cost about the same on a coarse and on a finely tessellated
    /// mesh. Returns the number of pieces.
    pub fn add_mesh_pieces(
        &mut self,
        name: String,
        vertices: &[Point3<f64>],
        triangles: &[[u32; 3]],
        cell_m: f64,
    ) -> Result<usize, WorldError> {
        validate_mesh(&name, vertices, triangles)?;
        if !(cell_m.is_finite() && cell_m > 0.0) {
            return Err(WorldError::BadMesh {
                name,
                message: format!("cell size {cell_m}: must be above 0 m"),
            });
        }
        let mut cells: std::collections::BTreeMap<[i64; 3], Vec<usize>> = Default::default();
        for (t, tri) in triangles.iter().enumerate() {
            let c = tri
                .iter()
                .map(|&i| vertices[i as usize].coords)
                .sum::<Vector3<f64>>()
                / 3.0;
            let key = [0, 1, 2].map(|k| (c[k] / cell_m).floor() as i64);
            cells.entry(key).or_default().push(t);
        }
        let mut parts = Vec::new();
        for tris in cells.values() {
            let mut normal = Vector3::zeros();
            let mut pts = Vec::new();
            for &t in tris {
                let [a, b, c] = triangles[t].map(|i| vertices[i as usize].coords);
                normal += (b - a).cross(&(c - a));
                pts.extend([a, b, c]);
            }
            let n = normal.try_normalize(1e-12).unwrap_or_else(Vector3::z);
            let thick: Vec<pm::Vector> = pts
                .iter()
                .flat_map(|p| [p - n * MESH_PIECE_THICKNESS_M, *p].map(|q| pm::Vector::new(q.x, q.y, q.z)))
                .collect();
            if let Some(h) = SharedShape::convex_hull(&thick) {
                parts.push((pm::Pose::IDENTITY, h));
            }
        }
        let count = parts.len();
        if count == 0 {
            return Err(WorldError::BadMesh {
                name,
                message: "no solid piece could be built (degenerate triangles only)".into(),
            });
        }
        self.obstacles.push(Obstacle::new(
            name,
            SharedShape::compound(parts),
            pm::Pose::IDENTITY,
            triangles.len(),
        ));
        Ok(count)
    }

    /// A triangle mesh (base frame vertices, counter-clockwise triangles).
    pub fn add_mesh(
        &mut self,
        name: String,
        vertices: &[Point3<f64>],
        triangles: &[[u32; 3]],
    ) -> Result<(), WorldError> {
        validate_mesh(&name, vertices, triangles)?;
        let bad = |message: String| WorldError::BadMesh {
            name: name.clone(),
            message,
        };
        let verts = vertices.iter().map(|v| pm::Vector::new(v.x, v.y, v.z)).collect();
        let mesh = TriMesh::new(verts, triangles.to_vec()).map_err(|e| bad(format!("{e:?}")))?;
        self.obstacles.push(Obstacle::new(
            name,
            SharedShape::new(mesh),
            pm::Pose::IDENTITY,
            triangles.len(),
        ));
        Ok(())
    }

    /// Triangles over every mesh obstacle.
    pub fn triangles(&self) -> usize {
        self.obstacles.iter().map(|o| o.triangles).sum()
    }
}

/// Mesh pieces are thickened by this much behind their surface, metres.
pub const MESH_PIECE_THICKNESS_M: f64 = 1e-3;

fn validate_mesh(name: &str, vertices: &[Point3<f64>], triangles: &[[u32; 3]]) -> Result<(), WorldError> {
    let bad = |message: String| WorldError::BadMesh {
        name: name.to_string(),
        message,
    };
    if triangles.is_empty() {
        return Err(bad("no triangles".into()));
    }
    if let Some(i) = vertices
        .iter()
        .position(|v| !v.coords.iter().all(|c| c.is_finite()))
    {
        return Err(bad(format!("vertex {i} is not finite")));
    }
    if let Some(t) = triangles
        .iter()
        .position(|t| t.iter().any(|&i| i as usize >= vertices.len()))
    {
        return Err(bad(format!(
            "triangle {t} indexes a vertex beyond the {} given",
            vertices.len()
        )));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A flat square tessellated into `n` x `n` cells, at height 0.
    fn square(n: usize) -> (Vec<Point3<f64>>, Vec<[u32; 3]>) {
        let mut v = Vec::new();
        for i in 0..=n {
            for j in 0..=n {
                v.push(Point3::new(
                    i as f64 / n as f64 - 0.5,
                    j as f64 / n as f64 - 0.5,
                    0.0,
                ));
            }
        }
        let at = |i: usize, j: usize| (i * (n + 1) + j) as u32;
        let mut t = Vec::new();
        for i in 0..n {
            for j in 0..n {
                t.push([at(i, j), at(i + 1, j), at(i + 1, j + 1)]);
                t.push([at(i, j), at(i + 1, j + 1), at(i, j + 1)]);
            }
        }
        (v, t)
    }

    /// Convex pieces keep a flat mesh's distances, and their number does not follow the
    /// tessellation.
    #[test]
    fn mesh_pieces_match_the_mesh() {
        use parry3d_f64::query::distance;
        let probe = SharedShape::ball(0.05);
        let at = |x: f64, y: f64, z: f64| pm::Pose::translation(x, y, z);
        let mut counts = Vec::new();
        for n in [4, 64] {
            let (v, t) = square(n);
            let mut exact = CollisionWorld::default();
            exact.add_mesh("m".into(), &v, &t).unwrap();
            let mut pieces = CollisionWorld::default();
            counts.push(pieces.add_mesh_pieces("m".into(), &v, &t, 0.1).unwrap());
            for (x, y, z) in [(0.0, 0.0, 0.2), (0.13, -0.31, 0.08), (0.45, 0.45, 0.3)] {
                let d = |w: &CollisionWorld| {
                    let o = &w.obstacles[0];
                    distance(&at(x, y, z), probe.as_ref(), &o.pose, o.shape.as_ref())
                        .unwrap()
                        .distance
                };
                assert!((d(&exact) - d(&pieces)).abs() < 1e-6, "n {n} at ({x}, {y}, {z})");
            }
        }
        // 8192 triangles over 1 m^2 become at most the 100 cells of 0.1 m that cover it.
        assert!(counts[1] <= 100, "{counts:?}");
    }

    #[test]
    fn bad_meshes_and_barriers_are_named() {
        let mut w = CollisionWorld::default();
        let v = [
            Point3::origin(),
            Point3::new(1.0, 0.0, 0.0),
            Point3::new(0.0, 1.0, 0.0),
        ];
        assert!(matches!(
            w.add_mesh("m".into(), &v, &[]),
            Err(WorldError::BadMesh { .. })
        ));
        let e = w.add_mesh("m".into(), &v, &[[0, 1, 3]]).unwrap_err();
        assert!(e.to_string().contains("triangle 0"), "{e}");
        let nan = [Point3::new(f64::NAN, 0.0, 0.0), v[1], v[2]];
        assert!(w.add_mesh("m".into(), &nan, &[[0, 1, 2]]).is_err());
        w.add_mesh("m".into(), &v, &[[0, 1, 2]]).unwrap();
        assert_eq!(w.triangles(), 1);
        let b = Barrier {
            name: "back".into(),
            center: [0.0; 3],
            size: [0.0, 1.0, 1.0],
            yaw_deg: 0.0,
        };
        assert!(w.add_barriers(&[b]).unwrap_err().to_string().contains("back"));
    }
}
