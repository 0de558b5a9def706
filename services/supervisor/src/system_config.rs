//! `config/system.toml`: the processes of the system, their arguments, counts, restart policies.

use std::path::{Path, PathBuf};

use homearm_runtime::IpcConfig;
use serde::Deserialize;

use crate::InputError;

/// When the supervisor restarts a process that ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RestartPolicy {
    /// Whatever the exit status.
    Always,
    /// Only after a non-zero exit or a signal.
    OnFailure,
    /// Never.
    Never,
}

/// The `[supervisor]` section.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SupervisorSettings {
    /// How often children are checked for exit, ms. Default 10 (death is seen within this).
    #[serde(default = "default_poll_ms")]
    pub poll_ms: u64,
    /// A running child silent for this long is considered hung, killed and restarted, ms. Default 3000.
    #[serde(default = "default_heartbeat_timeout_ms")]
    pub heartbeat_timeout_ms: u64,
    /// After SIGTERM, how long a child may take to exit before SIGKILL, ms. Default 2000.
    #[serde(default = "default_stop_timeout_ms")]
    pub stop_timeout_ms: u64,
    /// SCHED_FIFO priority of the supervisor's loop, so it wakes ahead of the system's ordinary
    /// work and a pool race's losers die promptly; below the sim loop's 50. 0: ordinary
    /// scheduling. Without the privilege to raise it, the supervisor says so and runs ordinary.
    /// The children start with ordinary scheduling either way. Default 10.
    #[serde(default = "default_realtime_priority")]
    pub realtime_priority: i32,
    /// Folder for the pid file, the state file and the children's logs; relative to the config
    /// folder. Default: `/tmp/homearm-<prefix>`.
    #[serde(default)]
    pub state_dir: Option<PathBuf>,
    /// The configuration folder the services get (`HOMEARM_CONFIG`); relative to the system
    /// file's folder. Default: the system file's folder.
    #[serde(default)]
    pub config_dir: Option<PathBuf>,
}

fn default_poll_ms() -> u64 {
    10
}
fn default_heartbeat_timeout_ms() -> u64 {
    3000
}
fn default_stop_timeout_ms() -> u64 {
    2000
}
fn default_realtime_priority() -> i32 {
    10
}

impl Default for SupervisorSettings {
    fn default() -> Self {
        Self {
            poll_ms: default_poll_ms(),
            heartbeat_timeout_ms: default_heartbeat_timeout_ms(),
            stop_timeout_ms: default_stop_timeout_ms(),
            realtime_priority: default_realtime_priority(),
            state_dir: None,
            config_dir: None,
        }
    }
}

/// One `[[process]]` entry.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProcessSpec {
    /// Name in `status` (instances get `-0`, `-1`, ... or `-SEED` appended).
    pub name: String,
    /// Executable: a bare name is looked up next to `homearm`, then on `PATH`.
    pub binary: String,
    /// Arguments for every instance.
    #[serde(default)]
    pub args: Vec<String>,
    /// How many instances. Default 1. Exclusive with `seeds`.
    #[serde(default)]
    pub count: Option<u32>,
    /// One instance per seed, each given `--seed SEED` (the planner pool).
    #[serde(default)]
    pub seeds: Vec<String>,
    /// Default `always`.
    #[serde(default = "default_restart")]
    pub restart: RestartPolicy,
    /// The rate the process runs its main loop at, Hz, passed as `--rate-hz` when given.
    #[serde(default)]
    pub rate_hz: Option<f64>,
}

fn default_restart() -> RestartPolicy {
    RestartPolicy::Always
}

/// The whole file.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SystemConfig {
    pub ipc: IpcConfig,
    #[serde(default)]
    pub supervisor: SupervisorSettings,
    #[serde(default, rename = "process")]
    pub processes: Vec<ProcessSpec>,
}

/// One process instance to run.
#[derive(Debug, Clone, PartialEq)]
pub struct Instance {
    pub name: String,
    pub binary: PathBuf,
    pub args: Vec<String>,
    pub restart: RestartPolicy,
    /// Index among the instances of its `[[process]]` (the seed index for the pool).
    pub index: u32,
}

/// A loaded, validated system configuration.
#[derive(Debug, Clone)]
pub struct System {
    pub path: PathBuf,
    pub config: SystemConfig,
    pub instances: Vec<Instance>,
    pub state_dir: PathBuf,
    /// The services' configuration folder.
    pub config_dir: PathBuf,
}

/// Finds an executable: a path as given, or a bare name next to the running binary, then on PATH.
pub fn resolve_binary(name: &str) -> Result<PathBuf, Vec<PathBuf>> {
    let p = Path::new(name);
    let mut tried = Vec::new();
    if p.components().count() > 1 || p.is_absolute() {
        if p.is_file() {
            return Ok(p.to_path_buf());
        }
        tried.push(p.to_path_buf());
        return Err(tried);
    }
    if let Ok(exe) = std::env::current_exe()
        && let Some(dir) = exe.parent()
    {
        let c = dir.join(name);
        if c.is_file() {
            return Ok(c);
        }
        tried.push(c);
    }
    if let Some(path) = std::env::var_os("PATH") {
        for d in std::env::split_paths(&path) {
            let c = d.join(name);
            if c.is_file() {
                return Ok(c);
            }
        }
        tried.push(PathBuf::from(format!("$PATH/{name}")));
    }
    Err(tried)
}

impl System {
    /// Reads and validates a system file; every error names the file and the field.
    pub fn load(path: &Path) -> Result<Self, InputError> {
        let fail = |field: &str, msg: String| InputError(format!("{}: {field}: {msg}", path.display()));
        let text = std::fs::read_to_string(path).map_err(|e| fail("file", format!("cannot read: {e}")))?;
        let config: SystemConfig =
            toml::from_str(&text).map_err(|e| fail("toml", e.to_string().trim_end().replace('\n', " ")))?;
        config.ipc.validate().map_err(|e| fail("ipc", e.to_string()))?;
        let s = &config.supervisor;
        if s.poll_ms == 0 || s.poll_ms > 1000 {
            return Err(fail(
                "supervisor.poll_ms",
                format!("{} is not accepted: 1..=1000", s.poll_ms),
            ));
        }
        if !(0..homearm_runtime::SIM_LOOP_PRIORITY).contains(&s.realtime_priority) {
            return Err(fail(
                "supervisor.realtime_priority",
                format!(
                    "{} is not accepted: 0 (ordinary scheduling) to {} (below the sim loop's {})",
                    s.realtime_priority,
                    homearm_runtime::SIM_LOOP_PRIORITY - 1,
                    homearm_runtime::SIM_LOOP_PRIORITY
                ),
            ));
        }
        if s.heartbeat_timeout_ms < 100 {
            return Err(fail(
                "supervisor.heartbeat_timeout_ms",
                format!("{} is not accepted: at least 100", s.heartbeat_timeout_ms),
            ));
        }
        let mut instances = Vec::new();
        let mut names = std::collections::BTreeSet::new();
        for (i, p) in config.processes.iter().enumerate() {
            let field = |f: &str| format!("process[{i}] ('{}').{f}", p.name);
            if p.name.is_empty()
                || !p
                    .name
                    .bytes()
                    .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-')
            {
                return Err(fail(
                    &field("name"),
                    "must be ASCII letters, digits, '_' or '-'".into(),
                ));
            }
            let binary = resolve_binary(&p.binary).map_err(|tried| {
                fail(
                    &field("binary"),
                    format!(
                        "'{}' not found (tried {}); build it with `cargo build --release` or give a path",
                        p.binary,
                        tried
                            .iter()
                            .map(|t| t.display().to_string())
                            .collect::<Vec<_>>()
                            .join(", ")
                    ),
                )
            })?;
            if p.count.is_some() && !p.seeds.is_empty() {
                return Err(fail(
                    &field("count"),
                    "give either count or seeds, not both".into(),
                ));
            }
            let mut args = p.args.clone();
            if let Some(r) = p.rate_hz {
                if !(r.is_finite() && r > 0.0) {
                    return Err(fail(
                        &field("rate_hz"),
                        format!("{r} is not accepted: a positive number"),
                    ));
                }
                args.extend(["--rate-hz".to_string(), r.to_string()]);
            }
            let mut push = |name: String, args: Vec<String>, index: u32| -> Result<(), InputError> {
                if !names.insert(name.clone()) {
                    return Err(fail(
                        &field("name"),
                        format!("instance name '{name}' is used twice"),
                    ));
                }
                instances.push(Instance {
                    name,
                    binary: binary.clone(),
                    args,
                    restart: p.restart,
                    index,
                });
                Ok(())
            };
            if !p.seeds.is_empty() {
                for (k, seed) in p.seeds.iter().enumerate() {
                    let mut a = args.clone();
                    a.extend(["--seed".to_string(), seed.clone()]);
                    push(format!("{}-{seed}", p.name), a, k as u32)?;
                }
            } else {
                let count = p.count.unwrap_or(1);
                if count == 0 || count > 32 {
                    return Err(fail(&field("count"), format!("{count} is not accepted: 1..=32")));
                }
                for k in 0..count {
                    let name = if count == 1 {
                        p.name.clone()
                    } else {
                        format!("{}-{k}", p.name)
                    };
                    push(name, args.clone(), k)?;
                }
            }
        }
        let dir = path.parent().unwrap_or(Path::new("."));
        let state_dir = match &s.state_dir {
            Some(d) => dir.join(d),
            None => std::env::temp_dir().join(format!("homearm-{}", config.ipc.prefix)),
        };
        let config_dir = match &s.config_dir {
            Some(d) => dir.join(d),
            None => dir.to_path_buf(),
        };
        Ok(Self {
            path: path.to_path_buf(),
            config,
            instances,
            state_dir,
            config_dir,
        })
    }
}

impl System {
    /// This system with every process's `--scene` argument replaced by `scene` (an absolute
    /// path), written beside the state (`<state_dir>/scene-system.toml`) and loaded from there;
    /// the state and configuration folders stay the same, so it is the same system to `up`,
    /// `down` and `status`, and its services read the same configuration.
    pub fn with_scene(&self, scene: &Path) -> Result<System, InputError> {
        let fail = |m: String| InputError(format!("{}: {m}", self.path.display()));
        let scene = std::fs::canonicalize(scene)
            .map_err(|e| InputError(format!("--scene {}: {e}", scene.display())))?;
        let text = std::fs::read_to_string(&self.path).map_err(|e| fail(format!("cannot read: {e}")))?;
        let mut doc: toml::Table = toml::from_str(&text).map_err(|e| fail(e.to_string()))?;
        if let Some(toml::Value::Array(procs)) = doc.get_mut("process") {
            for p in procs.iter_mut() {
                if let Some(toml::Value::Array(args)) = p.get_mut("args")
                    && let Some(k) = args.iter().position(|a| a.as_str() == Some("--scene"))
                    && k + 1 < args.len()
                {
                    args[k + 1] = toml::Value::String(scene.display().to_string());
                }
            }
        }
        let sup = doc
            .entry("supervisor")
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        if let toml::Value::Table(t) = sup {
            let abs = |p: &Path| std::fs::canonicalize(p).unwrap_or_else(|_| p.to_path_buf());
            t.insert(
                "state_dir".into(),
                toml::Value::String(abs(&self.state_dir).display().to_string()),
            );
            t.insert(
                "config_dir".into(),
                toml::Value::String(abs(&self.config_dir).display().to_string()),
            );
        }
        std::fs::create_dir_all(&self.state_dir)
            .map_err(|e| fail(format!("{}: {e}", self.state_dir.display())))?;
        let out = self.state_dir.join("scene-system.toml");
        crate::supervise::write_atomic(
            &out,
            toml::to_string(&doc).map_err(|e| fail(e.to_string()))?.as_bytes(),
        )
        .map_err(|e| fail(format!("{}: {e}", out.display())))?;
        System::load(&out)
    }
}

/// `cargo run --release --bin homearm -- pick` on a fresh checkout builds only the `homearm`
/// binary; the services it starts are other packages' binaries. When some binary of the system
/// file is missing next to `homearm` and `homearm` runs from a cargo target folder of a
/// workspace, this builds the workspace's binaries once (`cargo build --bins`, same profile),
/// its output on stderr so that stdout stays JSON-only.
pub fn build_missing_binaries(system_file: &Path) -> Result<(), InputError> {
    let Ok(text) = std::fs::read_to_string(system_file) else {
        return Ok(());
    };
    let Ok(doc) = toml::from_str::<toml::Table>(&text) else {
        return Ok(());
    };
    let Some(dir) = std::env::current_exe()
        .ok()
        .and_then(|e| e.parent().map(Path::to_path_buf))
    else {
        return Ok(());
    };
    let missing = doc
        .get("process")
        .and_then(|p| p.as_array())
        .into_iter()
        .flatten()
        .filter_map(|p| p.get("binary").and_then(|b| b.as_str()))
        .any(|b| Path::new(b).components().count() == 1 && !dir.join(b).is_file());
    let profile = dir.file_name().and_then(|n| n.to_str()).unwrap_or("");
    let target = dir.parent();
    let root = target.and_then(Path::parent);
    let in_cargo_target = matches!(profile, "release" | "debug")
        && target.and_then(|t| t.file_name()).is_some_and(|n| n == "target")
        && root.is_some_and(|r| r.join("Cargo.toml").is_file());
    if !missing || !in_cargo_target {
        return Ok(());
    }
    let root = root.expect("checked");
    eprintln!("homearm: building the service binaries once (cargo build --bins)...");
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    let mut cmd = std::process::Command::new(cargo);
    cmd.current_dir(root).args(["build", "--workspace", "--bins"]);
    if profile == "release" {
        cmd.arg("--release");
    }
    let status = cmd
        .stdout(std::process::Stdio::from(std::io::stderr()))
        .status()
        .map_err(|e| InputError(format!("cannot run cargo to build the services: {e}")))?;
    if !status.success() {
        return Err(InputError(format!(
            "building the services failed ({status}); run `cargo build --release` in {}",
            root.display()
        )));
    }
    Ok(())
}
