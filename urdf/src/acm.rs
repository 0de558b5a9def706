//! The allowed-collision matrix: link pairs whose contact self-collision checking ignores.

use std::path::Path;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::Pose;
use crate::error::ModelError;
use crate::geometry::to_parry_pose;
use crate::model::RobotModel;

/// Why a pair of links is allowed to touch.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AllowedReason {
    /// Same rigid body (joined by fixed joints) or joined by one moving joint.
    Adjacent,
    /// Never in contact over all random samples.
    Never,
    /// In contact in every random sample (overlapping by design, e.g. a finger in its palm).
    Always,
    /// Declared by the robot's SRDF (`disable_collisions`).
    Declared,
    /// An object held in a hand, and a link of the hand holding it.
    Holding,
}

/// Options of [`AllowedCollisionMatrix::compute`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AcmOptions {
    /// Random configurations sampled within the joint limits. Default: 20000.
    pub samples: usize,
    /// Seed of the sampler, so the matrix is reproducible. Default: 7.
    pub seed: u64,
}

impl Default for AcmOptions {
    fn default() -> Self {
        Self {
            samples: 20_000,
            seed: 7,
        }
    }
}

/// A pair of link names whose contact is allowed, and why.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct AllowedPair {
    pub a: String,
    pub b: String,
    pub reason: AllowedReason,
}

/// Which link pairs self-collision checking skips.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AllowedCollisionMatrix {
    /// Fingerprint of the model and options the matrix was computed for.
    pub fingerprint: u64,
    pub links: Vec<String>,
    pub pairs: Vec<AllowedPair>,
    #[serde(skip)]
    allowed: Vec<bool>,
}

/// FNV-1a's offset basis: the `h` to start a hash from.
pub const FNV_OFFSET: u64 = 0xcbf2_9ce4_8422_2325;

/// FNV-1a: a stable hash for cache keys (std's hasher is not stable across releases).
pub fn fnv1a(bytes: &[u8], mut h: u64) -> u64 {
    for b in bytes {
        h ^= *b as u64;
        h = h.wrapping_mul(0x100_0000_01b3);
    }
    h
}

/// A fingerprint of everything the matrix depends on: the model's structure and geometry.
pub fn model_fingerprint(model: &RobotModel, options: &AcmOptions) -> u64 {
    let mut text = format!("{}|{}|{}|", model.name, options.samples, options.seed);
    for l in &model.links {
        text.push_str(&format!(
            "{}:{:?};",
            l.name,
            l.collision
                .iter()
                .map(|c| format!("{:?}{:?}", c.link_from_shape, c.geometry_key()))
                .collect::<Vec<_>>()
        ));
    }
    for j in &model.joints {
        text.push_str(&format!(
            "{}:{:?}{:?}{:?}{:?};",
            j.name, j.parent_from_joint, j.axis, j.limits, j.mimic
        ));
    }
    fnv1a(text.as_bytes(), FNV_OFFSET)
}

/// The rigid body each link belongs to: links joined by fixed joints share the body of the
/// topmost one.
fn rigid_bodies(model: &RobotModel) -> Vec<usize> {
    let mut body: Vec<usize> = (0..model.links.len()).collect();
    for j in &model.joints {
        if !j.is_movable() {
            body[j.child] = body[j.parent];
        }
    }
    body
}

impl AllowedCollisionMatrix {
    /// Samples `options.samples` configurations and allows adjacent, never- and always-colliding pairs.
    pub fn compute(model: &RobotModel, options: &AcmOptions) -> Self {
        let n = model.links.len();
        let body = rigid_bodies(model);
        let mut reason: Vec<Option<AllowedReason>> = vec![None; n * n];
        // Adjacent: same body, or bodies joined by one moving joint.
        for a in 0..n {
            for b in 0..n {
                if a != b && body[a] == body[b] {
                    reason[a * n + b] = Some(AllowedReason::Adjacent);
                }
            }
        }
        for j in model.joints.iter().filter(|j| j.is_movable()) {
            let (pa, cb) = (body[j.parent], body[j.child]);
            for a in 0..n {
                for b in 0..n {
                    if (body[a] == pa && body[b] == cb) || (body[a] == cb && body[b] == pa) {
                        reason[a * n + b] = Some(AllowedReason::Adjacent);
                    }
                }
            }
        }
        let with_geometry: Vec<usize> = (0..n).filter(|&i| !model.links[i].collision.is_empty()).collect();
        let mut candidates = Vec::new();
        for (ia, &a) in with_geometry.iter().enumerate() {
            for &b in &with_geometry[ia + 1..] {
                if reason[a * n + b].is_none() {
                    candidates.push((a, b));
                }
            }
        }
        let mut hits = vec![0usize; candidates.len()];
        let mut rng = ChaCha8Rng::seed_from_u64(options.seed);
        let limits = model.variable_limits();
        let mut q = vec![0.0; model.dof()];
        let mut poses = vec![Pose::identity(); n];
        for _ in 0..options.samples {
            for (v, l) in q.iter_mut().zip(&limits) {
                *v = l.sample(&mut rng);
            }
            model.forward_kinematics(&q, &mut poses);
            for (k, &(a, b)) in candidates.iter().enumerate() {
                if links_touch(model, &poses, a, b) {
                    hits[k] += 1;
                }
            }
        }
        for (k, &(a, b)) in candidates.iter().enumerate() {
            let r = if hits[k] == 0 {
                Some(AllowedReason::Never)
            } else if hits[k] == options.samples {
                Some(AllowedReason::Always)
            } else {
                None
            };
            reason[a * n + b] = r;
            reason[b * n + a] = r;
        }
        let mut pairs = Vec::new();
        for a in 0..n {
            for b in a + 1..n {
                if let Some(r) = reason[a * n + b] {
                    pairs.push(AllowedPair {
                        a: model.links[a].name.clone(),
                        b: model.links[b].name.clone(),
                        reason: r,
                    });
                }
            }
        }
        Self {
            fingerprint: model_fingerprint(model, options),
            links: model.links.iter().map(|l| l.name.clone()).collect(),
            allowed: reason.iter().map(Option::is_some).collect(),
            pairs,
        }
    }

    /// Exactly the given pairs (an SRDF's): nothing computed, nothing cached.
    pub fn from_pairs(model: &RobotModel, pairs: Vec<AllowedPair>) -> Self {
        let mut m = Self {
            fingerprint: 0,
            links: model.links.iter().map(|l| l.name.clone()).collect(),
            pairs,
            allowed: Vec::new(),
        };
        m.rebuild_index().expect("pairs name links of the model");
        m
    }

    /// The matrix for `model`, this one's model with links added after its own (a held object:
    /// [`RobotModel::with_fixed_link`]): the same pairs, and `extra` (link indices of `model`)
    /// allowed for [`AllowedReason::Holding`].
    pub fn extended(&self, model: &RobotModel, extra: &[(usize, usize)]) -> Result<Self, ModelError> {
        let n = self.links.len();
        if model.links.len() < n
            || model.links[..n]
                .iter()
                .zip(&self.links)
                .any(|(l, name)| &l.name != name)
        {
            return Err(ModelError::lookup(format!(
                "robot '{}' does not extend the model the allowed-collision matrix is for",
                model.name
            )));
        }
        let name = |i: usize| {
            model
                .links
                .get(i)
                .map(|l| l.name.clone())
                .ok_or_else(|| ModelError::lookup(format!("robot '{}' has no link {i}", model.name)))
        };
        let mut pairs = self.pairs.clone();
        for &(a, b) in extra {
            pairs.push(AllowedPair {
                a: name(a)?,
                b: name(b)?,
                reason: AllowedReason::Holding,
            });
        }
        let mut m = Self {
            fingerprint: self.fingerprint,
            links: model.links.iter().map(|l| l.name.clone()).collect(),
            pairs,
            allowed: Vec::new(),
        };
        m.rebuild_index()?;
        Ok(m)
    }

    fn rebuild_index(&mut self) -> Result<(), ModelError> {
        let n = self.links.len();
        let index: std::collections::HashMap<&str, usize> = self
            .links
            .iter()
            .enumerate()
            .map(|(i, l)| (l.as_str(), i))
            .collect();
        self.allowed = vec![false; n * n];
        for p in &self.pairs {
            let (Some(&a), Some(&b)) = (index.get(p.a.as_str()), index.get(p.b.as_str())) else {
                return Err(ModelError::lookup(format!(
                    "pair ({}, {}) names an unknown link",
                    p.a, p.b
                )));
            };
            self.allowed[a * n + b] = true;
            self.allowed[b * n + a] = true;
        }
        Ok(())
    }

    /// Reads a cached matrix if its fingerprint matches the model, else computes and stores it.
    ///
    /// The cache file is written atomically (temporary file, then rename); an unreadable or stale
    /// cache is recomputed, never trusted.
    pub fn load_or_compute(
        model: &RobotModel,
        options: &AcmOptions,
        cache_dir: &Path,
    ) -> Result<Self, ModelError> {
        let fp = model_fingerprint(model, options);
        let file = cache_dir.join(format!("acm-{}-{fp:016x}.json", sanitize(&model.name)));
        if let Ok(text) = std::fs::read_to_string(&file)
            && let Ok(mut m) = serde_json::from_str::<Self>(&text)
            && m.fingerprint == fp
            && m.links.len() == model.links.len()
            && m.rebuild_index().is_ok()
        {
            return Ok(m);
        }
        let m = Self::compute(model, options);
        let io = |e: std::io::Error| ModelError::Settings {
            path: file.clone(),
            field: "cache".into(),
            message: format!("cannot write the allowed-collision cache: {e}"),
        };
        std::fs::create_dir_all(cache_dir).map_err(io)?;
        // Unique per writer, threads of one process included: each renames its own whole file.
        static WRITES: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
        let n = WRITES.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let tmp = file.with_extension(format!("tmp{}-{n}", std::process::id()));
        std::fs::write(&tmp, serde_json::to_string_pretty(&m).expect("serialisable")).map_err(io)?;
        std::fs::rename(&tmp, &file).map_err(io)?;
        Ok(m)
    }

    /// Whether contact between links `a` and `b` is allowed (always true for `a == b`).
    #[inline]
    pub fn is_allowed(&self, a: usize, b: usize) -> bool {
        a == b || self.allowed[a * self.links.len() + b]
    }
}

fn sanitize(name: &str) -> String {
    name.chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
        .collect()
}

/// Whether any collision shape of link `a` intersects any of link `b` at the given link poses.
pub fn links_touch(model: &RobotModel, poses: &[Pose], a: usize, b: usize) -> bool {
    for sa in &model.links[a].collision {
        let pa = poses[a] * sa.link_from_shape;
        for sb in &model.links[b].collision {
            let pb = poses[b] * sb.link_from_shape;
            let d = (pa.translation.vector - pb.translation.vector).norm();
            if d > sa.bounding_radius + sb.bounding_radius {
                continue;
            }
            let hit = parry3d_f64::query::intersection_test(
                &to_parry_pose(&pa),
                sa.parry.as_ref(),
                &to_parry_pose(&pb),
                sb.parry.as_ref(),
            )
            .map(|r| r.intersecting)
            .unwrap_or(false);
            if hit {
                return true;
            }
        }
    }
    false
}

/// Pairs of links in collision at configuration `q` that the matrix does not allow.
pub fn self_collisions(model: &RobotModel, acm: &AllowedCollisionMatrix, q: &[f64]) -> Vec<(String, String)> {
    let poses = model.link_poses(q);
    let mut out = Vec::new();
    for a in 0..model.links.len() {
        for b in a + 1..model.links.len() {
            if !acm.is_allowed(a, b) && links_touch(model, &poses, a, b) {
                out.push((model.links[a].name.clone(), model.links[b].name.clone()));
            }
        }
    }
    out
}
