//! BiRRT (RRT-Connect, Kuffner and LaValle 2000) with shortcut smoothing: the paper's baseline.
//!
//! The start tree grows from the start, the goal tree from every valid goal at once; the trees
//! swap roles each iteration. States are valid when inside the joint limits with the validation
//! clearance; edges are checked at `edge_resolution_rad`.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use homearm_collision::checker::Workspace;
use homearm_collision::{Clearances, CollisionChecker};

use crate::settings::BiRrtSettings;
use crate::termination::{Stop, Termination};
use crate::validity::{EndRelief, Required};

/// How a BiRRT run ended.
#[derive(Debug, Clone, PartialEq)]
pub enum BiRrtOutcome {
    /// A path from the start to goal `goal_index`, shortcut.
    Found {
        path: Vec<Vec<f64>>,
        goal_index: usize,
    },
    /// The node budget ran out.
    Exhausted,
    Stopped(Stop),
}

/// The validity checks BiRRT uses.
pub struct Validity<'a> {
    pub checker: &'a CollisionChecker,
    /// From the world and between the robot's own links (ramping near a close start or goal,
    /// see [`EndRelief`]).
    pub margin: Required,
    pub resolution_rad: f64,
    ws: Workspace,
    /// States checked.
    pub checked: usize,
    /// The relief near ends (start, goals) closer than the margins.
    relief: EndRelief,
}

impl<'a> Validity<'a> {
    pub fn new(checker: &'a CollisionChecker, margin: Required, resolution_rad: f64) -> Self {
        Self {
            checker,
            margin,
            resolution_rad,
            ws: checker.workspace(),
            checked: 0,
            relief: EndRelief::new(margin),
        }
    }

    /// The motion's start and goals: where one sits closer than the clearance, states near it
    /// need less (see [`EndRelief`]).
    pub fn set_ends(&mut self, start: &[f64], goals: &[&[f64]]) {
        let cap = self.margin.world_m.max(self.margin.self_m);
        let mut clearances = |q: &[f64]| {
            self.checker.set_configuration(q, &mut self.ws);
            self.checker.clearances(&self.ws, cap)
        };
        let start = (start, clearances(start));
        let goals: Vec<(&[f64], Clearances)> = goals.iter().map(|&g| (g, clearances(g))).collect();
        self.relief = EndRelief::of_motion(self.margin, start, &goals);
    }

    pub fn state(&mut self, q: &[f64]) -> bool {
        self.checked += 1;
        if self
            .checker
            .chain
            .limits
            .iter()
            .zip(q)
            .any(|(l, v)| *v < l.lower || *v > l.upper)
        {
            return false;
        }
        let required = self.relief.required(q);
        self.checker.set_configuration(q, &mut self.ws);
        // Only contacts within the clearance matter: a tiny horizon keeps the broad phase tight.
        self.checker.keeps(&self.ws, required.world_m, required.self_m)
    }

    /// Whether the straight edge from `a` to `b` is valid (the end `a` assumed checked).
    pub fn edge(&mut self, a: &[f64], b: &[f64]) -> bool {
        let d = a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max);
        let m = ((d / self.resolution_rad).ceil() as usize).max(1);
        let mut q = a.to_vec();
        // Coarse-to-fine order finds collisions in the middle early.
        let mut order: Vec<usize> = (1..=m).collect();
        order.sort_by_key(|&j| (j != m, std::cmp::Reverse(j.trailing_zeros())));
        for j in order {
            let f = j as f64 / m as f64;
            for k in 0..q.len() {
                q[k] = a[k] + (b[k] - a[k]) * f;
            }
            if !self.state(&q) {
                return false;
            }
        }
        true
    }
}

struct Tree {
    q: Vec<Vec<f64>>,
    parent: Vec<usize>,
    /// Goal index of the root each node descends from.
    root: Vec<usize>,
}

impl Tree {
    fn nearest(&self, q: &[f64]) -> usize {
        let d = |a: &[f64]| a.iter().zip(q).map(|(x, y)| (x - y).powi(2)).sum::<f64>();
        (0..self.q.len())
            .min_by(|&a, &b| d(&self.q[a]).total_cmp(&d(&self.q[b])))
            .expect("non-empty tree")
    }
    fn add(&mut self, q: Vec<f64>, parent: usize) -> usize {
        self.root.push(self.root[parent]);
        self.q.push(q);
        self.parent.push(parent);
        self.q.len() - 1
    }
    fn path_to_root(&self, mut i: usize) -> Vec<Vec<f64>> {
        let mut p = vec![self.q[i].clone()];
        while self.parent[i] != i {
            i = self.parent[i];
            p.push(self.q[i].clone());
        }
        p
    }
}

enum Extend {
    Reached(usize),
    Advanced(usize),
    Trapped,
}

fn steer(from: &[f64], to: &[f64], range: f64) -> Vec<f64> {
    let d = from
        .iter()
        .zip(to)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max);
    if d <= range {
        return to.to_vec();
    }
    from.iter()
        .zip(to)
        .map(|(a, b)| a + (b - a) * range / d)
        .collect()
}

fn extend(tree: &mut Tree, target: &[f64], range: f64, v: &mut Validity) -> Extend {
    let near = tree.nearest(target);
    let new = steer(&tree.q[near], target, range);
    if !v.edge(&tree.q[near].clone(), &new) {
        return Extend::Trapped;
    }
    let reached = new == target;
    let i = tree.add(new, near);
    if reached {
        Extend::Reached(i)
    } else {
        Extend::Advanced(i)
    }
}

/// Plans from `start` (valid) to any of `goals` (valid ones; at least one).
pub fn plan(
    v: &mut Validity,
    start: &[f64],
    goals: &[(usize, Vec<f64>)],
    s: &BiRrtSettings,
    term: &Termination,
) -> BiRrtOutcome {
    let mut rng = ChaCha8Rng::seed_from_u64(s.seed);
    let mut a = Tree {
        q: vec![start.to_vec()],
        parent: vec![0],
        root: vec![usize::MAX],
    };
    let mut b = Tree {
        q: goals.iter().map(|(_, q)| q.clone()).collect(),
        parent: (0..goals.len()).collect(),
        root: goals.iter().map(|(i, _)| *i).collect(),
    };
    // A goal in straight sight of the start needs no tree.
    for (gi, g) in goals {
        if v.edge(start, g) {
            return BiRrtOutcome::Found {
                path: vec![start.to_vec(), g.clone()],
                goal_index: *gi,
            };
        }
    }
    let limits = v.checker.chain.limits.clone();
    let mut a_is_start = true;
    while a.q.len() + b.q.len() < s.max_nodes {
        if let Some(stop) = term.check() {
            return BiRrtOutcome::Stopped(stop);
        }
        let sample: Vec<f64> = limits
            .iter()
            .map(|l| rng.random_range(l.lower..=l.upper))
            .collect();
        if let Extend::Advanced(i) | Extend::Reached(i) = extend(&mut a, &sample, s.range_rad, v) {
            let target = a.q[i].clone();
            loop {
                match extend(&mut b, &target, s.range_rad, v) {
                    Extend::Advanced(_) => continue,
                    Extend::Trapped => break,
                    Extend::Reached(j) => {
                        let (start_tree, si, goal_tree, gj) = if a_is_start {
                            (&a, i, &b, j)
                        } else {
                            (&b, j, &a, i)
                        };
                        let mut path = start_tree.path_to_root(si);
                        path.reverse();
                        let tail = goal_tree.path_to_root(gj);
                        path.extend(tail.into_iter().skip(1));
                        let goal_index = goal_tree.root[gj];
                        let path = shortcut(v, path, s, &mut rng, term);
                        return BiRrtOutcome::Found { path, goal_index };
                    }
                }
            }
        }
        std::mem::swap(&mut a, &mut b);
        a_is_start = !a_is_start;
    }
    BiRrtOutcome::Exhausted
}

/// Random shortcuts: joins two path states directly where the edge is valid.
fn shortcut(
    v: &mut Validity,
    mut path: Vec<Vec<f64>>,
    s: &BiRrtSettings,
    rng: &mut ChaCha8Rng,
    term: &Termination,
) -> Vec<Vec<f64>> {
    for _ in 0..s.shortcut_iterations {
        if path.len() <= 2 || term.check().is_some() {
            break;
        }
        let i = rng.random_range(0..path.len() - 2);
        let j = rng.random_range(i + 2..path.len());
        if v.edge(&path[i].clone(), &path[j].clone()) {
            path.drain(i + 1..j);
        }
    }
    path
}
