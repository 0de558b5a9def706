//! Euclidean clustering over a voxel grid: voxels within the tolerance (in whole voxels) are
//! connected, and each connected set of enough points is a cluster.

use crate::cloud::VoxelGrid;

/// Connected sets of the voxels `keep` marks, each with at least `min_points` and at most
/// `max_points` points; voxel indices, in order of their first voxel.
pub fn clusters(
    grid: &VoxelGrid,
    keep: &[bool],
    tolerance_m: f64,
    min_points: usize,
    max_points: usize,
) -> Vec<Vec<u32>> {
    let reach = ((tolerance_m / grid.voxel_m).ceil() as i32).max(1);
    let mut label = vec![u32::MAX; grid.len()];
    let mut out = Vec::new();
    let mut stack = Vec::new();
    for seed in 0..grid.len() {
        if !keep[seed] || label[seed] != u32::MAX {
            continue;
        }
        let id = out.len() as u32;
        let mut members = vec![seed as u32];
        label[seed] = id;
        stack.push(seed as u32);
        while let Some(v) = stack.pop() {
            let k = grid.keys[v as usize];
            for dx in -reach..=reach {
                for dy in -reach..=reach {
                    for dz in -reach..=reach {
                        let n = [k[0] + dx, k[1] + dy, k[2] + dz];
                        if let Some(&j) = grid.index.get(&n)
                            && keep[j as usize]
                            && label[j as usize] == u32::MAX
                        {
                            label[j as usize] = id;
                            members.push(j);
                            stack.push(j);
                        }
                    }
                }
            }
        }
        let points: usize = members.iter().map(|&v| grid.counts[v as usize] as usize).sum();
        // Too small or too large: mark as visited under an id no cluster keeps.
        if (min_points..=max_points).contains(&points) {
            out.push(members);
        } else {
            for &m in &members {
                label[m as usize] = u32::MAX - 1;
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    #[test]
    fn separates_blobs_a_gap_apart_and_drops_small_ones() {
        let mut pts = Vec::new();
        for i in 0..10 {
            for j in 0..10 {
                pts.push(Vector3::new(i as f64 * 0.005, j as f64 * 0.005, 0.0));
                pts.push(Vector3::new(0.1 + i as f64 * 0.005, j as f64 * 0.005, 0.0));
            }
        }
        pts.push(Vector3::new(0.5, 0.5, 0.5));
        let g = VoxelGrid::build(&pts, 0.01);
        let keep = vec![true; g.len()];
        let c = clusters(&g, &keep, 0.01, 10, 1000);
        assert_eq!(c.len(), 2);
        let sizes: Vec<u32> = c
            .iter()
            .map(|m| m.iter().map(|&v| g.counts[v as usize]).sum())
            .collect();
        assert_eq!(sizes, vec![100, 100]);
    }
}
