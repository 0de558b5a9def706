//! The scene as perception sees it, for the services that plan in it (grasp/IK, the planner
//! pool): the static geometry of a scene file (table slabs, walls) with its objects replaced by
//! the estimate's, under their track ids.

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};

use crate::{ObjectKind, PlacedObject, Scene};
use homearm_ipc_types::Payload as _;
use homearm_ipc_types::perception::{OBJECT_TOO_CLOSE, ObjectKind as WireKind, SceneEstimate, SceneStatus};

/// A cut object (part of it nearer than the sensor's range) is assumed this much taller than
/// seen, so that planners keep clear of its unseen top.
pub const CUT_EXTRA_HEIGHT_M: f64 = 0.15;

/// `base` with its objects replaced by those of `est`; `None` unless the estimate is usable
/// (status `Ok`). With `grow_cut` (for collision worlds; not for grasping, which needs the seen
/// size), objects flagged as cut are [`CUT_EXTRA_HEIGHT_M`] taller.
pub fn with_perceived_objects(base: &Scene, est: &SceneEstimate, grow_cut: bool) -> Option<Scene> {
    if est.status != SceneStatus::Ok as u32 {
        return None;
    }
    let n = (est.n_objects as usize).min(est.objects.len());
    let objects = est.objects[..n]
        .iter()
        .map(|o| {
            let q = o.quat;
            let rot = UnitQuaternion::from_quaternion(Quaternion::new(q[3], q[0], q[1], q[2]));
            let mut pose =
                Isometry3::from_parts(Translation3::from(nalgebra::Vector3::from(o.position)), rot);
            let cylinder = o.kind == WireKind::Cylinder as u32;
            let mut dims = if cylinder {
                [o.dimensions[0], o.dimensions[1], 0.0]
            } else {
                o.dimensions
            };
            let hk = if cylinder { 1 } else { 2 };
            let bottom = o.position[2] - dims[hk] / 2.0;
            if grow_cut && o.flags & OBJECT_TOO_CLOSE != 0 {
                // Grow upwards from the bottom: the centre rises by half the extra height.
                dims[hk] += CUT_EXTRA_HEIGHT_M;
                pose.translation.vector += rot * nalgebra::Vector3::z() * (CUT_EXTRA_HEIGHT_M / 2.0);
            }
            let surface = supporting_surface(base, &pose.translation.vector, bottom);
            PlacedObject {
                id: o.id,
                label: o.label.as_str().unwrap_or("").to_string(),
                kind: if cylinder {
                    ObjectKind::Cylinder
                } else {
                    ObjectKind::Box
                },
                base_from_object: pose,
                dimensions: dims,
                surface,
                support_z: bottom,
            }
        })
        .collect();
    Some(Scene {
        objects,
        ..base.clone()
    })
}

/// The name of the scene box whose top is nearest below or at `bottom` under `xy` (the surface
/// an object stands on), or "none".
fn supporting_surface(base: &Scene, center: &nalgebra::Vector3<f64>, bottom: f64) -> String {
    base.boxes
        .iter()
        .filter_map(|(name, b)| {
            let l = b.base_from_box.inverse_transform_point(&(*center).into());
            let h = b.half_extents;
            let top = b.base_from_box.translation.vector.z + h.z;
            (l.x.abs() <= h.x && l.y.abs() <= h.y).then_some((name, (top - bottom).abs()))
        })
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(n, _)| n.clone())
        .unwrap_or_else(|| "none".into())
}

#[cfg(test)]
mod tests {
    use super::*;
    use homearm_ipc_types::Payload;

    #[test]
    fn objects_are_replaced_and_cut_ones_grown() {
        let dir =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/scenes/kitchen_table.toml");
        let base = Scene::load(&dir).unwrap();
        let mut est = SceneEstimate::boxed_zeroed();
        assert!(
            with_perceived_objects(&base, &est, true).is_some(),
            "status Ok, no objects"
        );
        est.n_objects = 2;
        est.objects[0].id = 7;
        est.objects[0].kind = WireKind::Cylinder as u32;
        est.objects[0].position = [0.6, -0.2, 0.84];
        est.objects[0].quat = [0.0, 0.0, 0.0, 1.0];
        est.objects[0].dimensions = [0.035, 0.2, 0.0];
        est.objects[0].flags = OBJECT_TOO_CLOSE;
        est.objects[1] = est.objects[0];
        est.objects[1].id = 8;
        est.objects[1].kind = WireKind::Box as u32;
        est.objects[1].flags = 0;
        est.objects[1].dimensions = [0.1, 0.05, 0.2];
        let s = with_perceived_objects(&base, &est, true).unwrap();
        let seen = with_perceived_objects(&base, &est, false).unwrap();
        assert_eq!(seen.objects[0].dimensions, [0.035, 0.2, 0.0]);
        assert_eq!(s.boxes, base.boxes);
        assert_eq!(s.objects.iter().map(|o| o.id).collect::<Vec<_>>(), vec![7, 8]);
        assert_eq!(s.objects[0].surface, "table");
        let cut = &s.objects[0];
        assert!((cut.dimensions[1] - (0.2 + CUT_EXTRA_HEIGHT_M)).abs() < 1e-12);
        assert!((cut.support_z - 0.74).abs() < 1e-12);
        assert!((cut.base_from_object.translation.z - (0.74 + cut.dimensions[1] / 2.0)).abs() < 1e-12);
        assert_eq!(s.objects[1].dimensions, [0.1, 0.05, 0.2]);
        est.status = SceneStatus::NoTable as u32;
        assert!(with_perceived_objects(&base, &est, true).is_none());
    }
}

/// Usable scene estimates kept, so a request can name the one it was made from (about a second
/// of perception at 30 Hz).
pub const KEPT_ESTIMATES: usize = 32;

/// The latest usable scene estimates, oldest first (at most [`KEPT_ESTIMATES`]): a request
/// names the one it came from by header sequence number, so a service answers in the scene its
/// asker saw, not in whichever estimate happened to arrive last (and a replay, reading the
/// recording in order, answers in the same one).
#[derive(Debug, Default)]
pub struct Estimates {
    kept: std::collections::VecDeque<Box<SceneEstimate>>,
}

impl Estimates {
    /// Keeps a usable estimate (others are ignored).
    pub fn observe(&mut self, e: &SceneEstimate) {
        if e.status == SceneStatus::Ok as u32 {
            if self.kept.len() == KEPT_ESTIMATES {
                self.kept.pop_front();
            }
            let mut b = SceneEstimate::boxed_zeroed();
            *b = *e;
            self.kept.push_back(b);
        }
    }

    /// Forgets every estimate (a freshly started process has none).
    pub fn clear(&mut self) {
        self.kept.clear();
    }

    /// The estimate of sequence number `seq` (the newest such, should perception have
    /// restarted); the latest for [`homearm_ipc_types::plan::LATEST_SCENE`] or one no longer
    /// kept; none before the first.
    pub fn named(&self, seq: u64) -> Option<&SceneEstimate> {
        match seq {
            homearm_ipc_types::plan::LATEST_SCENE => self.kept.back(),
            seq => self
                .kept
                .iter()
                .rev()
                .find(|e| e.header.seq == seq)
                .or(self.kept.back()),
        }
        .map(|e| &**e)
    }
}

#[cfg(test)]
mod estimates_tests {
    use super::*;
    use homearm_ipc_types::plan::LATEST_SCENE;

    fn estimate(seq: u64, status: SceneStatus) -> Box<SceneEstimate> {
        let mut e = SceneEstimate::boxed_zeroed();
        e.header.seq = seq;
        e.status = status as u32;
        e
    }

    #[test]
    fn a_named_estimate_is_found_else_the_latest_and_unusable_ones_are_skipped() {
        let mut h = Estimates::default();
        assert!(h.named(LATEST_SCENE).is_none());
        for seq in 1..=KEPT_ESTIMATES as u64 + 5 {
            h.observe(&estimate(seq, SceneStatus::Ok));
        }
        h.observe(&estimate(99, SceneStatus::NoTable));
        let last = KEPT_ESTIMATES as u64 + 5;
        assert_eq!(h.named(LATEST_SCENE).unwrap().header.seq, last);
        assert_eq!(h.named(10).unwrap().header.seq, 10);
        assert_eq!(h.named(3).unwrap().header.seq, last, "forgotten: the latest");
        assert_eq!(h.named(99).unwrap().header.seq, last, "unusable: never kept");
        // A restarted perception counts from 1 again: the newest of a number wins.
        h.observe(&estimate(10, SceneStatus::Ok));
        assert!(std::ptr::eq(h.named(10).unwrap(), h.named(LATEST_SCENE).unwrap()));
        h.clear();
        assert!(h.named(10).is_none());
    }
}
