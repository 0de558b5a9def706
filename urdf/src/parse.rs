//! Reading URDF files: the kinematic tree (links parents-first, joints, limits, mimic joints)
//! and each link's collision geometry, with mesh files (OBJ, STL) found from `package://`, relative
//! or absolute URIs. Every error names the file and the element.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use nalgebra::{Point3, Rotation3, Translation3, Unit, Vector3};

use crate::Pose;
use crate::error::ModelError;
use crate::geometry::{CollisionShape, Geometry};
use crate::model::{Joint, JointKind, Limits, Link, Mimic, RobotModel};

/// Options for loading a URDF.
#[derive(Debug, Clone, Default)]
pub struct LoadOptions {
    /// Extra folders searched for `package://NAME/...` mesh URIs, after the URDF's own folder and
    /// its parent. Default: empty.
    pub package_paths: Vec<PathBuf>,
}

/// A URDF `<origin>` (xyz, roll-pitch-yaw) as a pose.
pub(crate) fn pose_from_urdf(origin: &urdf_rs::Pose) -> Pose {
    let [x, y, z] = origin.xyz.0;
    let [r, p, yw] = origin.rpy.0;
    Pose::from_parts(Translation3::new(x, y, z), Rotation3::from_euler_angles(r, p, yw))
}

fn all_finite(values: &[f64]) -> bool {
    values.iter().all(|v| v.is_finite())
}

impl RobotModel {
    /// Loads a URDF file, resolving its collision meshes relative to the file.
    pub fn from_urdf_file(path: &Path, options: &LoadOptions) -> Result<Self, ModelError> {
        let text = homearm_settings::input::read_text(path, homearm_settings::InputKind::Urdf)?;
        Self::from_urdf_str(&text, path, options)
    }

    /// Builds a model from URDF text; `path` names the file in errors and anchors relative meshes.
    pub fn from_urdf_str(text: &str, path: &Path, options: &LoadOptions) -> Result<Self, ModelError> {
        let robot = urdf_rs::read_from_string(text).map_err(|e| ModelError::Parse {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        model_from_urdf(&robot, path, options)
    }
}

/// The errors of one URDF file.
struct Errors<'a> {
    path: &'a Path,
}

impl Errors<'_> {
    fn structure(&self, element: String, message: String) -> ModelError {
        ModelError::Structure {
            path: self.path.to_path_buf(),
            element,
            message,
        }
    }

    fn value(&self, element: String, message: String) -> ModelError {
        ModelError::Value {
            path: self.path.to_path_buf(),
            element,
            message,
        }
    }
}

/// The model of a parsed URDF: links in a parents-first order, joints in the order of their
/// child links, mimic joints resolved to free leaders, variables numbered.
pub(crate) fn model_from_urdf(
    robot: &urdf_rs::Robot,
    path: &Path,
    options: &LoadOptions,
) -> Result<RobotModel, ModelError> {
    let err = Errors { path };
    let tree = tree_order(robot, &err)?;
    let new_link_index: HashMap<usize, usize> = tree.links.iter().enumerate().map(|(n, &o)| (o, n)).collect();
    let mut links = tree
        .links
        .iter()
        .map(|&o| parse_link(&robot.links[o], path, options, &err))
        .collect::<Result<Vec<_>, _>>()?;
    let mut joints = Vec::with_capacity(tree.joints.len());
    for &ji in &tree.joints {
        let j = &robot.joints[ji];
        let parent = new_link_index[&tree.link_index[&j.parent.link]];
        let child = new_link_index[&tree.link_index[&j.child.link]];
        joints.push(parse_joint(j, parent, child, &err)?);
    }
    let joint_by_name: HashMap<String, usize> = joints
        .iter()
        .enumerate()
        .map(|(i, j)| (j.name.clone(), i))
        .collect();
    resolve_mimics(robot, &tree.joints, &joint_by_name, &mut joints, &err)?;
    let mut variables = Vec::new();
    for (i, j) in joints.iter_mut().enumerate() {
        if j.is_movable() && j.mimic.is_none() {
            j.variable = Some(variables.len());
            variables.push(i);
        }
    }
    for (i, j) in joints.iter().enumerate() {
        links[j.child].parent_joint = Some(i);
        links[j.parent].child_joints.push(i);
    }
    let link_by_name = links
        .iter()
        .enumerate()
        .map(|(i, l)| (l.name.clone(), i))
        .collect();
    Ok(RobotModel {
        name: robot.name.clone(),
        source: path.to_path_buf(),
        links,
        joints,
        variables,
        link_by_name,
        joint_by_name,
    })
}

/// The tree's order: each URDF link's index by name, the URDF links parents-first (depth-first
/// from the root, so each branch has contiguous variables) and the URDF joints in the order of
/// their child links.
struct TreeOrder {
    link_index: HashMap<String, usize>,
    links: Vec<usize>,
    joints: Vec<usize>,
}

fn tree_order(robot: &urdf_rs::Robot, err: &Errors) -> Result<TreeOrder, ModelError> {
    if robot.links.is_empty() {
        return Err(err.structure("robot".into(), "has no <link> elements".into()));
    }
    let mut link_index = HashMap::new();
    for (i, l) in robot.links.iter().enumerate() {
        if link_index.insert(l.name.clone(), i).is_some() {
            return Err(err.structure(format!("link '{}'", l.name), "is defined twice".into()));
        }
    }
    let parent_of = parent_joints(robot, &link_index, err)?;
    let root = single_root(robot, &parent_of, err)?;
    let mut children: Vec<Vec<usize>> = vec![Vec::new(); robot.links.len()];
    for (ji, j) in robot.joints.iter().enumerate() {
        children[link_index[&j.parent.link]].push(ji);
    }
    let mut links = Vec::new();
    let mut joints = Vec::new();
    let mut stack: Vec<(usize, Option<usize>)> = vec![(root, None)];
    while let Some((l, via)) = stack.pop() {
        links.push(l);
        if let Some(ji) = via {
            joints.push(ji);
        }
        for &ji in children[l].iter().rev() {
            stack.push((link_index[&robot.joints[ji].child.link], Some(ji)));
        }
    }
    if links.len() != robot.links.len() {
        let cyc = (0..robot.links.len())
            .find(|i| !links.contains(i))
            .map(|i| robot.links[i].name.clone())
            .unwrap_or_default();
        return Err(err.structure(
            format!("link '{cyc}'"),
            "is part of a kinematic cycle (not reachable from the root link)".into(),
        ));
    }
    Ok(TreeOrder {
        link_index,
        links,
        joints,
    })
}

/// Each URDF link's parent joint, checking that joints are unique, connect known links and give
/// each link one parent at most.
fn parent_joints(
    robot: &urdf_rs::Robot,
    link_index: &HashMap<String, usize>,
    err: &Errors,
) -> Result<Vec<Option<usize>>, ModelError> {
    let mut parent_of: Vec<Option<usize>> = vec![None; robot.links.len()];
    let mut seen_joints = HashMap::new();
    for (ji, j) in robot.joints.iter().enumerate() {
        let element = || format!("joint '{}'", j.name);
        if seen_joints.insert(j.name.clone(), ji).is_some() {
            return Err(err.structure(element(), "is defined twice".into()));
        }
        let known = |name: &str, role: &str| {
            link_index.get(name).copied().ok_or_else(|| {
                err.structure(
                    element(),
                    format!("{role} link '{name}' is not a <link> of this robot"),
                )
            })
        };
        let p = known(&j.parent.link, "parent")?;
        let c = known(&j.child.link, "child")?;
        if p == c {
            return Err(err.structure(element(), format!("connects link '{}' to itself", j.parent.link)));
        }
        if let Some(prev) = parent_of[c] {
            return Err(err.structure(
                element(),
                format!(
                    "link '{}' already has parent joint '{}': a link may have one parent only",
                    j.child.link, robot.joints[prev].name
                ),
            ));
        }
        parent_of[c] = Some(ji);
    }
    Ok(parent_of)
}

/// The one link without a parent joint.
fn single_root(
    robot: &urdf_rs::Robot,
    parent_of: &[Option<usize>],
    err: &Errors,
) -> Result<usize, ModelError> {
    let roots: Vec<usize> = (0..robot.links.len())
        .filter(|&i| parent_of[i].is_none())
        .collect();
    match roots.as_slice() {
        [root] => Ok(*root),
        [] => Err(err.structure(
            "robot".into(),
            "every link has a parent joint, so the joints form a kinematic cycle".into(),
        )),
        _ => {
            let names: Vec<&str> = roots.iter().map(|&i| robot.links[i].name.as_str()).collect();
            Err(err.structure(
                "robot".into(),
                format!(
                    "has several root links ({}); a URDF must form one tree",
                    names.join(", ")
                ),
            ))
        }
    }
}

/// One link: its collision shapes and inertial data (tree links filled in later).
fn parse_link(
    l: &urdf_rs::Link,
    path: &Path,
    options: &LoadOptions,
    err: &Errors,
) -> Result<Link, ModelError> {
    let mut collision = Vec::new();
    for c in &l.collision {
        if let Some(shape) = load_collision(c, &l.name, path, options)? {
            collision.push(shape);
        }
    }
    let com = Vector3::from(l.inertial.origin.xyz.0);
    let mass = l.inertial.mass.value;
    if !mass.is_finite() || mass < 0.0 || !all_finite(com.as_slice()) {
        return Err(err.value(
            format!("link '{}' <inertial>", l.name),
            "mass must be a finite number >= 0 and the origin finite".into(),
        ));
    }
    Ok(Link {
        name: l.name.clone(),
        parent_joint: None,
        child_joints: Vec::new(),
        collision,
        mass,
        com,
    })
}

/// One joint between the model's links `parent` and `child` (mimic and variable filled in later).
fn parse_joint(j: &urdf_rs::Joint, parent: usize, child: usize, err: &Errors) -> Result<Joint, ModelError> {
    let element = format!("joint '{}'", j.name);
    let kind = match j.joint_type {
        urdf_rs::JointType::Revolute => JointKind::Revolute,
        urdf_rs::JointType::Continuous => JointKind::Continuous,
        urdf_rs::JointType::Prismatic => JointKind::Prismatic,
        urdf_rs::JointType::Fixed => JointKind::Fixed,
        ref other => {
            return Err(err.value(
                element,
                format!("type {other:?} is not supported; accepted: revolute, continuous, prismatic, fixed"),
            ));
        }
    };
    if !all_finite(&j.origin.xyz.0) || !all_finite(&j.origin.rpy.0) {
        return Err(err.value(element, "<origin> must hold finite numbers".into()));
    }
    let axis_v = Vector3::from(j.axis.xyz.0);
    let axis = if kind == JointKind::Fixed {
        Vector3::z_axis()
    } else {
        if !all_finite(axis_v.as_slice()) || axis_v.norm() < 1e-9 {
            return Err(err.value(element, "<axis xyz> must be a finite, non-zero vector".into()));
        }
        Unit::new_normalize(axis_v)
    };
    let lim = &j.limit;
    let limits = match kind {
        JointKind::Continuous => Limits {
            lower: f64::NEG_INFINITY,
            upper: f64::INFINITY,
            velocity: lim.velocity,
            effort: lim.effort,
        },
        JointKind::Fixed => Limits {
            lower: 0.0,
            upper: 0.0,
            velocity: 0.0,
            effort: 0.0,
        },
        _ => {
            if !all_finite(&[lim.lower, lim.upper, lim.velocity, lim.effort]) || lim.lower > lim.upper {
                return Err(err.value(
                    element,
                    format!(
                        "<limit> needs finite lower <= upper (got {} .. {}) and finite velocity, effort",
                        lim.lower, lim.upper
                    ),
                ));
            }
            Limits {
                lower: lim.lower,
                upper: lim.upper,
                velocity: lim.velocity,
                effort: lim.effort,
            }
        }
    };
    Ok(Joint {
        name: j.name.clone(),
        kind,
        parent,
        child,
        parent_from_joint: pose_from_urdf(&j.origin),
        axis,
        limits,
        mimic: None,
        variable: None,
    })
}

/// Mimic joints: each resolved to a leader that is itself free, detecting cycles.
fn resolve_mimics(
    robot: &urdf_rs::Robot,
    joint_order: &[usize],
    joint_by_name: &HashMap<String, usize>,
    joints: &mut [Joint],
    err: &Errors,
) -> Result<(), ModelError> {
    let mut direct: Vec<Option<(usize, f64, f64)>> = vec![None; joints.len()];
    for (me, &ji) in joint_order.iter().enumerate() {
        let j = &robot.joints[ji];
        let Some(m) = &j.mimic else { continue };
        let element = || format!("joint '{}' <mimic>", j.name);
        let leader = *joint_by_name.get(&m.joint).ok_or_else(|| {
            err.structure(
                element(),
                format!("follows joint '{}', which is not a joint of this robot", m.joint),
            )
        })?;
        let multiplier = m.multiplier.unwrap_or(1.0);
        let offset = m.offset.unwrap_or(0.0);
        if !multiplier.is_finite() || !offset.is_finite() {
            return Err(err.value(element(), "multiplier and offset must be finite".into()));
        }
        if !joints[leader].is_movable() {
            return Err(err.structure(element(), format!("follows joint '{}', which is fixed", m.joint)));
        }
        direct[me] = Some((leader, multiplier, offset));
    }
    for i in 0..joints.len() {
        let Some((mut leader, mut mult, mut off)) = direct[i].filter(|_| joints[i].is_movable()) else {
            continue;
        };
        let mut steps = 0;
        while let Some((l2, m2, o2)) = direct[leader] {
            leader = l2;
            off += mult * o2;
            mult *= m2;
            steps += 1;
            if steps > joints.len() {
                return Err(err.structure(
                    format!("joint '{}' <mimic>", joints[i].name),
                    "mimic joints follow each other in a cycle".into(),
                ));
            }
        }
        joints[i].mimic = Some(Mimic {
            leader,
            multiplier: mult,
            offset: off,
        });
    }
    Ok(())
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
            let mut reader = std::io::Cursor::new(read_mesh_file(path)?);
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
            let mut file = std::io::Cursor::new(read_mesh_file(path)?);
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

/// A mesh file's bytes (a regular file within the mesh size limit).
fn read_mesh_file(path: &Path) -> Result<Vec<u8>, String> {
    homearm_settings::input::read_bytes(path, homearm_settings::InputKind::Mesh).map_err(|e| e.reason())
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
    let origin = pose_from_urdf(&c.origin);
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
