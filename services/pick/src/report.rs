//! What a pick is asked (the target, the arm) and what it reports; the choice of targets among
//! an estimate's objects.

use std::collections::BTreeMap;

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use homearm_grasp_ik::grasp::cylinder_fits_open_hand;
use homearm_ipc_types::command::Group;
use homearm_ipc_types::perception::{ObjectEstimate, ObjectKind, SceneEstimate};
use homearm_ipc_types::sim::Arm;

impl Serialize for PickReport {
    /// The `homearm pick --json` document.
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        ShownPick::of(self).serialize(s)
    }
}

/// [`PickReport`] as `homearm pick --json` shows it.
#[derive(Serialize)]
struct ShownPick<'a> {
    outcome: &'static str,
    object: Option<ShownObject>,
    arm: &'static str,
    torso: bool,
    stages_ms: &'a BTreeMap<&'static str, f64>,
    lifted_m: f64,
    sensor_to_plan_ms: Option<f64>,
    returned_to_ready: bool,
    approach_axis: Option<[f64; 3]>,
    sim_restarts_at_rest: u32,
    sim_restart_seen_ns: Option<u64>,
    collision_faults: u32,
    tipped_objects: &'a [u32],
    disturbed_objects: &'a [crate::disturb::Disturbed],
    sim_step_us: Option<StepCost>,
    place: Option<Placed>,
    target_true_id: Option<u32>,
    detail: &'a str,
}

/// The picked (or last tried) object's estimate.
#[derive(Serialize)]
struct ShownObject {
    id: u32,
    label: String,
    /// cylinder or box.
    kind: &'static str,
    position: homearm_ipc_types::Vec3,
    dimensions: homearm_ipc_types::Vec3,
    flags: u32,
}

impl<'a> ShownPick<'a> {
    fn of(r: &'a PickReport) -> Self {
        Self {
            outcome: r.outcome.name(),
            object: r.object.map(|o| ShownObject {
                id: o.id,
                label: o.label.as_str().unwrap_or("").to_string(),
                kind: if o.kind == ObjectKind::Cylinder as u32 {
                    "cylinder"
                } else {
                    "box"
                },
                position: o.position,
                dimensions: o.dimensions,
                flags: o.flags,
            }),
            arm: arm_name(r.arm),
            torso: r.torso,
            stages_ms: &r.stages_ms,
            lifted_m: r.lifted_m,
            sensor_to_plan_ms: r.sensor_to_plan_ms,
            returned_to_ready: r.returned_to_ready,
            approach_axis: r.approach_axis,
            sim_restarts_at_rest: r.sim_restarts_at_rest,
            sim_restart_seen_ns: r.sim_restart_seen_ns,
            collision_faults: r.collision_faults,
            tipped_objects: &r.tipped_objects,
            disturbed_objects: &r.disturbed_objects,
            sim_step_us: r.sim_step_us,
            place: r.place,
            target_true_id: r.target_true_id,
            detail: &r.detail,
        }
    }
}

impl std::fmt::Display for PickReport {
    /// The `homearm pick` line: outcome, object, lift, the stages' times, and why on a failure.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let stages: Vec<String> = STAGES
            .iter()
            .filter_map(|s| self.stages_ms.get(s).map(|ms| format!("{s} {ms:.0}")))
            .collect();
        write!(f, "{}", self.outcome.name())?;
        if let Some(o) = self.object {
            write!(f, " ({} {})", o.label.as_str().unwrap_or(""), o.id)?;
        }
        write!(
            f,
            ": lifted {:.3} m; stages ms: {}",
            self.lifted_m,
            stages.join(", ")
        )?;
        if !self.detail.is_empty() {
            write!(f, "; {}", self.detail)?;
        }
        Ok(())
    }
}

/// A pick option the policy cannot take (`--object ''`, an unknown arm).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct BadOption(pub String);

/// No object of the estimate is the one asked for.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct NoTarget(pub String);

/// The pick's models could not be loaded.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct ModelError(pub String);

/// Which object to pick.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum TargetChoice {
    /// The graspable cylinder nearest the right shoulder.
    Nearest,
    /// An object whose detection label is this.
    Label(String),
    /// A perception track id.
    Id(u32),
    /// Any object that fits the open hand (a cylinder by its radius, a box by its narrower
    /// side), nearest first, but these track ids and those centred within
    /// [`SKIP_NEAR_M`] (horizontally) of these points, base frame (a tidy's objects that
    /// failed: perception may track one set back down under a new id).
    Any { skip: Vec<u32>, near: Vec<[f64; 3]> },
}

/// See [`TargetChoice::Any`], m.
pub const SKIP_NEAR_M: f64 = 0.05;

/// Whether an estimate fits the open hand: a cylinder by its radius, a box by its narrower
/// footprint side (what `homearm tidy` counts as graspable).
pub fn fits_open_hand(o: &ObjectEstimate) -> bool {
    homearm_grasp_ik::grasp::fits_open_hand(
        o.kind == ObjectKind::Cylinder as u32,
        [o.dimensions[0], o.dimensions[1]],
    )
}

impl TargetChoice {
    /// `--object LABEL|ID` (none: the nearest graspable cylinder).
    pub fn parse(s: Option<&str>) -> Result<Self, BadOption> {
        match s {
            None => Ok(Self::Nearest),
            Some(t) if t.trim().is_empty() => Err(BadOption("--object '': give a label or an id".into())),
            Some(t) => Ok(match t.parse::<u32>() {
                Ok(id) => Self::Id(id),
                Err(_) => Self::Label(t.to_string()),
            }),
        }
    }
}

/// How a pick ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PickOutcome {
    Success,
    /// No usable scene estimate (no table, no valid depth) in time.
    PerceptionFailed,
    ObjectNotFound,
    NoReachableGrasp,
    PlanningFailed,
    /// The sim rejected or aborted a trajectory.
    ExecutionFailed,
    /// The fingers closed on nothing.
    GraspMissed,
    /// Held, but the ground truth says the object did not rise with the hand (it slipped).
    NotLifted,
    /// The sim raised a collision fault (a robot link in a table, shelf, wall or its own body)
    /// during some stage.
    Collision,
    /// The ground truth says the target moved or tipped before the grasp held it.
    TargetDisturbed,
    /// The sim (the hardware) restarted during the pick: its messages came from a new process.
    HardwareRestarted,
    /// Placing: no reachable pose above the spot (or none planned to).
    NoPlaceFound,
    /// Placing: the ground truth says the object does not rest at the spot upright.
    PlaceMissed,
    /// Into a bin this arm does not reach: the object was set down on the relay top (a free
    /// spot nearest the bin) for the other arm to take it on (`homearm tidy`).
    Relayed,
}

impl PickOutcome {
    pub fn name(self) -> &'static str {
        match self {
            Self::Success => "Success",
            Self::PerceptionFailed => "PerceptionFailed",
            Self::ObjectNotFound => "ObjectNotFound",
            Self::NoReachableGrasp => "NoReachableGrasp",
            Self::PlanningFailed => "PlanningFailed",
            Self::ExecutionFailed => "ExecutionFailed",
            Self::GraspMissed => "GraspMissed",
            Self::NotLifted => "NotLifted",
            Self::Collision => "Collision",
            Self::TargetDisturbed => "TargetDisturbed",
            Self::HardwareRestarted => "HardwareRestarted",
            Self::NoPlaceFound => "NoPlaceFound",
            Self::PlaceMissed => "PlaceMissed",
            Self::Relayed => "Relayed",
        }
    }
}

/// The stages timed, in order.
pub const STAGES: [&str; 9] = [
    "perceive",
    "grasp_ik",
    "plan",
    "kill_losers",
    "execute",
    "approach",
    "grasp",
    "lift",
    "place",
];

/// What a pick reports.
#[derive(Debug, Clone)]
pub struct PickReport {
    pub outcome: PickOutcome,
    pub detail: String,
    pub object: Option<ObjectEstimate>,
    /// The arm that picked (or last tried), and whether the waist moved with it.
    pub arm: Arm,
    pub torso: bool,
    pub stages_ms: BTreeMap<&'static str, f64>,
    /// From the depth frame's capture to the plan in hand.
    pub sensor_to_plan_ms: Option<f64>,
    /// How far the true object rose (ground truth), metres.
    pub lifted_m: f64,
    /// Whether the arm is back at ready after a failure.
    pub returned_to_ready: bool,
    /// The tool's axis (base frame) at the end of the last final approach, if one ended.
    pub approach_axis: Option<[f64; 3]>,
    /// Restarts of the sim while the arm was at rest, which the pick went on through (the new
    /// sim resumed from its checkpoint).
    pub sim_restarts_at_rest: u32,
    /// A restart during a move: when the pick saw the new sim's message (monotonic clock, ns).
    pub sim_restart_seen_ns: Option<u64>,
    /// Collision faults the sim raised during the pick.
    pub collision_faults: u32,
    /// Objects (any but the one held) tipped during the pick, by the ground truth's ids.
    pub tipped_objects: Vec<u32>,
    /// Objects other than the target that moved more than 5 mm or tipped during the pick.
    pub disturbed_objects: Vec<crate::disturb::Disturbed>,
    /// The sim's step cost during the pick, as its joint states' stamps show it (filled by the
    /// adapter that received them; `None` when not measured: a sim not in real time).
    pub sim_step_us: Option<StepCost>,
    /// Where the object was set down, when the pick was asked to place it and got that far.
    pub place: Option<Placed>,
    /// The ground truth's id of the object picked (or last tried), when it was matched.
    pub target_true_id: Option<u32>,
    /// The sim's ground truth at the pick's end (not shown: `homearm tidy` reads what ended in
    /// the bin from it).
    pub truth_at_end: Option<Box<homearm_ipc_types::sim::GroundTruth>>,
}

/// Where a placed object came to rest, by the ground truth.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Placed {
    /// The spot asked for: where the object's bottom centre should rest, base frame.
    pub spot: [f64; 3],
    /// The object's centre at rest (ground truth), base frame.
    pub rest_position: [f64; 3],
    /// How far its bottom centre rests from the spot, metres (its height from the ground
    /// truth's centre less its true half height, measured before the pick).
    pub off_m: f64,
    /// How far it tilts from upright, degrees.
    pub tilt_deg: f64,
    /// Dropped into a bin: whether it rests inside the bin's walls, below its rim (`None` for
    /// a spot on a surface).
    pub in_bin: Option<bool>,
}

/// Percentiles of the sim's step cost (joints, hands, physics, sensors), us.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct StepCost {
    pub p50: f64,
    pub p99: f64,
    pub max: f64,
    pub steps: usize,
}

impl StepCost {
    /// Of step costs in ns (`None` for none).
    pub fn of(ns: &[u64]) -> Option<Self> {
        let mut v = ns.to_vec();
        v.sort_unstable();
        let q = |p: f64| v[((v.len() - 1) as f64 * p).round() as usize] as f64 / 1e3;
        (!v.is_empty()).then(|| Self {
            p50: q(0.5),
            p99: q(0.99),
            max: q(1.0),
            steps: v.len(),
        })
    }
}

/// `--arm right|left` (none: either).
pub fn parse_arm(s: Option<&str>) -> Result<Option<Arm>, BadOption> {
    match s {
        None => Ok(None),
        Some("right") => Ok(Some(Arm::Right)),
        Some("left") => Ok(Some(Arm::Left)),
        Some(other) => Err(BadOption(format!("--arm '{other}': accepted right, left"))),
    }
}

pub fn arm_name(arm: Arm) -> &'static str {
    match arm {
        Arm::Right => "right",
        Arm::Left => "left",
    }
}

/// The group that moves `arm`, with the waist when `torso`.
pub(crate) fn arm_group(arm: Arm, torso: bool) -> Group {
    match (arm, torso) {
        (Arm::Right, false) => Group::RightArm,
        (Arm::Left, false) => Group::LeftArm,
        (Arm::Right, true) => Group::RightArmWithTorso,
        (Arm::Left, true) => Group::LeftArmWithTorso,
    }
}

/// The right shoulder in the base frame (urdf: torso at 0.7 m, shoulder 0.17 m right, 0.4 up).
const RIGHT_SHOULDER: [f64; 3] = [0.0, -0.17, 1.1];

/// The objects `choice` may mean among an estimate's objects, best first: the one with the id;
/// those with the label, nearest the right shoulder first; every graspable cylinder, nearest
/// first. A box partly unseen (cut by the sensor's minimum range or the frame's edge) comes after
/// every box seen whole: its footprint is a lower bound, and the hand closes across it (a cut
/// cylinder's radius and axis come from the arc seen).
pub fn select_targets(est: &SceneEstimate, choice: &TargetChoice) -> Result<Vec<ObjectEstimate>, NoTarget> {
    let objects = &est.objects[..(est.n_objects as usize).min(est.objects.len())];
    let seen = || {
        objects
            .iter()
            .map(|o| format!("{} ({})", o.id, o.label.as_str().unwrap_or("")))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let shoulder = Vector3::from(RIGHT_SHOULDER);
    let by_distance = |a: &&ObjectEstimate, b: &&ObjectEstimate| {
        let d = |o: &ObjectEstimate| (Vector3::from(o.position) - shoulder).norm();
        d(a).total_cmp(&d(b))
    };
    let mut found: Vec<ObjectEstimate> = objects
        .iter()
        .filter(|o| match choice {
            TargetChoice::Id(id) => o.id == *id,
            TargetChoice::Label(l) => o.label.as_str() == Some(l.as_str()),
            TargetChoice::Nearest => {
                o.kind == ObjectKind::Cylinder as u32 && cylinder_fits_open_hand(o.dimensions[0])
            }
            TargetChoice::Any { skip, near } => {
                let p = Vector3::from(o.position);
                let close = |n: &[f64; 3]| (p - Vector3::from(*n)).xy().norm() < SKIP_NEAR_M;
                !skip.contains(&o.id) && !near.iter().any(close) && fits_open_hand(o)
            }
        })
        .copied()
        .collect();
    let cut_box = |o: &ObjectEstimate| o.kind == ObjectKind::Box as u32 && o.flags != 0;
    found.sort_by(|a, b| cut_box(a).cmp(&cut_box(b)).then_with(|| by_distance(&a, &b)));
    if !found.is_empty() {
        return Ok(found);
    }
    Err(NoTarget(match choice {
        TargetChoice::Id(id) => format!("no object with track id {id}; seen: {}", seen()),
        TargetChoice::Label(l) => format!("no object labelled '{l}'; seen: {}", seen()),
        TargetChoice::Nearest => format!("no graspable cylinder; seen: {}", seen()),
        TargetChoice::Any { skip, .. } => {
            format!("nothing graspable left (skipping {skip:?}); seen: {}", seen())
        }
    }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use homearm_ipc_types::Payload;
    use homearm_ipc_types::perception::{OBJECT_AT_FRAME_EDGE, OBJECT_TOO_CLOSE};
    use homearm_ipc_types::wire::Label;

    fn object(id: u32, kind: ObjectKind, label: &str, x: f64, flags: u32) -> ObjectEstimate {
        let mut e = SceneEstimate::boxed_zeroed();
        let o = &mut e.objects[0];
        o.id = id;
        o.kind = kind as u32;
        o.label = Label::new(label);
        o.position = [x, RIGHT_SHOULDER[1], 0.78];
        o.quat = [0.0, 0.0, 0.0, 1.0];
        o.dimensions = if kind == ObjectKind::Box {
            [0.08, 0.06, 0.07]
        } else {
            [0.03, 0.12, 0.0]
        };
        o.flags = flags;
        *o
    }

    /// Nearest first, but a box partly unseen after every box seen whole; a cut cylinder keeps
    /// its place.
    #[test]
    fn a_cut_box_is_picked_after_the_boxes_seen_whole() {
        let mut e = SceneEstimate::boxed_zeroed();
        let objects = [
            object(1, ObjectKind::Box, "tea_box", 0.45, OBJECT_TOO_CLOSE),
            object(2, ObjectKind::Box, "tea_box", 0.75, 0),
            object(3, ObjectKind::Box, "tea_box", 0.55, OBJECT_AT_FRAME_EDGE),
            object(4, ObjectKind::Box, "tea_box", 0.65, 0),
            object(5, ObjectKind::Cylinder, "can", 0.45, OBJECT_TOO_CLOSE),
            object(6, ObjectKind::Cylinder, "can", 0.60, 0),
        ];
        e.objects[..objects.len()].copy_from_slice(&objects);
        e.n_objects = objects.len() as u32;
        let ids =
            |c: TargetChoice| -> Vec<u32> { select_targets(&e, &c).unwrap().iter().map(|o| o.id).collect() };
        assert_eq!(ids(TargetChoice::Label("tea_box".into())), [4, 2, 1, 3]);
        assert_eq!(ids(TargetChoice::Label("can".into())), [5, 6]);
        assert_eq!(ids(TargetChoice::Nearest), [5, 6]);
        assert!(select_targets(&e, &TargetChoice::Label("jar".into())).is_err());
    }
}
