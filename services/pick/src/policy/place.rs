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
use homearm_scene::perceived::in_view;
use homearm_scene::{Bin, Top};

use super::{Outcome, Pick, RETREAT_M, Step, TRUTH_WAIT_NS, go_ready, stage};
use crate::report::{PickOutcome, PickReport, Placed};

/// The object is carried to this high over its spot before it is lowered, metres.
pub const PREPLACE_M: f64 = 0.08;
/// The hand opens with the object's bottom this high over the spot, metres.
const RELEASE_M: f64 = 0.005;
/// The hand (fingers opened too) stays this high over the surface it sets an object on, m.
const HAND_CLEAR_M: f64 = 0.01;
/// Into a bin the pool plans straight to the object's bottom this high over the rim, and the
/// hand opens there (the camera does not see into the bin: the object drops in), metres.
const RIM_CLEAR_M: f64 = 0.04;
/// A place succeeds when the object's bottom centre rests within this of the spot, metres,
/// and it tilts less than [`UPRIGHT_TOL_DEG`].
pub const PLACE_TOL_M: f64 = 0.02;
pub const UPRIGHT_TOL_DEG: f64 = 11.0;
/// Turns of the hand about the vertical tried for the pose above the spot (an upright object
/// stands the same whatever the turn), rad, in order; goals of the first few that reach (a
/// bin beside the robot takes the hand turned outwards by 1-1.4 rad).
const PLACE_YAWS_RAD: [f64; 9] = [0.0, 0.35, -0.35, 0.7, -0.7, 1.05, -1.05, 1.4, -1.4];
/// Into a bin the object need not stand: where no upright hold over a spot reaches, the hand's
/// approach pitches down by these, rad, in order (a low bin beside the body is reached from
/// above), the object's bottom raised by its footprint's radius x sin(pitch) (its lowest edge
/// keeps the height over the rim).
const BIN_PITCHES_RAD: [f64; 3] = [0.0, 0.45, 0.9];
/// Free spots on a top are looked for on a grid this fine, metres, keeping the object this far
/// inside the top's edges and from the footprints of the objects perceived, metres.
const SPOT_STEP_M: f64 = 0.04;
const SPOT_MARGIN_M: f64 = 0.03;
/// A relay spot is looked for nearest this far in from the top's edge nearest the robot, and
/// this far to the robot's right of its midline (the right arm, which reaches the bin, picks it
/// up next), metres. Measured with `homearm grasp` (a glass alone on the table of `scene generate
/// --seed 2`, near edge 0.37 m from the base): both
/// arms have goals at 0.45 m from the base, y -0.1..0.1; at 0.55 m both only at y 0 (the right
/// arm for y <= 0).
const RELAY_INSET_M: f64 = 0.08;
const RELAY_RIGHT_M: f64 = 0.05;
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
/// by `yaw` about the vertical (an upright object stays upright), then its approach pitched
/// down by `pitch` (the object tilts as much; a vertical approach is not pitched).
pub fn tool_above(
    base_from_tool: &Pose,
    bottom_in_tool: &Point3<f64>,
    spot: &Vector3<f64>,
    above: f64,
    yaw: f64,
    pitch: f64,
) -> Pose {
    let mut rotation = Rotation3::from_axis_angle(&Vector3::z_axis(), yaw) * base_from_tool.rotation;
    let side = Vector3::z().cross(&(rotation * Vector3::z()));
    if pitch != 0.0 && side.norm() > 1e-6 {
        rotation = Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(side), pitch) * rotation;
    }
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
        in_bin: None,
    })
}

/// Whether a point (base frame) lies inside `bin`: within its walls, over its bottom, below its
/// rim.
pub fn inside_bin(bin: &Bin, p: &Vector3<f64>) -> bool {
    let l = bin
        .floor
        .base_from_top()
        .inverse_transform_point(&Point3::from(*p));
    l.x.abs() <= bin.floor.size[0] / 2.0
        && l.y.abs() <= bin.floor.size[1] / 2.0
        && l.z >= -1e-3
        && p.z <= bin.rim_z
}

/// Where to set the object down: a spot, a free one on a top, or into a bin.
pub enum PlaceTarget {
    At(Vector3<f64>),
    On(Top),
    Into(Bin),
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
    let lifted = straighten(p).await?;
    let c = Carry {
        bottom_in_tool: grasp_tool.inverse() * bottom_of(target),
        here: p.chain.fk(&p.arm_q().await?),
        radius: footprint_radius(target),
        held_truth,
        t0,
        lifted,
    };
    let from = (c.here * c.bottom_in_tool).coords;
    // The spots, the bottom's height over a spot planned to, and at the release (into a bin:
    // where the plan ends).
    let (spots, over, release) = match &to {
        PlaceTarget::At(spot) => (vec![*spot], upright(PREPLACE_M), Some(RELEASE_M)),
        PlaceTarget::On(top) => match seen_free(p, top, target, grasp_tool, &c, &from).await {
            Ok(spots) => (spots, upright(PREPLACE_M), Some(RELEASE_M)),
            Err(e) => {
                put_back(p, &c).await?;
                return Err(e);
            }
        },
        PlaceTarget::Into(bin) => (
            bin_spots(bin, c.radius, &p.start.bin_taken, &from),
            Over {
                above: RIM_CLEAR_M,
                pitches: &BIN_PITCHES_RAD,
            },
            None,
        ),
    };
    let (spot, planned) = match plan_above(p, &c, &spots, over).await {
        Ok(found) => found,
        Err(e) => {
            if let (PlaceTarget::Into(bin), Some(top)) = (&to, p.start.relay_on.clone()) {
                return relay(p, report, target, grasp_tool, &c, bin, &top, e.1).await;
            }
            put_back(p, &c).await?;
            return Err(e);
        }
    };
    set_down(p, report, &c, &spot, &planned, release).await?;
    match &to {
        PlaceTarget::Into(bin) => check_in_bin(p, report, held_truth, &spot, bin).await,
        _ => check(p, report, held_truth, target, &spot).await,
    }
}

/// The carried object as the place needs it.
struct Carry {
    /// Its bottom centre in the tool frame.
    bottom_in_tool: Point3<f64>,
    /// The tool where the place began.
    here: Pose,
    /// Its footprint's radius.
    radius: f64,
    /// Its id in the ground truth.
    held_truth: u32,
    /// When the place began.
    t0: u64,
    /// Where the lift ended, when the carry began by straightening the waist from there: the
    /// torso group's configuration and the tool's pose.
    lifted: Option<(Vec<f64>, Pose)>,
}

/// With the waist bent (a far reach), the carry starts upright: the arm with the waist takes
/// the held object to ready (the waist straight, the camera on the table again), and the arm
/// alone places from there. Returns where the lift ended; `None` (and the waist stays bent)
/// when the pick is not bending it or no way to ready is found.
async fn straighten(p: &mut Pick) -> Step<Option<(Vec<f64>, Pose)>> {
    if !p.torso {
        return Ok(None);
    }
    let q = p.arm_q().await?;
    let tool = p.chain.fk(&q);
    let ready = p.named("wing", PickOutcome::NoPlaceFound)?;
    let Ok(planned) = p.plan(std::slice::from_ref(&ready), None).await else {
        return Ok(None);
    };
    p.execute(&planned.trajectory).await?;
    p.set_arm(p.arm, false)?;
    Ok(Some((q, tool)))
}

/// Free spots on `top` in a fresh estimate, nearest `from` first; NoPlaceFound when none.
async fn seen_free(
    p: &mut Pick,
    top: &Top,
    target: &ObjectEstimate,
    grasp_tool: &Pose,
    c: &Carry,
    from: &Vector3<f64>,
) -> Step<Vec<Vector3<f64>>> {
    let est = p
        .perceive()
        .await
        .map_err(|(_, e)| (PickOutcome::NoPlaceFound, format!("{} not seen: {e}", top.name)))?;
    let centre = (c.here * grasp_tool.inverse() * object_pose(target))
        .translation
        .vector;
    let reach = p
        .held
        .as_ref()
        .and_then(Held::from_wire)
        .map_or(0.0, |h| h.bounding_radius());
    let others = footprints(&est, target.id, &centre, reach);
    let spots = free_spots(top, c.radius, &others, Some(&est.view), from);
    if spots.is_empty() {
        return Err((
            PickOutcome::NoPlaceFound,
            format!("no free spot seen on {}", top.name),
        ));
    }
    Ok(spots)
}

/// Executes the plan to over `spot`, lowers the object's bottom to `release` over it (if
/// given), opens,
/// backs off and goes to ready.
async fn set_down(
    p: &mut Pick,
    report: &mut PickReport,
    c: &Carry,
    spot: &Vector3<f64>,
    planned: &super::Planned,
    release: Option<f64>,
) -> Step<()> {
    p.execute(&planned.trajectory).await?;
    let q = p.robot_q().await?;
    let tool = p.chain.fk(&p.chain.gather(&q));
    // Down to the release height, or as far as the hand keeps clear of the surface (a steep
    // grasp holds the object with a finger under its bottom; the object then drops the rest).
    let room = p.hand_lowest_z(&q) - spot.z - HAND_CLEAR_M;
    let drop = release.map_or(0.0, |r| ((tool * c.bottom_in_tool).z - spot.z - r).min(room));
    if drop > 1e-3 {
        // As far as the arm lowers it: the check says whether it landed.
        p.move_tool(
            &Vector3::new(0.0, 0.0, -drop),
            0.0,
            PickOutcome::PlaceMissed,
            false,
        )
        .await?;
    }
    p.open_hand().await?;
    p.held = None;
    let axis = p.chain.fk(&p.arm_q().await?).rotation * Vector3::z();
    p.move_tool(&(-axis * RETREAT_M), 0.0, PickOutcome::PlaceMissed, false)
        .await?;
    stage(report, "place", c.t0, p.now());
    report.returned_to_ready = go_ready(p, PickOutcome::PlaceMissed).await.is_ok();
    Ok(())
}

/// The bin is out of this arm's reach (`why`): the object is set down on a free spot of `top`
/// nearest the robot's midline in front of it (where both arms reach), checked there, and the
/// pick ends `Relayed`.
#[allow(clippy::too_many_arguments)]
async fn relay(
    p: &mut Pick,
    report: &mut PickReport,
    target: &ObjectEstimate,
    grasp_tool: &Pose,
    c: &Carry,
    bin: &Bin,
    top: &Top,
    why: String,
) -> Step<()> {
    let toward = relay_point(top);
    let found = match seen_free(p, top, target, grasp_tool, c, &toward).await {
        Ok(spots) => plan_above(p, c, &spots, upright(PREPLACE_M)).await,
        Err(e) => Err(e),
    };
    let (spot, planned) = match found {
        Ok(f) => f,
        Err((outcome, e)) => {
            put_back(p, c).await?;
            return Err((outcome, format!("{why}; no relay spot on {}: {e}", top.name)));
        }
    };
    set_down(p, report, c, &spot, &planned, Some(RELEASE_M)).await?;
    check(p, report, c.held_truth, target, &spot).await?;
    Err((
        PickOutcome::Relayed,
        format!(
            "set down on {} at ({:.3}, {:.3}), nearer '{}': {why}",
            top.name, spot.x, spot.y, bin.floor.name
        ),
    ))
}

/// Where on `top` both arms reach best: [`RELAY_RIGHT_M`] right of the robot's midline,
/// [`RELAY_INSET_M`] in from the top's edge nearest the robot.
pub fn relay_point(top: &Top) -> Vector3<f64> {
    let frame = top.base_from_top();
    let near_x = [(1.0, 1.0), (-1.0, 1.0), (-1.0, -1.0), (1.0, -1.0)]
        .iter()
        .map(|(a, b)| (frame * Point3::new(a * top.size[0] / 2.0, b * top.size[1] / 2.0, 0.0)).x)
        .fold(f64::INFINITY, f64::min);
    Vector3::new(near_x + RELAY_INSET_M, -RELAY_RIGHT_M, top.position[2])
}

/// No place for the object: the hand lowers it back to where the lift began, lets go where it
/// was picked (not dropped from the height it was carried at) and backs off.
async fn put_back(p: &mut Pick, c: &Carry) -> Step<()> {
    let mut lift_end = c.here;
    if let Some((q, tool)) = &c.lifted {
        // Back to where the waist was straightened from.
        p.set_arm(p.arm, true)?;
        let planned = p
            .plan(std::slice::from_ref(q), None)
            .await
            .map_err(|(_, e)| (PickOutcome::NoPlaceFound, format!("no way back to the lift: {e}")))?;
        p.execute(&planned.trajectory).await?;
        lift_end = *tool;
    }
    let z = p.chain.fk(&p.arm_q().await?).translation.vector.z;
    let down = z - (lift_end.translation.vector.z - super::LIFT_M);
    p.move_tool(
        &Vector3::new(0.0, 0.0, -down),
        0.5,
        PickOutcome::NoPlaceFound,
        true,
    )
    .await?;
    p.open_hand().await?;
    p.held = None;
    let axis = p.chain.fk(&p.arm_q().await?).rotation * Vector3::z();
    p.move_tool(&(-axis * RETREAT_M), 0.0, PickOutcome::NoPlaceFound, false)
        .await
}

/// Spots over `bin` for an object of footprint radius `radius`, at its rim's height: on the
/// grid of [`free_spots`] over its inner bottom, clear of `taken` (x, y, z, radius) while any
/// spot is, else all of them (things pile up in a bin); nearest `from` first.
pub fn bin_spots(bin: &Bin, radius: f64, taken: &[[f64; 4]], from: &Vector3<f64>) -> Vec<Vector3<f64>> {
    let taken: Vec<(Vector3<f64>, f64)> = taken
        .iter()
        .map(|t| (Vector3::new(t[0], t[1], t[2]), t[3]))
        .collect();
    let mut spots = free_spots(&bin.floor, radius, &taken, None, from);
    if spots.is_empty() {
        spots = free_spots(&bin.floor, radius, &[], None, from);
    }
    for s in &mut spots {
        s.z = bin.rim_z;
    }
    spots
}

/// How the object is held over a spot: its bottom `above` metres over it, the hand's approach
/// pitched down by one of `pitches` (see [`tool_above`]).
#[derive(Clone, Copy)]
struct Over {
    above: f64,
    pitches: &'static [f64],
}

/// Upright, `above` over the spot.
const fn upright(above: f64) -> Over {
    Over {
        above,
        pitches: &[0.0],
    }
}

/// The first of `spots` (up to [`MAX_SPOTS`]) with goals holding the carried object over it
/// as `over` says that the pool plans to, and its plan.
async fn plan_above(
    p: &mut Pick,
    c: &Carry,
    spots: &[Vector3<f64>],
    over: Over,
) -> Step<(Vector3<f64>, super::Planned)> {
    let mut why = Vec::new();
    let mut raised = false;
    let mut bent_tried = false;
    for spot in spots.iter().take(MAX_SPOTS) {
        // A start too close to something for the pool (a far reach with the waist bent leaves
        // the forearm low over the table's edge): once, higher by the lift again.
        if !raised && p.plan_outcome == Some(Outcome::StartInCollision) {
            raised = true;
            p.move_tool(
                &Vector3::new(0.0, 0.0, super::LIFT_M),
                0.5,
                PickOutcome::NoPlaceFound,
                true,
            )
            .await?;
        }
        // Goals and plans in a fresh estimate: grasp-ik and the pool keep the last second of
        // estimates, and one no longer kept would be answered in the latest, not the one named.
        // (With the waist bent the camera may see no table: then in the last one taken.)
        let _ = p.perceive().await;
        let mut found = goals_above(p, c, spot, over).await;
        // Out of the arm's reach: once, with the waist bending too (a low bin beside the body).
        if found.is_err() && !p.torso && !bent_tried {
            bent_tried = true;
            p.set_arm(p.arm, true)?;
            found = goals_above(p, c, spot, over).await;
            if found.is_err() {
                p.set_arm(p.arm, false)?;
            }
        }
        let goals = match found {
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
pub fn footprint_radius(o: &ObjectEstimate) -> f64 {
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
/// footprint `view` saw when given (where the camera did not look, something may stand);
/// nearest `from` first.
pub fn free_spots(
    top: &Top,
    radius: f64,
    others: &[(Vector3<f64>, f64)],
    view: Option<&CameraView>,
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
            let seen = view.is_none_or(|view| {
                (0..4).all(|k| {
                    let a = k as f64 * std::f64::consts::FRAC_PI_2;
                    in_view(view, &(spot + Vector3::new(a.cos(), a.sin(), 0.0) * radius))
                })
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
async fn goals_above(p: &mut Pick, c: &Carry, spot: &Vector3<f64>, over: Over) -> Step<Vec<Vec<f64>>> {
    let mut goals = Vec::new();
    let mut why = Vec::new();
    let holds = over
        .pitches
        .iter()
        .flat_map(|&pitch| PLACE_YAWS_RAD.iter().map(move |&yaw| (pitch, yaw)));
    for (pitch, yaw) in holds {
        let above = over.above + c.radius * pitch.sin().abs();
        let pose = tool_above(&c.here, &c.bottom_in_tool, spot, above, yaw, pitch);
        let mut r = GraspRequest::boxed_zeroed();
        r.target_kind = TargetKind::Pose as u32;
        r.target_position = pose.translation.vector.into();
        let q = UnitQuaternion::from_rotation_matrix(&pose.rotation);
        r.target_quat = [q.i, q.j, q.k, q.w];
        match p
            .ik_goals(
                r,
                &format!("the pose above the spot turned {yaw:.2} rad, pitched {pitch:.2}"),
            )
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

/// Whether the dropped object (the ground truth's `id`) rests inside `bin`.
async fn check_in_bin(
    p: &Pick,
    report: &mut PickReport,
    id: u32,
    spot: &Vector3<f64>,
    bin: &Bin,
) -> Step<()> {
    let Some(now) = p.truth_within(TRUTH_WAIT_NS).await else {
        return Err((PickOutcome::PlaceMissed, "no ground truth from the sim".into()));
    };
    let Some(mut rest) = placed(&now, id, spot, 0.0) else {
        return Err((
            PickOutcome::PlaceMissed,
            format!("object {id} is not in the ground truth"),
        ));
    };
    let inside = inside_bin(bin, &Vector3::from(rest.rest_position));
    // How far its centre came to rest from the spot's vertical.
    rest.off_m = (Vector3::from(rest.rest_position) - spot).xy().norm();
    rest.in_bin = Some(inside);
    report.place = Some(rest);
    if !inside {
        let c = rest.rest_position;
        return Err((
            PickOutcome::PlaceMissed,
            format!(
                "object {id} came to rest at ({:.3}, {:.3}, {:.3}), not inside '{}'",
                c[0], c[1], c[2], bin.floor.name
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
        let elevation = |r: &Rotation3<f64>| (r * Vector3::z()).z.asin();
        for (pitch, yaw) in BIN_PITCHES_RAD
            .iter()
            .flat_map(|&pitch| PLACE_YAWS_RAD.iter().map(move |&yaw| (pitch, yaw)))
        {
            let t = tool_above(&tool, &bottom_in_tool, &spot, PREPLACE_M, yaw, pitch);
            let b = t * bottom_in_tool;
            assert!(
                (b.coords - (spot + Vector3::z() * PREPLACE_M)).norm() < 1e-12,
                "yaw {yaw} pitch {pitch}"
            );
            // The tool keeps its place beside the object: as far from the bottom as at the grasp.
            let reach = (tool.translation.vector - bottom_of(&o).coords).norm();
            assert!(((t.translation.vector - b.coords).norm() - reach).abs() < 1e-12);
            // Turned about the vertical, then the approach pitched down by as much as asked.
            let down = elevation(&tool.rotation) - elevation(&t.rotation);
            assert!(
                (down - pitch).abs() < 1e-9,
                "yaw {yaw}: pitched {down}, not {pitch}"
            );
        }
        // A vertical approach is not pitched (no side to pitch it about).
        let from_above = Pose::from_parts(
            Vector3::new(0.6, -0.2, 0.9).into(),
            Rotation3::from_euler_angles(std::f64::consts::PI, 0.0, 0.0),
        );
        let flat = tool_above(&from_above, &bottom_in_tool, &spot, PREPLACE_M, 0.3, 0.0);
        let pitched = tool_above(&from_above, &bottom_in_tool, &spot, PREPLACE_M, 0.3, 0.9);
        assert!((flat.rotation.matrix() - pitched.rotation.matrix()).norm() < 1e-12);
    }

    /// Free spots on the kitchen table as our neck camera sees it: on the grid, inside the
    /// edges, clear of the other objects' footprints, in view; nearest first.
    /// The relay point: in from the top's edge nearest the robot, right of the midline, at the
    /// top's height, whichever way the top is turned.
    #[test]
    fn the_relay_point_is_in_from_the_near_edge_right_of_the_midline() {
        // A 0.8 x 1.4 m top centred 0.8 m ahead: its nearest point is 0.4 m ahead of the base;
        // turned a quarter, 0.1 m; turned 0.3 rad, 0.8 - (0.4 cos 0.3 + 0.7 sin 0.3).
        let (c, s) = (0.3f64.cos(), 0.3f64.sin());
        for (yaw, near_x) in [
            (0.0, 0.4),
            (std::f64::consts::FRAC_PI_2, 0.1),
            (0.3, 0.8 - (0.4 * c + 0.7 * s)),
        ] {
            let top = Top {
                name: "table".into(),
                position: [0.8, 0.1, 0.74],
                yaw_rad: yaw,
                size: [0.8, 1.4],
            };
            let p = relay_point(&top);
            assert!(
                (p.x - (near_x + RELAY_INSET_M)).abs() < 1e-9,
                "yaw {yaw}: {}",
                p.x
            );
            assert_eq!((p.y, p.z), (-RELAY_RIGHT_M, 0.74));
        }
    }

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
        let spots = free_spots(&top, r, &[can], Some(&view), &from);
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
            free_spots(&tiny, r, &[], Some(&view), &from).is_empty(),
            "too small for it"
        );
        assert!(
            free_spots(&top, r, &[], Some(&CameraView::default()), &from).is_empty(),
            "nothing seen"
        );
    }

    /// Spots over the kitchen table's bin are at its rim, inside its walls by the object's
    /// radius and the margin, clear of what was dropped there before while anything is; a
    /// point is inside the bin within its walls and below its rim.
    #[test]
    fn bin_spots_keep_inside_the_walls_and_clear_of_earlier_drops() {
        let repo = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
        let scene = homearm_scene::Scene::load(&repo.join("config/scenes/kitchen_table.toml")).unwrap();
        let bin = scene.bins().remove(0);
        let (r, from) = (0.035, Vector3::new(0.3, -0.4, 0.9));
        let all = bin_spots(&bin, r, &[], &from);
        assert!(all.len() >= 9, "{} spots", all.len());
        for s in &all {
            assert!((s.z - bin.rim_z).abs() < 1e-12, "at the rim");
            let l = bin.floor.base_from_top().inverse_transform_point(&Point3::new(
                s.x,
                s.y,
                bin.floor.position[2],
            ));
            assert!(l.x.abs() + r + SPOT_MARGIN_M <= bin.floor.size[0] / 2.0 + 1e-9);
            assert!(l.y.abs() + r + SPOT_MARGIN_M <= bin.floor.size[1] / 2.0 + 1e-9);
            assert!(inside_bin(&bin, &Vector3::new(s.x, s.y, 0.3)));
        }
        let first = all[0];
        let taken = [[first.x, first.y, bin.floor.position[2], 0.04]];
        let clear = bin_spots(&bin, r, &taken, &from);
        assert!(!clear.is_empty() && clear.len() < all.len());
        assert!(
            clear
                .iter()
                .all(|s| (s - first).xy().norm() > r + 0.04 + SPOT_MARGIN_M)
        );
        // A full bin: every spot again.
        let full: Vec<[f64; 4]> = all.iter().map(|s| [s.x, s.y, s.z, 0.1]).collect();
        assert_eq!(bin_spots(&bin, r, &full, &from), all);
        let c = Vector3::from(bin.floor.position);
        assert!(!inside_bin(&bin, &(c + Vector3::z() * 0.7)), "above the rim");
        assert!(!inside_bin(&bin, &(c + Vector3::new(0.2, 0.0, 0.1))), "beside it");
        assert!(!inside_bin(&bin, &(c - Vector3::z() * 0.05)), "under it");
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
