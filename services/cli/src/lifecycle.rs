//! `homearm up / down / status`. `up` runs the supervisor binary (`homearm-supervisor`, next to
//! `homearm`): in the foreground by becoming it, detached as a session of its own.

use std::os::unix::process::CommandExt;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use homearm_supervisor::os::{pid_alive, signal, unix_ms};
use homearm_supervisor::state::{pid_path, read_state, state_path};
use serde::Serialize;

use crate::InputError;
use crate::system::{SUPERVISOR_BINARY, System};

/// How a lifecycle command failed.
#[derive(Debug)]
pub enum LifecycleError {
    /// Bad configuration or arguments (exit code 2).
    Input(InputError),
    /// The system could not be brought to the asked state (exit code 1).
    Failed(String),
}

impl From<InputError> for LifecycleError {
    fn from(e: InputError) -> Self {
        Self::Input(e)
    }
}

/// The pid of the running supervisor of this system, if any.
pub fn running_supervisor(system: &System) -> Option<u32> {
    homearm_supervisor::state::running_supervisor(&system.state_dir)
}

/// Refuses a second supervisor of the system, and folders others could change (the state
/// folder and IPC root, created owner-only when missing).
fn refuse_second(system: &System) -> Result<(), LifecycleError> {
    homearm_supervisor::private::private_folders(system)
        .map_err(|e| LifecycleError::Input(InputError(e.to_string())))?;
    match running_supervisor(system) {
        Some(pid) => Err(LifecycleError::Failed(format!(
            "a supervisor for prefix '{}' already runs (pid {pid}); `homearm down` first",
            system.config.ipc.prefix
        ))),
        None => Ok(()),
    }
}

/// The supervisor's command for `system`.
fn supervisor_command(system: &System) -> Result<Command, LifecycleError> {
    let binary = homearm_supervisor::system::resolve_binary(SUPERVISOR_BINARY).map_err(|tried| {
        LifecycleError::Failed(format!(
            "{SUPERVISOR_BINARY} not found (tried {}); build it with `cargo build --release`",
            tried
                .iter()
                .map(|t| t.display().to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ))
    })?;
    let mut cmd = Command::new(binary);
    cmd.arg("--system").arg(&system.path).stdin(Stdio::null());
    Ok(cmd)
}

/// Becomes the supervisor, in the foreground until Ctrl-C / SIGTERM; returns only on failure.
pub fn up_foreground(system: System) -> Result<(), LifecycleError> {
    refuse_second(&system)?;
    let e = supervisor_command(&system)?.exec();
    Err(LifecycleError::Failed(format!(
        "cannot run {SUPERVISOR_BINARY}: {e}"
    )))
}

/// Starts the supervisor in the background and returns once every service is alive and its warm
/// spare (where it gets one) waits loaded.
pub fn up_detached(system: &System, wait: Duration) -> Result<Status, LifecycleError> {
    refuse_second(system)?;
    let failed = |e: std::io::Error| LifecycleError::Failed(format!("{}: {e}", system.state_dir.display()));
    homearm_supervisor::private::owner_only_umask();
    let log = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(system.state_dir.join("supervisor.log"))
        .map_err(failed)?;
    let mut cmd = supervisor_command(system)?;
    cmd.stdout(log.try_clone().map_err(failed)?).stderr(log);
    // SAFETY: setsid is async-signal-safe; it detaches the supervisor from our terminal.
    unsafe {
        cmd.pre_exec(|| {
            libc::setsid();
            Ok(())
        });
    }
    let child = cmd
        .spawn()
        .map_err(|e| LifecycleError::Failed(format!("cannot start the supervisor: {e}")))?;
    let pid = child.id();
    let t0 = Instant::now();
    let mut alive = false;
    loop {
        if let Some(st) = read_state(&system.state_dir)
            && st.supervisor_pid == pid
        {
            alive = st.services.iter().all(|s| s.alive);
            // Ready as after a while: the spares loaded too, so the first pick or plan does not
            // share the machine with their start.
            if alive && warm(system, &st) {
                return Ok(status(system));
            }
        }
        if !pid_alive(pid) {
            return Err(LifecycleError::Failed(format!(
                "the supervisor exited during start-up; see {}",
                system.state_dir.join("supervisor.log").display()
            )));
        }
        if t0.elapsed() > wait {
            let what = if alive { "had a warm spare" } else { "was alive" };
            return Err(LifecycleError::Failed(format!(
                "not every service {what} after {} ms; see `homearm status` and {}",
                wait.as_millis(),
                system.state_dir.join("logs").display()
            )));
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// Whether every service the supervisor keeps a warm spare for has one loaded and waiting (the
/// system in its steady state), as the state file `st` says.
fn warm(system: &System, st: &homearm_supervisor::state::StateFile) -> bool {
    st.services.iter().all(|s| {
        s.spare_ready
            || !system
                .instances
                .iter()
                .any(|i| i.name == s.name && system.keeps_spare(i))
    })
}

/// What `homearm down` did.
#[derive(Debug, Clone, Serialize)]
pub struct Down {
    pub was_running: bool,
    /// Pids that had to be SIGKILLed.
    pub killed: Vec<u32>,
    /// iceoryx2 files removed.
    pub removed_files: usize,
    /// iceoryx2 files of the system still there afterwards.
    pub residue: Vec<String>,
}

impl std::fmt::Display for Down {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let was = if self.was_running {
            "stopped"
        } else {
            "not running"
        };
        writeln!(f, "{was}; removed {} iceoryx2 files", self.removed_files)
    }
}

/// Stops the system: SIGTERM to the supervisor (which stops its children), SIGKILL to whatever
/// remains after `timeout`, then removes the system's IPC residue.
pub fn down(system: &System, timeout: Duration) -> Result<Down, LifecycleError> {
    let state = read_state(&system.state_dir);
    let sup = running_supervisor(system);
    let mut killed = Vec::new();
    if let Some(pid) = sup {
        signal(pid, libc::SIGTERM);
        let t0 = Instant::now();
        while pid_alive(pid) && t0.elapsed() < timeout {
            std::thread::sleep(Duration::from_millis(5));
        }
        if pid_alive(pid) {
            signal(pid, libc::SIGKILL);
            killed.push(pid);
        }
    }
    // Children of a supervisor that died by SIGKILL get SIGTERM by PDEATHSIG; make sure.
    for p in state.iter().flat_map(|st| {
        st.services
            .iter()
            .flat_map(|s| s.pid.into_iter().chain(s.spare_pid))
    }) {
        if pid_alive(p) {
            signal(p, libc::SIGKILL);
            killed.push(p);
        }
    }
    if !killed.is_empty() {
        std::thread::sleep(Duration::from_millis(50));
    }
    let removed = homearm_supervisor::cleanup::remove_residue(&system.config.ipc);
    let _ = std::fs::remove_file(state_path(&system.state_dir));
    let _ = std::fs::remove_file(pid_path(&system.state_dir));
    let left = homearm_supervisor::cleanup::residue(&system.config.ipc);
    Ok(Down {
        was_running: sup.is_some(),
        killed,
        removed_files: removed.len(),
        residue: left.iter().map(|p| p.display().to_string()).collect(),
    })
}

/// One service in `homearm status`.
#[derive(Debug, Clone, Serialize)]
pub struct ServiceStatus {
    pub name: String,
    pub pid: Option<u32>,
    pub alive: bool,
    pub restarts: u32,
    pub last_heartbeat_ms_ago: Option<u64>,
    pub dropped_invalid: u64,
    pub last_exit: Option<String>,
    /// The warm spare that takes over when this one dies, if one runs.
    pub spare_pid: Option<u32>,
    /// Whether that spare is loaded and waiting (else it is still starting).
    pub spare_ready: bool,
}

/// `homearm status`.
#[derive(Debug, Clone, Serialize)]
pub struct Status {
    pub running: bool,
    pub prefix: String,
    /// The iceoryx2 root folder (node and service descriptions; segments live in /dev/shm).
    pub ipc_root: String,
    /// The supervisor's state folder (state file, logs).
    pub state_dir: String,
    pub supervisor_pid: Option<u32>,
    pub state_age_ms: Option<u64>,
    pub services: Vec<ServiceStatus>,
}

/// The system's status, from its supervisor's state file.
pub fn status(system: &System) -> Status {
    let sup = running_supervisor(system);
    let state = sup.and_then(|_| read_state(&system.state_dir));
    let now = unix_ms();
    let services = state
        .iter()
        .flat_map(|st| st.services.iter())
        .map(|s| ServiceStatus {
            name: s.name.clone(),
            pid: s.pid,
            alive: s.alive && s.pid.is_some_and(pid_alive),
            restarts: s.restarts,
            last_heartbeat_ms_ago: s.last_heartbeat_unix_ms.map(|t| now.saturating_sub(t)),
            dropped_invalid: s.dropped_invalid,
            last_exit: s.last_exit.clone(),
            spare_pid: s.spare_pid,
            spare_ready: s.spare_ready,
        })
        .collect();
    Status {
        running: sup.is_some(),
        prefix: system.config.ipc.prefix.clone(),
        ipc_root: system.config.ipc.effective_root().display().to_string(),
        state_dir: system.state_dir.display().to_string(),
        supervisor_pid: sup,
        state_age_ms: state.as_ref().map(|s| now.saturating_sub(s.updated_unix_ms)),
        services,
    }
}

impl std::fmt::Display for Status {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let Some(pid) = self.supervisor_pid.filter(|_| self.running) else {
            return writeln!(f, "homearm (prefix \"{}\") is not running", self.prefix);
        };
        writeln!(f, "homearm (prefix \"{}\") supervisor pid {pid}", self.prefix)?;
        let row = |f: &mut std::fmt::Formatter<'_>, cells: [&str; 7]| {
            writeln!(
                f,
                "{:24} {:>8} {:>6} {:>9} {:>12} {:>8} {:>8}",
                cells[0], cells[1], cells[2], cells[3], cells[4], cells[5], cells[6]
            )
        };
        row(
            f,
            [
                "service",
                "pid",
                "alive",
                "restarts",
                "heartbeat",
                "invalid",
                "spare",
            ],
        )?;
        for s in &self.services {
            let heartbeat = s
                .last_heartbeat_ms_ago
                .map(|m| format!("{m} ms ago"))
                .unwrap_or("never".into());
            let pid = s.pid.map(|p| p.to_string()).unwrap_or("null".into());
            row(
                f,
                [
                    &s.name,
                    &pid,
                    &s.alive.to_string(),
                    &s.restarts.to_string(),
                    &heartbeat,
                    &s.dropped_invalid.to_string(),
                    &match (s.spare_pid, s.spare_ready) {
                        (Some(p), true) => p.to_string(),
                        (Some(p), false) => format!("{p}..."),
                        (None, _) => "-".into(),
                    },
                ],
            )?;
        }
        Ok(())
    }
}
