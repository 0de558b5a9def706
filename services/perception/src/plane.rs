//! The supporting plane: RANSAC over voxel centroids restricted to near-horizontal planes at a
//! table's height, refit by least squares on its inliers.

use nalgebra::{Matrix3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::settings::PlaneSettings;

/// Points `p` with `normal . p = offset`; the normal is a unit vector pointing up (+z).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plane {
    pub normal: Vector3<f64>,
    pub offset: f64,
}

impl Plane {
    /// Signed height of `p` above the plane.
    pub fn height(&self, p: &Vector3<f64>) -> f64 {
        self.normal.dot(p) - self.offset
    }

    /// The plane through three points, normal up; `None` when they are (nearly) collinear.
    pub fn through(a: &Vector3<f64>, b: &Vector3<f64>, c: &Vector3<f64>) -> Option<Self> {
        let n = (b - a).cross(&(c - a));
        let len = n.norm();
        if len < 1e-9 {
            return None;
        }
        let n = if n.z < 0.0 { -n / len } else { n / len };
        Some(Self {
            normal: n,
            offset: n.dot(a),
        })
    }

    /// The least-squares plane of `points` (normal: the covariance's smallest eigenvector).
    pub fn fit(points: &[Vector3<f64>]) -> Option<Self> {
        if points.len() < 3 {
            return None;
        }
        let mean = points.iter().sum::<Vector3<f64>>() / points.len() as f64;
        let mut cov = Matrix3::zeros();
        for p in points {
            let d = p - mean;
            cov += d * d.transpose();
        }
        let eig = cov.symmetric_eigen();
        let (k, _) = eig
            .eigenvalues
            .iter()
            .enumerate()
            .min_by(|a, b| a.1.total_cmp(b.1))?;
        let n = eig.eigenvectors.column(k).into_owned();
        let n = if n.z < 0.0 { -n } else { n };
        Some(Self {
            normal: n,
            offset: n.dot(&mean),
        })
    }
}

/// The table found in a cloud: its plane, inlier indices and extent in the base xy.
#[derive(Debug, Clone, PartialEq)]
pub struct Table {
    pub plane: Plane,
    pub inliers: Vec<u32>,
    pub extent_min_xy: [f64; 2],
    pub extent_max_xy: [f64; 2],
}

/// Share of inliers cut at each end of the extent, so stray points do not stretch it.
const EXTENT_TRIM: f64 = 0.005;

/// RANSAC of the largest near-horizontal plane at a table's height among `points`.
pub fn find_table(points: &[Vector3<f64>], s: &PlaneSettings) -> Option<Table> {
    let candidates: Vec<u32> = (0..points.len() as u32)
        .filter(|&i| {
            let z = points[i as usize].z;
            z >= s.min_height_m - s.inlier_m && z <= s.max_height_m + s.inlier_m
        })
        .collect();
    if candidates.len() < s.min_inliers {
        return None;
    }
    let mut rng = ChaCha8Rng::seed_from_u64(s.seed);
    let sample: Vec<u32> = if candidates.len() <= s.score_sample {
        candidates.clone()
    } else {
        (0..s.score_sample)
            .map(|_| candidates[rng.random_range(0..candidates.len())])
            .collect()
    };
    let min_nz = s.max_tilt_deg.to_radians().cos();
    let acceptable = |p: &Plane| {
        // Height of the plane above the base origin along z.
        let z0 = p.offset / p.normal.z;
        p.normal.z >= min_nz && (s.min_height_m..=s.max_height_m).contains(&z0)
    };
    let mut best: Option<(usize, Plane)> = None;
    for _ in 0..s.iterations {
        let mut pick = || candidates[rng.random_range(0..candidates.len())] as usize;
        let (a, b, c) = (pick(), pick(), pick());
        let Some(plane) = Plane::through(&points[a], &points[b], &points[c]) else {
            continue;
        };
        if !acceptable(&plane) {
            continue;
        }
        let score = sample
            .iter()
            .filter(|&&i| plane.height(&points[i as usize]).abs() <= s.inlier_m)
            .count();
        if best.is_none_or(|(n, _)| score > n) {
            best = Some((score, plane));
        }
    }
    let (_, mut plane) = best?;
    let mut inliers = Vec::new();
    // Two refits: the first on the hypothesis's inliers, the second on the refit's.
    for _ in 0..2 {
        inliers = candidates
            .iter()
            .copied()
            .filter(|&i| plane.height(&points[i as usize]).abs() <= s.inlier_m)
            .collect();
        let pts: Vec<Vector3<f64>> = inliers.iter().map(|&i| points[i as usize]).collect();
        match Plane::fit(&pts) {
            Some(p) if acceptable(&p) => plane = p,
            _ => break,
        }
    }
    if inliers.len() < s.min_inliers {
        return None;
    }
    let mut xs: Vec<f64> = inliers.iter().map(|&i| points[i as usize].x).collect();
    let mut ys: Vec<f64> = inliers.iter().map(|&i| points[i as usize].y).collect();
    let (x0, x1) = trimmed_range(&mut xs);
    let (y0, y1) = trimmed_range(&mut ys);
    Some(Table {
        plane,
        inliers,
        extent_min_xy: [x0, y0],
        extent_max_xy: [x1, y1],
    })
}

/// The range of `v` without the [`EXTENT_TRIM`] share at each end.
fn trimmed_range(v: &mut [f64]) -> (f64, f64) {
    v.sort_by(f64::total_cmp);
    let cut = ((v.len() as f64 * EXTENT_TRIM) as usize).min(v.len().saturating_sub(1) / 2);
    (v[cut], v[v.len() - 1 - cut])
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A tilted table plane at 0.74 m with 2 mm noise, boxes of clutter and a wall: RANSAC finds
    /// the table within a millimetre and a fraction of a degree.
    #[test]
    fn finds_a_noisy_table_among_clutter() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let tilt = 2f64.to_radians();
        let n = Vector3::new(tilt.sin(), 0.0, tilt.cos());
        let mut pts = Vec::new();
        for _ in 0..4000 {
            let (x, y) = (rng.random_range(0.4..1.2), rng.random_range(-0.7..0.7));
            let noise = rng.random_range(-0.002..0.002);
            // n . p = 0.74 * n.z at (0, 0): solve z.
            let z = (0.74 * n.z - n.x * x) / n.z + noise;
            pts.push(Vector3::new(x, y, z));
        }
        for _ in 0..1500 {
            pts.push(Vector3::new(
                rng.random_range(0.5..0.6),
                rng.random_range(0.0..0.1),
                rng.random_range(0.75..1.0),
            ));
            pts.push(Vector3::new(
                1.4,
                rng.random_range(-1.0..1.0),
                rng.random_range(0.0..2.0),
            ));
        }
        let t = find_table(&pts, &PlaneSettings::default()).expect("a table");
        assert!((t.plane.normal - n).norm() < 0.2f64.to_radians(), "{:?}", t.plane);
        let z0 = t.plane.offset / t.plane.normal.z;
        assert!((z0 - 0.74).abs() < 1e-3, "{z0}");
        assert!(
            t.inliers.len() >= 3900 && t.inliers.len() <= 4100,
            "{}",
            t.inliers.len()
        );
        assert!((t.extent_min_xy[0] - 0.4).abs() < 0.02 && (t.extent_max_xy[1] - 0.7).abs() < 0.02);
    }

    #[test]
    fn no_table_in_a_vertical_wall_or_at_the_floor() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let wall: Vec<Vector3<f64>> = (0..3000)
            .map(|_| Vector3::new(1.4, rng.random_range(-1.0..1.0), rng.random_range(0.0..2.0)))
            .collect();
        assert!(find_table(&wall, &PlaneSettings::default()).is_none());
        let floor: Vec<Vector3<f64>> = (0..3000)
            .map(|_| Vector3::new(rng.random_range(0.5..2.0), rng.random_range(-1.0..1.0), 0.0))
            .collect();
        assert!(find_table(&floor, &PlaneSettings::default()).is_none());
    }
}
