//! The paper's grasp heuristic (Algorithm 1) for cylinders on tables, and top/side grasps for boxes.

use nalgebra::{Matrix3, Rotation3, Translation3, Vector3};

use homearm_urdf::Pose;

/// Settings of the heuristic, each with its default.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GraspOptions {
    /// Step between tried approach angles, degrees.
    pub step_deg: f64,
    /// Largest deviation from the best angle, degrees.
    pub max_deviation_deg: f64,
    /// The hand's wedge offset, degrees (the paper's 30; positive for the right arm).
    pub wrist_offset_deg: f64,
    /// The tool stops this far short of the grasp point along the approach, m (the final
    /// approach is servoed on the palm sensor).
    pub standoff_m: f64,
    /// Grasp height above the object's bottom as a share of its height, capped at
    /// `max_grasp_height_m`.
    pub grasp_height_fraction: f64,
    /// The grasp is at most this high above the object's bottom, metres.
    pub max_grasp_height_m: f64,
    /// The grasp is at least this high (lower, the hand meets the table), or 1 cm below the top
    /// of an object shorter than that, metres.
    pub min_grasp_height_m: f64,
    /// The approach vector's tilt below the table plane, degrees (Algorithm 1's `A`; 0 is
    /// horizontal).
    pub approach_elevation_deg: f64,
}

impl Default for GraspOptions {
    fn default() -> Self {
        Self {
            step_deg: 10.0,
            max_deviation_deg: 90.0,
            wrist_offset_deg: 30.0,
            standoff_m: 0.06,
            grasp_height_fraction: 0.45,
            max_grasp_height_m: 0.12,
            min_grasp_height_m: 0.038,
            approach_elevation_deg: 0.0,
        }
    }
}

/// One candidate grasp: the approach angle in the table plane and the tool pose.
#[derive(Debug, Clone, PartialEq)]
pub struct GraspPose {
    pub theta_rad: f64,
    pub base_from_tool: Pose,
}

/// The approach angles of Algorithm 1 in order: `theta_best`, then `theta_best + d`,
/// `theta_best - d` for `d` in steps up to the maximum deviation.
pub fn heuristic_angles(theta_best: f64, o: &GraspOptions) -> Vec<f64> {
    let step = o.step_deg.to_radians();
    let n = (o.max_deviation_deg / o.step_deg).floor() as usize;
    let mut out = vec![theta_best];
    for k in 1..=n {
        let d = k as f64 * step;
        out.push(theta_best + d);
        out.push(theta_best - d);
    }
    out
}

/// How far below an object's top a grasp raised to `min_grasp_height_m` may go, metres.
const BELOW_TOP_M: f64 = 0.01;

/// The grasp height above the bottom of an object `height` tall: the heuristic's share of it,
/// at least `min_grasp_height_m` (at most 1 cm below the top), at most `max_grasp_height_m`.
pub fn grasp_height(height: f64, o: &GraspOptions) -> f64 {
    (height * o.grasp_height_fraction)
        .max(o.min_grasp_height_m.min(height - BELOW_TOP_M))
        .min(o.max_grasp_height_m)
}

/// `theta_best`: the angle in the table plane from the upper-arm centre (joint 3 in the ready
/// configuration) to the object centre, plus the wrist offset.
pub fn theta_best(joint3: &Vector3<f64>, object: &Vector3<f64>, o: &GraspOptions) -> f64 {
    (object.y - joint3.y).atan2(object.x - joint3.x) + o.wrist_offset_deg.to_radians()
}

/// The tool pose approaching `center` (a point on the object's axis at grasp height) along the
/// direction at angle `theta` in the table plane, tilted `elevation` below it, stopping `standoff`
/// short: z = approach, x = up (the table normal, made orthogonal), so the fingers close around
/// an upright object.
pub fn side_grasp(center: &Vector3<f64>, theta: f64, elevation: f64, standoff: f64) -> Pose {
    let (se, ce) = elevation.sin_cos();
    let z = Vector3::new(theta.cos() * ce, theta.sin() * ce, -se);
    let x = (Vector3::z() - z * z.z).normalize();
    let y = z.cross(&x);
    let r = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, z]));
    // The tool point is the grasp centre between the fingers, so it backs off by the standoff
    // only: the object's radius lies between the fingers.
    let p = center - z * standoff;
    Pose::from_parts(Translation3::from(p), r)
}

/// Candidate grasps of an upright cylinder standing at `bottom_center` with `height`, for an arm whose joint 3 sits at `joint3` in the ready configuration, in the
/// heuristic's order.
pub fn cylinder_grasps(
    joint3: &Vector3<f64>,
    bottom_center: &Vector3<f64>,
    height: f64,
    o: &GraspOptions,
) -> (f64, Vec<GraspPose>) {
    let best = theta_best(joint3, bottom_center, o);
    let h = grasp_height(height, o);
    let c = bottom_center + Vector3::z() * h;
    let grasps = heuristic_angles(best, o)
        .into_iter()
        .map(|t| GraspPose {
            theta_rad: t,
            base_from_tool: side_grasp(&c, t, o.approach_elevation_deg.to_radians(), o.standoff_m),
        })
        .collect();
    (best, grasps)
}

/// How far behind the face it approaches a box grasp's tool point (the centre between the
/// fingers) may go at most, metres: the palm is [`PALM_TO_TOOL_M`] behind the tool point, less a
/// margin. Wider boxes allow less: [`box_grasp_depth`].
pub const BOX_GRASP_DEPTH_M: f64 = 0.05;

/// The open hand of `urdf/robots/homearm.urdf`: the palm face (where the palm range sensor and
/// the finger joints sit) lies this far behind the tool point, metres.
pub const PALM_TO_TOOL_M: f64 = 0.064;
/// The finger joints' offset either side of the tool axis (two fingers one side, the thumb the
/// other), the proximal capsules' radius, and how far the open fingers splay out (the sim's
/// open closure, -0.5 rad): open, the fingers form a V from the palm.
const FINGER_BASE_OFFSET_M: f64 = 0.035;
const FINGER_RADIUS_M: f64 = 0.011;
const FINGER_SPLAY_RAD: f64 = 0.5;
/// Room kept between the open fingers and a box's sides where they pass its end face, metres.
const FINGER_CLEARANCE_M: f64 = 0.005;
/// A box side grasp whose tool point could not go this far behind the end face holds nothing.
const MIN_BOX_GRASP_DEPTH_M: f64 = 0.01;

/// How far behind a box's face the tool point may go when the fingers close across `width`:
/// the open fingers' V must pass the face outside the box's sides, so the wider the box, the
/// farther out from the palm the face must stay. At most [`BOX_GRASP_DEPTH_M`]; `None` for a box
/// too wide for the open hand (about 9 cm).
pub fn box_grasp_depth(width: f64) -> Option<f64> {
    // The inner edge of an open finger, `z` beyond the palm face, is
    // offset - radius / cos(splay) + z tan(splay) from the tool axis.
    let inner_at_palm = FINGER_BASE_OFFSET_M - FINGER_RADIUS_M / FINGER_SPLAY_RAD.cos();
    let z = ((width / 2.0 + FINGER_CLEARANCE_M - inner_at_palm) / FINGER_SPLAY_RAD.tan()).max(0.0);
    let depth = (PALM_TO_TOOL_M - z).min(BOX_GRASP_DEPTH_M);
    (depth >= MIN_BOX_GRASP_DEPTH_M).then_some(depth)
}

/// Whether an object fits the open hand: a cylinder (`footprint[0]` its radius) by its radius,
/// a box (footprint `[x, y]`) by its narrower side.
pub fn fits_open_hand(cylinder: bool, footprint: [f64; 2]) -> bool {
    if cylinder {
        cylinder_fits_open_hand(footprint[0])
    } else {
        box_grasp_depth(footprint[0].min(footprint[1])).is_some()
    }
}

/// Whether an upright cylinder of `radius` fits the open hand when the tool point is on its
/// axis (the cylinder grasp): the open fingers' V must stay [`FINGER_CLEARANCE_M`] outside the
/// cylinder at every depth between its front and its axis (up to about 4.6 cm).
pub fn cylinder_fits_open_hand(radius: f64) -> bool {
    let inner_at_palm = FINGER_BASE_OFFSET_M - FINGER_RADIUS_M / FINGER_SPLAY_RAD.cos();
    (0..=100).all(|i| {
        // From the cylinder's front (z = PALM_TO_TOOL_M - radius beyond the palm) to its axis.
        let ahead = radius * (1.0 - i as f64 / 100.0);
        let z = PALM_TO_TOOL_M - ahead;
        let half_chord = (radius * radius - ahead * ahead).max(0.0).sqrt();
        inner_at_palm + z * FINGER_SPLAY_RAD.tan() >= half_chord + FINGER_CLEARANCE_M
    })
}

/// A box side grasp's approach may be this far off the end face's normal, degrees (the fingers
/// still close across the narrow side).
pub const BOX_APPROACH_SKEW_DEG: f64 = 20.0;

/// Candidate grasps of a box: side grasps with the fingers across its narrower footprint side
/// first (approached along the longer side: the heuristic angles within
/// [`BOX_APPROACH_SKEW_DEG`] of the two end faces' normals; the tool point at the box's centre,
/// or [`box_grasp_depth`] behind the end face of a longer box), then, when the longer side fits
/// the open hand too, side grasps across it (approaching the long faces), then a top grasp; none
/// for a box too wide for the open hand.
pub fn box_grasps(
    joint3: &Vector3<f64>,
    center_bottom: &Vector3<f64>,
    yaw: f64,
    size: [f64; 3],
    o: &GraspOptions,
) -> (f64, Vec<GraspPose>) {
    let best = theta_best(joint3, center_bottom, o);
    let h = grasp_height(size[2], o);
    let c = center_bottom + Vector3::z() * h;
    // The faces approached (normal along the longer side first: the fingers close across the
    // narrow side), each with its half extent along the normal and the width across.
    let (along, half_long) = if size[0] >= size[1] {
        (yaw, size[0] / 2.0)
    } else {
        (yaw + std::f64::consts::FRAC_PI_2, size[1] / 2.0)
    };
    let half_short = size[0].min(size[1]) / 2.0;
    let faces = [
        (along, half_long, 2.0 * half_short),
        (along + std::f64::consts::FRAC_PI_2, half_short, 2.0 * half_long),
    ];
    if box_grasp_depth(faces[0].2).is_none() {
        return (best, Vec::new());
    }
    let mut grasps = Vec::new();
    for (normal, half, width) in faces {
        let Some(depth) = box_grasp_depth(width) else {
            continue;
        };
        let back = (half - depth).max(0.0);
        for t in heuristic_angles(best, o) {
            // The nearest face's normal (either direction).
            let snapped = [normal, normal + std::f64::consts::PI]
                .into_iter()
                .min_by(|a, b| angle_diff(*a, t).abs().total_cmp(&angle_diff(*b, t).abs()))
                .expect("two candidates");
            if angle_diff(snapped, t).abs() <= BOX_APPROACH_SKEW_DEG.to_radians() + 1e-9 {
                // The grasp centre moves toward the hand where the box is longer than the hand is
                // deep.
                let toward = Vector3::new(snapped.cos(), snapped.sin(), 0.0);
                let centre = c - toward * back;
                grasps.push(GraspPose {
                    theta_rad: t,
                    base_from_tool: side_grasp(
                        &centre,
                        t,
                        o.approach_elevation_deg.to_radians(),
                        o.standoff_m,
                    ),
                });
            }
        }
    }
    // Top grasp: approach straight down onto the box top, fingers across the narrow side.
    let top = center_bottom + Vector3::z() * (size[2] + o.standoff_m);
    let z = -Vector3::z();
    let x = Vector3::new(along.cos(), along.sin(), 0.0);
    let y = z.cross(&x);
    grasps.push(GraspPose {
        theta_rad: along,
        base_from_tool: Pose::from_parts(
            Translation3::from(top),
            Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, z])),
        ),
    });
    (best, grasps)
}

/// The face of a box (footprint `size[0]` along `box_x`, a horizontal unit vector, and `size[1]`
/// across) that a side grasp approaching along `approach` meets: the half extent along its
/// normal (from the box's centre to the face) and the width the fingers close across.
pub fn box_face_toward(approach: &Vector3<f64>, box_x: &Vector3<f64>, size: [f64; 3]) -> (f64, f64) {
    let box_y = Vector3::z().cross(box_x);
    if approach.dot(box_x).abs() >= approach.dot(&box_y).abs() {
        (size[0] / 2.0, size[1])
    } else {
        (size[1] / 2.0, size[0])
    }
}

/// `a - b` wrapped into (-pi, pi].
pub fn angle_diff(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(std::f64::consts::TAU);
    if d > std::f64::consts::PI {
        d - std::f64::consts::TAU
    } else {
        d
    }
}
