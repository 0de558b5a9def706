//! The simulated world's geometry for ray casting: the scene's static boxes and its objects
//! (which the hand may carry), as parry shapes in the robot's base frame.

use nalgebra::{Isometry3, Vector3};
use parry3d_f64::math as pm;
use parry3d_f64::query::Ray;
use parry3d_f64::shape::{Cuboid, Cylinder};

use homearm_scene::{ObjectKind, Scene};

/// An object's shape for parry (and rapier) and its pose in the object's frame: a cylinder along
/// the object's z (parry's cylinders are along y), or a box.
pub fn object_collider(o: &homearm_scene::PlacedObject) -> (parry3d_f64::shape::SharedShape, Isometry3<f64>) {
    use parry3d_f64::shape::SharedShape;
    let d = o.dimensions;
    match o.kind {
        ObjectKind::Cylinder => (
            SharedShape::cylinder(d[1] / 2.0, d[0]),
            Isometry3::rotation(Vector3::x() * std::f64::consts::FRAC_PI_2),
        ),
        ObjectKind::Box => (
            SharedShape::cuboid(d[0] / 2.0, d[1] / 2.0, d[2] / 2.0),
            Isometry3::identity(),
        ),
    }
}

/// An object's shape for parry's queries and its pose in the base frame.
pub fn object_parry(o: &homearm_scene::PlacedObject) -> (pm::Pose, parry3d_f64::shape::SharedShape) {
    let (shape, local) = object_collider(o);
    (
        homearm_urdf::geometry::isometry_to_parry(&(o.base_from_object * local)),
        shape,
    )
}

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

    /// The shape's eight box corners in the base frame (a cylinder's bounding box).
    pub fn corners(&self) -> [Vector3<f64>; 8] {
        let h = match &self.primitive {
            Primitive::Cuboid(c) => Vector3::new(c.half_extents.x, c.half_extents.y, c.half_extents.z),
            Primitive::Cylinder(c) => Vector3::new(c.radius, c.radius, c.half_height),
        };
        let mut out = [Vector3::zeros(); 8];
        for (k, o) in out.iter_mut().enumerate() {
            let s = |bit: usize| if k & bit == 0 { -1.0 } else { 1.0 };
            *o = (self.base_from_shape * nalgebra::Point3::new(s(1) * h.x, s(2) * h.y, s(4) * h.z)).coords;
        }
        out
    }

    /// Casts a ray (base frame) against the shape: distance along the ray and the base-frame
    /// normal at the hit.
    pub fn cast(&self, origin: &Vector3<f64>, dir: &Vector3<f64>, max: f64) -> Option<(f64, Vector3<f64>)> {
        PreparedShape::new(0, self, origin).cast(origin, dir, max)
    }
}

/// A shape prepared for many rays from one origin (a camera's): the origin in the shape's frame
/// and the rotations between frames, computed once per frame instead of once per pixel.
#[derive(Debug, Clone, Copy)]
pub struct PreparedShape {
    pub index: usize,
    local_origin: pm::Vector,
    local_from_base: nalgebra::Matrix3<f64>,
    base_from_local: nalgebra::Matrix3<f64>,
    primitive: Primitive,
    center: Vector3<f64>,
    radius: f64,
}

impl PreparedShape {
    pub fn new(index: usize, s: &WorldShape, origin: &Vector3<f64>) -> Self {
        // Cylinders stay in their own z-up frame: they are intersected analytically below.
        let frame = s.base_from_shape;
        let r = frame.rotation.to_rotation_matrix().into_inner();
        let lo = r.transpose() * (origin - frame.translation.vector);
        Self {
            index,
            local_origin: pm::Vector::new(lo.x, lo.y, lo.z),
            local_from_base: r.transpose(),
            base_from_local: r,
            primitive: s.primitive,
            center: s.base_from_shape.translation.vector,
            radius: s.bounding_radius,
        }
    }

    /// Distance along the unit ray `dir` (base frame) from the prepared origin, and the normal.
    #[inline]
    pub fn cast(&self, origin: &Vector3<f64>, dir: &Vector3<f64>, max: f64) -> Option<(f64, Vector3<f64>)> {
        let c = self.center - origin;
        let along = c.dot(dir);
        if along < -self.radius
            || along - self.radius > max
            || (c - dir * along).norm_squared() > self.radius * self.radius
        {
            return None;
        }
        let d = self.local_from_base * dir;
        let ray = Ray::new(self.local_origin, pm::Vector::new(d.x, d.y, d.z));
        let (t, n) = match &self.primitive {
            Primitive::Cuboid(c) => ray_box_local(&self.local_origin, &ray.dir, &c.half_extents, max)?,
            Primitive::Cylinder(c) => {
                ray_cylinder_z(&self.local_origin, &ray.dir, c.radius, c.half_height, max)?
            }
        };
        Some((t, self.base_from_local * n))
    }
}

/// A ray against a solid axis-aligned box of half extents `h` (slab method): the entry distance
/// and the normal of the face entered. parry's general ray-AABB clipping cost the depth camera a
/// third of its frame time; this is the same test, specialised.
#[inline]
pub fn ray_box_local(
    o: &pm::Vector,
    d: &pm::Vector,
    h: &pm::Vector,
    max: f64,
) -> Option<(f64, Vector3<f64>)> {
    let (o, d, h) = ([o.x, o.y, o.z], [d.x, d.y, d.z], [h.x, h.y, h.z]);
    let (mut t_in, mut t_out, mut axis, mut sign) = (0.0f64, max, usize::MAX, 0.0);
    for k in 0..3 {
        if d[k].abs() < 1e-15 {
            if o[k].abs() > h[k] {
                return None;
            }
            continue;
        }
        let inv = 1.0 / d[k];
        let (mut t0, mut t1) = ((-h[k] - o[k]) * inv, (h[k] - o[k]) * inv);
        let mut s = -1.0;
        if t0 > t1 {
            std::mem::swap(&mut t0, &mut t1);
            s = 1.0;
        }
        if t0 > t_in {
            t_in = t0;
            axis = k;
            sign = s;
        }
        t_out = t_out.min(t1);
        if t_in > t_out {
            return None;
        }
    }
    if axis == usize::MAX {
        // The origin is inside the box.
        return Some((0.0, Vector3::zeros()));
    }
    let mut n = Vector3::zeros();
    n[axis] = sign;
    Some((t_in, n))
}

/// A ray against a solid cylinder along z (radius `r`, from `-hh` to `hh`), in closed form:
/// parry casts rays on cylinders by GJK iterations, which cost the depth camera ~20x more.
/// Returns the entry distance and the outward normal there.
#[inline]
pub fn ray_cylinder_z(
    o: &pm::Vector,
    d: &pm::Vector,
    r: f64,
    hh: f64,
    max: f64,
) -> Option<(f64, Vector3<f64>)> {
    let mut best: Option<(f64, Vector3<f64>)> = None;
    // Side: (ox + t dx)^2 + (oy + t dy)^2 = r^2.
    let a = d.x * d.x + d.y * d.y;
    if a > 1e-18 {
        let b = o.x * d.x + o.y * d.y;
        let c = o.x * o.x + o.y * o.y - r * r;
        let disc = b * b - a * c;
        if disc >= 0.0 {
            let t = (-b - disc.sqrt()) / a;
            let z = o.z + t * d.z;
            if t >= 0.0 && t <= max && z.abs() <= hh {
                let (x, y) = (o.x + t * d.x, o.y + t * d.y);
                best = Some((t, Vector3::new(x / r, y / r, 0.0)));
            }
        }
    }
    // Caps.
    if d.z.abs() > 1e-18 {
        for (zc, nz) in [(hh, 1.0), (-hh, -1.0)] {
            let t = (zc - o.z) / d.z;
            if t >= 0.0 && t <= max && best.is_none_or(|b| t < b.0) {
                let (x, y) = (o.x + t * d.x, o.y + t * d.y);
                if x * x + y * y <= r * r {
                    best = Some((t, Vector3::new(0.0, 0.0, nz)));
                }
            }
        }
    }
    best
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
