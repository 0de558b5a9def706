//! The scene as perception sees it, for the services that plan in it (grasp/IK, the planner
//! pool): the static geometry of a scene file (table slabs, walls) with its objects replaced by
//! the estimate's, under their track ids; for the planners, the parts of the tables the camera
//! did not see are assumed occupied.

use nalgebra::{Isometry3, Point3, Quaternion, Translation3, UnitQuaternion, Vector3};

use crate::{BoxShape, ObjectKind, PlacedObject, Scene};
use homearm_ipc_types::Payload as _;
use homearm_ipc_types::perception::{
    CameraView, OBJECT_TOO_CLOSE, ObjectKind as WireKind, SceneEstimate, SceneStatus,
};

/// A cut object (part of it nearer than the sensor's range) is assumed this much taller than
/// seen, so that planners keep clear of its unseen top.
pub const CUT_EXTRA_HEIGHT_M: f64 = 0.15;

/// The columns over unseen parts of a table are this tall: the tallest object we pick (a
/// bottle, 0.28 m) and a little more.
pub const UNSEEN_HEIGHT_M: f64 = 0.3;
/// A table's top is divided into cells about this wide to tell what the camera saw.
pub const UNSEEN_CELL_M: f64 = 0.03;

/// A pose from a wire position and quaternion (x, y, z, w).
fn pose(position: &[f64; 3], quat_xyzw: &[f64; 4]) -> Isometry3<f64> {
    let q = quat_xyzw;
    Isometry3::from_parts(
        Translation3::from(Vector3::from(*position)),
        UnitQuaternion::from_quaternion(Quaternion::new(q[3], q[0], q[1], q[2])),
    )
}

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
            let mut pose = pose(&o.position, &o.quat);
            let rot = pose.rotation;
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

/// The world the planner pool plans in for `est`: its objects with cut ones grown, and the
/// tables' unseen parts as columns ([`unseen_columns`]); `None` unless the estimate is usable.
/// (grasp-ik checks its goals without the columns: an arm reaching anything near the image's
/// edge stands in them at the grasp, and the planners lower them around their goals.)
pub fn planning_scene(base: &Scene, est: &SceneEstimate) -> Option<Scene> {
    let mut scene = with_perceived_objects(base, est, true)?;
    scene.unseen = unseen_columns(base, &est.view);
    Some(scene)
}

/// The view of an R200-like camera (640 x 480, 59 x 46 degrees, the sim's default) at
/// `base_from_camera`, with perception's default depth range (0.5-2.5 m): what perception
/// reports for the sim's frames.
pub fn r200_view(base_from_camera: &Isometry3<f64>) -> CameraView {
    let f = |px: f64, deg: f64| (px / 2.0) / (deg.to_radians() / 2.0).tan();
    let r = base_from_camera.rotation;
    CameraView {
        base_from_camera_position: base_from_camera.translation.vector.into(),
        base_from_camera_quat: [r.i, r.j, r.k, r.w],
        fx: f(640.0, 59.0),
        fy: f(480.0, 46.0),
        cx: 319.5,
        cy: 239.5,
        min_depth_m: 0.5,
        max_depth_m: 2.5,
        width: 640,
        height: 480,
    }
}

/// The parts of each table's and counter's top in `base` that `view` does not cover, as boxes
/// standing on the top, [`UNSEEN_HEIGHT_M`] tall: an object there (out of the image, or beyond
/// the depth range) would not have been seen. A cell of the top (about [`UNSEEN_CELL_M`]) is
/// unseen when its centre is; the cells are merged into rectangles. None when the view is not
/// known (`width` 0).
///
/// The strip of a table nearer than the sensor's minimum range (for our robot a few centimetres
/// along the near edge, where every reach passes over the edge) is not assumed occupied: a
/// column there would stand where the forearm must go to any grasp. Objects reaching into the
/// near range from beyond it are seen in part, flagged cut and grown instead.
pub fn unseen_columns(base: &Scene, view: &CameraView) -> Vec<(String, BoxShape)> {
    if view.width == 0 {
        return Vec::new();
    }
    let camera_from_base = pose(&view.base_from_camera_position, &view.base_from_camera_quat).inverse();
    let mut out = Vec::new();
    for s in base.tops() {
        let base_from_top = s.base_from_top();
        let n = s.size.map(|l| ((l / UNSEEN_CELL_M).ceil() as usize).max(1));
        let step = [s.size[0] / n[0] as f64, s.size[1] / n[1] as f64];
        // The centre of cells [i0, i1) x [j0, j1) on the top, in the top's frame.
        let centre = |i0: usize, i1: usize, j0: usize, j1: usize| {
            Point3::new(
                (i0 + i1) as f64 * step[0] / 2.0 - s.size[0] / 2.0,
                (j0 + j1) as f64 * step[1] / 2.0 - s.size[1] / 2.0,
                0.0,
            )
        };
        let unseen = |i: usize, j: usize| {
            !sees(
                view,
                &(camera_from_base * base_from_top * centre(i, i + 1, j, j + 1)),
            )
        };
        for [i0, i1, j0, j1] in merge_cells(n, unseen) {
            let c = centre(i0, i1, j0, j1);
            out.push((
                s.name.clone(),
                BoxShape {
                    base_from_box: base_from_top * Isometry3::translation(c.x, c.y, UNSEEN_HEIGHT_M / 2.0),
                    half_extents: Vector3::new(
                        (i1 - i0) as f64 * step[0] / 2.0,
                        (j1 - j0) as f64 * step[1] / 2.0,
                        UNSEEN_HEIGHT_M / 2.0,
                    ),
                },
            ));
        }
    }
    out
}

/// Whether `view` sees the point `p` of the base frame: in its image, within its depth range
/// (the near range included).
pub fn in_view(view: &CameraView, p: &Point3<f64>) -> bool {
    if view.width == 0 {
        return false;
    }
    let c = pose(&view.base_from_camera_position, &view.base_from_camera_quat).inverse() * p;
    sees(view, &c) && c.z >= view.min_depth_m
}

/// Whether a point (camera frame) is in the image of `v`, not beyond its depth range (the near
/// range is not held against it: see [`unseen_columns`]).
fn sees(v: &CameraView, p: &Point3<f64>) -> bool {
    let u = v.fx * p.x / p.z + v.cx;
    let w = v.fy * p.y / p.z + v.cy;
    p.z > 0.0
        && p.z <= v.max_depth_m
        && (-0.5..=v.width as f64 - 0.5).contains(&u)
        && (-0.5..=v.height as f64 - 0.5).contains(&w)
}

/// Rectangles `[i0, i1, j0, j1]` (half-open) covering exactly the cells of an `n[0] x n[1]` grid
/// where `set(i, j)`: each row's runs along j, a run extended over the following rows that have
/// the same run.
fn merge_cells(n: [usize; 2], set: impl Fn(usize, usize) -> bool) -> Vec<[usize; 4]> {
    let mut done = Vec::new();
    let mut open: Vec<[usize; 4]> = Vec::new();
    for i in 0..n[0] {
        let mut runs = Vec::new();
        let mut j = 0;
        while j < n[1] {
            if set(i, j) {
                let j0 = j;
                while j < n[1] && set(i, j) {
                    j += 1;
                }
                runs.push((j0, j));
            } else {
                j += 1;
            }
        }
        let mut next = Vec::with_capacity(runs.len());
        for (j0, j1) in runs {
            match open.iter().position(|r| r[2] == j0 && r[3] == j1) {
                Some(k) => {
                    let mut r = open.swap_remove(k);
                    r[1] = i + 1;
                    next.push(r);
                }
                None => next.push([i, i + 1, j0, j1]),
            }
        }
        done.append(&mut open);
        open = next;
    }
    done.append(&mut open);
    done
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

    /// Our robot's camera as it looks at a table (waist upright, neck at 0.75 rad).
    fn robot_view() -> CameraView {
        r200_view(&pose(
            &[0.1136, 0.0, 1.1899],
            &[0.64839, -0.64839, 0.28212, -0.28212],
        ))
    }

    fn kitchen_table() -> Scene {
        let dir =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/scenes/kitchen_table.toml");
        Scene::load(&dir).unwrap()
    }

    #[test]
    fn merged_cells_cover_exactly_the_set_ones() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        for _ in 0..50 {
            let n = [rng.random_range(1..12), rng.random_range(1..12)];
            let set: Vec<Vec<bool>> = (0..n[0])
                .map(|_| (0..n[1]).map(|_| rng.random_bool(0.4)).collect())
                .collect();
            let mut covered = vec![vec![0; n[1]]; n[0]];
            for [i0, i1, j0, j1] in merge_cells(n, |i, j| set[i][j]) {
                assert!(i0 < i1 && j0 < j1);
                for row in &mut covered[i0..i1] {
                    for c in &mut row[j0..j1] {
                        *c += 1;
                    }
                }
            }
            for i in 0..n[0] {
                for j in 0..n[1] {
                    assert_eq!(covered[i][j], set[i][j] as i32, "cell {i},{j} of {n:?}");
                }
            }
        }
        // Rows with the same run are one rectangle.
        assert_eq!(merge_cells([4, 5], |_, j| j >= 3), vec![[0, 4, 3, 5]]);
    }

    #[test]
    fn the_tables_unseen_corners_are_columns_and_the_rest_is_free() {
        let scene = kitchen_table();
        assert!(
            unseen_columns(&scene, &CameraView::default()).is_empty(),
            "no view, nothing assumed"
        );
        let columns = unseen_columns(&scene, &robot_view());
        assert!(!columns.is_empty());
        let inside = |p: Point3<f64>| {
            columns.iter().any(|(_, b)| {
                let l = b.base_from_box.inverse_transform_point(&p);
                (0..3).all(|k| l[k].abs() <= b.half_extents[k])
            })
        };
        // The table's top is at 0.74, x 0.38 to 1.18, y -0.7 to 0.7. The image (59 degrees wide)
        // covers a wedge of it, |y| up to 0.28 at the near edge and 0.6 at the far one; the
        // sides beyond are unseen.
        assert!(inside(Point3::new(0.45, -0.55, 0.80)) && inside(Point3::new(0.45, 0.55, 0.80)));
        assert!(inside(Point3::new(0.45, -0.55, 0.74 + UNSEEN_HEIGHT_M - 0.01)));
        assert!(!inside(Point3::new(0.45, -0.55, 0.74 + UNSEEN_HEIGHT_M + 0.01)));
        for x in [0.40, 0.6, 0.8, 1.0, 1.15] {
            assert!(!inside(Point3::new(x, 0.0, 0.8)), "x {x} is seen");
        }
        assert!(!inside(Point3::new(0.45, -0.25, 0.8)) && !inside(Point3::new(1.1, -0.55, 0.8)));
        assert!(inside(Point3::new(1.1, -0.65, 0.8)));
        for (name, b) in &columns {
            assert_eq!(name, "table");
            let c = b.base_from_box.translation.vector;
            assert!((c.z - b.half_extents.z - 0.74).abs() < 1e-9, "stands on the top");
            assert!(c.x - b.half_extents.x >= 0.38 - 1e-9 && c.x + b.half_extents.x <= 1.18 + 1e-9);
            assert!(c.y.abs() + b.half_extents.y <= 0.7 + 1e-9);
        }
        // A few rectangles, not a cell each.
        assert!(columns.len() < 60, "{} columns", columns.len());
        // What the columns leave free is what the camera sees.
        let view = robot_view();
        assert!(in_view(&view, &Point3::new(0.8, 0.0, 0.74)));
        assert!(
            !in_view(&view, &Point3::new(0.45, -0.55, 0.74)),
            "beside the image"
        );
        assert!(
            !in_view(&view, &Point3::new(0.40, 0.0, 0.95)),
            "nearer than the range"
        );
        assert!(
            !in_view(&CameraView::default(), &Point3::new(0.8, 0.0, 0.74)),
            "no view"
        );
        let tops = scene.tops();
        assert_eq!(tops.len(), 1, "the wall is no top");
        assert_eq!(tops[0].name, "table");
        assert_eq!((tops[0].position, tops[0].size), ([0.78, 0.0, 0.74], [0.8, 1.4]));
    }

    #[test]
    fn unseen_columns_only_in_the_planners_world() {
        let base = kitchen_table();
        let mut est = SceneEstimate::boxed_zeroed();
        est.view = robot_view();
        let planning = planning_scene(&base, &est).unwrap();
        assert!(!planning.unseen.is_empty());
        assert_eq!(
            planning.objects,
            with_perceived_objects(&base, &est, true).unwrap().objects
        );
        for grow_cut in [true, false] {
            assert!(
                with_perceived_objects(&base, &est, grow_cut)
                    .unwrap()
                    .unseen
                    .is_empty(),
                "grasp-ik's worlds have none"
            );
        }
        assert!(base.unseen.is_empty(), "a scene file sees everything");
    }

    #[test]
    fn objects_are_replaced_and_cut_ones_grown() {
        let base = kitchen_table();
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
