//! The one notion of a valid state every planner uses: it keeps the safety margin, relaxed near
//! a start or goal that itself sits closer than the margin (a grasp goal a few centimetres from
//! the table), so the motion can leave or reach it. Near such an end the requirement ramps from
//! the end's own clearance up to the full margin over [`END_RAMP_SHARE`] of the joint distance
//! (max norm) between the start and that goal, measured from the end, and at least
//! [`END_RAMP_MIN_RAD`]. BiRRT asks it of every
//! state it samples; TrajOpt of each waypoint where its seed puts it (on a straight seed of the
//! default 20 waypoints: over the first and last three). The final dense validation of every
//! trajectory requires no penetration at all.

/// Share of the start-goal joint distance over which the required clearance ramps from a close
/// end's own clearance up to the full margin: what three of the optimizer's default nineteen
/// segments span.
pub const END_RAMP_SHARE: f64 = 3.0 / 19.0;

/// The shortest ramp, rad: a short motion's share would leave states a few degrees from a
/// cramped end needing the full margin, and BiRRT, stepping a degree at a time, could not leave
/// it (with the share alone, 21 of 40 Table II plans from hang timed out).
pub const END_RAMP_MIN_RAD: f64 = 0.2;

/// The ramp of a motion of joint length `d`.
fn ramp_of(d: f64) -> f64 {
    (d * END_RAMP_SHARE).max(END_RAMP_MIN_RAD)
}

/// Joint distance (max norm) between two configurations.
pub fn joint_distance(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max)
}

/// The ends (starts and goals) that relax the requirement near them.
#[derive(Debug, Clone, PartialEq)]
pub struct EndRelief {
    margin_m: f64,
    /// Each end closer than the margin, with its own clearance (at least 0) and the joint
    /// distance its ramp spans.
    ends: Vec<(Vec<f64>, f64, f64)>,
}

impl EndRelief {
    /// No relief yet: every state must keep `margin_m`.
    pub fn new(margin_m: f64) -> Self {
        Self {
            margin_m,
            ends: Vec::new(),
        }
    }

    /// The relief of a motion from `start` to one of `goals`, with each end's clearance: the
    /// start ramps over its share of the distance to the nearest goal, each goal over its
    /// share of the distance from the start.
    pub fn of_motion(margin_m: f64, start: (&[f64], f64), goals: &[(&[f64], f64)]) -> Self {
        let mut r = Self::new(margin_m);
        let nearest = goals
            .iter()
            .map(|(g, _)| joint_distance(start.0, g))
            .fold(f64::INFINITY, f64::min);
        r.add_end(
            start.0,
            start.1,
            ramp_of(if nearest.is_finite() { nearest } else { 0.0 }),
        );
        for &(g, c) in goals {
            r.add_end(g, c, ramp_of(joint_distance(start.0, g)));
        }
        r
    }

    /// An end `q` whose clearance is `clearance_m`: if below the margin, states near it need
    /// only that clearance, ramping up to the margin over `ramp_rad` of joint distance.
    pub fn add_end(&mut self, q: &[f64], clearance_m: f64, ramp_rad: f64) {
        if clearance_m < self.margin_m && ramp_rad.is_finite() {
            self.ends
                .push((q.to_vec(), clearance_m.max(0.0), ramp_rad.max(1e-9)));
        }
    }

    /// The clearance required of state `q`.
    pub fn required(&self, q: &[f64]) -> f64 {
        let mut r = self.margin_m;
        for (e, c, ramp) in &self.ends {
            let d = joint_distance(e, q);
            r = r.min(c + (self.margin_m - c) * (d / ramp).min(1.0));
        }
        r
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_requirement_ramps_from_a_close_end_to_the_margin() {
        let mut r = EndRelief::new(0.02);
        r.add_end(&[0.0, 0.0], 0.005, 0.2);
        r.add_end(&[1.0, 1.0], 0.05, 0.2);
        assert_eq!(
            r.required(&[0.0, 0.0]),
            0.005,
            "at the close end: its own clearance"
        );
        assert!(
            (r.required(&[0.1, -0.05]) - 0.0125).abs() < 1e-12,
            "half-way up the ramp"
        );
        assert_eq!(r.required(&[0.6, 0.6]), 0.02, "past the ramp: the margin");
        assert_eq!(
            r.required(&[1.0, 1.0]),
            0.02,
            "an end clear of the margin relaxes nothing"
        );
        let mut inside = EndRelief::new(0.02);
        inside.add_end(&[0.0], -0.01, 0.2);
        assert_eq!(inside.required(&[0.0]), 0.0, "never below no penetration");
    }

    #[test]
    fn a_motions_ramps_span_a_share_of_its_length() {
        // A close start and a close goal 1.9 rad apart: each ramps over 0.3 rad.
        let r = EndRelief::of_motion(0.02, (&[0.0], 0.0), &[(&[1.9], 0.01)]);
        assert_eq!(r.required(&[0.0]), 0.0);
        assert!(
            (r.required(&[0.15]) - 0.01).abs() < 1e-12,
            "half-way up the start's ramp"
        );
        assert_eq!(r.required(&[0.95]), 0.02);
        assert!(
            (r.required(&[1.75]) - 0.015).abs() < 1e-12,
            "half-way up the goal's ramp"
        );
        // A short motion ramps over the shortest ramp.
        let r = EndRelief::of_motion(0.02, (&[0.0], 0.0), &[(&[0.5], 0.02)]);
        assert!((r.required(&[0.1]) - 0.01).abs() < 1e-12);
        // No goal (a free end): the start ramps over the shortest ramp too.
        let r = EndRelief::of_motion(0.02, (&[0.0], 0.0), &[]);
        assert!((r.required(&[0.1]) - 0.01).abs() < 1e-12);
    }
}
