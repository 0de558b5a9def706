//! Swept shapes by their cores: a capsule is a segment swept by a ball, a rounded hull its inner
//! hull swept by a ball, so their signed distance to a convex shape is the core's distance less
//! the radius, whenever the cores do not touch. GJK between polytopes (a segment, a hull, a box)
//! ends exactly in a few iterations; on the swept shapes' curved support maps it iterates to a
//! tolerance (parry 0.31, measured: capsule against box 1.9 us, its segment 0.47 us, agreeing
//! within parry's own tolerance of 5e-6 m). Cores that touch fall back to the whole shapes
//! (penetration depth by EPA).

use parry3d_f64::math::{Pose, Vector};
use parry3d_f64::query::contact::contact_support_map_support_map_with_params;
use parry3d_f64::query::gjk::{GJKResult, VoronoiSimplex};
use parry3d_f64::query::{Contact, Unsupported, contact};
use parry3d_f64::shape::{Shape, SharedShape};

/// Cores closer than this are taken as touching: the normal between them would be ill-defined.
pub const CORE_APART_M: f64 = 1e-6;

/// A shape's core and the radius it is swept by.
#[derive(Clone)]
pub struct Core {
    pub inner: SharedShape,
    pub radius: f64,
}

impl std::fmt::Debug for Core {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Core").field("radius", &self.radius).finish()
    }
}

impl Core {
    /// The core of a capsule (its segment) or a rounded convex hull (its hull); none for other
    /// shapes (a ball's own queries are already point projections).
    pub fn of(shape: &dyn Shape) -> Option<Core> {
        if let Some(c) = shape.as_capsule() {
            return Some(Core {
                inner: SharedShape::new(c.segment),
                radius: c.radius,
            });
        }
        shape.as_round_convex_polyhedron().map(|r| Core {
            inner: SharedShape::new(r.inner_shape.clone()),
            radius: r.border_radius,
        })
    }
}

/// A shape where it is (world frame), with its core if it is a swept one.
#[derive(Clone, Copy)]
pub struct Placed<'a> {
    pub pose: &'a Pose,
    pub shape: &'a dyn Shape,
    pub core: Option<&'a Core>,
}

/// parry's `contact` of two convex shapes within `horizon` (world frame), through their cores
/// where they have one: the same signed distance, closest points and normal. `warm` carries
/// GJK's last direction between calls on one pair of shapes (in the first shape's frame; start
/// with None): nearby configurations' queries then take a step or two.
pub fn convex_contact(a: Placed, b: Placed, horizon: f64, warm: &mut Option<Vector>) -> Option<Contact> {
    let (p1, s1, c1, p2, s2, c2) = (a.pose, a.shape, a.core, b.pose, b.shape, b.core);
    let (r1, r2) = (c1.map_or(0.0, |c| c.radius), c2.map_or(0.0, |c| c.radius));
    if r1 + r2 > 0.0 {
        let i1 = c1.map_or(s1, |c| c.inner.as_ref());
        let i2 = c2.map_or(s2, |c| c.inner.as_ref());
        match warm_contact(p1, i1, p2, i2, horizon + r1 + r2, warm) {
            Ok(None) => return None,
            Ok(Some(mut c)) if c.dist > CORE_APART_M => {
                c.dist -= r1 + r2;
                c.point1 += c.normal1 * r1;
                c.point2 += c.normal2 * r2;
                return Some(c);
            }
            _ => {}
        }
    }
    contact(p1, s1, p2, s2, horizon).ok().flatten()
}

/// parry's `contact` of two shapes, by GJK from `warm`'s direction when both are support maps
/// other than balls (parry answers those by point projection), updating `warm`.
fn warm_contact(
    p1: &Pose,
    s1: &dyn Shape,
    p2: &Pose,
    s2: &dyn Shape,
    prediction: f64,
    warm: &mut Option<Vector>,
) -> Result<Option<Contact>, Unsupported> {
    let (Some(g1), Some(g2)) = (s1.as_support_map(), s2.as_support_map()) else {
        return contact(p1, s1, p2, s2, prediction);
    };
    if s1.as_ball().is_some() || s2.as_ball().is_some() {
        return contact(p1, s1, p2, s2, prediction);
    }
    let pos12 = p1.inv_mul(p2);
    let mut simplex = VoronoiSimplex::new();
    match contact_support_map_support_map_with_params(&pos12, g1, g2, prediction, &mut simplex, *warm) {
        GJKResult::ClosestPoints(point1, point2_1, normal1) => {
            *warm = Some(normal1);
            let dist = (point2_1 - point1).dot(normal1);
            let point2 = pos12.inverse_transform_point(point2_1);
            let normal2 = pos12.rotation.inverse() * -normal1;
            let mut c = Contact::new(point1, point2, normal1, normal2, dist);
            c.transform_by_mut(p1, p2);
            Ok(Some(c))
        }
        GJKResult::NoIntersection(dir) => {
            *warm = Some(dir);
            Ok(None)
        }
        GJKResult::Intersection | GJKResult::Proximity(_) => contact(p1, s1, p2, s2, prediction),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use parry3d_f64::math::Rotation;

    /// A xorshift stream in [0, 1).
    struct Rng(u64);
    impl Rng {
        fn next(&mut self) -> f64 {
            self.0 ^= self.0 << 13;
            self.0 ^= self.0 >> 7;
            self.0 ^= self.0 << 17;
            (self.0 >> 11) as f64 / (1u64 << 53) as f64
        }
        fn pose(&mut self, spread: f64) -> Pose {
            let t = Vector::new(self.next() - 0.5, self.next() - 0.5, self.next() - 0.5) * spread;
            let r = Vector::new(self.next(), self.next(), self.next()) * 6.0;
            Pose::from_parts(t, Rotation::from_scaled_axis(r))
        }
    }

    fn shapes() -> Vec<SharedShape> {
        let hull: Vec<Vector> = [
            (0.0, 0.0, 0.0),
            (0.08, 0.0, 0.01),
            (0.0, 0.06, 0.0),
            (0.01, 0.02, 0.09),
        ]
        .iter()
        .map(|&(x, y, z)| Vector::new(x, y, z))
        .collect();
        vec![
            SharedShape::capsule_z(0.06, 0.035),
            SharedShape::capsule_z(0.015, 0.01),
            SharedShape::round_convex_hull(&hull, 0.004).expect("a hull"),
            SharedShape::cuboid(0.4, 0.3, 0.05),
            SharedShape::cylinder(0.17, 0.25),
            SharedShape::ball(0.03),
        ]
    }

    /// Against parry's own query on the whole shapes, over random placements near and apart,
    /// overlapping included: the same pairs within the horizon, distances within parry's
    /// tolerance on curved shapes, the same normal wherever the shapes are apart.
    #[test]
    fn core_contacts_agree_with_the_whole_shapes() {
        let mut rng = Rng(0x5eed_c0de);
        let shapes = shapes();
        let horizon = 0.12;
        let (mut compared, mut overlapping) = (0, 0);
        for _ in 0..4000 {
            let (a, b) = (
                &shapes[(rng.next() * 6.0) as usize],
                &shapes[(rng.next() * 6.0) as usize],
            );
            let (pa, pb) = (rng.pose(0.5), rng.pose(0.5));
            let (ca, cb) = (Core::of(a.as_ref()), Core::of(b.as_ref()));
            // Warm from a nearby placement's query (as along a trajectory), or cold.
            let mut warm = None;
            let (sa, sb) = (a.as_ref(), b.as_ref());
            let on_b = Placed {
                pose: &pb,
                shape: sb,
                core: cb.as_ref(),
            };
            if rng.next() < 0.5 {
                let nudged = Pose::from_translation(Vector::new(0.01, -0.02, 0.01)) * pa;
                let at = |pose| Placed {
                    pose,
                    shape: sa,
                    core: ca.as_ref(),
                };
                convex_contact(at(&nudged), on_b, horizon, &mut warm);
            }
            let on_a = Placed {
                pose: &pa,
                shape: sa,
                core: ca.as_ref(),
            };
            let fast = convex_contact(on_a, on_b, horizon, &mut warm);
            let whole = contact(&pa, a.as_ref(), &pb, b.as_ref(), horizon).unwrap();
            match (fast, whole) {
                (Some(f), Some(w)) => {
                    compared += 1;
                    overlapping += usize::from(w.dist < 0.0);
                    assert!((f.dist - w.dist).abs() < 2e-5, "{} vs {}", f.dist, w.dist);
                    // The fast one is consistent: its points lie the distance apart along the normal.
                    assert!(((f.point2 - f.point1).dot(f.normal1) - f.dist).abs() < 1e-9);
                    if w.dist > 1e-3 {
                        assert!(
                            f.normal1.dot(w.normal1) > 0.999,
                            "{:?} vs {:?}",
                            f.normal1,
                            w.normal1
                        );
                        assert!(
                            (f.point1 - w.point1).length() < 2e-3 && (f.point2 - w.point2).length() < 2e-3
                        );
                    }
                }
                (None, None) => {}
                (f, w) => {
                    // Only at the horizon's edge, by the tolerance.
                    let d = f.or(w).unwrap().dist;
                    assert!((d - horizon).abs() < 2e-5, "one query found {d}, the other none");
                }
            }
        }
        assert!(
            compared > 1000 && overlapping > 100,
            "{compared} compared, {overlapping} overlapping"
        );
    }
}
