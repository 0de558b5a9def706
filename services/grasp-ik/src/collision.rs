//! Collision filtering of IK solutions: the robot's links against each other (allowed-collision
//! matrix applied) and against the scene's surfaces and objects. Intersection only; the planner's
//! collision world (signed distances, meshes, swept checks) is a separate piece.

use nalgebra::{Isometry3, Vector3};
use parry3d_f64::math as pm;
use parry3d_f64::query::intersection_test;
use parry3d_f64::shape::{Cuboid, Cylinder, SharedShape};

use homearm_scene::{ObjectKind, Scene};
use homearm_urdf::acm::links_touch;
use homearm_urdf::geometry::{isometry_to_parry, to_parry_pose};
use homearm_urdf::{AllowedCollisionMatrix, Pose, RobotModel};

struct Obstacle {
    pose: pm::Pose,
    shape: SharedShape,
    center: Vector3<f64>,
    radius: f64,
}

/// The scene as obstacles, and the checks of robot configurations against it.
pub struct SceneCollider {
    obstacles: Vec<Obstacle>,
}

impl SceneCollider {
    /// Obstacles from the scene's boxes and objects, leaving out `exclude` (an object id).
    pub fn new(scene: &Scene, exclude: Option<u32>) -> Self {
        let mut obstacles: Vec<Obstacle> = scene
            .boxes
            .iter()
            .map(|(_, b)| Obstacle {
                pose: isometry_to_parry(&b.base_from_box),
                shape: SharedShape::new(Cuboid::new(pm::Vector::new(
                    b.half_extents.x,
                    b.half_extents.y,
                    b.half_extents.z,
                ))),
                center: b.base_from_box.translation.vector,
                radius: b.half_extents.norm(),
            })
            .collect();
        for o in scene.objects.iter().filter(|o| Some(o.id) != exclude) {
            let (shape, radius, pose) = match o.kind {
                ObjectKind::Cylinder => (
                    SharedShape::new(Cylinder::new(o.dimensions[1] / 2.0, o.dimensions[0])),
                    (o.dimensions[0].powi(2) + o.dimensions[1].powi(2) / 4.0).sqrt(),
                    // parry's cylinders stand along y.
                    o.base_from_object * Isometry3::rotation(Vector3::x() * std::f64::consts::FRAC_PI_2),
                ),
                ObjectKind::Box => (
                    SharedShape::new(Cuboid::new(pm::Vector::new(
                        o.dimensions[0] / 2.0,
                        o.dimensions[1] / 2.0,
                        o.dimensions[2] / 2.0,
                    ))),
                    Vector3::from(o.dimensions).norm() / 2.0,
                    o.base_from_object,
                ),
            };
            obstacles.push(Obstacle {
                pose: isometry_to_parry(&pose),
                shape,
                center: o.base_from_object.translation.vector,
                radius,
            });
        }
        Self { obstacles }
    }

    /// Whether any of `links` (at `poses`) touches an obstacle.
    pub fn hits_scene(&self, model: &RobotModel, poses: &[Pose], links: &[usize]) -> bool {
        for &l in links {
            for c in &model.links[l].collision {
                let p = poses[l] * c.link_from_shape;
                let pc = p.translation.vector;
                for o in &self.obstacles {
                    if (pc - o.center).norm() > c.bounding_radius + o.radius {
                        continue;
                    }
                    if intersection_test(&to_parry_pose(&p), c.parry.as_ref(), &o.pose, o.shape.as_ref())
                        .map(|r| r.intersecting)
                        .unwrap_or(true)
                    {
                        return true;
                    }
                }
            }
        }
        false
    }
}

/// Whether any of `links` touches another link of the robot where the matrix does not allow it.
pub fn hits_self(model: &RobotModel, acm: &AllowedCollisionMatrix, poses: &[Pose], links: &[usize]) -> bool {
    links.iter().any(|&a| {
        (0..model.links.len())
            .any(|b| !links.contains(&b) && !acm.is_allowed(a, b) && links_touch(model, poses, a, b))
    }) || links.iter().enumerate().any(|(i, &a)| {
        links[i + 1..]
            .iter()
            .any(|&b| !acm.is_allowed(a, b) && links_touch(model, poses, a, b))
    })
}
