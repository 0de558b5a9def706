//! What a pick did to the objects, from the sim's ground truth: the target's true id, whether it
//! moved or tipped before the grasp held it, and every other object it moved or knocked over.

use homearm_ipc_types::sim::GroundTruth;
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use serde::Serialize;

/// A target moved more than this before the grasp held it is disturbed, m.
pub const TARGET_MOVED_M: f64 = 0.01;
/// A target tilted more than this before the grasp held it is disturbed, rad (about 11 deg).
pub const TARGET_TILT_RAD: f64 = 0.2;
/// Another object that moved more than this is reported as disturbed, m.
pub const OTHER_MOVED_M: f64 = 0.005;
/// An object whose axis is further than this from where it was is tipped, rad (30 deg).
pub const TIPPED_RAD: f64 = std::f64::consts::FRAC_PI_6;
/// The true object nearest to the perceived target is it when within this, m.
const MATCH_M: f64 = 0.1;

/// An object other than the target that the pick moved.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Disturbed {
    pub id: u32,
    pub moved_m: f64,
    pub tipped: bool,
}

/// An object's pose in a ground-truth message: position and z axis (its up).
pub fn pose(g: &GroundTruth, id: u32) -> Option<(Vector3<f64>, Vector3<f64>)> {
    let k = (0..(g.n_objects as usize).min(g.ids.len())).find(|&k| g.ids[k] == id)?;
    let [x, y, z, w] = g.quats[k];
    let q = Quaternion::new(w, x, y, z);
    let up = if q.norm() > 1e-9 {
        UnitQuaternion::from_quaternion(q) * Vector3::z()
    } else {
        Vector3::z()
    };
    Some((Vector3::from(g.positions[k]), up))
}

/// The id of the true object nearest to `position` (the perceived target's centre), if close.
pub fn true_target(g: &GroundTruth, position: [f64; 3]) -> Option<u32> {
    let p = Vector3::from(position);
    (0..(g.n_objects as usize).min(g.ids.len()))
        .map(|k| (g.ids[k], (Vector3::from(g.positions[k]) - p).norm()))
        .filter(|&(_, d)| d < MATCH_M)
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(id, _)| id)
}

/// How far object `id` moved between two ground truths, and how far its axis turned (rad).
pub fn motion(before: &GroundTruth, after: &GroundTruth, id: u32) -> Option<(f64, f64)> {
    let ((p0, u0), (p1, u1)) = (pose(before, id)?, pose(after, id)?);
    Some(((p1 - p0).norm(), u0.dot(&u1).clamp(-1.0, 1.0).acos()))
}

/// Why the target counts as disturbed between `before` (the pick's start) and `now`, if it does.
pub fn target_disturbed(before: &GroundTruth, now: &GroundTruth, id: u32) -> Option<String> {
    let (moved, turned) = motion(before, now, id)?;
    (moved > TARGET_MOVED_M || turned > TARGET_TILT_RAD).then(|| {
        format!(
            "the target (object {id}) moved {:.1} cm and tilted {:.0} deg before the grasp held it (accepted: {:.0} cm, {:.0} deg)",
            moved * 100.0,
            turned.to_degrees(),
            TARGET_MOVED_M * 100.0,
            TARGET_TILT_RAD.to_degrees()
        )
    })
}

/// The objects other than `except` that moved more than [`OTHER_MOVED_M`] or tipped, and the
/// ids of every object (but `except`) tipped since `before`.
pub fn disturbed(before: &GroundTruth, after: &GroundTruth, except: &[u32]) -> (Vec<Disturbed>, Vec<u32>) {
    let (mut moved, mut tipped) = (Vec::new(), Vec::new());
    for &id in &before.ids[..(before.n_objects as usize).min(before.ids.len())] {
        if except.contains(&id) {
            continue;
        }
        let Some((m, turned)) = motion(before, after, id) else {
            continue;
        };
        let t = turned > TIPPED_RAD;
        if t {
            tipped.push(id);
        }
        if m > OTHER_MOVED_M || t {
            moved.push(Disturbed {
                id,
                moved_m: m,
                tipped: t,
            });
        }
    }
    (moved, tipped)
}

#[cfg(test)]
mod tests {
    use super::*;
    use homearm_ipc_types::Payload;

    fn truth(objects: &[(u32, [f64; 3], f64)]) -> Box<GroundTruth> {
        let mut g = GroundTruth::boxed_zeroed();
        g.n_objects = objects.len() as u32;
        for (k, &(id, p, tilt)) in objects.iter().enumerate() {
            let q = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), tilt);
            (g.ids[k], g.positions[k], g.quats[k]) = (id, p, [q.i, q.j, q.k, q.w]);
        }
        g
    }

    #[test]
    fn moved_and_tipped_objects_are_found_and_the_target_matched() {
        let a = truth(&[
            (1, [0.5, 0.0, 0.8], 0.0),
            (2, [0.6, 0.1, 0.8], 0.0),
            (3, [0.7, 0.0, 0.8], 0.0),
        ]);
        let b = truth(&[
            (1, [0.5, 0.0, 0.9], 0.0),
            (2, [0.6, 0.104, 0.8], 0.0),
            (3, [0.75, 0.0, 0.76], 1.5),
        ]);
        assert_eq!(true_target(&a, [0.52, 0.01, 0.8]), Some(1));
        assert_eq!(true_target(&a, [2.0, 0.0, 0.8]), None);
        let (moved, tipped) = disturbed(&a, &b, &[1]);
        assert_eq!(tipped, [3]);
        assert_eq!(moved.len(), 1, "object 2 moved 4 mm only: {moved:?}");
        assert_eq!((moved[0].id, moved[0].tipped), (3, true));
        assert!(target_disturbed(&a, &b, 1).is_some(), "10 cm");
        let c = truth(&[(1, [0.505, 0.0, 0.8], 0.1)]);
        assert_eq!(target_disturbed(&a, &c, 1), None, "5 mm and 6 deg are accepted");
    }
}
