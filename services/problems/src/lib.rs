//! Problem files: families of planning problems for any arm, as the field benchmarks planners on
//! them (a start configuration, a goal configuration or tool pose, a list of primitive
//! obstacles in the robot's base frame), read and checked; and reproducible generated families.
//!
//! ```json
//! {"shelf": [{"index": 1, "start": [0.0, ...], "goal": [0.1, ...],
//!             "obstacles": [{"id": "board", "kind": "box", "position": [0.6, 0, 0.4],
//!                            "quat_xyzw": [0, 0, 0, 1], "dims": [0.3, 0.8, 0.02]}]}]}
//! ```
//! Box dims are full extents `[x, y, z]`; cylinder dims `[length, radius]` along its local z;
//! sphere dims `[radius]`. A goal may instead be `"goal_pose": {"link", "position", "quat_xyzw"}`.

pub mod generate;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use homearm_collision::CollisionWorld;
use homearm_urdf::{Chain, RobotModel};
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

/// Why a problem file cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ProblemError {
    /// The file could not be read (missing, not a regular file, too large, not UTF-8).
    #[error(transparent)]
    Input(#[from] homearm_settings::InputFileError),
    /// Not JSON, or not an object of families.
    #[error(
        "{path}: not a problem file: {message}; accepted: {{\"FAMILY\": [{{\"index\", \"start\", \"goal\" | \"goal_pose\", \"obstacles\"}}]}}"
    )]
    Parse { path: PathBuf, message: String },
    /// One field of one problem.
    #[error("{path}: family '{family}' index {index}: {field}: {message}")]
    Field {
        path: PathBuf,
        family: String,
        index: i64,
        field: String,
        message: String,
    },
    /// One field of an obstacle list file (`homearm plan --obstacles`).
    #[error("{path}: {field}: {message}")]
    List {
        path: PathBuf,
        field: String,
        message: String,
    },
    /// A family or problem asked for that the file does not have.
    #[error("{path}: {message}")]
    Missing { path: PathBuf, message: String },
}

/// A primitive obstacle's shape.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Kind {
    Box,
    Cylinder,
    Sphere,
}

impl Kind {
    fn parse(s: &str) -> Option<Self> {
        match s {
            "box" => Some(Self::Box),
            "cylinder" => Some(Self::Cylinder),
            "sphere" => Some(Self::Sphere),
            _ => None,
        }
    }

    /// How many dims the kind takes, and what they are.
    fn dims(self) -> (usize, &'static str) {
        match self {
            Self::Box => (3, "[x, y, z] full extents"),
            Self::Cylinder => (2, "[length, radius]"),
            Self::Sphere => (1, "[radius]"),
        }
    }
}

/// One obstacle, in the robot's base frame (metres).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Obstacle {
    pub id: String,
    pub kind: Kind,
    pub position: [f64; 3],
    /// Unit quaternion (normalised on reading).
    pub quat_xyzw: [f64; 4],
    pub dims: Vec<f64>,
}

impl Obstacle {
    /// The obstacle's pose in the base frame.
    pub fn pose(&self) -> Isometry3<f64> {
        pose_of(&self.position, &self.quat_xyzw)
    }
}

/// A pose from a position and an `[x, y, z, w]` unit quaternion.
pub fn pose_of(position: &[f64; 3], q: &[f64; 4]) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(position[0], position[1], position[2]),
        UnitQuaternion::new_normalize(Quaternion::new(q[3], q[0], q[1], q[2])),
    )
}

/// A goal tool pose: where `link` must be, in the base frame.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GoalPose {
    pub link: String,
    pub position: [f64; 3],
    pub quat_xyzw: [f64; 4],
}

/// What a problem asks to reach.
#[derive(Debug, Clone, PartialEq)]
pub enum Goal {
    Joints(Vec<f64>),
    Pose(GoalPose),
}

/// One problem of a family.
#[derive(Debug, Clone, PartialEq)]
pub struct Problem {
    pub index: i64,
    pub start: Vec<f64>,
    pub goal: Goal,
    pub obstacles: Vec<Obstacle>,
}

impl Problem {
    /// The obstacles as the planner's collision world.
    pub fn world(&self) -> CollisionWorld {
        let mut w = CollisionWorld::default();
        for o in &self.obstacles {
            let d = &o.dims;
            match o.kind {
                Kind::Box => w.add_box(o.id.clone(), &o.pose(), Vector3::new(d[0], d[1], d[2]) / 2.0),
                Kind::Cylinder => w.add_cylinder(o.id.clone(), &o.pose(), d[1], d[0]),
                Kind::Sphere => w.add_sphere(o.id.clone(), &Vector3::from(o.position), d[0]),
            }
        }
        w
    }
}

/// A problem file: families by name, each a list of problems.
#[derive(Debug, Clone, PartialEq)]
pub struct ProblemSet {
    pub path: PathBuf,
    pub families: BTreeMap<String, Vec<Problem>>,
}

#[derive(Deserialize)]
struct RawProblem {
    index: i64,
    start: Vec<f64>,
    #[serde(default)]
    goal: Option<Vec<f64>>,
    #[serde(default)]
    goal_pose: Option<RawPose>,
    #[serde(default)]
    obstacles: Vec<RawObstacle>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawPose {
    link: String,
    position: Vec<f64>,
    quat_xyzw: Vec<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawObstacle {
    id: String,
    kind: String,
    position: Vec<f64>,
    #[serde(default)]
    quat_xyzw: Option<Vec<f64>>,
    dims: Vec<f64>,
}

/// Field-level checks of one problem (or of an obstacle list: no family), before any robot is
/// known.
struct Checker<'a> {
    path: &'a Path,
    family: Option<&'a str>,
    index: i64,
}

impl Checker<'_> {
    fn err(&self, field: impl Into<String>, message: impl Into<String>) -> ProblemError {
        let (path, field, message) = (self.path.to_path_buf(), field.into(), message.into());
        match self.family {
            Some(family) => ProblemError::Field {
                path,
                family: family.to_string(),
                index: self.index,
                field,
                message,
            },
            None => ProblemError::List { path, field, message },
        }
    }

    fn finite(&self, field: &str, v: &[f64]) -> Result<(), ProblemError> {
        match v.iter().position(|x| !x.is_finite()) {
            Some(i) => Err(self.err(format!("{field}[{i}]"), "not a finite number")),
            None => Ok(()),
        }
    }

    fn position(&self, field: &str, v: &[f64]) -> Result<[f64; 3], ProblemError> {
        self.finite(field, v)?;
        <[f64; 3]>::try_from(v)
            .map_err(|_| self.err(field, format!("{} values; accepted [x, y, z] in metres", v.len())))
    }

    fn quaternion(&self, field: &str, v: &[f64]) -> Result<[f64; 4], ProblemError> {
        self.finite(field, v)?;
        let q = <[f64; 4]>::try_from(v)
            .map_err(|_| self.err(field, format!("{} values; accepted [x, y, z, w]", v.len())))?;
        let n = q.iter().map(|x| x * x).sum::<f64>().sqrt();
        if (n - 1.0).abs() > 1e-3 {
            return Err(self.err(
                field,
                format!("norm {n:.6}; a unit quaternion is accepted (norm 1 within 1e-3)"),
            ));
        }
        Ok(q.map(|x| x / n))
    }

    fn obstacle(&self, k: usize, o: RawObstacle) -> Result<Obstacle, ProblemError> {
        let f = |name: &str| format!("obstacles[{k}].{name}");
        let kind = Kind::parse(&o.kind)
            .ok_or_else(|| self.err(f("kind"), format!("'{}'; accepted box, cylinder, sphere", o.kind)))?;
        let (n, what) = kind.dims();
        if o.dims.len() != n {
            return Err(self.err(
                f("dims"),
                format!("{} values; a {:?} takes {n}: {what}", o.dims.len(), kind).to_lowercase(),
            ));
        }
        self.finite(&f("dims"), &o.dims)?;
        if let Some(i) = o.dims.iter().position(|&d| d <= 0.0) {
            return Err(self.err(format!("{}[{i}]", f("dims")), "must be positive (metres)"));
        }
        Ok(Obstacle {
            id: o.id,
            kind,
            position: self.position(&f("position"), &o.position)?,
            quat_xyzw: match &o.quat_xyzw {
                Some(q) => self.quaternion(&f("quat_xyzw"), q)?,
                None => [0.0, 0.0, 0.0, 1.0],
            },
            dims: o.dims,
        })
    }

    fn problem(&self, p: RawProblem) -> Result<Problem, ProblemError> {
        self.finite("start", &p.start)?;
        let goal = match (p.goal, p.goal_pose) {
            (Some(q), None) => {
                self.finite("goal", &q)?;
                Goal::Joints(q)
            }
            (None, Some(g)) => Goal::Pose(GoalPose {
                position: self.position("goal_pose.position", &g.position)?,
                quat_xyzw: self.quaternion("goal_pose.quat_xyzw", &g.quat_xyzw)?,
                link: g.link,
            }),
            _ => {
                return Err(self.err(
                    "goal",
                    "give exactly one of \"goal\" (joint values) and \"goal_pose\"",
                ));
            }
        };
        let obstacles = p
            .obstacles
            .into_iter()
            .enumerate()
            .map(|(k, o)| self.obstacle(k, o))
            .collect::<Result<_, _>>()?;
        Ok(Problem {
            index: p.index,
            start: p.start,
            goal,
            obstacles,
        })
    }
}

impl ProblemSet {
    /// Reads and checks a problem file.
    pub fn load(path: &Path) -> Result<Self, ProblemError> {
        let text = homearm_settings::input::read_text(path, homearm_settings::InputKind::Problem)?;
        Self::from_text(&text, path)
    }

    /// A problem set from JSON text; `path` names it in errors.
    pub fn from_text(text: &str, path: &Path) -> Result<Self, ProblemError> {
        let parse = |message: String| ProblemError::Parse {
            path: path.to_path_buf(),
            message,
        };
        let raw: BTreeMap<String, Vec<serde_json::Value>> =
            serde_json::from_str(text).map_err(|e| parse(e.to_string()))?;
        if raw.is_empty() {
            return Err(parse("no families".into()));
        }
        let mut families = BTreeMap::new();
        for (family, list) in raw {
            let mut problems: Vec<Problem> = Vec::new();
            for (k, v) in list.into_iter().enumerate() {
                let index = v
                    .get("index")
                    .and_then(serde_json::Value::as_i64)
                    .unwrap_or(k as i64);
                let c = Checker {
                    path,
                    family: Some(&family),
                    index,
                };
                let p = RawProblem::deserialize(v).map_err(|e| c.err("problem", e.to_string()))?;
                if problems.iter().any(|q| q.index == p.index) {
                    return Err(c.err("index", "used twice in the family"));
                }
                problems.push(c.problem(p)?);
            }
            families.insert(family, problems);
        }
        Ok(Self {
            path: path.to_path_buf(),
            families,
        })
    }

    /// One problem by family and index.
    pub fn get(&self, family: &str, index: i64) -> Result<&Problem, ProblemError> {
        let missing = |message: String| ProblemError::Missing {
            path: self.path.clone(),
            message,
        };
        let list = self.families.get(family).ok_or_else(|| {
            missing(format!(
                "no family '{family}'; families: {}",
                self.families.keys().cloned().collect::<Vec<_>>().join(", ")
            ))
        })?;
        list.iter().find(|p| p.index == index).ok_or_else(|| {
            missing(format!(
                "family '{family}' has no index {index}; it has {} problems",
                list.len()
            ))
        })
    }

    /// Checks every problem against the planned chain of `model`: start and goal lengths and
    /// joint limits, goal pose links.
    pub fn check_for(&self, model: &RobotModel, chain: &Chain) -> Result<(), ProblemError> {
        for (family, list) in &self.families {
            for p in list {
                let c = Checker {
                    path: &self.path,
                    family: Some(family),
                    index: p.index,
                };
                check_q(&c, "start", &p.start, chain)?;
                match &p.goal {
                    Goal::Joints(q) => check_q(&c, "goal", q, chain)?,
                    Goal::Pose(g) => {
                        if model.link_index(&g.link).is_none() {
                            return Err(c.err(
                                "goal_pose.link",
                                format!("no link '{}' in robot '{}'", g.link, model.name),
                            ));
                        }
                    }
                }
            }
        }
        Ok(())
    }

    /// The file's JSON text (problems with joint goals or goal poses as read).
    pub fn to_json(&self) -> String {
        let mut out = serde_json::Map::new();
        for (family, list) in &self.families {
            let problems = list
                .iter()
                .map(|p| {
                    let mut v = serde_json::json!({
                        "index": p.index,
                        "start": p.start,
                        "obstacles": p.obstacles,
                    });
                    match &p.goal {
                        Goal::Joints(q) => v["goal"] = serde_json::json!(q),
                        Goal::Pose(g) => v["goal_pose"] = serde_json::json!(g),
                    }
                    v
                })
                .collect();
            out.insert(family.clone(), serde_json::Value::Array(problems));
        }
        serde_json::to_string_pretty(&out).expect("problem sets serialise")
    }
}

fn check_q(c: &Checker, field: &str, q: &[f64], chain: &Chain) -> Result<(), ProblemError> {
    match configuration_problem(chain, q) {
        None => Ok(()),
        Some((None, why)) => Err(c.err(field, why)),
        Some((Some(i), why)) => Err(c.err(format!("{field}[{i}]"), why)),
    }
}

/// What is wrong with `q` as a configuration of `chain`: its length, or the value (by index)
/// that is not finite or outside its joint's limits.
pub fn configuration_problem(chain: &Chain, q: &[f64]) -> Option<(Option<usize>, String)> {
    if q.len() != chain.dof() {
        return Some((
            None,
            format!(
                "{} values; the planned chain has {} joints ({})",
                q.len(),
                chain.dof(),
                chain.joint_names.join(", ")
            ),
        ));
    }
    for (i, (v, l)) in q.iter().zip(&chain.limits).enumerate() {
        if !v.is_finite() {
            return Some((Some(i), "not a finite number".into()));
        }
        if *v < l.lower - 1e-9 || *v > l.upper + 1e-9 {
            return Some((
                Some(i),
                format!(
                    "{v} rad is outside the limits of joint '{}': accepted {} ..= {}",
                    chain.joint_names[i], l.lower, l.upper
                ),
            ));
        }
    }
    None
}

/// Reads an obstacle list: a JSON array of obstacles as in problem files.
pub fn load_obstacles(path: &Path) -> Result<Vec<Obstacle>, ProblemError> {
    let text = homearm_settings::input::read_text(path, homearm_settings::InputKind::Problem)?;
    obstacles_from_text(&text, path)
}

/// An obstacle list from JSON text; `path` names it in errors.
pub fn obstacles_from_text(text: &str, path: &Path) -> Result<Vec<Obstacle>, ProblemError> {
    let c = Checker {
        path,
        family: None,
        index: 0,
    };
    let raw: Vec<serde_json::Value> = serde_json::from_str(text).map_err(|e| ProblemError::Parse {
        path: path.to_path_buf(),
        message: format!("{e} (an obstacle list is a JSON array of obstacles)"),
    })?;
    raw.into_iter()
        .enumerate()
        .map(|(k, v)| {
            let o =
                RawObstacle::deserialize(v).map_err(|e| c.err(format!("obstacles[{k}]"), e.to_string()))?;
            c.obstacle(k, o)
        })
        .collect()
}

/// A goal pose from `x,y,z,qx,qy,qz,qw` values: the position and the unit quaternion checked
/// (the error names which is wrong).
pub fn goal_pose(link: &str, v: &[f64]) -> Result<GoalPose, String> {
    let c = Checker {
        path: Path::new("--goal-pose"),
        family: None,
        index: 0,
    };
    if v.len() != 7 {
        return Err(format!("{} values; accepted x,y,z,qx,qy,qz,qw", v.len()));
    }
    let strip = |e: ProblemError| e.to_string().trim_start_matches("--goal-pose: ").to_string();
    Ok(GoalPose {
        link: link.to_string(),
        position: c.position("position", &v[..3]).map_err(strip)?,
        quat_xyzw: c.quaternion("quaternion", &v[3..]).map_err(strip)?,
    })
}
