//! Collision geometry: URDF primitives kept as primitives, OBJ/STL meshes turned into convex hulls.

use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use parry3d_f64::math as pm;
use parry3d_f64::shape::SharedShape;

use crate::Pose;
use crate::error::ModelError;
use crate::model::LoadOptions;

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
            Geometry::ConvexHull { points, mesh } => format!("hull({},{})", mesh.display(), points.len()),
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
                let r = points.iter().map(|p| p.coords.norm()).fold(0.0, f64::max);
                (SharedShape::convex_hull(&pts)?, r)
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

/// Where a mesh URI points, trying `package://` search folders in order.
pub fn resolve_mesh_path(
    uri: &str,
    urdf_path: &Path,
    options: &LoadOptions,
) -> Result<PathBuf, Vec<PathBuf>> {
    let urdf_dir = urdf_path.parent().map(Path::to_path_buf).unwrap_or_default();
    let mut tried = Vec::new();
    if let Some(rest) = uri.strip_prefix("package://") {
        let (package, inner) = rest.split_once('/').unwrap_or((rest, ""));
        let mut roots = vec![urdf_dir.clone()];
        if let Some(p) = urdf_dir.parent() {
            roots.push(p.to_path_buf());
        }
        roots.extend(options.package_paths.iter().cloned());
        for root in roots {
            // `root` may hold the package folder, or be the package folder itself.
            let mut candidates = vec![root.join(package).join(inner)];
            if root.file_name().is_some_and(|n| n == package) {
                candidates.push(root.join(inner));
            }
            for c in candidates {
                if c.is_file() {
                    return Ok(c);
                }
                tried.push(c);
            }
        }
        return Err(tried);
    }
    let plain = uri.strip_prefix("file://").unwrap_or(uri);
    let p = Path::new(plain);
    let p = if p.is_absolute() {
        p.to_path_buf()
    } else {
        urdf_dir.join(p)
    };
    if p.is_file() { Ok(p) } else { Err(vec![p]) }
}

/// Reads the vertices of an OBJ or STL file.
pub fn read_mesh_vertices(path: &Path) -> Result<Vec<Point3<f64>>, String> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
        .unwrap_or_default();
    match ext.as_str() {
        "obj" => {
            let opts = tobj::LoadOptions {
                triangulate: false,
                single_index: false,
                ..Default::default()
            };
            let file = std::fs::File::open(path).map_err(|e| format!("cannot open: {e}"))?;
            let mut reader = std::io::BufReader::new(file);
            // Materials are irrelevant to collision: ignore .mtl files, present or not.
            let (models, _) = tobj::load_obj_buf(&mut reader, &opts, |_| Ok(Default::default()))
                .map_err(|e| format!("not a readable OBJ file: {e}"))?;
            Ok(models
                .iter()
                .flat_map(|m| m.mesh.positions.chunks_exact(3))
                .map(|c| Point3::new(c[0] as f64, c[1] as f64, c[2] as f64))
                .collect())
        }
        "stl" => {
            let mut file = std::fs::File::open(path).map_err(|e| format!("cannot open: {e}"))?;
            let mesh = stl_io::read_stl(&mut file).map_err(|e| format!("not a readable STL file: {e}"))?;
            Ok(mesh
                .vertices
                .iter()
                .map(|v| Point3::new(v.0[0] as f64, v.0[1] as f64, v.0[2] as f64))
                .collect())
        }
        other => Err(format!(
            "unsupported mesh format '.{other}'; accepted: .obj, .stl (a .dae next to it can be converted)"
        )),
    }
}

/// Whether points span three dimensions (by more than a micrometre in every direction).
fn spans_volume(points: &[Point3<f64>]) -> bool {
    const MIN_THICKNESS_M: f64 = 1e-6;
    let n = points.len() as f64;
    let mean = points.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / n;
    let cov = points.iter().fold(nalgebra::Matrix3::zeros(), |a, p| {
        let d = p.coords - mean;
        a + d * d.transpose()
    }) / n;
    cov.symmetric_eigenvalues().min() > MIN_THICKNESS_M * MIN_THICKNESS_M
}

/// Converts one URDF `<collision>` element of link `link` into a collision shape.
///
/// Returns `Ok(None)` for a zero-size primitive (some URDFs use them as placeholders).
pub(crate) fn load_collision(
    c: &urdf_rs::Collision,
    link: &str,
    urdf_path: &Path,
    options: &LoadOptions,
) -> Result<Option<CollisionShape>, ModelError> {
    let element = format!("link '{link}' <collision>");
    let bad = |message: String| ModelError::Value {
        path: urdf_path.to_path_buf(),
        element: element.clone(),
        message,
    };
    let origin = crate::model::pose_from_urdf(&c.origin);
    if !origin.translation.vector.iter().all(|v| v.is_finite())
        || !origin.rotation.matrix().iter().all(|v| v.is_finite())
    {
        return Err(bad("<origin> must hold finite numbers".into()));
    }
    let positive = |v: f64| v.is_finite() && v >= 0.0;
    let geometry = match &c.geometry {
        urdf_rs::Geometry::Sphere { radius } => {
            if !positive(*radius) {
                return Err(bad(format!("sphere radius {radius} must be finite and >= 0")));
            }
            if *radius == 0.0 {
                return Ok(None);
            }
            Geometry::Sphere { radius: *radius }
        }
        urdf_rs::Geometry::Box { size } => {
            let s = Vector3::from(size.0);
            if !s.iter().all(|v| positive(*v)) {
                return Err(bad(format!("box size {:?} must be finite and >= 0", size.0)));
            }
            if s.min() == 0.0 {
                return Ok(None);
            }
            Geometry::Box {
                half_extents: s / 2.0,
            }
        }
        urdf_rs::Geometry::Capsule { radius, length } | urdf_rs::Geometry::Cylinder { radius, length } => {
            if !positive(*radius) || !positive(*length) {
                return Err(bad(format!(
                    "radius {radius} and length {length} must be finite and >= 0"
                )));
            }
            if *radius == 0.0 {
                return Ok(None);
            }
            if matches!(c.geometry, urdf_rs::Geometry::Capsule { .. }) {
                Geometry::Capsule {
                    radius: *radius,
                    half_length: length / 2.0,
                }
            } else {
                if *length == 0.0 {
                    return Ok(None);
                }
                Geometry::Cylinder {
                    radius: *radius,
                    half_length: length / 2.0,
                }
            }
        }
        urdf_rs::Geometry::Mesh { filename, scale } => {
            let mesh_err = |message: String| ModelError::Mesh {
                path: urdf_path.to_path_buf(),
                link: link.to_string(),
                mesh: filename.clone(),
                message,
            };
            let file = resolve_mesh_path(filename, urdf_path, options).map_err(|tried| {
                mesh_err(format!(
                    "file not found; tried: {}",
                    tried
                        .iter()
                        .map(|p| p.display().to_string())
                        .collect::<Vec<_>>()
                        .join(", ")
                ))
            })?;
            let scale = Vector3::from(scale.as_ref().map(|s| s.0).unwrap_or([1.0, 1.0, 1.0]));
            if !scale.iter().all(|v| v.is_finite() && *v != 0.0) {
                return Err(mesh_err(format!(
                    "scale {:?} must be finite and non-zero",
                    scale.as_slice()
                )));
            }
            let points: Vec<Point3<f64>> = read_mesh_vertices(&file)
                .map_err(|m| mesh_err(format!("{}: {m}", file.display())))?
                .into_iter()
                .map(|p| Point3::from(p.coords.component_mul(&scale)))
                .collect();
            if points.is_empty() {
                return Err(mesh_err(format!("{}: the mesh has no vertices", file.display())));
            }
            if !points.iter().all(|p| p.coords.iter().all(|v| v.is_finite())) {
                return Err(mesh_err(format!(
                    "{}: the mesh has non-finite vertices",
                    file.display()
                )));
            }
            if !spans_volume(&points) {
                return Err(mesh_err(format!(
                    "{}: the vertices are degenerate (flat, a line or a single point): no convex hull; \
                     give the collision geometry a thickness",
                    file.display()
                )));
            }
            let geometry = Geometry::ConvexHull {
                points,
                mesh: file.clone(),
            };
            return CollisionShape::new(origin, geometry).map(Some).ok_or_else(|| {
                mesh_err(format!(
                    "{}: the vertices are degenerate (flat or a single point): no convex hull",
                    file.display()
                ))
            });
        }
    };
    Ok(CollisionShape::new(origin, geometry))
}
