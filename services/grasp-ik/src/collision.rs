//! Collision filtering of IK solutions: the robot's links against each other (allowed-collision
//! matrix applied) and against the scene's surfaces and objects: intersection tests on the
//! planner's collision world (the same obstacles, built once by `homearm-collision`).

use parry3d_f64::query::{distance, intersection_test};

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

    /// Object `id` of the scene alone, as an obstacle (none when the scene has no such object).
    pub fn object_only(scene: &Scene, id: u32) -> Self {
        let mut world = CollisionWorld::from_scene(scene, None);
        let name = format!("object {id} (");
        world.obstacles.retain(|o| o.name.starts_with(&name));
        Self { world }
    }

    /// Whether all of `links` (at `poses`) are at least `clearance` m from every obstacle.
    pub fn clear_of(&self, model: &RobotModel, poses: &[Pose], links: &[usize], clearance: f64) -> bool {
        links.iter().all(|&l| {
            model.links[l].collision.iter().all(|c| {
                let p = poses[l] * c.link_from_shape;
                self.world.obstacles.iter().all(|o| {
                    o.aabb_distance(&p.translation.vector) > c.bounding_radius + clearance
                        || distance(&to_parry_pose(&p), c.parry.as_ref(), &o.pose, o.shape.as_ref())
                            .is_ok_and(|d| d.distance >= clearance)
                })
            })
        })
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
