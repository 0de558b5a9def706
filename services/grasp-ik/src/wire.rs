//! Conversions between grasp requests / answers and their wire types (plain data, no IPC).

use nalgebra::{UnitQuaternion, Vector3};

use homearm_collision::held::{HELD_LINK, Held, holding, without_held};
use homearm_ipc_types::grasp::{
    GoalChoice as WireChoice, GraspRequest, GraspStatus, IkGoals, MAX_GOAL_JOINTS, MAX_IK_GOALS, TargetKind,
};
use homearm_ipc_types::sim::Arm;
use homearm_scene::Scene;

use crate::request::{Answer, GoalChoice, GraspFailure, Grasper, Side};

/// Default size of the cylinder assumed at a bare target position.
const POSITION_TARGET_RADIUS_M: f64 = 0.035;
const POSITION_TARGET_HEIGHT_M: f64 = 0.2;

/// Answers one request against `scene` with the robot at `q_full`, filling `out` (status, goals).
/// A held object is checked with the goals as part of the arm, and left out of `scene` where
/// it is now.
pub fn answer(grasper: &Grasper, scene: &Scene, req: &GraspRequest, q_full: &[f64], out: &mut IkGoals) {
    out.request_id = req.request_id;
    out.n_goals = 0;
    let side = if req.arm == Arm::Left as u32 {
        Side::Left
    } else {
        Side::Right
    };
    if let Some(held) = Held::from_wire(&req.held) {
        match holding_grasper(grasper, scene, side, &held, q_full) {
            Ok((g, s)) => answer_with(&g, &s, req, side, q_full, out),
            Err(_) => out.status = GraspStatus::InvalidRequest as u32,
        }
        return;
    }
    answer_with(grasper, scene, req, side, q_full, out);
}

/// `grasper` with `held` in `side`'s hand, and `scene` without it (where it is at `q_full`).
fn holding_grasper(
    grasper: &Grasper,
    scene: &Scene,
    side: Side,
    held: &Held,
    q_full: &[f64],
) -> Result<(Grasper, Scene), homearm_collision::held::HeldError> {
    let (robot, acm) = holding(&grasper.robot, &grasper.acm, side.group(), held)?;
    let link = robot.model.require_link(HELD_LINK)?;
    let mut scene = scene.clone();
    if q_full.len() == robot.model.dof() {
        without_held(&mut scene, held, &robot.model.link_poses(q_full)[link]);
    }
    let options = grasper.options;
    Ok((Grasper { robot, acm, options }, scene))
}

fn answer_with(
    grasper: &Grasper,
    scene: &Scene,
    req: &GraspRequest,
    side: Side,
    q_full: &[f64],
    out: &mut IkGoals,
) {
    let choice = if req.goal_choice == WireChoice::Random as u32 {
        GoalChoice::Random(req.request_id)
    } else {
        GoalChoice::Natural
    };
    let torso = req.with_torso == 1;
    let result = if req.target_kind == TargetKind::Object as u32 {
        grasper.request_with(scene, req.object_id, side, torso, choice, q_full)
    } else if req.target_kind == TargetKind::Position as u32 {
        position_target(scene, &Vector3::from(req.target_position))
            .and_then(|(s, id)| grasper.request_with(&s, id, side, torso, choice, q_full))
    } else {
        let q = req.target_quat;
        let rot = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q[3], q[0], q[1], q[2]));
        let pose = homearm_urdf::Pose::from_parts(
            nalgebra::Translation3::from(Vector3::from(req.target_position)),
            rot.to_rotation_matrix(),
        );
        grasper.request_pose(scene, &pose, side, choice, q_full)
    };
    match result {
        Ok(a) => fill(&a, req.max_goals.max(1) as usize, out),
        Err(f) => {
            out.status = match f {
                GraspFailure::UnknownObject(_) => GraspStatus::UnknownObject,
                GraspFailure::NotOnTable(_) => GraspStatus::NotOnTable,
                GraspFailure::InvalidTarget(_) => GraspStatus::InvalidRequest,
                GraspFailure::NoIkSolution => GraspStatus::NoIkSolution,
            } as u32
        }
    }
}

/// The scene with a default cylinder standing at `p` on the table below it, and its id.
pub fn position_target(scene: &Scene, p: &Vector3<f64>) -> Result<(Scene, u32), GraspFailure> {
    let (_, top) = scene
        .boxes
        .iter()
        .filter(|(_, b)| {
            let l = b.base_from_box.inverse() * nalgebra::Point3::from(*p);
            l.x.abs() <= b.half_extents.x && l.y.abs() <= b.half_extents.y
        })
        .map(|(n, b)| (n.clone(), b.base_from_box.translation.z + b.half_extents.z))
        .filter(|(_, z)| *z <= p.z + 0.05)
        .max_by(|a, b| a.1.total_cmp(&b.1))
        .ok_or(GraspFailure::NotOnTable(format!(
            "no table under ({:.3}, {:.3}, {:.3})",
            p.x, p.y, p.z
        )))?;
    let mut file = scene.file.clone();
    let id = file.objects.iter().map(|o| o.id).max().unwrap_or(0) + 1;
    // The scene's own frame is not the base frame in general: place the target in scene coordinates.
    let world = scene.world_from_base * nalgebra::Point3::from(*p);
    file.objects.retain(|o| {
        let dx = o.position[0] - world.x;
        let dy = o.position[1] - world.y;
        (dx * dx + dy * dy).sqrt() > POSITION_TARGET_RADIUS_M + 0.01
    });
    file.objects.push(homearm_scene::Object {
        id,
        label: "target".into(),
        kind: homearm_scene::ObjectKind::Cylinder,
        position: vec![world.x, world.y, top],
        surface: None,
        level: None,
        radius: Some(POSITION_TARGET_RADIUS_M),
        height: Some(POSITION_TARGET_HEIGHT_M),
        size: None,
        yaw_deg: 0.0,
    });
    let s = Scene::from_file(file, "grasp target").map_err(|e| GraspFailure::InvalidTarget(e.to_string()))?;
    Ok((s, id))
}

/// Writes the best `n` goals of an answer into the wire message.
pub fn fill(a: &Answer, n: usize, out: &mut IkGoals) {
    out.status = GraspStatus::Ok as u32;
    out.theta_best_rad = a.theta_best;
    let ranked = a.ranked_goals(n.min(MAX_IK_GOALS));
    out.n_goals = ranked.len() as u32;
    for (k, (ci, g)) in ranked.iter().enumerate() {
        let c = &a.candidates[*ci];
        let w = &mut out.goals[k];
        w.n_joints = g.q.len().min(MAX_GOAL_JOINTS) as u32;
        w.q = [0.0; MAX_GOAL_JOINTS];
        w.q[..w.n_joints as usize].copy_from_slice(&g.q[..w.n_joints as usize]);
        w.grasp_index = *ci as u32;
        w.weighted_distance = g.weighted_distance;
        w.theta_rad = c.grasp.theta_rad;
        let p = &c.grasp.base_from_tool;
        let r = UnitQuaternion::from_rotation_matrix(&p.rotation);
        w.grasp_position = [p.translation.x, p.translation.y, p.translation.z];
        w.grasp_quat = [r.i, r.j, r.k, r.w];
    }
}
