//! The simulated world's geometry for ray casting: the scene's static boxes and its objects
//! (which the hand may carry), as parry shapes in the robot's base frame.

use nalgebra::{Isometry3, Vector3};
use parry3d_f64::math as pm;
use parry3d_f64::query::{Ray, RayCast};
use parry3d_f64::shape::{Cuboid, Cylinder};

use homearm_scene::{ObjectKind, Scene};

/// The primitive of a world shape.
#[derive(Debug, Clone, Copy)]
pub enum Primitive {
    Cuboid(Cuboid),
    /// A cylinder along its frame's z axis (parry's are along y: see `local_from_z`).
    Cylinder(Cylinder),
}

/// One shape of the world.
#[derive(Debug, Clone, Copy)]
pub struct WorldShape {
    /// The object id, or `None` for static scene geometry.
    pub object: Option<u32>,
    pub base_from_shape: Isometry3<f64>,
    pub primitive: Primitive,
    /// Radius of a sphere about the shape's origin containing it (culling).
    pub bounding_radius: f64,
}

/// Rotates parry's y-axis cylinder onto z.
fn z_to_y() -> Isometry3<f64> {
    Isometry3::rotation(Vector3::x() * std::f64::consts::FRAC_PI_2)
}

impl WorldShape {
    /// The shape of a scene object at a pose of its centre.
    pub fn object(id: u32, kind: ObjectKind, dims: [f64; 3], base_from_object: Isometry3<f64>) -> Self {
        match kind {
            ObjectKind::Cylinder => WorldShape {
                object: Some(id),
                base_from_shape: base_from_object,
                primitive: Primitive::Cylinder(Cylinder::new(dims[1] / 2.0, dims[0])),
                bounding_radius: (dims[0] * dims[0] + dims[1] * dims[1] / 4.0).sqrt(),
            },
            ObjectKind::Box => WorldShape {
                object: Some(id),
                base_from_shape: base_from_object,
                primitive: Primitive::Cuboid(Cuboid::new(pm::Vector::new(
                    dims[0] / 2.0,
                    dims[1] / 2.0,
                    dims[2] / 2.0,
                ))),
                bounding_radius: Vector3::from(dims).norm() / 2.0,
            },
        }
    }

    /// Casts a ray (base frame) against the shape: distance along the ray and the base-frame
    /// normal at the hit.
    pub fn cast(&self, origin: &Vector3<f64>, dir: &Vector3<f64>, max: f64) -> Option<(f64, Vector3<f64>)> {
        let (frame, shape): (Isometry3<f64>, &dyn RayCast) = match &self.primitive {
            Primitive::Cuboid(c) => (self.base_from_shape, c),
            Primitive::Cylinder(c) => (self.base_from_shape * z_to_y(), c),
        };
        let inv = frame.inverse();
        let o = inv * nalgebra::Point3::from(*origin);
        let d = inv.rotation * dir;
        let ray = Ray::new(pm::Vector::new(o.x, o.y, o.z), pm::Vector::new(d.x, d.y, d.z));
        let hit = shape.cast_local_ray_and_get_normal(&ray, max, true)?;
        let n = frame.rotation * Vector3::new(hit.normal.x, hit.normal.y, hit.normal.z);
        Some((hit.time_of_impact, n))
    }
}

/// The static geometry of a scene and its objects at their initial poses.
pub fn shapes_of(scene: &Scene) -> Vec<WorldShape> {
    let mut out: Vec<WorldShape> = scene
        .boxes
        .iter()
        .map(|(_, b)| WorldShape {
            object: None,
            base_from_shape: b.base_from_box,
            primitive: Primitive::Cuboid(Cuboid::new(pm::Vector::new(
                b.half_extents.x,
                b.half_extents.y,
                b.half_extents.z,
            ))),
            bounding_radius: b.half_extents.norm(),
        })
        .collect();
    out.extend(
        scene
            .objects
            .iter()
            .map(|o| WorldShape::object(o.id, o.kind, o.dimensions, o.base_from_object)),
    );
    out
}

/// The nearest hit of a ray among `shapes`: distance, normal, the shape's index.
pub fn cast_all(
    shapes: &[WorldShape],
    origin: &Vector3<f64>,
    dir: &Vector3<f64>,
    max: f64,
) -> Option<(f64, Vector3<f64>, usize)> {
    let mut best: Option<(f64, Vector3<f64>, usize)> = None;
    for (i, s) in shapes.iter().enumerate() {
        let limit = best.map(|b| b.0).unwrap_or(max);
        // Skip shapes whose bounding sphere the ray misses.
        let c = s.base_from_shape.translation.vector - origin;
        let along = c.dot(dir);
        if along < -s.bounding_radius
            || (c - dir * along).norm_squared() > s.bounding_radius * s.bounding_radius
        {
            continue;
        }
        if let Some((t, n)) = s.cast(origin, dir, limit)
            && t < limit
        {
            best = Some((t, n, i));
        }
    }
    best
}
