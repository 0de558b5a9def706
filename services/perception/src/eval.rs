//! Scoring estimates against ground truth (the sim's scene): each true object is matched to the
//! nearest estimated object within a radius, each estimate used once; what is left over are
//! misses and false positives.

use nalgebra::Vector3;

use crate::Object;
use crate::fit::Shape;

/// A true object: its centre, shape and dimensions as [`Object::dimensions`] gives them.
#[derive(Debug, Clone, PartialEq)]
pub struct Truth {
    pub id: u32,
    pub label: String,
    pub shape: Shape,
    pub position: Vector3<f64>,
    pub dimensions: [f64; 3],
}

/// The true objects of a scene.
pub fn truths_of(scene: &homearm_scene::Scene) -> Vec<Truth> {
    scene
        .objects
        .iter()
        .map(|o| Truth {
            id: o.id,
            label: o.label.clone(),
            shape: match o.kind {
                homearm_scene::ObjectKind::Cylinder => Shape::Cylinder,
                homearm_scene::ObjectKind::Box => Shape::Box,
            },
            position: o.base_from_object.translation.vector,
            dimensions: o.dimensions,
        })
        .collect()
}

/// A matched pair's errors.
#[derive(Debug, Clone, PartialEq)]
pub struct Match {
    pub truth_id: u32,
    pub estimate_id: u32,
    pub center_err_m: f64,
    /// Cylinders estimated as cylinders only.
    pub radius_err_m: Option<f64>,
    pub height_err_m: f64,
    pub shape_ok: bool,
    /// The estimate's label equals the true label.
    pub label_ok: bool,
}

/// The score of one frame.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Score {
    pub matches: Vec<Match>,
    /// True objects without an estimate.
    pub missed: Vec<u32>,
    /// Estimates of nothing true.
    pub false_positives: usize,
}

/// Matches estimates to truths whose centres are within `radius_m` of each other in the base
/// xy plane (objects stand on the table; a cut object's height, and so its centre's z, is a lower
/// bound), nearest pairs first.
pub fn score(truths: &[Truth], estimates: &[Object], radius_m: f64) -> Score {
    let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
    for (i, t) in truths.iter().enumerate() {
        for (j, e) in estimates.iter().enumerate() {
            let d = (t.position - e.position).xy().norm();
            if d <= radius_m {
                pairs.push((d, i, j));
            }
        }
    }
    pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
    let (mut t_used, mut e_used) = (vec![false; truths.len()], vec![false; estimates.len()]);
    let mut out = Score::default();
    for (_, i, j) in pairs {
        if t_used[i] || e_used[j] {
            continue;
        }
        t_used[i] = true;
        e_used[j] = true;
        let (t, e) = (&truths[i], &estimates[j]);
        let height = |s: Shape, dims: &[f64; 3]| match s {
            Shape::Cylinder => dims[1],
            Shape::Box => dims[2],
        };
        out.matches.push(Match {
            truth_id: t.id,
            estimate_id: e.id,
            center_err_m: (t.position - e.position).norm(),
            radius_err_m: (t.shape == Shape::Cylinder && e.shape == Shape::Cylinder)
                .then(|| (t.dimensions[0] - e.dimensions[0]).abs()),
            height_err_m: (height(t.shape, &t.dimensions) - height(e.shape, &e.dimensions)).abs(),
            shape_ok: t.shape == e.shape,
            label_ok: e.label.as_ref().is_some_and(|l| l.0 == t.label),
        });
    }
    out.missed = truths
        .iter()
        .zip(&t_used)
        .filter(|(_, u)| !**u)
        .map(|(t, _)| t.id)
        .collect();
    out.false_positives = e_used.iter().filter(|u| !**u).count();
    out
}
