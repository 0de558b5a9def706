//! Setting the held object down (`homearm pick --place-at`): the pool plans, with the object in
//! the hand as part of the robot, to a pose that holds it upright above the spot; the hand
//! lowers it until its bottom is just over the spot, opens, backs off and goes to ready; the
//! ground truth says whether the object rests there, upright.

use homearm_urdf::Pose;
use nalgebra::{Point3, Rotation3, UnitQuaternion, Vector3};

use homearm_collision::held::Held;
use homearm_ipc_types::Payload;
use homearm_ipc_types::grasp::{GraspRequest, MAX_IK_GOALS, TargetKind};
use homearm_ipc_types::perception::{CameraView, ObjectEstimate, ObjectKind, SceneEstimate};
use homearm_ipc_types::plan::{HeldKind, HeldObject};
use homearm_ipc_types::sim::GroundTruth;
use homearm_scene::Top;
use homearm_scene::perceived::in_view;

use super::{Pick, RETREAT_M, Step, TRUTH_WAIT_NS, go_ready, stage};
use crate::report::{PickOutcome, PickReport, Placed};

/// The object is carried to this high over its spot before it is lowered, metres.
pub const PREPLACE_M: f64 = 0.08;
/// The hand opens with the object's bottom this high over the spot, metres.
const RELEASE_M: f64 = 0.005;
/// A place succeeds when the object's bottom centre rests within this of the spot, metres,
/// and it tilts less than [`UPRIGHT_TOL_DEG`].
pub const PLACE_TOL_M: f64 = 0.02;
pub const UPRIGHT_TOL_DEG: f64 = 11.0;
/// Turns of the hand about the vertical tried for the pose above the spot (an upright object
/// stands the same whatever the turn), rad, in order; goals of the first few that reach.
const PLACE_YAWS_RAD: [f64; 7] = [0.0, 0.35, -0.35, 0.7, -0.7, 1.05, -1.05];
/// Free spots on a top are looked for on a grid this fine, metres, keeping the object this far
/// inside the top's edges and from the footprints of the objects perceived, metres.
const SPOT_STEP_M: f64 = 0.04;
const SPOT_MARGIN_M: f64 = 0.03;
/// Spots tried, nearest first, before NoPlaceFound.
const MAX_SPOTS: usize = 6;

/// The held object for the planners: the estimate's shape, at its pose relative to the tool
/// when the hand closed on it (`base_from_tool`), of mass `mass_kg`.
pub fn held_object(target: &ObjectEstimate, base_from_tool: &Pose, mass_kg: f64) -> HeldObject {
    let object = object_pose(target);
    let tip_from_object = base_from_tool.inverse() * object;
    let r = UnitQuaternion::from_rotation_matrix(&tip_from_object.rotation);
    let cylinder = target.kind == ObjectKind::Cylinder as u32;
    HeldObject {
        kind: if cylinder {
            HeldKind::Cylinder
        } else {
            HeldKind::Box
        } as u32,
        object_id: target.id,
        dimensions: if cylinder {
            [target.dimensions[0], target.dimensions[1], 0.0]
        } else {
            target.dimensions
        },
        tip_from_object_position: tip_from_object.translation.vector.into(),
        tip_from_object_quat: [r.i, r.j, r.k, r.w],
        mass_kg,
    }
}

/// An estimate's mass at its label's density (`physics`' table, the sim's), kg.
pub fn object_mass(physics: &homearm_sim::physics::PhysicsParams, o: &ObjectEstimate) -> f64 {
    let d = o.dimensions;
    let volume = if o.kind == ObjectKind::Cylinder as u32 {
        std::f64::consts::PI * d[0] * d[0] * d[1]
    } else {
        d[0] * d[1] * d[2]
    };
    physics.density(o.label.as_str().unwrap_or("")) * volume
}

/// An estimate's pose (validated: its quaternion is a unit one).
fn object_pose(o: &ObjectEstimate) -> Pose {
    let q = o.quat;
    Pose::from_parts(
        Vector3::from(o.position).into(),
        UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q[3], q[0], q[1], q[2]))
            .to_rotation_matrix(),
    )
}

/// The estimate's bottom centre (its centre less half its height along its axis), base frame.
pub fn bottom_of(o: &ObjectEstimate) -> Point3<f64> {
    let h = if o.kind == ObjectKind::Cylinder as u32 {
        o.dimensions[1]
    } else {
        o.dimensions[2]
    };
    object_pose(o) * Point3::new(0.0, 0.0, -h / 2.0)
}

/// The tool pose that holds the object, whose bottom centre is `bottom_in_tool` in the tool
/// frame, with that bottom `above` metres over `spot`: the tool as at `base_from_tool` turned
/// by `yaw` about the vertical (an upright object stays upright).
pub fn tool_above(
    base_from_tool: &Pose,
    bottom_in_tool: &Point3<f64>,
    spot: &Vector3<f64>,
    above: f64,
    yaw: f64,
) -> Pose {
    let rotation = Rotation3::from_axis_angle(&Vector3::z_axis(), yaw) * base_from_tool.rotation;
    let bottom = spot + Vector3::z() * above;
    Pose::from_parts((bottom - rotation * bottom_in_tool.coords).into(), rotation)
}

/// Where object `id` of `truth` rests against `spot`: `half_height` is its true half height
/// (its centre's height over its support before the pick). `None` when it is not in `truth`.
pub fn placed(truth: &GroundTruth, id: u32, spot: &Vector3<f64>, half_height: f64) -> Option<Placed> {
    let (centre, axis) = crate::disturb::pose(truth, id)?;
    let bottom = centre - axis * half_height;
    Some(Placed {
        spot: (*spot).into(),
        rest_position: centre.into(),
        off_m: (bottom - spot).norm(),
        tilt_deg: axis.z.clamp(-1.0, 1.0).acos().to_degrees(),
    })
}

/// Where to set the object down: a spot, or a free one on a top.
pub enum PlaceTarget {
    At(Vector3<f64>),
    On(Top),
}

/// Places the object the hand holds (the pick's `target`, grasped with the tool at
/// `grasp_tool`) at `to`.
pub(super) async fn place(
    p: &mut Pick,
    report: &mut PickReport,
    target: &ObjectEstimate,
    grasp_tool: &Pose,
    to: PlaceTarget,
) -> Step<()> {
    let t0 = p.begin("place");
    let held_truth = p.truth().await?.held[p.arm as usize];
    let held = held_object(target, grasp_tool, object_mass(&p.model.physics, target));
    p.held = Some(held);
    let bottom_in_tool = grasp_tool.inverse() * bottom_of(target);
    let here = p.chain.fk(&p.arm_q().await?);
    let spots = match to {
        PlaceTarget::At(spot) => vec![spot],
        PlaceTarget::On(top) => {
            let est = p.perceive().await?;
            let centre = (here * grasp_tool.inverse() * object_pose(target))
                .translation
                .vector;
            let reach = Held::from_wire(&held).map_or(0.0, |h| h.bounding_radius());
            let others = footprints(&est, target.id, &centre, reach);
            let from = here * bottom_in_tool;
            let spots = free_spots(&top, footprint_radius(target), &others, &est.view, &from.coords);
            if spots.is_empty() {
                return Err((
                    PickOutcome::NoPlaceFound,
                    format!("no free spot seen on {}", top.name),
                ));
            }
            spots
        }
    };
    let (spot, planned) = plan_above(p, &here, &bottom_in_tool, &spots).await?;
    p.execute(&planned.trajectory).await?;
    // Down until the bottom is just over the spot.
    let tool = p.chain.fk(&p.arm_q().await?);
    let drop = (tool * bottom_in_tool).z - spot.z - RELEASE_M;
    p.move_tool(
        &Vector3::new(0.0, 0.0, -drop),
        1.0,
        PickOutcome::PlaceMissed,
        false,
    )
    .await?;
    p.open_hand().await?;
    p.held = None;
    let axis = p.chain.fk(&p.arm_q().await?).rotation * Vector3::z();
    p.move_tool(&(-axis * RETREAT_M), 0.0, PickOutcome::PlaceMissed, false)
        .await?;
    stage(report, "place", t0, p.now());
    report.returned_to_ready = go_ready(p, PickOutcome::PlaceMissed).await.is_ok();
    check(p, report, held_truth, target, &spot).await
}

/// The first of `spots` (up to [`MAX_SPOTS`]) with goals above it that the pool plans to, and
/// its plan.
async fn plan_above(
    p: &mut Pick,
    here: &Pose,
    bottom_in_tool: &Point3<f64>,
    spots: &[Vector3<f64>],
) -> Step<(Vector3<f64>, super::Planned)> {
    let mut why = Vec::new();
    for spot in spots.iter().take(MAX_SPOTS) {
        let goals = match goals_above(p, here, bottom_in_tool, spot).await {
            Ok(g) => g,
            Err((_, e)) => {
                why.push(e);
                continue;
            }
        };
        match p.plan(&goals, None).await {
            Ok(planned) => return Ok((*spot, planned)),
            Err((_, e)) => why.push(format!("no plan to above the spot: {e}")),
        }
    }
    Err((PickOutcome::NoPlaceFound, why.join("; ")))
}

/// The radius of an estimate's footprint on its surface.
fn footprint_radius(o: &ObjectEstimate) -> f64 {
    if o.kind == ObjectKind::Cylinder as u32 {
        o.dimensions[0]
    } else {
        o.dimensions[0].hypot(o.dimensions[1]) / 2.0
    }
}

/// The footprints (centre, radius) of `est`'s objects but the held one: `held_id`, and any
/// centred within `reach` (+ [`homearm_collision::held::SELF_VIEW_MARGIN_M`]) of `held_at`
/// (perception's view of it in the hand).
fn footprints(
    est: &SceneEstimate,
    held_id: u32,
    held_at: &Vector3<f64>,
    reach: f64,
) -> Vec<(Vector3<f64>, f64)> {
    let n = (est.n_objects as usize).min(est.objects.len());
    est.objects[..n]
        .iter()
        .filter(|o| o.id != held_id)
        .filter(|o| {
            (Vector3::from(o.position) - held_at).norm() > reach + homearm_collision::held::SELF_VIEW_MARGIN_M
        })
        .map(|o| (Vector3::from(o.position), footprint_radius(o)))
        .collect()
}

/// Free spots on `top` for an object of footprint radius `radius`: points of a grid of
/// [`SPOT_STEP_M`] on it, inside its edges by the radius and [`SPOT_MARGIN_M`], clear of every
/// footprint in `others` (centre, radius; base frame) by the two radii and the margin, and whose
/// footprint `view` saw (where the camera did not look, something may stand); nearest `from`
/// first.
pub fn free_spots(
    top: &Top,
    radius: f64,
    others: &[(Vector3<f64>, f64)],
    view: &CameraView,
    from: &Vector3<f64>,
) -> Vec<Vector3<f64>> {
    let frame = top.base_from_top();
    let inset = radius + SPOT_MARGIN_M;
    let (hx, hy) = (top.size[0] / 2.0 - inset, top.size[1] / 2.0 - inset);
    if hx < 0.0 || hy < 0.0 {
        return Vec::new();
    }
    let steps = |h: f64| (h / SPOT_STEP_M).floor() as i64;
    let mut spots = Vec::new();
    for i in -steps(hx)..=steps(hx) {
        for j in -steps(hy)..=steps(hy) {
            let spot = frame * Point3::new(i as f64 * SPOT_STEP_M, j as f64 * SPOT_STEP_M, 0.0);
            let clear = others.iter().all(|(c, r)| {
                let d = spot.coords - c;
                d.x.hypot(d.y) > radius + r + SPOT_MARGIN_M
            });
            let seen = (0..4).all(|k| {
                let a = k as f64 * std::f64::consts::FRAC_PI_2;
                in_view(view, &(spot + Vector3::new(a.cos(), a.sin(), 0.0) * radius))
            });
            if clear && seen {
                spots.push(spot.coords);
            }
        }
    }
    spots.sort_by(|a, b| (a - from).norm().total_cmp(&(b - from).norm()));
    spots
}

/// grasp-ik's goals for the tool above the spot, over the turns of [`PLACE_YAWS_RAD`] until
/// [`MAX_IK_GOALS`] are found.
async fn goals_above(
    p: &mut Pick,
    here: &Pose,
    bottom_in_tool: &Point3<f64>,
    spot: &Vector3<f64>,
) -> Step<Vec<Vec<f64>>> {
    let mut goals = Vec::new();
    let mut why = Vec::new();
    for yaw in PLACE_YAWS_RAD {
        let pose = tool_above(here, bottom_in_tool, spot, PREPLACE_M, yaw);
        let mut r = GraspRequest::boxed_zeroed();
        r.target_kind = TargetKind::Pose as u32;
        r.target_position = pose.translation.vector.into();
        let q = UnitQuaternion::from_rotation_matrix(&pose.rotation);
        r.target_quat = [q.i, q.j, q.k, q.w];
        match p
            .ik_goals(r, &format!("the pose above the spot turned {yaw:.2} rad"))
            .await
        {
            Ok(a) => goals.extend(
                a.goals[..a.n_goals as usize]
                    .iter()
                    .map(|g| g.q[..g.n_joints as usize].to_vec()),
            ),
            Err(e) => why.push(e),
        }
        if goals.len() >= MAX_IK_GOALS {
            break;
        }
    }
    goals.truncate(MAX_IK_GOALS);
    if goals.is_empty() {
        return Err((
            PickOutcome::NoPlaceFound,
            format!(
                "no reachable pose above ({:.3}, {:.3}, {:.3}): {}",
                spot.x,
                spot.y,
                spot.z,
                why.first().map_or("", String::as_str)
            ),
        ));
    }
    Ok(goals)
}

/// Whether the placed object (the ground truth's `id`) rests on the spot, upright.
async fn check(
    p: &Pick,
    report: &mut PickReport,
    id: u32,
    target: &ObjectEstimate,
    spot: &Vector3<f64>,
) -> Step<()> {
    let (Some(before), Some(now)) = (&p.initial_truth, p.truth_within(TRUTH_WAIT_NS).await) else {
        return Err((PickOutcome::PlaceMissed, "no ground truth from the sim".into()));
    };
    // Its true half height: its centre over its support (the estimate's bottom) before the pick.
    let rest = crate::disturb::pose(before, id)
        .and_then(|(start, _)| placed(&now, id, spot, start.z - bottom_of(target).z));
    let Some(rest) = rest else {
        return Err((
            PickOutcome::PlaceMissed,
            format!("object {id} is not in the ground truth"),
        ));
    };
    report.place = Some(rest);
    if rest.off_m > PLACE_TOL_M || rest.tilt_deg > UPRIGHT_TOL_DEG {
        return Err((
            PickOutcome::PlaceMissed,
            format!(
                "object {id} rests {:.3} m from the spot, tilted {:.0} deg (accepted: {PLACE_TOL_M} m, {UPRIGHT_TOL_DEG} deg)",
                rest.off_m, rest.tilt_deg
            ),
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cylinder_at(x: f64, y: f64, z: f64) -> ObjectEstimate {
        let mut o = homearm_ipc_types::perception::SceneEstimate::boxed_zeroed().objects[0];
        o.id = 4;
        o.kind = ObjectKind::Cylinder as u32;
        o.position = [x, y, z];
        o.quat = [0.0, 0.0, 0.0, 1.0];
        o.dimensions = [0.03, 0.12, 0.0];
        o
    }

    /// The held object's pose in the tool frame, and the tool pose above a spot, put the
    /// object's bottom where asked, whatever the turn.
    #[test]
    fn the_tool_above_a_spot_holds_the_bottom_over_it() {
        let o = cylinder_at(0.6, -0.2, 0.80);
        assert!((bottom_of(&o) - Point3::new(0.6, -0.2, 0.74)).norm() < 1e-12);
        // A tool beside the object's axis, pointing along +x and tilted a little.
        let tool = Pose::from_parts(
            Vector3::new(0.58, -0.2, 0.81).into(),
            Rotation3::from_euler_angles(0.0, std::f64::consts::FRAC_PI_2, 0.1),
        );
        let h = held_object(&o, &tool, 0.2);
        assert_eq!(h.kind, HeldKind::Cylinder as u32);
        assert_eq!(h.dimensions, [0.03, 0.12, 0.0]);
        let q = h.tip_from_object_quat;
        let back = tool
            * Pose::from_parts(
                Vector3::from(h.tip_from_object_position).into(),
                UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q[3], q[0], q[1], q[2]))
                    .to_rotation_matrix(),
            );
        assert!((back.translation.vector - Vector3::from(o.position)).norm() < 1e-12);
        let bottom_in_tool = tool.inverse() * bottom_of(&o);
        let spot = Vector3::new(0.7, 0.1, 0.74);
        for yaw in PLACE_YAWS_RAD {
            let t = tool_above(&tool, &bottom_in_tool, &spot, PREPLACE_M, yaw);
            let b = t * bottom_in_tool;
            assert!(
                (b.coords - (spot + Vector3::z() * PREPLACE_M)).norm() < 1e-12,
                "yaw {yaw}"
            );
            // The tool keeps its place beside the object: as far from the bottom as at the grasp.
            let reach = (tool.translation.vector - bottom_of(&o).coords).norm();
            assert!(((t.translation.vector - b.coords).norm() - reach).abs() < 1e-12);
            // Only turned about the vertical: the tool's tilt is the same.
            let tilt = |r: &Rotation3<f64>| (r * Vector3::z()).z;
            assert!((tilt(&t.rotation) - tilt(&tool.rotation)).abs() < 1e-12);
        }
    }

    /// Free spots on the kitchen table as our neck camera sees it: on the grid, inside the
    /// edges, clear of the other objects' footprints, in view; nearest first.
    #[test]
    fn free_spots_keep_clear_of_objects_edges_and_the_unseen() {
        let repo = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
        let robot = homearm_urdf::Robot::from_settings(&repo.join("config/robot.toml")).unwrap();
        let q = robot.default_configuration().unwrap();
        let poses = robot.model.link_poses(&q);
        let camera = robot.model.require_link("camera_optical_frame").unwrap();
        let view = homearm_scene::perceived::r200_view(&homearm_urdf::geometry::to_isometry(&poses[camera]));
        let scene = homearm_scene::Scene::load(&repo.join("config/scenes/kitchen_table.toml")).unwrap();
        let top = scene.tops().remove(0);
        let can = (Vector3::new(0.66, -0.02, 0.80), 0.033);
        let from = Vector3::new(0.6, 0.1, 0.74);
        let r = 0.035;
        let spots = free_spots(&top, r, &[can], &view, &from);
        assert!(spots.len() > 50, "{} spots", spots.len());
        for (k, s) in spots.iter().enumerate() {
            assert!((s.z - 0.74).abs() < 1e-9, "on the top");
            assert!(s.x - r - SPOT_MARGIN_M >= 0.38 - 1e-9 && s.x + r + SPOT_MARGIN_M <= 1.18 + 1e-9);
            assert!(s.y.abs() + r + SPOT_MARGIN_M <= 0.7 + 1e-9);
            let d = s - can.0;
            assert!(d.x.hypot(d.y) > r + can.1 + SPOT_MARGIN_M, "clear of the can");
            assert!(in_view(&view, &Point3::from(*s)));
            if k > 0 {
                assert!((s - from).norm() >= (spots[k - 1] - from).norm(), "nearest first");
            }
        }
        // Beside the image (the table's near corners) is no spot.
        assert!(spots.iter().all(|s| !(s.x < 0.5 && s.y.abs() > 0.4)));
        assert!((spots[0] - from).norm() < SPOT_STEP_M, "the grid point nearest");
        let tiny = Top {
            size: [0.05, 0.05],
            ..top.clone()
        };
        assert!(
            free_spots(&tiny, r, &[], &view, &from).is_empty(),
            "too small for it"
        );
        assert!(
            free_spots(&top, r, &[], &CameraView::default(), &from).is_empty(),
            "nothing seen"
        );
    }

    /// The ground truth's object against the spot: how far its bottom rests, how far it tilts.
    #[test]
    fn a_placed_object_is_measured_against_its_spot() {
        let mut g = GroundTruth::boxed_zeroed();
        g.n_objects = 2;
        g.ids[..2].copy_from_slice(&[3, 9]);
        g.positions[1] = [0.7, 0.11, 0.80];
        g.quats[1] = [0.0, 0.0, 0.0, 1.0];
        let spot = Vector3::new(0.7, 0.1, 0.74);
        let p = placed(&g, 9, &spot, 0.06).unwrap();
        assert!((p.off_m - 0.01).abs() < 1e-9 && p.tilt_deg.abs() < 1e-9);
        assert!(placed(&g, 5, &spot, 0.06).is_none());
        // Lying on its side.
        let side = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::FRAC_PI_2);
        g.quats[1] = [side.i, side.j, side.k, side.w];
        g.positions[1] = [0.7, 0.1, 0.77];
        let p = placed(&g, 9, &spot, 0.06).unwrap();
        assert!((p.tilt_deg - 90.0).abs() < 1e-6 && p.off_m > PLACE_TOL_M);
    }
}
