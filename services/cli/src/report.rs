//! Pieces several command reports share.

use nalgebra::UnitQuaternion;
use serde::Serialize;

/// A pose as reports show it: position (metres) and unit quaternion `[x, y, z, w]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PoseReport {
    pub position: [f64; 3],
    pub quaternion_xyzw: [f64; 4],
}

impl PoseReport {
    pub fn of(pose: &homearm_urdf::Pose) -> Self {
        let t = pose.translation.vector;
        let r = UnitQuaternion::from_rotation_matrix(&pose.rotation);
        Self {
            position: [t.x, t.y, t.z],
            quaternion_xyzw: [r.i, r.j, r.k, r.w],
        }
    }
}

/// `v` in ascending order.
pub fn sorted(mut v: Vec<f64>) -> Vec<f64> {
    v.sort_by(f64::total_cmp);
    v
}

/// The `q`-quantile of an ascending slice (nearest rank), `None` when empty.
pub fn quantile(sorted: &[f64], q: f64) -> Option<f64> {
    (!sorted.is_empty()).then(|| sorted[((sorted.len() - 1) as f64 * q).round() as usize])
}

/// `{:.N}` of a value that may be missing: `-` then.
pub fn or_dash(v: Option<f64>, decimals: usize, unit: &str) -> String {
    v.map_or_else(|| "-".to_string(), |x| format!("{x:.decimals$}{unit}"))
}
