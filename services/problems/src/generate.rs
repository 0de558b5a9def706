//! Reproducible problem families for any arm: obstacle layouts scaled to the arm's reach, a
//! collision-free start, and a collision-free goal whose tool point lies in the clutter (between
//! the objects on a table or under it, in a shelf slot, inside a cage, in an open box, on a
//! counter under a cabinet). Goals are found by sampling configurations within the joint limits
//! and keeping one whose tip is in the goal region, so nothing but forward kinematics and the
//! exact collision check decides them.

use homearm_collision::{Barrier, CollisionChecker, CollisionWorld};
use homearm_urdf::Pose;
use homearm_urdf::{AllowedCollisionMatrix, Chain, RobotModel};
use nalgebra::{UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::{Goal, Kind, Obstacle, Problem};

/// A generated family's layout kind.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Family {
    Table,
    Shelf,
    Cage,
    Box,
    Counter,
}

impl Family {
    pub const ALL: [Family; 5] = [
        Family::Table,
        Family::Shelf,
        Family::Cage,
        Family::Box,
        Family::Counter,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Family::Table => "table",
            Family::Shelf => "shelf",
            Family::Cage => "cage",
            Family::Box => "box",
            Family::Counter => "counter",
        }
    }

    pub fn parse(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|f| f.name() == s)
    }
}

/// Why a family could not be generated.
#[derive(Debug, thiserror::Error)]
pub enum GenerateError {
    #[error(
        "family '{family}': no layout of {layouts} tried had a collision-free start and goal for the arm (is the chain an arm with a reach of a few decimetres?)"
    )]
    NoLayout { family: &'static str, layouts: usize },
    #[error(transparent)]
    Barrier(homearm_collision::WorldError),
}

/// The arm problems are generated for: the planned chain, the rest of the robot held.
pub struct Arm<'a> {
    pub model: &'a RobotModel,
    pub acm: &'a AllowedCollisionMatrix,
    pub chain: &'a Chain,
    /// Model configuration the joints outside the chain are held at.
    pub q_base: &'a [f64],
    /// Virtual walls the planner keeps out of (our robot's): starts and goals keep out too.
    pub barriers: &'a [Barrier],
}

impl Arm<'_> {
    /// The chain's base link in the robot's root frame (where problems are written).
    fn root_from_base(&self) -> Pose {
        self.model.link_poses(self.q_base)[self.chain.base]
    }
}

/// Clearance of generated starts and goals from the obstacles and the robot's own links.
pub const MARGIN_M: f64 = 0.01;
const LAYOUTS: usize = 40;
const SAMPLES_PER_GOAL: usize = 200_000;

/// Where the arm works: the shoulder (the first moving joint's origin) and the reach (the 90th
/// percentile of the tip's distance from it over random configurations).
#[derive(Debug, Clone, Copy)]
struct Workspace {
    shoulder: Vector3<f64>,
    reach: f64,
}

fn random_q(chain: &Chain, rng: &mut ChaCha8Rng) -> Vec<f64> {
    chain.limits.iter().map(|l| l.sample(rng)).collect()
}

fn workspace(arm: &Arm, rng: &mut ChaCha8Rng) -> Workspace {
    let mut c = arm.chain.clone();
    c.set_held(arm.model, arm.q_base);
    // The shoulder: where the chain's second joint is (its first turns the whole arm about it).
    let poses = arm.model.link_poses(arm.q_base);
    let shoulder = match c.joints.get(c.joints.len().min(2).saturating_sub(1)) {
        Some(&j) => poses[arm.model.joints[j].child].translation.vector,
        None => poses[c.base].translation.vector,
    };
    let root = arm.root_from_base();
    let mut d: Vec<f64> = (0..4000)
        .map(|_| ((root * c.fk(&random_q(&c, rng))).translation.vector - shoulder).norm())
        .collect();
    d.sort_by(f64::total_cmp);
    Workspace {
        shoulder,
        reach: d[d.len() * 9 / 10].max(0.05),
    }
}

/// An axis-aligned region of the base frame a goal's tip must lie in.
#[derive(Debug, Clone, Copy)]
struct Region {
    min: Vector3<f64>,
    max: Vector3<f64>,
}

impl Region {
    fn contains(&self, p: &Vector3<f64>) -> bool {
        (0..3).all(|i| p[i] >= self.min[i] && p[i] <= self.max[i])
    }
}

struct Layout {
    obstacles: Vec<Obstacle>,
    goal_regions: Vec<Region>,
}

fn cuboid(id: String, center: Vector3<f64>, yaw: f64, dims: [f64; 3]) -> Obstacle {
    let q = UnitQuaternion::from_euler_angles(0.0, 0.0, yaw);
    Obstacle {
        id,
        kind: Kind::Box,
        position: center.into(),
        quat_xyzw: [q.i, q.j, q.k, q.w],
        dims: dims.to_vec(),
    }
}

/// Upright cans and boxes on a surface at height `top`, within `x` and `y` ranges.
fn clutter(rng: &mut ChaCha8Rng, n: usize, top: f64, x: (f64, f64), y: (f64, f64), r: f64) -> Vec<Obstacle> {
    let mut out: Vec<Obstacle> = Vec::new();
    let scale = r / 0.85;
    for k in 0..n * 20 {
        if out.len() == n {
            break;
        }
        let (cx, cy) = (rng.random_range(x.0..x.1), rng.random_range(y.0..y.1));
        let h = rng.random_range(0.08..0.22) * scale;
        let w = rng.random_range(0.03..0.05) * scale;
        if out
            .iter()
            .any(|o| ((o.position[0] - cx).powi(2) + (o.position[1] - cy).powi(2)).sqrt() < 3.5 * w)
        {
            continue;
        }
        let center = Vector3::new(cx, cy, top + h / 2.0);
        out.push(if k % 2 == 0 {
            Obstacle {
                id: format!("can{}", out.len()),
                kind: Kind::Cylinder,
                position: center.into(),
                quat_xyzw: [0.0, 0.0, 0.0, 1.0],
                dims: vec![h, w],
            }
        } else {
            cuboid(
                format!("box{}", out.len()),
                center,
                rng.random_range(0.0..3.0),
                [1.5 * w, 2.0 * w, h],
            )
        });
    }
    out
}

fn table(ws: &Workspace, rng: &mut ChaCha8Rng) -> Layout {
    let (s, r) = (ws.shoulder, ws.reach);
    // Room under the table for the arm, above the floor (the base's plane, z = 0).
    let top = (s.z - rng.random_range(0.25..0.45) * r).max(0.4 * r);
    let (x0, x1) = (s.x + 0.3 * r, s.x + 0.3 * r + rng.random_range(0.45..0.6) * r);
    let t = 0.03;
    let mut obstacles = vec![cuboid(
        "table".into(),
        Vector3::new((x0 + x1) / 2.0, s.y, top - t / 2.0),
        0.0,
        [x1 - x0, 1.6 * r, t],
    )];
    let n = rng.random_range(4..8);
    obstacles.extend(clutter(
        rng,
        n,
        top,
        (x0 + 0.05 * r, x1 - 0.05 * r),
        (s.y - 0.5 * r, s.y + 0.5 * r),
        r,
    ));
    let above = Region {
        min: Vector3::new(x0 + 0.05 * r, s.y - 0.5 * r, top + 0.04 * r),
        max: Vector3::new(x1 - 0.05 * r, s.y + 0.5 * r, top + 0.2 * r),
    };
    let under = Region {
        min: Vector3::new(x0 + 0.05 * r, s.y - 0.5 * r, top - t - 0.3 * r),
        max: Vector3::new(x1 - 0.1 * r, s.y + 0.5 * r, top - t - 0.06 * r),
    };
    Layout {
        obstacles,
        goal_regions: vec![above, under],
    }
}

/// An open-fronted unit of `boards` horizontal boards between side walls and a back wall.
fn shelf(ws: &Workspace, rng: &mut ChaCha8Rng) -> Layout {
    let (s, r) = (ws.shoulder, ws.reach);
    let x0 = s.x + rng.random_range(0.45..0.6) * r;
    let (depth, width, t) = (0.35 * r, rng.random_range(0.8..1.1) * r, 0.02);
    let (z0, z1) = ((s.z - 0.55 * r).max(0.05 * r), s.z + 0.45 * r);
    let boards = 4;
    let cx = x0 + depth / 2.0;
    let mut obstacles = Vec::new();
    let mut goal_regions = Vec::new();
    for b in 0..boards {
        let z = z0 + (z1 - z0) * b as f64 / (boards - 1) as f64;
        obstacles.push(cuboid(
            format!("board{b}"),
            Vector3::new(cx, s.y, z),
            0.0,
            [depth, width, t],
        ));
        if b + 1 < boards {
            let zn = z0 + (z1 - z0) * (b + 1) as f64 / (boards - 1) as f64;
            goal_regions.push(Region {
                min: Vector3::new(x0 + 0.03 * r, s.y - width / 2.0 + 0.08 * r, z + 0.06 * r),
                max: Vector3::new(x0 + 0.6 * depth, s.y + width / 2.0 - 0.08 * r, zn - 0.06 * r),
            });
        }
    }
    let h = z1 - z0 + t;
    let zc = (z0 + z1) / 2.0;
    for (name, y) in [("left", s.y + width / 2.0), ("right", s.y - width / 2.0)] {
        obstacles.push(cuboid(name.into(), Vector3::new(cx, y, zc), 0.0, [depth, t, h]));
    }
    obstacles.push(cuboid(
        "back".into(),
        Vector3::new(x0 + depth, s.y, zc),
        0.0,
        [t, width, h],
    ));
    Layout {
        obstacles,
        goal_regions,
    }
}

/// A box of walls with a floor, a roof and a back, its front half closed by a bar.
fn cage(ws: &Workspace, rng: &mut ChaCha8Rng) -> Layout {
    let (s, r) = (ws.shoulder, ws.reach);
    let (size, t) = (rng.random_range(0.55..0.65) * r, 0.02);
    let h = size / 2.0;
    let z = (s.z - 0.2 * r).max(h + 0.02);
    let c = Vector3::new(
        s.x + rng.random_range(0.5..0.6) * r,
        s.y + rng.random_range(-0.2..0.2) * r,
        z,
    );
    let mut obstacles = vec![
        cuboid("floor".into(), c - Vector3::z() * h, 0.0, [size, size, t]),
        cuboid("roof".into(), c + Vector3::z() * h, 0.0, [size, size, t]),
        cuboid("back".into(), c + Vector3::x() * h, 0.0, [t, size, size]),
        cuboid("left".into(), c + Vector3::y() * h, 0.0, [size, t, size]),
        cuboid("right".into(), c - Vector3::y() * h, 0.0, [size, t, size]),
    ];
    // The front: a bar across at mid height, the opening above and below it.
    obstacles.push(cuboid(
        "bar".into(),
        c - Vector3::x() * h,
        0.0,
        [t, size, 0.15 * size],
    ));
    let inner = h - 0.06 * r;
    Layout {
        obstacles,
        goal_regions: vec![Region {
            min: c - Vector3::new(inner * 0.5, inner, inner),
            max: c + Vector3::new(inner * 0.8, inner, inner),
        }],
    }
}

/// An open-topped box standing on a low surface in front of the arm.
fn open_box(ws: &Workspace, rng: &mut ChaCha8Rng) -> Layout {
    let (s, r) = (ws.shoulder, ws.reach);
    let (w, d, h, t) = (
        rng.random_range(0.35..0.5) * r,
        rng.random_range(0.3..0.4) * r,
        0.25 * r,
        0.02,
    );
    let bottom = (s.z - rng.random_range(0.45..0.6) * r).max(0.02);
    let c = Vector3::new(
        s.x + rng.random_range(0.45..0.6) * r,
        s.y + rng.random_range(-0.25..0.25) * r,
        bottom + h / 2.0,
    );
    let obstacles = vec![
        cuboid("bottom".into(), Vector3::new(c.x, c.y, bottom), 0.0, [d, w, t]),
        cuboid("near".into(), c - Vector3::x() * (d / 2.0), 0.0, [t, w, h]),
        cuboid("far".into(), c + Vector3::x() * (d / 2.0), 0.0, [t, w, h]),
        cuboid("left".into(), c + Vector3::y() * (w / 2.0), 0.0, [d, t, h]),
        cuboid("right".into(), c - Vector3::y() * (w / 2.0), 0.0, [d, t, h]),
    ];
    let m = 0.06 * r;
    Layout {
        obstacles,
        goal_regions: vec![Region {
            min: Vector3::new(c.x - d / 2.0 + m, c.y - w / 2.0 + m, bottom + m),
            max: Vector3::new(c.x + d / 2.0 - m, c.y + w / 2.0 - m, bottom + h - m),
        }],
    }
}

/// A counter top with a wall cabinet above its back half and objects on it.
fn counter(ws: &Workspace, rng: &mut ChaCha8Rng) -> Layout {
    let (s, r) = (ws.shoulder, ws.reach);
    let top = (s.z - rng.random_range(0.2..0.35) * r).max(0.2 * r);
    let (x0, depth, t) = (s.x + 0.3 * r, 0.6 * r, 0.03);
    let cab_z = top + rng.random_range(0.4..0.5) * r;
    let mut obstacles = vec![
        cuboid(
            "counter".into(),
            Vector3::new(x0 + depth / 2.0, s.y, top - t / 2.0),
            0.0,
            [depth, 1.6 * r, t],
        ),
        cuboid(
            "cabinet".into(),
            Vector3::new(x0 + 0.7 * depth, s.y, cab_z + 0.15 * r),
            0.0,
            [0.6 * depth, 1.6 * r, 0.3 * r],
        ),
        cuboid(
            "wall".into(),
            Vector3::new(x0 + depth + t / 2.0, s.y, top + 0.5 * r),
            0.0,
            [t, 1.6 * r, r],
        ),
    ];
    let n = rng.random_range(3..6);
    obstacles.extend(clutter(
        rng,
        n,
        top,
        (x0 + 0.1 * r, x0 + depth - 0.1 * r),
        (s.y - 0.5 * r, s.y + 0.5 * r),
        r,
    ));
    Layout {
        obstacles,
        goal_regions: vec![Region {
            min: Vector3::new(x0 + 0.45 * depth, s.y - 0.5 * r, top + 0.04 * r),
            max: Vector3::new(x0 + depth - 0.06 * r, s.y + 0.5 * r, cab_z - 0.06 * r),
        }],
    }
}

fn layout(family: Family, ws: &Workspace, rng: &mut ChaCha8Rng) -> Layout {
    match family {
        Family::Table => table(ws, rng),
        Family::Shelf => shelf(ws, rng),
        Family::Cage => cage(ws, rng),
        Family::Box => open_box(ws, rng),
        Family::Counter => counter(ws, rng),
    }
}

/// A configuration keeping [`MARGIN_M`] from everything whose tip satisfies `want`.
fn sample(
    checker: &CollisionChecker,
    root: &Pose,
    rng: &mut ChaCha8Rng,
    want: impl Fn(&Vector3<f64>) -> bool,
) -> Option<Vec<f64>> {
    let mut ws = checker.workspace();
    for _ in 0..SAMPLES_PER_GOAL {
        let q = random_q(&checker.chain, rng);
        if !want(&(root * checker.chain.fk(&q)).translation.vector) {
            continue;
        }
        checker.set_configuration(&q, &mut ws);
        if checker.keeps(&ws, MARGIN_M, MARGIN_M) {
            return Some(q);
        }
    }
    None
}

/// `n` problems of `family` (indices 1..=n), the same for the same arm and seed.
pub fn generate(arm: &Arm, family: Family, n: usize, seed: u64) -> Result<Vec<Problem>, GenerateError> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let ws = workspace(arm, &mut rng);
    let root = arm.root_from_base();
    let mut out = Vec::with_capacity(n);
    // Layouts without a start and goal since the last problem found.
    let mut failed_layouts = 0;
    while out.len() < n {
        let l = layout(family, &ws, &mut rng);
        let problem = Problem {
            index: out.len() as i64 + 1,
            start: Vec::new(),
            goal: Goal::Joints(Vec::new()),
            obstacles: l.obstacles,
        };
        let mut world: CollisionWorld = problem.world();
        world.add_barriers(arm.barriers).map_err(GenerateError::Barrier)?;
        let checker = CollisionChecker::new(arm.model, arm.acm, arm.chain, world, arm.q_base);
        let region = l.goal_regions[out.len() % l.goal_regions.len()];
        let goal = sample(&checker, &root, &mut rng, |p| region.contains(p));
        let far = |p: &Vector3<f64>| {
            // The start: away from the goal region and above the clutter's goal regions.
            l.goal_regions.iter().all(|g| !g.contains(p))
                && (p - (region.min + region.max) / 2.0).norm() > 0.3 * ws.reach
        };
        let start = goal.as_ref().and_then(|_| sample(&checker, &root, &mut rng, far));
        match (start, goal) {
            (Some(start), Some(goal)) => {
                failed_layouts = 0;
                out.push(Problem {
                    start,
                    goal: Goal::Joints(goal),
                    ..problem
                })
            }
            _ => {
                failed_layouts += 1;
                if failed_layouts >= LAYOUTS {
                    return Err(GenerateError::NoLayout {
                        family: family.name(),
                        layouts: failed_layouts,
                    });
                }
            }
        }
    }
    Ok(out)
}
