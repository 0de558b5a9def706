//! Primitive fits of one cluster standing on the table, in the table's frame: a vertical
//! cylinder (geometric circle fit of the side points) or a box (minimum-area rectangle of the
//! footprint); the one whose surface the side points follow better wins.

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};

use crate::plane::Plane;

/// The table's frame: origin on the plane, `n` up, `e1`, `e2` spanning the plane.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TableFrame {
    pub origin: Vector3<f64>,
    pub e1: Vector3<f64>,
    pub e2: Vector3<f64>,
    pub n: Vector3<f64>,
}

impl TableFrame {
    /// The frame of a plane, `e1` along the base x projected onto it.
    pub fn of(plane: &Plane) -> Self {
        let n = plane.normal;
        let e1 = (Vector3::x() - n * n.x).normalize();
        Self {
            origin: n * plane.offset,
            e1,
            e2: n.cross(&e1),
            n,
        }
    }

    /// A base-frame point in table coordinates `[x, y, height]`.
    pub fn local(&self, p: &Vector3<f64>) -> [f64; 3] {
        let d = p - self.origin;
        [d.dot(&self.e1), d.dot(&self.e2), d.dot(&self.n)]
    }

    /// Table coordinates back to the base frame.
    pub fn base(&self, l: &[f64; 3]) -> Vector3<f64> {
        self.origin + self.e1 * l[0] + self.e2 * l[1] + self.n * l[2]
    }

    /// Orientation in the base frame of a frame turned by `yaw` about the table's normal.
    pub fn orientation(&self, yaw: f64) -> UnitQuaternion<f64> {
        let (s, c) = yaw.sin_cos();
        let x = self.e1 * c + self.e2 * s;
        let y = self.n.cross(&x);
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[
            x, y, self.n,
        ])))
    }
}

/// A primitive's shape.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Shape {
    Cylinder,
    Box,
}

/// A fitted primitive in table coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fit {
    pub shape: Shape,
    /// Centre of the footprint in table coordinates.
    pub center_xy: [f64; 2],
    /// Box: the angle of its x side from `e1`, in [-pi/4, pi/4); cylinder: 0.
    pub yaw: f64,
    /// Cylinder: radius; box: full sides `[x, y]`.
    pub radius: f64,
    pub sides: [f64; 2],
    /// Top above the table.
    pub height: f64,
    /// Share of the cluster's points within the surface tolerance of the primitive.
    pub quality: f64,
    /// RMS distance of the side points to the primitive's side surface, metres.
    pub side_rms_m: f64,
}

/// Side points are those at least this far below the top.
const SIDE_BAND_M: f64 = 0.01;
/// Fewest side points for a circle fit.
const MIN_SIDE_POINTS: usize = 8;
/// Share of the footprint's projections cut at each end when measuring a box's sides.
const SIDE_TRIM: f64 = 0.005;

/// The geometric least-squares circle of 2D points: Kasa's algebraic fit, then Gauss-Newton on
/// the distances. `None` for fewer than three points or a degenerate (collinear) set.
pub fn fit_circle(pts: &[[f64; 2]]) -> Option<([f64; 2], f64)> {
    if pts.len() < 3 {
        return None;
    }
    // Kasa: x^2 + y^2 + D x + E y + F = 0, least squares.
    let (mut ata, mut atb) = (Matrix3::<f64>::zeros(), Vector3::<f64>::zeros());
    let m = pts.iter().fold([0.0; 2], |a, p| [a[0] + p[0], a[1] + p[1]]);
    let m = [m[0] / pts.len() as f64, m[1] / pts.len() as f64];
    for p in pts {
        let (x, y) = (p[0] - m[0], p[1] - m[1]);
        let row = Vector3::new(x, y, 1.0);
        ata += row * row.transpose();
        atb += row * -(x * x + y * y);
    }
    let sol = ata.lu().solve(&atb)?;
    let (mut cx, mut cy) = (-sol.x / 2.0, -sol.y / 2.0);
    let r2 = cx * cx + cy * cy - sol.z;
    if !(r2 > 0.0 && r2.is_finite()) {
        return None;
    }
    let mut r = r2.sqrt();
    for _ in 0..20 {
        let (mut jtj, mut jtr) = (Matrix3::<f64>::zeros(), Vector3::<f64>::zeros());
        for p in pts {
            let (dx, dy) = (p[0] - m[0] - cx, p[1] - m[1] - cy);
            let d = (dx * dx + dy * dy).sqrt().max(1e-12);
            let j = Vector3::new(-dx / d, -dy / d, -1.0);
            let res = d - r;
            jtj += j * j.transpose();
            jtr += j * res;
        }
        let step = jtj.lu().solve(&-jtr)?;
        cx += step.x;
        cy += step.y;
        r += step.z;
        if step.norm() < 1e-9 {
            break;
        }
    }
    (r > 0.0 && r.is_finite()).then_some(([cx + m[0], cy + m[1]], r))
}

/// Convex hull of 2D points (Andrew's monotone chain), counter-clockwise.
pub fn convex_hull(pts: &[[f64; 2]]) -> Vec<[f64; 2]> {
    let mut p = pts.to_vec();
    p.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    p.dedup();
    if p.len() < 3 {
        return p;
    }
    let cross = |o: &[f64; 2], a: &[f64; 2], b: &[f64; 2]| {
        (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
    };
    let mut hull: Vec<[f64; 2]> = Vec::with_capacity(2 * p.len());
    for pass in 0..2 {
        let start = hull.len();
        let iter: Box<dyn Iterator<Item = &[f64; 2]>> = if pass == 0 {
            Box::new(p.iter())
        } else {
            Box::new(p.iter().rev())
        };
        for q in iter {
            while hull.len() >= start + 2 && cross(&hull[hull.len() - 2], &hull[hull.len() - 1], q) <= 0.0 {
                hull.pop();
            }
            hull.push(*q);
        }
        hull.pop();
    }
    hull
}

/// The smallest and largest coordinates of `pts` along the axes turned by `yaw`.
fn extents(pts: &[[f64; 2]], yaw: f64) -> ([f64; 2], [f64; 2]) {
    let (s, c) = yaw.sin_cos();
    pts.iter().fold(([f64::MAX; 2], [f64::MIN; 2]), |(lo, hi), p| {
        let (u, v) = (c * p[0] + s * p[1], -s * p[0] + c * p[1]);
        ([lo[0].min(u), lo[1].min(v)], [hi[0].max(u), hi[1].max(v)])
    })
}

/// The yaw in [-pi/4, pi/4) of the minimum-area rectangle around a convex hull.
pub fn min_area_yaw(hull: &[[f64; 2]]) -> f64 {
    let mut best = (f64::MAX, 0.0);
    for i in 0..hull.len() {
        let (a, b) = (hull[i], hull[(i + 1) % hull.len()]);
        let yaw = (b[1] - a[1]).atan2(b[0] - a[0]);
        let (lo, hi) = extents(hull, yaw);
        let area = (hi[0] - lo[0]) * (hi[1] - lo[1]);
        if area < best.0 {
            best = (area, yaw);
        }
    }
    wrap_quarter(best.1)
}

/// The yaw in [-pi/4, pi/4), among the hull's edge directions, of the rectangle around the hull
/// whose sides the side points follow best (least squares). The minimum-area rectangle is
/// ambiguous when only two faces are seen (an L's hull is a triangle: the rectangle on its
/// hypotenuse has the same area).
pub fn best_side_yaw(hull: &[[f64; 2]], side: &[[f64; 2]]) -> f64 {
    let mut best = (f64::MAX, 0.0);
    for i in 0..hull.len() {
        let (a, b) = (hull[i], hull[(i + 1) % hull.len()]);
        let yaw = wrap_quarter((b[1] - a[1]).atan2(b[0] - a[0]));
        let (s, c) = yaw.sin_cos();
        let (lo, hi) = extents(hull, yaw);
        let cost: f64 = side
            .iter()
            .map(|p| {
                let (u, v) = (c * p[0] + s * p[1], -s * p[0] + c * p[1]);
                let d = (u - lo[0]).min(hi[0] - u).min(v - lo[1]).min(hi[1] - v).max(0.0);
                d * d
            })
            .sum();
        if cost < best.0 {
            best = (cost, yaw);
        }
    }
    best.1
}

/// An angle folded into [-pi/4, pi/4) (a rectangle's yaw is defined modulo pi/2).
fn wrap_quarter(a: f64) -> f64 {
    let q = std::f64::consts::FRAC_PI_2;
    a - q * ((a + q / 2.0) / q).floor()
}

/// The `q`-quantile of `v` (sorted in place).
fn quantile(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

/// Fits a cylinder and a box to `pts` (table coordinates `[x, y, height]`), keeping the better.
pub fn fit_object(pts: &[[f64; 3]], surface_tol_m: f64) -> Option<Fit> {
    if pts.len() < MIN_SIDE_POINTS {
        return None;
    }
    let mut hs: Vec<f64> = pts.iter().map(|p| p[2]).collect();
    let top_rough = quantile(&mut hs, 0.95);
    let side: Vec<[f64; 2]> = pts
        .iter()
        .filter(|p| p[2] < top_rough - SIDE_BAND_M)
        .map(|p| [p[0], p[1]])
        .collect();
    let footprint: Vec<[f64; 2]> = pts.iter().map(|p| [p[0], p[1]]).collect();
    let boxed = fit_box(pts, &footprint, &side, surface_tol_m);
    let cylinder = if side.len() >= MIN_SIDE_POINTS {
        fit_cylinder(pts, &side, surface_tol_m)
    } else {
        None
    };
    match (cylinder, boxed) {
        (Some(c), Some(b)) => Some(if c.side_rms_m <= b.side_rms_m { c } else { b }),
        (c, b) => c.or(b),
    }
}

/// The top above the table: the median height of the points well inside the footprint (the top
/// face seen from above), else the 98th percentile of all heights.
fn top_height(pts: &[[f64; 3]], inside: impl Fn(&[f64; 3]) -> bool) -> f64 {
    let mut top: Vec<f64> = pts.iter().filter(|p| inside(p)).map(|p| p[2]).collect();
    if top.len() >= 5 {
        quantile(&mut top, 0.5)
    } else {
        let mut hs: Vec<f64> = pts.iter().map(|p| p[2]).collect();
        quantile(&mut hs, 0.98)
    }
}

fn rms(v: impl Iterator<Item = f64>) -> f64 {
    let (s, n) = v.fold((0.0, 0usize), |(s, n), d| (s + d * d, n + 1));
    if n == 0 { f64::MAX } else { (s / n as f64).sqrt() }
}

fn fit_cylinder(pts: &[[f64; 3]], side: &[[f64; 2]], tol: f64) -> Option<Fit> {
    let (c, r) = fit_circle(side)?;
    if !(0.005..=0.3).contains(&r) {
        return None;
    }
    let radial = |p: &[f64]| ((p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2)).sqrt();
    let height = top_height(pts, |p| radial(p) < 0.6 * r);
    let side_rms_m = rms(side.iter().map(|p| radial(p) - r));
    let on_surface = pts
        .iter()
        .filter(|p| {
            let rho = radial(&p[..]);
            (rho - r).abs() <= tol || (rho < r && (p[2] - height).abs() <= tol)
        })
        .count();
    Some(Fit {
        shape: Shape::Cylinder,
        center_xy: c,
        yaw: 0.0,
        radius: r,
        sides: [2.0 * r, 2.0 * r],
        height,
        quality: on_surface as f64 / pts.len() as f64,
        side_rms_m,
    })
}

fn fit_box(pts: &[[f64; 3]], footprint: &[[f64; 2]], side: &[[f64; 2]], tol: f64) -> Option<Fit> {
    let hull = convex_hull(footprint);
    if hull.len() < 3 {
        return None;
    }
    let yaw = if side.len() >= MIN_SIDE_POINTS {
        best_side_yaw(&hull, side)
    } else {
        min_area_yaw(&hull)
    };
    let (s, c) = yaw.sin_cos();
    let to_box = |p: &[f64]| (c * p[0] + s * p[1], -s * p[0] + c * p[1]);
    let (mut us, mut vs): (Vec<f64>, Vec<f64>) = footprint.iter().map(|p| to_box(p)).unzip();
    let (u0, u1) = (quantile(&mut us, SIDE_TRIM), quantile(&mut us, 1.0 - SIDE_TRIM));
    let (v0, v1) = (quantile(&mut vs, SIDE_TRIM), quantile(&mut vs, 1.0 - SIDE_TRIM));
    let (uc, vc, hu, hv) = ((u0 + u1) / 2.0, (v0 + v1) / 2.0, (u1 - u0) / 2.0, (v1 - v0) / 2.0);
    if hu <= 0.0 || hv <= 0.0 {
        return None;
    }
    // Distance of a footprint point to the rectangle's boundary.
    let boundary = |p: &[f64]| {
        let (u, v) = to_box(p);
        let (du, dv) = ((u - uc).abs() - hu, (v - vc).abs() - hv);
        if du <= 0.0 && dv <= 0.0 {
            -du.max(dv)
        } else {
            (du.max(0.0).powi(2) + dv.max(0.0).powi(2)).sqrt()
        }
    };
    let inside = |p: &[f64]| {
        let (u, v) = to_box(p);
        (u - uc).abs() < 0.6 * hu && (v - vc).abs() < 0.6 * hv
    };
    let height = top_height(pts, |p| inside(&p[..]));
    let on_surface = pts
        .iter()
        .filter(|p| boundary(&p[..]) <= tol || (p[2] - height).abs() <= tol)
        .count();
    Some(Fit {
        shape: Shape::Box,
        center_xy: [c * uc - s * vc, s * uc + c * vc],
        yaw,
        radius: 0.0,
        sides: [2.0 * hu, 2.0 * hv],
        height,
        quality: on_surface as f64 / pts.len() as f64,
        side_rms_m: rms(side.iter().map(|p| boundary(p))),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Tolerances of the known-answer tests with 2 mm noise.
    const CENTER_TOL_M: f64 = 0.003;
    const SIZE_TOL_M: f64 = 0.004;

    /// Points of a cylinder's front half (as a camera at -x sees it) and of its top face.
    fn cylinder_points(c: [f64; 2], r: f64, h: f64, noise: f64, seed: u64) -> Vec<[f64; 3]> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut out = Vec::new();
        for _ in 0..1500 {
            let a = rng.random_range(std::f64::consts::FRAC_PI_2 * 1.1..std::f64::consts::FRAC_PI_2 * 2.9);
            let rr = r + rng.random_range(-noise..noise);
            out.push([
                c[0] + rr * a.cos(),
                c[1] + rr * a.sin(),
                rng.random_range(0.012..h),
            ]);
        }
        for _ in 0..600 {
            let (a, rho) = (
                rng.random_range(0.0..std::f64::consts::TAU),
                r * rng.random::<f64>().sqrt(),
            );
            out.push([
                c[0] + rho * a.cos(),
                c[1] + rho * a.sin(),
                h + rng.random_range(-noise..noise),
            ]);
        }
        out
    }

    #[test]
    fn circle_fit_of_a_half_arc_is_exact_without_noise() {
        let pts: Vec<[f64; 2]> = (0..50)
            .map(|i| {
                let a = std::f64::consts::PI * i as f64 / 49.0;
                [0.3 + 0.04 * a.cos(), -0.1 + 0.04 * a.sin()]
            })
            .collect();
        let (c, r) = fit_circle(&pts).unwrap();
        assert!((c[0] - 0.3).abs() < 1e-9 && (c[1] + 0.1).abs() < 1e-9 && (r - 0.04).abs() < 1e-9);
        assert!(fit_circle(&[[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]]).is_none());
    }

    #[test]
    fn a_noisy_cylinder_is_a_cylinder_of_its_radius_and_height() {
        let pts = cylinder_points([0.6, -0.2], 0.035, 0.25, 0.002, 1);
        let f = fit_object(&pts, 0.006).unwrap();
        assert_eq!(f.shape, Shape::Cylinder);
        assert!((f.center_xy[0] - 0.6).abs() < CENTER_TOL_M && (f.center_xy[1] + 0.2).abs() < CENTER_TOL_M);
        assert!((f.radius - 0.035).abs() < SIZE_TOL_M, "{}", f.radius);
        assert!((f.height - 0.25).abs() < SIZE_TOL_M, "{}", f.height);
        assert!(f.quality > 0.9, "{}", f.quality);
    }

    #[test]
    fn a_noisy_turned_box_is_a_box_of_its_sides() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let (yaw, sx, sy, h) = (0.3f64, 0.19, 0.07, 0.28);
        let (s, c) = yaw.sin_cos();
        let place = |u: f64, v: f64| [0.8 + c * u - s * v, -0.3 + s * u + c * v];
        let mut pts = Vec::new();
        for _ in 0..2000 {
            let (u, v) = (
                rng.random_range(-sx / 2.0..sx / 2.0),
                rng.random_range(-sy / 2.0..sy / 2.0),
            );
            let xy = place(u, v);
            pts.push([xy[0], xy[1], h + rng.random_range(-0.002..0.002)]);
        }
        for _ in 0..1000 {
            // The two faces towards -x.
            let (u, v) = if rng.random::<bool>() {
                (-sx / 2.0, rng.random_range(-sy / 2.0..sy / 2.0))
            } else {
                (rng.random_range(-sx / 2.0..sx / 2.0), -sy / 2.0)
            };
            let xy = place(u + rng.random_range(-0.002..0.002), v);
            pts.push([xy[0], xy[1], rng.random_range(0.012..h)]);
        }
        let f = fit_object(&pts, 0.006).unwrap();
        assert_eq!(f.shape, Shape::Box);
        assert!((f.yaw - yaw).abs() < 0.03, "{}", f.yaw);
        assert!((f.center_xy[0] - 0.8).abs() < CENTER_TOL_M && (f.center_xy[1] + 0.3).abs() < CENTER_TOL_M);
        assert!(
            (f.sides[0] - sx).abs() < SIZE_TOL_M && (f.sides[1] - sy).abs() < SIZE_TOL_M,
            "{:?}",
            f.sides
        );
        assert!((f.height - h).abs() < SIZE_TOL_M);
    }

    #[test]
    fn hull_and_rectangle_of_a_square() {
        let pts = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0], [0.5, 0.5]];
        assert_eq!(convex_hull(&pts).len(), 4);
        assert!(min_area_yaw(&convex_hull(&pts)).abs() < 1e-12);
        assert!((wrap_quarter(std::f64::consts::FRAC_PI_2 + 0.1) - 0.1).abs() < 1e-12);
    }

    #[test]
    fn table_frame_round_trips() {
        let plane = Plane {
            normal: Vector3::new(0.05, 0.0, 1.0).normalize(),
            offset: 0.74,
        };
        let f = TableFrame::of(&plane);
        let p = Vector3::new(0.6, -0.2, 0.9);
        assert!((f.base(&f.local(&p)) - p).norm() < 1e-12);
        assert!((f.local(&p)[2] - plane.height(&p)).abs() < 1e-12);
        assert!((f.orientation(0.0) * Vector3::z() - plane.normal).norm() < 1e-12);
    }
}
