//! An object in the hand. While held, it is a link of the robot fixed to the group's tip
//! ([`HELD_LINK`]): grasp/IK's goal checks, every planner and the validation check it against
//! the world and against the robot's own links like any other link, but for the hand holding
//! it (the links moving with the tip: palm, fingers, palm sensors). Its place in the world is
//! left out.

use homearm_ipc_types::perception::NO_OBJECT;
use homearm_ipc_types::plan::{HeldKind, HeldObject};
use homearm_scene::Scene;
use homearm_urdf::{AllowedCollisionMatrix, CollisionShape, Geometry, Pose, Robot};
use nalgebra::{Quaternion, Translation3, UnitQuaternion, Vector3};

/// Why a held object cannot be modelled.
#[derive(Debug, thiserror::Error)]
pub enum HeldError {
    /// The robot's group, or the link it would become.
    #[error(transparent)]
    Model(#[from] homearm_urdf::ModelError),
    /// Its shape (zero or negative sizes).
    #[error("held object: its shape is degenerate")]
    Shape,
}

/// The name of the link a held object becomes.
pub const HELD_LINK: &str = "held_object";

/// Objects of the world whose centre is within this of the held object's bounding sphere at
/// the start are taken for the held object itself (perception's view of it in the hand), m.
pub const SELF_VIEW_MARGIN_M: f64 = 0.03;

/// An object in a group's hand.
#[derive(Debug, Clone)]
pub struct Held {
    /// Its shape in its own frame (a cylinder along z).
    pub geometry: Geometry,
    /// Its frame in the group's tip link's frame.
    pub tip_from_object: Pose,
    /// Its id in the world it was taken from ([`NO_OBJECT`]: none).
    pub object_id: u32,
    /// Its mass, kg (at its centre; 0: unknown).
    pub mass_kg: f64,
}

impl Held {
    /// The held object of a (validated) request; `None` when nothing is held.
    pub fn from_wire(h: &HeldObject) -> Option<Self> {
        let d = h.dimensions;
        let geometry = match h.kind {
            k if k == HeldKind::Cylinder as u32 => Geometry::Cylinder {
                radius: d[0],
                half_length: d[1] / 2.0,
            },
            k if k == HeldKind::Box as u32 => Geometry::Box {
                half_extents: Vector3::from(d) / 2.0,
            },
            _ => return None,
        };
        let q = h.tip_from_object_quat;
        let rotation = UnitQuaternion::from_quaternion(Quaternion::new(q[3], q[0], q[1], q[2]));
        Some(Self {
            geometry,
            tip_from_object: Pose::from_parts(
                Translation3::from(Vector3::from(h.tip_from_object_position)),
                rotation.to_rotation_matrix(),
            ),
            object_id: h.object_id,
            mass_kg: h.mass_kg,
        })
    }

    /// The object as one collision shape in its own frame.
    fn shape(&self) -> Option<CollisionShape> {
        CollisionShape::new(Pose::identity(), self.geometry.clone())
    }

    /// Radius of a sphere about the object's centre that holds it, m.
    pub fn bounding_radius(&self) -> f64 {
        self.shape().map_or(0.0, |s| s.bounding_radius)
    }
}

/// `robot` with `held` fixed to `group`'s tip as the link [`HELD_LINK`], and `acm` extended for
/// it: allowed to touch the links that move with the tip (the hand holding it), nothing else.
pub fn holding(
    robot: &Robot,
    acm: &AllowedCollisionMatrix,
    group: &str,
    held: &Held,
) -> Result<(Robot, AllowedCollisionMatrix), HeldError> {
    let chain = robot.group(group)?;
    let m = &robot.model;
    let shape = held.shape().ok_or(HeldError::Shape)?;
    let model = m.with_fixed_link(
        chain.tip,
        HELD_LINK,
        held.tip_from_object,
        vec![shape],
        held.mass_kg,
    )?;
    let link = model.require_link(HELD_LINK)?;
    let pairs: Vec<(usize, usize)> = hand_links(robot, group)?.into_iter().map(|l| (link, l)).collect();
    let acm = acm.extended(&model, &pairs)?;
    Ok((
        Robot {
            model,
            ..robot.clone()
        },
        acm,
    ))
}

/// The links of `group`'s hand: the child of its last moving joint and everything below it
/// (palm, fingers, palm sensors).
pub fn hand_links(robot: &Robot, group: &str) -> Result<Vec<usize>, HeldError> {
    let chain = robot.group(group)?;
    let m = &robot.model;
    let hand = chain.joints.last().map_or(chain.tip, |&j| m.joints[j].child);
    Ok((0..m.links.len())
        .filter(|&l| l == hand || m.path(hand, l).is_ok())
        .collect())
}

/// The height of the lowest point of `links`' collision geometry at configuration `q`
/// (model variables), by each shape's bounding box: at most the true lowest point.
pub fn lowest_z(robot: &Robot, q: &[f64], links: &[usize]) -> f64 {
    let poses = robot.model.link_poses(q);
    links
        .iter()
        .flat_map(|&l| robot.model.links[l].collision.iter().map(move |c| (l, c)))
        .map(|(l, c)| {
            let pose = homearm_urdf::geometry::to_parry_pose(&(poses[l] * c.link_from_shape));
            c.parry.compute_aabb(&pose).mins.z
        })
        .fold(f64::INFINITY, f64::min)
}

/// `scene` without the held object: the object `held.object_id`, and any other whose centre is
/// within the held object's bounding sphere (and [`SELF_VIEW_MARGIN_M`]) at
/// `base_from_object`, its pose at the start (perception sees the object in the hand as a new
/// one). Returns the ids left out.
pub fn without_held(scene: &mut Scene, held: &Held, base_from_object: &Pose) -> Vec<u32> {
    let centre = base_from_object.translation.vector;
    let reach = held.bounding_radius() + SELF_VIEW_MARGIN_M;
    let mut gone = Vec::new();
    scene.objects.retain(|o| {
        let own = held.object_id != NO_OBJECT && o.id == held.object_id;
        let there = (o.base_from_object.translation.vector - centre).norm() <= reach;
        if own || there {
            gone.push(o.id);
        }
        !(own || there)
    });
    gone
}

#[cfg(test)]
mod tests {
    use super::*;
    use homearm_scene::{ObjectKind, PlacedObject};
    use nalgebra::Isometry3;

    fn wire(kind: HeldKind, dimensions: [f64; 3]) -> HeldObject {
        HeldObject {
            kind: kind as u32,
            object_id: 7,
            dimensions,
            tip_from_object_position: [0.0, 0.0, 0.05],
            tip_from_object_quat: [0.0, 0.0, 0.0, 1.0],
            mass_kg: 0.3,
        }
    }

    #[test]
    fn the_wire_says_its_shape_and_place() {
        assert!(Held::from_wire(&wire(HeldKind::None, [0.03, 0.2, 0.0])).is_none());
        let c = Held::from_wire(&wire(HeldKind::Cylinder, [0.03, 0.2, 0.0])).unwrap();
        assert!(
            matches!(c.geometry, Geometry::Cylinder { radius, half_length } if radius == 0.03 && half_length == 0.1)
        );
        assert_eq!(c.tip_from_object.translation.vector, Vector3::new(0.0, 0.0, 0.05));
        assert_eq!((c.object_id, c.mass_kg), (7, 0.3));
        let b = Held::from_wire(&wire(HeldKind::Box, [0.1, 0.2, 0.3])).unwrap();
        assert!(
            matches!(b.geometry, Geometry::Box { half_extents } if half_extents == Vector3::new(0.05, 0.1, 0.15))
        );
        assert!((b.bounding_radius() - Vector3::<f64>::new(0.05, 0.1, 0.15).norm()).abs() < 1e-12);
    }

    /// The held object leaves the world by its id and as perception sees it in the hand (any
    /// object centred within its bounding sphere and the margin); the rest stays.
    #[test]
    fn the_held_object_leaves_the_world() {
        let held = Held::from_wire(&wire(HeldKind::Cylinder, [0.03, 0.2, 0.0])).unwrap();
        let at = |id: u32, x: f64| PlacedObject {
            id,
            label: String::new(),
            kind: ObjectKind::Cylinder,
            base_from_object: Isometry3::translation(x, 0.0, 0.9),
            dimensions: [0.03, 0.2, 0.0],
            surface: "table".into(),
            support_z: 0.74,
        };
        let r = held.bounding_radius() + SELF_VIEW_MARGIN_M;
        let mut scene = Scene::load(
            &std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/scenes/kitchen_table.toml"),
        )
        .unwrap();
        // Where it was picked (id 7), seen again in the hand (id 30), and two others.
        scene.objects = vec![
            at(7, 0.9),
            at(30, 0.5 + r - 0.01),
            at(31, 0.5 + r + 0.01),
            at(32, 0.7),
        ];
        let gone = without_held(&mut scene, &held, &Pose::translation(0.5, 0.0, 0.9));
        assert_eq!(gone, vec![7, 30]);
        let left: Vec<u32> = scene.objects.iter().map(|o| o.id).collect();
        assert_eq!(left, vec![31, 32]);
    }

    /// The hand is the links below the group's last joint (the fingers, not the forearm), and
    /// its lowest point lies between its shapes' bounding spheres' bottoms and their centres.
    #[test]
    fn the_hands_lowest_point_is_bracketed_by_its_shapes() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config");
        let robot = Robot::from_settings(&dir.join("robot.toml")).unwrap();
        let hand = hand_links(&robot, "right_arm").unwrap();
        let name = |l: usize| robot.model.links[l].name.as_str();
        assert!(hand.iter().any(|&l| name(l).contains("right_finger")));
        assert!(
            !hand
                .iter()
                .any(|&l| name(l).contains("left") || name(l).contains("forearm"))
        );
        let q = robot
            .both_arms_at("wing", homearm_urdf::DEFAULT_NECK_RAD)
            .unwrap();
        let poses = robot.model.link_poses(&q);
        let (mut lo, mut hi) = (f64::INFINITY, f64::INFINITY);
        for &l in &hand {
            for c in &robot.model.links[l].collision {
                let z = (poses[l] * c.link_from_shape).translation.vector.z;
                lo = lo.min(z - c.bounding_radius);
                hi = hi.min(z);
            }
        }
        let z = lowest_z(&robot, &q, &hand);
        assert!(lo <= z && z <= hi, "{lo} <= {z} <= {hi}");
        assert_eq!(lowest_z(&robot, &q, &[]), f64::INFINITY);
    }
}
