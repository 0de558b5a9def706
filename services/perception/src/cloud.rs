//! Depth frame -> point cloud in the base frame -> voxel grid.

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};
use rustc_hash::FxHashMap;

use crate::settings::CloudSettings;

/// A depth frame as perception reads it (wire types convert at the edge).
#[derive(Debug, Clone, Copy)]
pub struct Frame<'a> {
    pub width: usize,
    pub height: usize,
    /// Pinhole intrinsics, pixels.
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    /// Millimetres, row-major, 0 = invalid; at least `width * height` values.
    pub depth_mm: &'a [u16],
}

/// Why a frame gives no cloud.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameProblem {
    /// Not the configured size, or fewer pixels than it claims, or bad intrinsics.
    BadSize,
    /// No valid depth pixel.
    NoValidDepth,
}

/// Largest deviation of a rigid pose's quaternion norm from 1.
pub const UNIT_QUAT_TOL: f64 = 1e-6;

/// The pose `(position, quaternion x y z w)` as an isometry, if it is a rigid transform.
pub fn rigid_pose(position: &[f64; 3], quat_xyzw: &[f64; 4]) -> Option<Isometry3<f64>> {
    if !position.iter().chain(quat_xyzw).all(|v| v.is_finite()) {
        return None;
    }
    let q = Quaternion::new(quat_xyzw[3], quat_xyzw[0], quat_xyzw[1], quat_xyzw[2]);
    if (q.norm() - 1.0).abs() > UNIT_QUAT_TOL {
        return None;
    }
    Some(Isometry3::from_parts(
        Translation3::new(position[0], position[1], position[2]),
        UnitQuaternion::new_unchecked(q),
    ))
}

/// Points of a frame in the base frame, with the pixel each came from.
#[derive(Debug, Clone, Default)]
pub struct Cloud {
    pub points: Vec<Vector3<f64>>,
    /// Row-major pixel index of each point.
    pub pixels: Vec<u32>,
}

/// Unprojects every `pixel_stride`-th pixel of valid depth within range.
pub fn unproject(
    frame: &Frame<'_>,
    base_from_camera: &Isometry3<f64>,
    s: &CloudSettings,
    out: &mut Cloud,
) -> Result<(), FrameProblem> {
    out.points.clear();
    out.pixels.clear();
    let (w, h) = (frame.width, frame.height);
    if w != s.width
        || h != s.height
        || frame.depth_mm.len() < w * h
        || !(frame.fx > 0.0 && frame.fy > 0.0 && frame.cx.is_finite() && frame.cy.is_finite())
    {
        return Err(FrameProblem::BadSize);
    }
    let rot = base_from_camera.rotation.to_rotation_matrix();
    let t = base_from_camera.translation.vector;
    let max_mm = (s.max_depth_m * 1000.0).min(u16::MAX as f64) as u16;
    let mut any_valid = false;
    for v in (0..h).step_by(s.pixel_stride) {
        let y_over_z = (v as f64 - frame.cy) / frame.fy;
        let row = &frame.depth_mm[v * w..(v + 1) * w];
        for u in (0..w).step_by(s.pixel_stride) {
            let d = row[u];
            if d == 0 {
                continue;
            }
            any_valid = true;
            if d > max_mm {
                continue;
            }
            let z = d as f64 * 1e-3;
            let p = Vector3::new((u as f64 - frame.cx) / frame.fx * z, y_over_z * z, z);
            out.points.push(rot * p + t);
            out.pixels.push((v * w + u) as u32);
        }
    }
    if !any_valid && !frame.depth_mm[..w * h].iter().any(|&d| d != 0) {
        return Err(FrameProblem::NoValidDepth);
    }
    Ok(())
}

/// A sparse voxel grid over a cloud: one centroid per occupied voxel.
#[derive(Debug, Clone, Default)]
pub struct VoxelGrid {
    pub voxel_m: f64,
    pub keys: Vec<[i32; 3]>,
    pub centroids: Vec<Vector3<f64>>,
    /// Points per voxel.
    pub counts: Vec<u32>,
    /// Voxel of each input point.
    pub point_voxel: Vec<u32>,
    pub index: FxHashMap<[i32; 3], u32>,
}

impl VoxelGrid {
    /// The voxel key of a point.
    pub fn key(&self, p: &Vector3<f64>) -> [i32; 3] {
        let k = |x: f64| (x / self.voxel_m).floor() as i32;
        [k(p.x), k(p.y), k(p.z)]
    }

    /// Downsamples `points` to voxel centroids.
    pub fn build(points: &[Vector3<f64>], voxel_m: f64) -> Self {
        let mut g = Self {
            voxel_m,
            ..Default::default()
        };
        g.index.reserve(points.len() / 4);
        g.point_voxel.reserve(points.len());
        for p in points {
            let key = g.key(p);
            let next = g.keys.len() as u32;
            let i = *g.index.entry(key).or_insert(next);
            if i == next {
                g.keys.push(key);
                g.centroids.push(Vector3::zeros());
                g.counts.push(0);
            }
            g.centroids[i as usize] += p;
            g.counts[i as usize] += 1;
            g.point_voxel.push(i);
        }
        for (c, n) in g.centroids.iter_mut().zip(&g.counts) {
            *c /= *n as f64;
        }
        g
    }

    pub fn len(&self) -> usize {
        self.keys.len()
    }

    pub fn is_empty(&self) -> bool {
        self.keys.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pose_must_be_rigid() {
        assert!(rigid_pose(&[0.0, 0.0, 1.0], &[0.0, 0.0, 0.0, 1.0]).is_some());
        assert!(rigid_pose(&[0.0, 0.0, 1.0], &[0.0, 0.0, 0.0, 2.0]).is_none());
        assert!(rigid_pose(&[f64::NAN, 0.0, 1.0], &[0.0, 0.0, 0.0, 1.0]).is_none());
    }

    #[test]
    fn unprojects_the_principal_point_along_the_optical_axis() {
        let s = CloudSettings {
            width: 4,
            height: 2,
            pixel_stride: 1,
            ..Default::default()
        };
        let mut depth = [0u16; 8];
        depth[5] = 1000;
        let frame = Frame {
            width: 4,
            height: 2,
            fx: 100.0,
            fy: 100.0,
            cx: 1.0,
            cy: 1.0,
            depth_mm: &depth,
        };
        let pose = Isometry3::translation(0.0, 0.0, 1.0);
        let mut c = Cloud::default();
        unproject(&frame, &pose, &s, &mut c).unwrap();
        assert_eq!(c.pixels, vec![5]);
        assert!((c.points[0] - Vector3::new(0.0, 0.0, 2.0)).norm() < 1e-12);
        let wrong = Frame { width: 3, ..frame };
        assert_eq!(unproject(&wrong, &pose, &s, &mut c), Err(FrameProblem::BadSize));
        let empty = [0u16; 8];
        let dark = Frame {
            depth_mm: &empty,
            ..frame
        };
        assert_eq!(
            unproject(&dark, &pose, &s, &mut c),
            Err(FrameProblem::NoValidDepth)
        );
    }

    #[test]
    fn voxel_centroids_average_their_points() {
        let pts = [
            Vector3::new(0.001, 0.001, 0.001),
            Vector3::new(0.003, 0.005, 0.001),
            Vector3::new(0.021, 0.0, 0.0),
        ];
        let g = VoxelGrid::build(&pts, 0.01);
        assert_eq!(g.len(), 2);
        assert_eq!(g.counts, vec![2, 1]);
        assert!((g.centroids[0] - Vector3::new(0.002, 0.003, 0.001)).norm() < 1e-12);
        assert_eq!(g.point_voxel, vec![0, 0, 1]);
    }
}
