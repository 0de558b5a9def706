//! `homearm tidy` as a pure policy over pick reports: which object to pick next (any that fits
//! the open hand, nearest first, skipping those that failed), when to stop (nothing graspable
//! left, too many failures in a row, a pick limit), and what the picks did in all (what ended in
//! the bin, what was knocked over) from the sim's ground truth.

use std::collections::BTreeSet;

use homearm_ipc_types::sim::GroundTruth;
use homearm_scene::Bin;
use nalgebra::Vector3;
use serde::Serialize;

use crate::report::{PickOutcome, PickReport, TargetChoice};

/// Failed picks in a row after which a tidy stops.
pub const FAILURES_IN_A_ROW: usize = 3;
/// Picks after which a tidy stops whatever is left (every object tried twice in a 10-object
/// scene, and more).
pub const MAX_PICKS: usize = 30;

/// Why a tidy stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Stop {
    /// The last survey found no graspable object that had not failed.
    NothingLeft,
    /// [`FAILURES_IN_A_ROW`] picks failed one after another.
    FailureLimit,
    /// [`MAX_PICKS`] picks were made.
    PickLimit,
}

/// What to do next.
#[derive(Debug, Clone, PartialEq)]
pub enum Next {
    /// Pick this target into the bin, its spots clear of these footprints (x, y, z, radius).
    Pick(TargetChoice, Vec<[f64; 4]>),
    Done(Stop),
}

/// The tidy's state between picks.
#[derive(Debug, Clone, Default)]
pub struct Tidy {
    /// Track ids whose pick failed, and where those objects were: not chosen again.
    skip: Vec<u32>,
    near: Vec<[f64; 3]>,
    /// Footprints in the bin of the objects dropped there.
    taken: Vec<[f64; 4]>,
    failures_in_row: usize,
    /// Whether the last pick relayed its object (set it down nearer the bin).
    relayed_last: bool,
    picks: usize,
    stop: Option<Stop>,
}

impl Tidy {
    pub fn next(&self) -> Next {
        if let Some(s) = self.stop {
            return Next::Done(s);
        }
        if self.picks >= MAX_PICKS {
            return Next::Done(Stop::PickLimit);
        }
        Next::Pick(
            TargetChoice::Any {
                skip: self.skip.clone(),
                near: self.near.clone(),
            },
            self.taken.clone(),
        )
    }

    /// Takes a pick's report into account: a success's spot is taken in the bin; a failure's object
    /// is not chosen again; a relay (the object set down nearer the bin) counts as a failure only
    /// when the pick before relayed too.
    pub fn record(&mut self, r: &PickReport) {
        if r.outcome == PickOutcome::ObjectNotFound {
            self.stop = Some(Stop::NothingLeft);
            return;
        }
        self.picks += 1;
        let relayed_again = r.outcome == PickOutcome::Relayed && self.relayed_last;
        self.relayed_last = r.outcome == PickOutcome::Relayed;
        // A relay is progress (the other arm takes the object on), once.
        if self.relayed_last && !relayed_again {
            return;
        }
        if r.outcome == PickOutcome::Success {
            self.failures_in_row = 0;
            if let (Some(place), Some(o)) = (&r.place, &r.object) {
                let radius = crate::policy::footprint_radius(o);
                self.taken
                    .push([place.spot[0], place.spot[1], place.spot[2], radius]);
            }
            return;
        }
        self.failures_in_row += 1;
        if let Some(o) = &r.object {
            self.skip.push(o.id);
            self.near.push(o.position);
        }
        if self.failures_in_row >= FAILURES_IN_A_ROW {
            self.stop = Some(Stop::FailureLimit);
        }
    }
}

/// The ground truth's objects inside `bin`: within its walls, below its rim.
pub fn in_bin(truth: &GroundTruth, bin: &Bin) -> Vec<u32> {
    let n = (truth.n_objects as usize).min(truth.ids.len());
    (0..n)
        .filter(|&k| crate::policy::inside_bin(bin, &Vector3::from(truth.positions[k])))
        .map(|k| truth.ids[k])
        .collect()
}

/// Objects the picks knocked over (tipped, by the ground truth's ids) that did not end in the
/// bin: what a tidy left lying about.
pub fn knocked_over(picks: &[PickReport], in_bin: &[u32]) -> Vec<u32> {
    let tipped: BTreeSet<u32> = picks
        .iter()
        .flat_map(|r| r.tipped_objects.iter().copied())
        .filter(|id| !in_bin.contains(id))
        .collect();
    tipped.into_iter().collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use homearm_ipc_types::Payload;
    use homearm_ipc_types::perception::SceneEstimate;
    use homearm_ipc_types::sim::Arm;

    fn report(outcome: PickOutcome, id: u32, x: f64) -> PickReport {
        let mut o = SceneEstimate::boxed_zeroed().objects[0];
        o.id = id;
        o.position = [x, 0.1, 0.8];
        o.kind = homearm_ipc_types::perception::ObjectKind::Cylinder as u32;
        o.dimensions = [0.03, 0.12, 0.0];
        PickReport {
            outcome,
            detail: String::new(),
            object: Some(o),
            arm: Arm::Right,
            torso: false,
            stages_ms: Default::default(),
            sensor_to_plan_ms: None,
            lifted_m: 0.0,
            returned_to_ready: true,
            approach_axis: None,
            sim_restarts_at_rest: 0,
            sim_restart_seen_ns: None,
            collision_faults: 0,
            tipped_objects: Vec::new(),
            disturbed_objects: Vec::new(),
            sim_step_us: None,
            place: (outcome == PickOutcome::Success).then_some(crate::report::Placed {
                spot: [0.2, -0.5, 0.6],
                rest_position: [0.2, -0.5, 0.1],
                off_m: 0.0,
                tilt_deg: 0.0,
                in_bin: Some(true),
            }),
            target_true_id: Some(id),
            truth_at_end: None,
        }
    }

    fn choice(t: &Tidy) -> (Vec<u32>, usize) {
        match t.next() {
            Next::Pick(TargetChoice::Any { skip, near }, taken) => {
                assert_eq!(skip.len(), near.len());
                (skip, taken.len())
            }
            other => panic!("{other:?}"),
        }
    }

    /// Successes take their spot in the bin; a failure's object is skipped by id and place; a
    /// relay is progress once; three failures in a row stop it; nothing found stops it.
    #[test]
    fn a_tidy_skips_what_failed_and_stops_when_nothing_is_left_or_all_fails() {
        let mut t = Tidy::default();
        assert_eq!(choice(&t), (vec![], 0));
        t.record(&report(PickOutcome::Success, 3, 0.5));
        assert_eq!(choice(&t), (vec![], 1), "its spot is taken");
        let Next::Pick(_, taken) = t.next() else {
            unreachable!()
        };
        assert_eq!(
            taken[0],
            [0.2, -0.5, 0.6, 0.03],
            "at the spot, the cylinder's radius"
        );
        t.record(&report(PickOutcome::GraspMissed, 5, 0.6));
        assert_eq!(choice(&t), (vec![5], 1));
        t.record(&report(PickOutcome::Relayed, 6, 0.7));
        assert_eq!(choice(&t), (vec![5], 1), "a relay: the object is taken on next");
        t.record(&report(PickOutcome::Relayed, 6, 0.5));
        assert_eq!(choice(&t), (vec![5, 6], 1), "relayed twice: a failure");
        t.record(&report(PickOutcome::NoPlaceFound, 7, 0.4));
        assert_eq!(
            t.next(),
            Next::Done(Stop::FailureLimit),
            "three failures in a row"
        );
        let mut t = Tidy::default();
        t.record(&report(PickOutcome::Collision, 1, 0.5));
        t.record(&report(PickOutcome::Success, 2, 0.5));
        t.record(&report(PickOutcome::ObjectNotFound, 0, 0.5));
        assert_eq!(t.next(), Next::Done(Stop::NothingLeft));
        let mut t = Tidy::default();
        for k in 0..MAX_PICKS {
            t.record(&report(PickOutcome::Success, k as u32, 0.5));
        }
        assert_eq!(t.next(), Next::Done(Stop::PickLimit));
    }

    /// What the picks knocked over, less what ended in the bin anyway; the ground truth's
    /// objects inside the kitchen table's bin.
    #[test]
    fn knocked_over_and_in_the_bin_from_the_ground_truth() {
        let mut a = report(PickOutcome::Success, 1, 0.5);
        a.tipped_objects = vec![4, 2];
        let mut b = report(PickOutcome::GraspMissed, 2, 0.5);
        b.tipped_objects = vec![4, 7];
        assert_eq!(knocked_over(&[a, b], &[2]), vec![4, 7]);
        let repo = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
        let scene = homearm_scene::Scene::load(&repo.join("config/scenes/kitchen_table.toml")).unwrap();
        let bin = scene.bins().remove(0);
        let mut g = GroundTruth::boxed_zeroed();
        g.n_objects = 3;
        g.ids[..3].copy_from_slice(&[1, 2, 3]);
        g.positions[0] = [0.18, -0.55, 0.1];
        g.positions[1] = [0.5, 0.0, 0.8];
        g.positions[2] = [0.2, -0.5, 0.3];
        assert_eq!(in_bin(&g, &bin), vec![1, 3]);
    }
}
