//! The clearance BiRRT requires of a state: the safety margin, relaxed near a start or goal that
//! itself sits closer than the margin (a grasp goal a few centimetres from the table), so the
//! motion can leave or reach it. The requirement ramps from the end's own clearance up to the
//! full margin over [`END_RAMP_RAD`] of joint motion (max norm) away from it. The final dense
//! validation of every trajectory requires no penetration at all.
//!
//! TrajOpt still ramps its clearance rows over three waypoints from a close end
//! (`trajopt::END_RAMP_WAYPOINTS`): with this rule instead, a cramped tilted grasp approach
//! (`pick_reaches_a_far_low_cup_with_a_tilted_approach`) became infeasible at 0.2 rad; at
//! 0.5 rad it passed, and one quick Table II run gave TrajOpt from hang a median of 17.2 ms
//! (runs of the unchanged code: 13.0-14.5 ms). One rule both planners can share is still to find.

/// Joint distance (max norm) over which the required clearance ramps from an end's own
/// clearance up to the full one.
pub const END_RAMP_RAD: f64 = 0.2;

/// The ends (starts and goals) that relax the requirement near them.
#[derive(Debug, Clone, PartialEq)]
pub struct EndRelief {
    margin_m: f64,
    /// Each end closer than the margin, with its own clearance (at least 0).
    ends: Vec<(Vec<f64>, f64)>,
}

impl EndRelief {
    /// No relief yet: every state must keep `margin_m`.
    pub fn new(margin_m: f64) -> Self {
        Self {
            margin_m,
            ends: Vec::new(),
        }
    }

    /// An end `q` whose clearance is `clearance_m`: if below the margin, states near it need
    /// only that clearance, ramping up to the margin.
    pub fn add_end(&mut self, q: &[f64], clearance_m: f64) {
        if clearance_m < self.margin_m {
            self.ends.push((q.to_vec(), clearance_m.max(0.0)));
        }
    }

    /// The clearance required of state `q`.
    pub fn required(&self, q: &[f64]) -> f64 {
        let mut r = self.margin_m;
        for (e, c) in &self.ends {
            let d = e.iter().zip(q).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
            r = r.min(c + (self.margin_m - c) * (d / END_RAMP_RAD).min(1.0));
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
        r.add_end(&[0.0, 0.0], 0.005);
        r.add_end(&[1.0, 1.0], 0.05);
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
        inside.add_end(&[0.0], -0.01);
        assert_eq!(inside.required(&[0.0]), 0.0, "never below no penetration");
    }
}
