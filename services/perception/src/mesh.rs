//! The obstacle mesh: a grid mesh over the depth image (edges across depth discontinuities
//! dropped), limited to graspable range, with an object's box cut out on request, decimated by
//! quadric edge collapse (meshoptimizer) to a triangle budget.

use nalgebra::{Isometry3, Vector3};

use crate::cloud::Frame;
use crate::settings::MeshSettings;

/// A triangle mesh in the base frame, metres.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Mesh {
    pub vertices: Vec<[f32; 3]>,
    pub triangles: Vec<[u32; 3]>,
}

/// A box (an object's primitive grown by a margin) whose vertices are left out.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Exclusion {
    pub base_from_box: Isometry3<f64>,
    pub half_extents: Vector3<f64>,
}

impl Exclusion {
    /// Whether a base-frame point lies in the box.
    pub fn contains(&self, p: &Vector3<f64>) -> bool {
        let l = self.base_from_box.inverse_transform_point(&(*p).into());
        l.x.abs() <= self.half_extents.x
            && l.y.abs() <= self.half_extents.y
            && l.z.abs() <= self.half_extents.z
    }
}

/// The mesh of a frame whose size has been checked.
pub fn obstacle_mesh(
    frame: &Frame<'_>,
    base_from_camera: &Isometry3<f64>,
    s: &MeshSettings,
    exclude: Option<&Exclusion>,
) -> Mesh {
    let step = s.grid_step_px;
    let (gw, gh) = (frame.width.div_ceil(step), frame.height.div_ceil(step));
    let mut index = vec![u32::MAX; gw * gh];
    let mut points: Vec<Vector3<f64>> = Vec::with_capacity(gw * gh);
    let rot = base_from_camera.rotation.to_rotation_matrix();
    let t = base_from_camera.translation.vector;
    for gv in 0..gh {
        let v = gv * step;
        for gu in 0..gw {
            let u = gu * step;
            let d = frame.depth_mm[v * frame.width + u];
            if d == 0 {
                continue;
            }
            let z = d as f64 * 1e-3;
            let p =
                rot * Vector3::new(
                    (u as f64 - frame.cx) / frame.fx * z,
                    (v as f64 - frame.cy) / frame.fy * z,
                    z,
                ) + t;
            if p.xy().norm() > s.range_m || exclude.is_some_and(|e| e.contains(&p)) {
                continue;
            }
            index[gv * gw + gu] = points.len() as u32;
            points.push(p);
        }
    }
    let max2 = s.max_edge_m * s.max_edge_m;
    let near = |a: u32, b: u32| (points[a as usize] - points[b as usize]).norm_squared() <= max2;
    let mut indices: Vec<u32> = Vec::new();
    for gv in 0..gh.saturating_sub(1) {
        for gu in 0..gw.saturating_sub(1) {
            let a = index[gv * gw + gu];
            let b = index[gv * gw + gu + 1];
            let c = index[(gv + 1) * gw + gu];
            let d = index[(gv + 1) * gw + gu + 1];
            if a != u32::MAX && b != u32::MAX && c != u32::MAX && near(a, b) && near(a, c) && near(b, c) {
                indices.extend([a, c, b]);
            }
            if b != u32::MAX && c != u32::MAX && d != u32::MAX && near(b, d) && near(c, d) && near(b, c) {
                indices.extend([b, c, d]);
            }
        }
    }
    let vertices: Vec<[f32; 3]> = points
        .iter()
        .map(|p| [p.x as f32, p.y as f32, p.z as f32])
        .collect();
    if indices.len() / 3 > s.triangle_budget {
        let target = s.triangle_budget * 3;
        // Error relative to the mesh's extent; 1 lets the budget decide.
        let mut simplified = meshopt::simplify_decoder(
            &indices,
            &vertices,
            target,
            1.0,
            meshopt::SimplifyOptions::None,
            None,
        );
        if simplified.len() > target {
            // Topology stopped the collapses short of the budget: cluster vertices instead.
            simplified = meshopt::simplify_sloppy_decoder(&simplified, &vertices, target, 1.0, None);
        }
        indices = simplified;
    }
    compact(&vertices, &indices)
}

/// Keeps only the vertices the triangles use, renumbered in order of first use.
fn compact(vertices: &[[f32; 3]], indices: &[u32]) -> Mesh {
    let mut remap = vec![u32::MAX; vertices.len()];
    let mut out = Mesh::default();
    let mut tri = [0u32; 3];
    for (k, &i) in indices.iter().enumerate() {
        if remap[i as usize] == u32::MAX {
            remap[i as usize] = out.vertices.len() as u32;
            out.vertices.push(vertices[i as usize]);
        }
        tri[k % 3] = remap[i as usize];
        if k % 3 == 2 {
            out.triangles.push(tri);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A flat wall 1 m in front of the camera with a step in depth across its middle column
    /// (grid spacing 1 cm at 1 m, under the 4 cm edge limit).
    fn wall(depth: &mut [u16], w: usize, h: usize) {
        for v in 0..h {
            for u in 0..w {
                depth[v * w + u] = if u < w / 2 { 1000 } else { 1300 };
            }
        }
    }

    #[test]
    fn discontinuities_are_not_bridged_and_the_budget_holds() {
        let (w, h) = (64, 48);
        let mut depth = vec![0u16; w * h];
        wall(&mut depth, w, h);
        let frame = Frame {
            width: w,
            height: h,
            fx: 200.0,
            fy: 200.0,
            cx: 31.5,
            cy: 23.5,
            depth_mm: &depth,
        };
        let pose = Isometry3::identity();
        let s = MeshSettings {
            grid_step_px: 2,
            triangle_budget: 100_000,
            range_m: 10.0,
            ..Default::default()
        };
        let m = obstacle_mesh(&frame, &pose, &s, None);
        // 32 x 24 grid: two halves of 16 x 24 vertices, 15 x 23 cells each, none across.
        assert_eq!(m.triangles.len(), 2 * 2 * 15 * 23);
        assert_eq!(m.vertices.len(), 32 * 24);
        let small = MeshSettings {
            triangle_budget: 50,
            ..s
        };
        let d = obstacle_mesh(&frame, &pose, &small, None);
        assert!(
            d.triangles.len() <= 50 && d.triangles.len() >= 4,
            "{}",
            d.triangles.len()
        );
        assert!(
            d.triangles
                .iter()
                .flatten()
                .all(|&i| (i as usize) < d.vertices.len())
        );
        // Both planes survive decimation: vertices at both depths.
        assert!(d.vertices.iter().any(|v| (v[2] - 1.0).abs() < 1e-3));
        assert!(d.vertices.iter().any(|v| (v[2] - 1.3).abs() < 1e-3));
        let cut = Exclusion {
            base_from_box: Isometry3::translation(0.0, 0.0, 1.0),
            half_extents: Vector3::new(0.1, 0.1, 0.1),
        };
        let e = obstacle_mesh(&frame, &pose, &s, Some(&cut));
        assert!(e.triangles.len() < m.triangles.len());
        assert!(!e.vertices.iter().any(|v| cut.contains(&Vector3::new(
            v[0] as f64,
            v[1] as f64,
            v[2] as f64
        ))));
    }
}
