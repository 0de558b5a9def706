//! The one notion of a valid state every planner uses: it keeps a margin from the world and a
//! (smaller) one between the robot's own links (`trajopt.self_margin_m`: their hulls are
//! generous), each relaxed near a start or goal that itself sits closer than that margin (a
//! grasp goal a few centimetres from the table, a reach across the body with the forearm near
//! the torso), so the motion can leave or reach it. Near such an end the requirement ramps from
//! the end's own clearance (of that kind) up to the margin over [`END_RAMP_SHARE`] of the joint
//! distance (max norm) between the start and that goal, measured from the end, and at least
//! [`END_RAMP_MIN_RAD`]. BiRRT asks it of every state it samples; TrajOpt of each waypoint where
//! its seed puts it (on a straight seed of the default 20 waypoints: over the first and last
//! three). The final dense validation of every trajectory requires no penetration at all.

/// Share of the start-goal joint distance over which the required clearance ramps from a close
/// end's own clearance up to the full margin: what three of the optimizer's default nineteen
/// segments span.
pub const END_RAMP_SHARE: f64 = 3.0 / 19.0;

/// The shortest ramp, rad: a short motion's share would leave states a few degrees from a
/// cramped end needing the full margin, and BiRRT, stepping a degree at a time, could not leave
/// it (with the share alone, 21 of 40 Table II plans from hang timed out).
pub const END_RAMP_MIN_RAD: f64 = 0.2;

use homearm_collision::Clearances;

/// The ramp of a motion of joint length `d`.
fn ramp_of(d: f64) -> f64 {
    (d * END_RAMP_SHARE).max(END_RAMP_MIN_RAD)
}

/// Joint distance (max norm) between two configurations.
pub fn joint_distance(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max)
}

/// What a state must keep: from the world and from the robot's own links, metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Required {
    pub world_m: f64,
    pub self_m: f64,
}

impl Required {
    /// The smaller of each.
    pub fn min(self, o: Required) -> Required {
        Required {
            world_m: self.world_m.min(o.world_m),
            self_m: self.self_m.min(o.self_m),
        }
    }

    /// Whether clearances `c` keep it.
    pub fn kept_by(&self, c: &Clearances) -> bool {
        c.world_m >= self.world_m && c.self_m >= self.self_m
    }
}

/// One end closer than a margin: its configuration, its clearance from the world and from the
/// robot's own links (each at least 0), and the joint distance its ramp spans.
#[derive(Debug, Clone, PartialEq)]
struct End {
    q: Vec<f64>,
    clearance: Clearances,
    ramp_rad: f64,
}

/// The ends (starts and goals) that relax the requirement near them: from the world where an
/// end sits closer to it than the world margin, between the robot's links where an end's links
/// sit closer than the self margin, each ramping from the end's own up to its margin.
#[derive(Debug, Clone, PartialEq)]
pub struct EndRelief {
    margin: Required,
    ends: Vec<End>,
}

impl EndRelief {
    /// No relief yet: every state must keep `margin`.
    pub fn new(margin: Required) -> Self {
        Self {
            margin,
            ends: Vec::new(),
        }
    }

    /// The relief of a motion from `start` to one of `goals`, with each end's clearances: the
    /// start ramps over its share of the distance to the nearest goal, each goal over its
    /// share of the distance from the start.
    pub fn of_motion(margin: Required, start: (&[f64], Clearances), goals: &[(&[f64], Clearances)]) -> Self {
        let mut r = Self::new(margin);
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

    /// An end `q` with clearances `c`: where one is below its margin, states near the end need
    /// only that much, ramping up to the margin over `ramp_rad` of joint distance.
    pub fn add_end(&mut self, q: &[f64], c: Clearances, ramp_rad: f64) {
        let close = c.world_m < self.margin.world_m || c.self_m < self.margin.self_m;
        if close && ramp_rad.is_finite() {
            self.ends.push(End {
                q: q.to_vec(),
                clearance: Clearances {
                    world_m: c.world_m.clamp(0.0, self.margin.world_m),
                    self_m: c.self_m.clamp(0.0, self.margin.self_m),
                },
                ramp_rad: ramp_rad.max(1e-9),
            });
        }
    }

    /// The clearances required of state `q`.
    pub fn required(&self, q: &[f64]) -> Required {
        let m = self.margin;
        let mut r = m;
        for e in &self.ends {
            let f = (joint_distance(&e.q, q) / e.ramp_rad).min(1.0);
            let c = e.clearance;
            r = r.min(Required {
                world_m: c.world_m + (m.world_m - c.world_m) * f,
                self_m: c.self_m + (m.self_m - c.self_m) * f,
            });
        }
        r
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn c(world_m: f64, self_m: f64) -> Clearances {
        Clearances { world_m, self_m }
    }

    const MARGIN: Required = Required {
        world_m: 0.02,
        self_m: 0.005,
    };

    #[test]
    fn the_requirement_ramps_from_a_close_end_to_the_margin() {
        let mut r = EndRelief::new(MARGIN);
        r.add_end(&[0.0, 0.0], c(0.005, 0.01), 0.2);
        r.add_end(&[1.0, 1.0], c(0.05, 0.01), 0.2);
        assert_eq!(
            r.required(&[0.0, 0.0]),
            Required {
                world_m: 0.005,
                self_m: 0.005
            },
            "at the close end: its own clearance"
        );
        assert!(
            (r.required(&[0.1, -0.05]).world_m - 0.0125).abs() < 1e-12,
            "half-way up the ramp"
        );
        assert_eq!(r.required(&[0.6, 0.6]), MARGIN, "past the ramp: the margins");
        assert_eq!(
            r.required(&[1.0, 1.0]),
            MARGIN,
            "an end clear of both margins relaxes nothing"
        );
        let mut inside = EndRelief::new(MARGIN);
        inside.add_end(&[0.0], c(-0.01, 0.01), 0.2);
        assert_eq!(inside.required(&[0.0]).world_m, 0.0, "never below no penetration");
    }

    /// An end whose links sit close to each other (a reach across the body) relaxes only the
    /// self requirement, ramping from its own to the self margin; one close to the world only
    /// the world's.
    #[test]
    fn each_kind_ramps_from_the_ends_own_of_that_kind() {
        let mut r = EndRelief::new(MARGIN);
        r.add_end(&[0.0], c(0.05, 0.003), 0.2);
        assert_eq!(
            r.required(&[0.0]),
            Required {
                world_m: 0.02,
                self_m: 0.003
            }
        );
        let half = r.required(&[0.1]);
        assert_eq!(half.world_m, 0.02, "the world is not close: no relief from it");
        assert!(
            (half.self_m - 0.004).abs() < 1e-12,
            "half-way from 3 to 5 mm: {half:?}"
        );
        let mut r = EndRelief::new(MARGIN);
        r.add_end(&[0.0], c(0.01, 0.02), 0.2);
        assert_eq!(
            r.required(&[0.0]),
            Required {
                world_m: 0.01,
                self_m: 0.005
            }
        );
        let k = Required {
            world_m: 0.01,
            self_m: 0.005,
        };
        assert!(k.kept_by(&c(0.01, 0.005)) && !k.kept_by(&c(0.0099, 0.01)) && !k.kept_by(&c(0.02, 0.004)));
    }

    #[test]
    fn a_motions_ramps_span_a_share_of_its_length() {
        // A close start and a close goal 1.9 rad apart: each ramps over 0.3 rad.
        let r = EndRelief::of_motion(MARGIN, (&[0.0], c(0.0, 0.005)), &[(&[1.9], c(0.01, 0.005))]);
        let w = |q: f64| r.required(&[q]).world_m;
        assert_eq!(w(0.0), 0.0);
        assert!((w(0.15) - 0.01).abs() < 1e-12, "half-way up the start's ramp");
        assert_eq!(w(0.95), 0.02);
        assert!((w(1.75) - 0.015).abs() < 1e-12, "half-way up the goal's ramp");
        // A short motion ramps over the shortest ramp.
        let r = EndRelief::of_motion(MARGIN, (&[0.0], c(0.0, 0.005)), &[(&[0.5], c(0.02, 0.005))]);
        assert!((r.required(&[0.1]).world_m - 0.01).abs() < 1e-12);
        // No goal (a free end): the start ramps over the shortest ramp too.
        let r = EndRelief::of_motion(MARGIN, (&[0.0], c(0.0, 0.005)), &[]);
        assert!((r.required(&[0.1]).world_m - 0.01).abs() < 1e-12);
    }
}
