//! The `homearm scene show` report: a scene's objects, surfaces and base pose in the robot's
//! base frame.

use std::fmt;

use nalgebra::Isometry3;
use serde::Serialize;

use crate::{ObjectKind, Scene, SurfaceKind};

/// A scene as `scene show` reports it (`--json`: this, serialised; text: one line per object).
#[derive(Debug, Clone, Serialize)]
pub struct SceneShow {
    pub name: String,
    /// Always "robot base".
    pub frame: &'static str,
    pub objects: Vec<ShownObject>,
    pub surfaces: Vec<ShownSurface>,
    pub base_pose: ShownBasePose,
}

#[derive(Debug, Clone, Serialize)]
pub struct ShownObject {
    pub id: u32,
    pub label: String,
    pub kind: ObjectKind,
    /// The object's centre.
    pub position: [f64; 3],
    pub quaternion_xyzw: [f64; 4],
    /// Cylinder: `[radius, height, 0]`; box: `[x, y, z]` full sizes.
    pub dimensions: [f64; 3],
    pub surface: String,
}

#[derive(Debug, Clone, Serialize)]
pub struct ShownSurface {
    pub name: String,
    pub kind: SurfaceKind,
    pub height: f64,
    /// The boxes the surface is built of.
    pub boxes: Vec<ShownBox>,
}

#[derive(Debug, Clone, Serialize)]
pub struct ShownBox {
    pub position: [f64; 3],
    pub quaternion_xyzw: [f64; 4],
    pub half_extents: [f64; 3],
}

/// The base pose as written in the scene file (scene frame).
#[derive(Debug, Clone, Serialize)]
pub struct ShownBasePose {
    pub position: [f64; 3],
    pub yaw_deg: f64,
}

fn position(i: &Isometry3<f64>) -> [f64; 3] {
    let t = i.translation.vector;
    [t.x, t.y, t.z]
}

fn quaternion_xyzw(i: &Isometry3<f64>) -> [f64; 4] {
    let q = i.rotation;
    [q.i, q.j, q.k, q.w]
}

impl SceneShow {
    pub fn of(scene: &Scene) -> Self {
        let objects = scene
            .objects
            .iter()
            .map(|o| ShownObject {
                id: o.id,
                label: o.label.clone(),
                kind: o.kind,
                position: position(&o.base_from_object),
                quaternion_xyzw: quaternion_xyzw(&o.base_from_object),
                dimensions: o.dimensions,
                surface: o.surface.clone(),
            })
            .collect();
        let surfaces = scene
            .file
            .surfaces
            .iter()
            .map(|s| ShownSurface {
                name: s.name.clone(),
                kind: s.kind,
                height: s.height,
                boxes: scene
                    .boxes
                    .iter()
                    .filter(|(n, _)| n == &s.name)
                    .map(|(_, b)| ShownBox {
                        position: position(&b.base_from_box),
                        quaternion_xyzw: quaternion_xyzw(&b.base_from_box),
                        half_extents: [b.half_extents.x, b.half_extents.y, b.half_extents.z],
                    })
                    .collect(),
            })
            .collect();
        Self {
            name: scene.file.name.clone(),
            frame: "robot base",
            objects,
            surfaces,
            base_pose: ShownBasePose {
                position: scene.file.base_pose.position,
                yaw_deg: scene.file.base_pose.yaw_deg,
            },
        }
    }
}

impl fmt::Display for SceneShow {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for o in &self.objects {
            let [x, y, z] = o.position;
            writeln!(
                f,
                "{:3} {:12} {:?} at ({x:.3}, {y:.3}, {z:.3}) dims {:?} on {}",
                o.id, o.label, o.kind, o.dimensions, o.surface
            )?;
        }
        Ok(())
    }
}
