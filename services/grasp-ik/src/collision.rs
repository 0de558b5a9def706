//! Collision filtering of IK solutions: the robot's links against each other (allowed-collision
//! matrix applied) and against the scene's surfaces and objects: intersection tests on the
//! planner's collision world (the same obstacles, built once by `homearm-collision`).

use parry3d_f64::query::intersection_test;

use homearm_collision::CollisionWorld;
use homearm_scene::Scene;
use homearm_urdf::acm::links_touch;
use homearm_urdf::geometry::to_parry_pose;
use homearm_urdf::{AllowedCollisionMatrix, Pose, RobotModel};

/// The scene as obstacles (the planner's collision world, built by the same code), and the checks
/// of robot configurations against it.
pub struct SceneCollider {
    world: CollisionWorld,
}

impl SceneCollider {
    /// Obstacles from the scene's boxes and objects, leaving out `exclude` (an object id).
    pub fn new(scene: &Scene, exclude: Option<u32>) -> Self {
        Self {
            world: CollisionWorld::from_scene(scene, exclude),
        }
    }

    /// Whether any of `links` (at `poses`) touches an obstacle.
    pub fn hits_scene(&self, model: &RobotModel, poses: &[Pose], links: &[usize]) -> bool {
        for &l in links {
            for c in &model.links[l].collision {
                let p = poses[l] * c.link_from_shape;
                let pc = p.translation.vector;
                for o in &self.world.obstacles {
                    if o.aabb_distance(&pc) > c.bounding_radius {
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
