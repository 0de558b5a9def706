//! `config/system.toml`: the processes of the system, their arguments, counts, restart policies,
//! and the supervisor's settings.

use std::path::{Path, PathBuf};

use homearm_runtime::IpcConfig;
use serde::Deserialize;

/// A system file that failed to load or validate: the file, the field, what was wrong and what
/// is accepted.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{file}: {field}: {message}")]
pub struct SystemError {
    pub file: String,
    pub field: String,
    pub message: String,
}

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
    /// Keep a warm spare of every service: a second process, loaded and waiting, that takes over
    /// the moment the running one dies (a restart then costs the node, the ports and the first
    /// heartbeat, not a process start and a model load). Default true.
    #[serde(default = "default_warm_spares")]
    pub warm_spares: bool,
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
fn default_warm_spares() -> bool {
    true
}

impl Default for SupervisorSettings {
    fn default() -> Self {
        Self {
            poll_ms: default_poll_ms(),
            heartbeat_timeout_ms: default_heartbeat_timeout_ms(),
            stop_timeout_ms: default_stop_timeout_ms(),
            realtime_priority: default_realtime_priority(),
            warm_spares: default_warm_spares(),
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
    pub fn load(path: &Path) -> Result<Self, SystemError> {
        let fail = |field: &str, message: String| SystemError {
            file: path.display().to_string(),
            field: field.to_string(),
            message,
        };
        let text = homearm_settings::read(path).map_err(|e| fail("file", e.message))?;
        let config: SystemConfig =
            toml::from_str(&text).map_err(|e| fail("toml", e.to_string().trim_end().replace('\n', " ")))?;
        config.ipc.validate().map_err(|e| fail("ipc", e.to_string()))?;
        config.supervisor.validate().map_err(|(f, m)| fail(f, m))?;
        let mut instances = Vec::new();
        for (i, p) in config.processes.iter().enumerate() {
            let field = |f: &str| format!("process[{i}] ('{}').{f}", p.name);
            let more = p.instances().map_err(|(f, m)| fail(&field(f), m))?;
            for inst in more {
                if instances.iter().any(|o: &Instance| o.name == inst.name) {
                    return Err(fail(
                        &field("name"),
                        format!("instance name '{}' is used twice", inst.name),
                    ));
                }
                instances.push(inst);
            }
        }
        let dir = path.parent().unwrap_or(Path::new("."));
        let s = &config.supervisor;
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
    /// Whether the supervisor keeps a warm spare of `inst`: when the system keeps spares and it
    /// is restarted at all.
    pub fn keeps_spare(&self, inst: &Instance) -> bool {
        self.config.supervisor.warm_spares && inst.restart != RestartPolicy::Never
    }
}

impl SupervisorSettings {
    /// The settings' ranges; an error is the field and the message.
    fn validate(&self) -> Result<(), (&'static str, String)> {
        if self.poll_ms == 0 || self.poll_ms > 1000 {
            return Err((
                "supervisor.poll_ms",
                format!("{} is not accepted: 1..=1000", self.poll_ms),
            ));
        }
        if !(0..homearm_runtime::SIM_LOOP_PRIORITY).contains(&self.realtime_priority) {
            return Err((
                "supervisor.realtime_priority",
                format!(
                    "{} is not accepted: 0 (ordinary scheduling) to {} (below the sim loop's {})",
                    self.realtime_priority,
                    homearm_runtime::SIM_LOOP_PRIORITY - 1,
                    homearm_runtime::SIM_LOOP_PRIORITY
                ),
            ));
        }
        if self.heartbeat_timeout_ms < 100 {
            return Err((
                "supervisor.heartbeat_timeout_ms",
                format!("{} is not accepted: at least 100", self.heartbeat_timeout_ms),
            ));
        }
        Ok(())
    }
}

impl ProcessSpec {
    /// The instances of this entry; an error is the field (within the entry) and the message.
    fn instances(&self) -> Result<Vec<Instance>, (&'static str, String)> {
        if self.name.is_empty()
            || !self
                .name
                .bytes()
                .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-')
        {
            return Err(("name", "must be ASCII letters, digits, '_' or '-'".into()));
        }
        let binary = resolve_binary(&self.binary).map_err(|tried| {
            let tried: Vec<String> = tried.iter().map(|t| t.display().to_string()).collect();
            (
                "binary",
                format!(
                    "'{}' not found (tried {}); build it with `cargo build --release` or give a path",
                    self.binary,
                    tried.join(", ")
                ),
            )
        })?;
        if self.count.is_some() && !self.seeds.is_empty() {
            return Err(("count", "give either count or seeds, not both".into()));
        }
        let mut args = self.args.clone();
        if let Some(r) = self.rate_hz {
            if !(r.is_finite() && r > 0.0) {
                return Err(("rate_hz", format!("{r} is not accepted: a positive number")));
            }
            args.extend(["--rate-hz".to_string(), r.to_string()]);
        }
        let instance = |name: String, args: Vec<String>, index: usize| Instance {
            name,
            binary: binary.clone(),
            args,
            restart: self.restart,
            index: index as u32,
        };
        if !self.seeds.is_empty() {
            return Ok(self
                .seeds
                .iter()
                .enumerate()
                .map(|(k, seed)| {
                    let mut a = args.clone();
                    a.extend(["--seed".to_string(), seed.clone()]);
                    instance(format!("{}-{seed}", self.name), a, k)
                })
                .collect());
        }
        let count = self.count.unwrap_or(1);
        if count == 0 || count > 32 {
            return Err(("count", format!("{count} is not accepted: 1..=32")));
        }
        Ok((0..count as usize)
            .map(|k| {
                let name = if count == 1 {
                    self.name.clone()
                } else {
                    format!("{}-{k}", self.name)
                };
                instance(name, args.clone(), k)
            })
            .collect())
    }
}
