//! Scenes (`config/scenes/*.toml`): tables, counters, shelves, walls and the objects on them, and
//! the robot's base pose. Parsing with validation (every error names the file and the field),
//! random cluttered tabletop scenes reproducible from a seed, and the geometry in the robot's base
//! frame for the simulator, the collision world and grasping.
//!
//! Units: metres; angles in degrees where a field says `_deg`. The scene's own frame ("world") has
//! z up; an object's `position` is the centre of its bottom face.

pub mod perceived;
mod resolve;
pub mod show;

use std::path::Path;

use nalgebra::{Isometry3, Point2, Translation3, UnitQuaternion, Vector2, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// A scene that failed to load or validate: the file, the field, what was wrong and what is accepted.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{file}: {field}: {message}")]
pub struct SceneError {
    pub file: String,
    pub field: String,
    pub message: String,
}

/// The robot's base in the scene frame: a position on the floor and a heading.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BasePose {
    pub position: [f64; 3],
    #[serde(default)]
    pub yaw_deg: f64,
}

impl Default for BasePose {
    fn default() -> Self {
        Self {
            position: [0.0; 3],
            yaw_deg: 0.0,
        }
    }
}

/// What a surface is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SurfaceKind {
    /// A top slab on four legs.
    Table,
    /// A solid block from the floor to its top.
    Counter,
    /// Two side panels with boards at `levels` (the top board at `height`).
    Shelf,
    /// A thin vertical slab from the floor to `height`; objects cannot stand on it.
    Wall,
    /// An open-topped box on the floor (or on the table or counter named by `on`): a bottom and
    /// four walls `thickness` thick, its rim `height` above what it stands on; objects stand on
    /// its bottom, inside the walls.
    Bin,
}

/// A supporting surface or an obstacle, axis-aligned in its own yawed frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Surface {
    pub name: String,
    pub kind: SurfaceKind,
    /// Centre of the footprint, scene frame `[x, y]`.
    pub center: [f64; 2],
    /// Footprint `[x, y]` extent (a wall: `[thickness, length]`).
    pub size: [f64; 2],
    /// Height of the top surface above the floor (a wall: its height).
    pub height: f64,
    /// Thickness of the top slab or boards. Default 0.04.
    #[serde(default = "default_thickness")]
    pub thickness: f64,
    #[serde(default)]
    pub yaw_deg: f64,
    /// Heights of the lower boards of a shelf (the top board is at `height`).
    #[serde(default)]
    pub levels: Vec<f64>,
    /// A bin only: the table or counter it stands on (default: the floor).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub on: Option<String>,
}

fn default_thickness() -> f64 {
    0.04
}

/// The primitive of an object.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ObjectKind {
    Cylinder,
    Box,
}

/// An object standing on a surface.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Object {
    pub id: u32,
    pub label: String,
    pub kind: ObjectKind,
    /// Bottom centre, scene frame: `[x, y]` (standing on `surface`) or `[x, y, z]`.
    pub position: Vec<f64>,
    /// The surface it stands on (default: the one under it).
    #[serde(default)]
    pub surface: Option<String>,
    /// For a shelf: which board (0 = lowest level listed, `levels.len()` = the top).
    #[serde(default)]
    pub level: Option<usize>,
    /// Cylinder radius.
    #[serde(default)]
    pub radius: Option<f64>,
    /// Cylinder height, or box height.
    #[serde(default)]
    pub height: Option<f64>,
    /// Box footprint `[x, y]`.
    #[serde(default)]
    pub size: Option<[f64; 2]>,
    #[serde(default)]
    pub yaw_deg: f64,
}

/// A scene file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneFile {
    pub name: String,
    #[serde(default)]
    pub base_pose: BasePose,
    #[serde(default, rename = "surface")]
    pub surfaces: Vec<Surface>,
    #[serde(default, rename = "object")]
    pub objects: Vec<Object>,
}

/// An oriented box in the robot's base frame: a pose of its centre and half extents.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoxShape {
    pub base_from_box: Isometry3<f64>,
    pub half_extents: Vector3<f64>,
}

/// An object resolved into the robot's base frame.
#[derive(Debug, Clone, PartialEq)]
pub struct PlacedObject {
    pub id: u32,
    pub label: String,
    pub kind: ObjectKind,
    /// Pose of the object's centre (not its bottom), base frame; z along the object's axis.
    pub base_from_object: Isometry3<f64>,
    /// Cylinder: `[radius, height, 0]`; box: `[x, y, z]` full sizes.
    pub dimensions: [f64; 3],
    /// The surface it stands on.
    pub surface: String,
    /// Height of that surface's top, base frame z.
    pub support_z: f64,
}

/// A validated scene with its geometry in the robot's base frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Scene {
    pub file: SceneFile,
    /// The robot base in the scene frame.
    pub world_from_base: Isometry3<f64>,
    /// Static geometry (slabs, legs, panels, walls) as boxes, base frame, with the surface name.
    pub boxes: Vec<(String, BoxShape)>,
    pub objects: Vec<PlacedObject>,
    /// Regions of surfaces the camera did not see, as columns assumed occupied (named by their
    /// surface; empty for a scene file, see [`perceived::unseen_columns`]).
    pub unseen: Vec<(String, BoxShape)>,
}

/// Plausible ranges, so that millimetres or centimetres given by mistake are caught.
const OBJECT_RADIUS_M: (f64, f64) = (0.005, 0.3);
const OBJECT_SIZE_M: (f64, f64) = (0.01, 1.0);
const SURFACE_SIZE_M: (f64, f64) = (0.02, 6.0);
const SURFACE_HEIGHT_M: (f64, f64) = (0.05, 3.0);
/// An object's bottom must be within this of its surface's top.
const SUPPORT_TOL_M: f64 = 1e-3;
/// Radius of the robot's base footprint (`urdf/robots/homearm.urdf`'s base cylinder).
pub const ROBOT_BASE_RADIUS_M: f64 = 0.25;

fn yaw(deg: f64) -> UnitQuaternion<f64> {
    UnitQuaternion::from_axis_angle(&Vector3::z_axis(), deg.to_radians())
}

/// The top of a table or counter, where things are set down; base frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Top {
    /// The surface's name in its scene.
    pub name: String,
    /// The top's centre, at its height.
    pub position: [f64; 3],
    /// The turn of its sides (x along `size[0]`) about the vertical, rad.
    pub yaw_rad: f64,
    /// Its extents along its x and y, metres.
    pub size: [f64; 2],
}

impl Top {
    /// The top's frame: its centre at its height, x and y along its sides.
    pub fn base_from_top(&self) -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::from(Vector3::from(self.position)),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), self.yaw_rad),
        )
    }
}

/// A bin of a scene, base frame: its inner bottom (where things land, inside the walls) and the
/// height of its rim.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Bin {
    /// The inner bottom: its centre at the bottom's top face, its extents inside the walls.
    pub floor: Top,
    /// The rim's height, base frame z.
    pub rim_z: f64,
}

impl Scene {
    /// Its bins, in the base frame.
    pub fn bins(&self) -> Vec<Bin> {
        let base_from_world = self.world_from_base.inverse();
        self.file
            .surfaces
            .iter()
            .filter(|s| s.kind == SurfaceKind::Bin)
            .map(|s| {
                let z0 = resolve::standing_height(s, &self.file);
                let t = base_from_world
                    * s.world_from_surface()
                    * Isometry3::translation(0.0, 0.0, z0 + s.thickness);
                let rim =
                    base_from_world * s.world_from_surface() * nalgebra::Point3::new(0.0, 0.0, z0 + s.height);
                Bin {
                    floor: Top {
                        name: s.name.clone(),
                        position: t.translation.vector.into(),
                        yaw_rad: t.rotation.euler_angles().2,
                        size: [s.size[0] - 2.0 * s.thickness, s.size[1] - 2.0 * s.thickness],
                    },
                    rim_z: rim.z,
                }
            })
            .collect()
    }

    /// The tops of its tables and counters, in the base frame.
    pub fn tops(&self) -> Vec<Top> {
        let base_from_world = self.world_from_base.inverse();
        self.file
            .surfaces
            .iter()
            .filter(|s| matches!(s.kind, SurfaceKind::Table | SurfaceKind::Counter))
            .map(|s| {
                let t = base_from_world * s.world_from_surface() * Isometry3::translation(0.0, 0.0, s.height);
                Top {
                    name: s.name.clone(),
                    position: t.translation.vector.into(),
                    yaw_rad: t.rotation.euler_angles().2,
                    size: s.size,
                }
            })
            .collect()
    }
}

impl Surface {
    /// The surface's own frame in the scene frame: on the floor under its footprint's centre,
    /// yawed.
    fn world_from_surface(&self) -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::new(self.center[0], self.center[1], 0.0),
            yaw(self.yaw_deg),
        )
    }
}

/// A 2D footprint for overlap tests.
#[derive(Debug, Clone, Copy)]
enum Footprint {
    Circle {
        c: Point2<f64>,
        r: f64,
    },
    Rect {
        c: Point2<f64>,
        half: Vector2<f64>,
        yaw: f64,
    },
}

impl Footprint {
    fn rect_corners(c: Point2<f64>, half: Vector2<f64>, yaw: f64) -> [Point2<f64>; 4] {
        let (s, co) = yaw.sin_cos();
        let rot = |v: Vector2<f64>| Vector2::new(co * v.x - s * v.y, s * v.x + co * v.y);
        [(1.0, 1.0), (-1.0, 1.0), (-1.0, -1.0), (1.0, -1.0)]
            .map(|(a, b)| c + rot(Vector2::new(a * half.x, b * half.y)))
    }

    /// The point of the rectangle nearest to `p`.
    fn rect_nearest(c: Point2<f64>, half: Vector2<f64>, yaw: f64, p: Point2<f64>) -> Point2<f64> {
        let (s, co) = yaw.sin_cos();
        let d = p - c;
        let local = Vector2::new(co * d.x + s * d.y, -s * d.x + co * d.y);
        let cl = Vector2::new(local.x.clamp(-half.x, half.x), local.y.clamp(-half.y, half.y));
        c + Vector2::new(co * cl.x - s * cl.y, s * cl.x + co * cl.y)
    }

    /// Whether two footprints overlap by more than `clearance` (negative: must be apart by it).
    fn overlaps(&self, other: &Footprint, clearance: f64) -> bool {
        match (*self, *other) {
            (Footprint::Circle { c: a, r: ra }, Footprint::Circle { c: b, r: rb }) => {
                (a - b).norm() < ra + rb + clearance
            }
            (Footprint::Circle { c, r }, Footprint::Rect { c: rc, half, yaw })
            | (Footprint::Rect { c: rc, half, yaw }, Footprint::Circle { c, r }) => {
                (Self::rect_nearest(rc, half, yaw, c) - c).norm() < r + clearance
            }
            (
                Footprint::Rect {
                    c: a,
                    half: ha,
                    yaw: ya,
                },
                Footprint::Rect {
                    c: b,
                    half: hb,
                    yaw: yb,
                },
            ) => {
                // Separating axis test on the four edge normals, with the clearance as margin.
                let ca = Self::rect_corners(a, ha, ya);
                let cb = Self::rect_corners(b, hb, yb);
                for angle in [
                    ya,
                    ya + std::f64::consts::FRAC_PI_2,
                    yb,
                    yb + std::f64::consts::FRAC_PI_2,
                ] {
                    let n = Vector2::new(angle.cos(), angle.sin());
                    let pa = ca.iter().map(|p| p.coords.dot(&n));
                    let pb = cb.iter().map(|p| p.coords.dot(&n));
                    let (amin, amax) = pa.fold((f64::MAX, f64::MIN), |(lo, hi), v| (lo.min(v), hi.max(v)));
                    let (bmin, bmax) = pb.fold((f64::MAX, f64::MIN), |(lo, hi), v| (lo.min(v), hi.max(v)));
                    if amax + clearance <= bmin || bmax + clearance <= amin {
                        return false;
                    }
                }
                true
            }
        }
    }

    /// Whether the footprint lies within the rectangle (c, half, yaw), shrunk by `margin`.
    fn inside_rect(&self, c: Point2<f64>, half: Vector2<f64>, yaw: f64, margin: f64) -> bool {
        let (s, co) = yaw.sin_cos();
        let local = |p: Point2<f64>| {
            let d = p - c;
            Vector2::new(co * d.x + s * d.y, -s * d.x + co * d.y)
        };
        let within = |v: Vector2<f64>, r: f64| {
            v.x.abs() + r <= half.x - margin + 1e-9 && v.y.abs() + r <= half.y - margin + 1e-9
        };
        match *self {
            Footprint::Circle { c: p, r } => within(local(p), r),
            Footprint::Rect {
                c: rc,
                half: h,
                yaw: y,
            } => Self::rect_corners(rc, h, y)
                .iter()
                .all(|p| within(local(*p), 0.0)),
        }
    }
}

impl Scene {
    /// Reads and validates a scene file.
    pub fn load(path: &Path) -> Result<Self, SceneError> {
        let file = path.display().to_string();
        let text =
            homearm_settings::input::read_text(path, homearm_settings::InputKind::Scene).map_err(|e| {
                SceneError {
                    file: file.clone(),
                    field: "file".into(),
                    message: e.reason(),
                }
            })?;
        Self::parse(&text, &file)
    }

    /// Parses and validates scene TOML; `file` names the source in errors.
    pub fn parse(text: &str, file: &str) -> Result<Self, SceneError> {
        let parsed: SceneFile = toml::from_str(text).map_err(|e| SceneError {
            file: file.to_string(),
            field: "toml".into(),
            message: e.to_string().trim_end().replace('\n', " "),
        })?;
        Self::from_file(parsed, file)
    }

    /// Validates a parsed scene and resolves its geometry into the robot's base frame.
    pub fn from_file(f: SceneFile, file: &str) -> Result<Self, SceneError> {
        resolve::resolve(f, file)
    }

    /// An object by id.
    pub fn object(&self, id: u32) -> Option<&PlacedObject> {
        self.objects.iter().find(|o| o.id == id)
    }

    /// The scene as TOML.
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(&self.file).expect("scene files serialise")
    }
}

/// A kind of generated object: label, primitive, range of radius (or footprint x), range of height.
type Template = (&'static str, ObjectKind, (f64, f64), (f64, f64));

/// Labels of generated objects, with their kind and size ranges (radius or footprint, height).
const GENERATED: [Template; 7] = [
    ("bottle", ObjectKind::Cylinder, (0.030, 0.040), (0.20, 0.28)),
    ("can", ObjectKind::Cylinder, (0.032, 0.034), (0.11, 0.13)),
    ("cup", ObjectKind::Cylinder, (0.035, 0.045), (0.08, 0.11)),
    ("jar", ObjectKind::Cylinder, (0.040, 0.050), (0.10, 0.16)),
    ("glass", ObjectKind::Cylinder, (0.030, 0.037), (0.10, 0.14)),
    ("cereal_box", ObjectKind::Box, (0.06, 0.20), (0.15, 0.30)),
    ("tea_box", ObjectKind::Box, (0.06, 0.12), (0.05, 0.10)),
];

/// The labels [`generate`] gives its objects.
pub fn generated_labels() -> impl Iterator<Item = &'static str> {
    GENERATED.iter().map(|t| t.0)
}

/// Minimum gap between generated objects, so a hand fits between them.
pub const GENERATED_GAP_M: f64 = 0.03;

/// A random cluttered tabletop scene: a table in front of the robot with `objects` objects in the
/// region the arms reach, reproducible from `seed`.
pub fn generate(seed: u64, objects: usize) -> Result<Scene, SceneError> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let table_x = rng.random_range(0.72..0.80);
    let table = Surface {
        name: "table".into(),
        kind: SurfaceKind::Table,
        center: [table_x, 0.0],
        size: [0.8, 1.4],
        height: rng.random_range(0.72..0.76),
        thickness: 0.04,
        yaw_deg: 0.0,
        levels: Vec::new(),
        on: None,
    };
    let front = table_x - 0.4;
    let mut placed: Vec<Object> = Vec::new();
    let mut fps: Vec<Footprint> = Vec::new();
    let mut attempts = 0;
    while placed.len() < objects {
        attempts += 1;
        if attempts > 20_000 {
            return Err(SceneError {
                file: format!("generated (seed {seed})"),
                field: "objects".into(),
                message: format!(
                    "could place only {} of {objects} objects without overlap",
                    placed.len()
                ),
            });
        }
        let (label, kind, wr, hr) = GENERATED[rng.random_range(0..GENERATED.len())];
        let x = rng.random_range(front + 0.08..front + 0.45);
        let y = rng.random_range(-0.50..0.40);
        let h = rng.random_range(hr.0..hr.1);
        let (fp, o) = match kind {
            ObjectKind::Cylinder => {
                let r = rng.random_range(wr.0..wr.1);
                (
                    Footprint::Circle {
                        c: Point2::new(x, y),
                        r,
                    },
                    Object {
                        id: 0,
                        label: label.into(),
                        kind,
                        position: vec![x, y],
                        surface: Some("table".into()),
                        level: None,
                        radius: Some(r),
                        height: Some(h),
                        size: None,
                        yaw_deg: 0.0,
                    },
                )
            }
            ObjectKind::Box => {
                let sx = rng.random_range(wr.0..wr.1);
                let sy = rng.random_range(0.05..0.08_f64.max(sx * 0.5));
                let yaw_deg = rng.random_range(-45.0..45.0);
                (
                    Footprint::Rect {
                        c: Point2::new(x, y),
                        half: Vector2::new(sx / 2.0, sy / 2.0),
                        yaw: f64::to_radians(yaw_deg),
                    },
                    Object {
                        id: 0,
                        label: label.into(),
                        kind,
                        position: vec![x, y],
                        surface: Some("table".into()),
                        level: None,
                        radius: None,
                        height: Some(h),
                        size: Some([sx, sy]),
                        yaw_deg,
                    },
                )
            }
        };
        if !fp.inside_rect(Point2::new(table_x, 0.0), Vector2::new(0.4, 0.7), 0.0, 0.02)
            || fps.iter().any(|f| f.overlaps(&fp, GENERATED_GAP_M))
        {
            continue;
        }
        let mut o = o;
        o.id = placed.len() as u32 + 1;
        fps.push(fp);
        placed.push(o);
    }
    let file = SceneFile {
        name: format!("generated_seed{seed}_objects{objects}"),
        base_pose: BasePose::default(),
        surfaces: vec![table],
        objects: placed,
    };
    Scene::from_file(file, &format!("generated (seed {seed})"))
}

/// The bin [`with_bin`] adds: beside the robot's right, in front of its base and clear of it,
/// below and before the table's near edge (where the right hand reaches down into it and the
/// camera, looking at the table, does not take it for an object); scene frame of a robot at the
/// origin facing +x.
pub const GENERATED_BIN: ([f64; 2], [f64; 2], f64) = ([0.18, -0.55], [0.26, 0.30], 0.60);

/// `scene` with a bin named `bin` ([`GENERATED_BIN`]: centre, footprint, rim height) on the
/// floor, in the base's frame wherever the base stands.
pub fn with_bin(scene: Scene) -> Result<Scene, SceneError> {
    let mut file = scene.file;
    let (c, size, height) = GENERATED_BIN;
    let w = Isometry3::from_parts(
        Translation3::from(Vector3::from(file.base_pose.position)),
        yaw(file.base_pose.yaw_deg),
    ) * nalgebra::Point3::new(c[0], c[1], 0.0);
    file.surfaces.push(Surface {
        name: "bin".into(),
        kind: SurfaceKind::Bin,
        center: [w.x, w.y],
        size,
        height,
        thickness: 0.01,
        yaw_deg: file.base_pose.yaw_deg,
        levels: Vec::new(),
        on: None,
    });
    let name = file.name.clone();
    Scene::from_file(file, &name)
}
