//! `homearm up / down / status`.

use std::os::unix::process::CommandExt;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use serde_json::{Value, json};

use crate::InputError;
use crate::supervise::{Supervisor, pid_alive, pid_path, read_state, signal, unix_ms};
use crate::system_config::System;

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
    let text = std::fs::read_to_string(pid_path(&system.state_dir)).ok()?;
    let pid: u32 = text.trim().parse().ok()?;
    pid_alive(pid).then_some(pid)
}

/// Runs the supervisor in the foreground until Ctrl-C / SIGTERM.
pub fn up_foreground(system: System) -> Result<(), LifecycleError> {
    if let Some(pid) = running_supervisor(&system) {
        return Err(LifecycleError::Failed(format!(
            "a supervisor for prefix '{}' already runs (pid {pid}); `homearm down` first",
            system.config.ipc.prefix
        )));
    }
    Supervisor::new(system, Box::new(std::io::stderr()))
        .run()
        .map_err(LifecycleError::Failed)
}

/// Starts the supervisor in the background and returns once every service is alive.
pub fn up_detached(system: &System, config_dir: &Path, wait: Duration) -> Result<Value, LifecycleError> {
    if let Some(pid) = running_supervisor(system) {
        return Err(LifecycleError::Failed(format!(
            "a supervisor for prefix '{}' already runs (pid {pid}); `homearm down` first",
            system.config.ipc.prefix
        )));
    }
    std::fs::create_dir_all(&system.state_dir)
        .map_err(|e| LifecycleError::Failed(format!("{}: {e}", system.state_dir.display())))?;
    let log = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(system.state_dir.join("supervisor.log"))
        .map_err(|e| LifecycleError::Failed(format!("supervisor.log: {e}")))?;
    let exe = std::env::current_exe().map_err(|e| LifecycleError::Failed(e.to_string()))?;
    let mut cmd = Command::new(exe);
    cmd.arg("--config")
        .arg(config_dir)
        .arg("up")
        .arg("--system")
        .arg(&system.path)
        .stdin(Stdio::null())
        .stdout(
            log.try_clone()
                .map_err(|e| LifecycleError::Failed(e.to_string()))?,
        )
        .stderr(log);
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
    loop {
        if let Some(st) = read_state(&system.state_dir)
            && st.supervisor_pid == pid
            && st.services.iter().all(|s| s.alive)
        {
            return Ok(status_json(system));
        }
        if !pid_alive(pid) {
            return Err(LifecycleError::Failed(format!(
                "the supervisor exited during start-up; see {}",
                system.state_dir.join("supervisor.log").display()
            )));
        }
        if t0.elapsed() > wait {
            return Err(LifecycleError::Failed(format!(
                "not every service was alive after {} ms; see `homearm status` and {}",
                wait.as_millis(),
                system.state_dir.join("logs").display()
            )));
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// Stops the system: SIGTERM to the supervisor (which stops its children), SIGKILL to whatever
/// remains after `timeout`, then removes the system's IPC residue.
pub fn down(system: &System, timeout: Duration) -> Result<Value, LifecycleError> {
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
    if let Some(st) = &state {
        for s in &st.services {
            if let Some(p) = s.pid
                && pid_alive(p)
            {
                signal(p, libc::SIGKILL);
                killed.push(p);
            }
        }
    }
    if !killed.is_empty() {
        std::thread::sleep(Duration::from_millis(50));
    }
    let removed = crate::cleanup::remove_residue(&system.config.ipc);
    let _ = std::fs::remove_file(crate::supervise::state_path(&system.state_dir));
    let _ = std::fs::remove_file(pid_path(&system.state_dir));
    let left = crate::cleanup::residue(&system.config.ipc);
    Ok(json!({
        "was_running": sup.is_some(),
        "killed": killed,
        "removed_files": removed.len(),
        "residue": left.iter().map(|p| p.display().to_string()).collect::<Vec<_>>(),
    }))
}

/// The `status --json` document.
pub fn status_json(system: &System) -> Value {
    let sup = running_supervisor(system);
    let state = sup.and_then(|_| read_state(&system.state_dir));
    let now = unix_ms();
    let services: Vec<Value> = state
        .as_ref()
        .map(|st| {
            st.services
                .iter()
                .map(|s| {
                    json!({
                        "name": s.name,
                        "pid": s.pid,
                        "alive": s.alive && s.pid.is_some_and(pid_alive),
                        "restarts": s.restarts,
                        "last_heartbeat_ms_ago": s.last_heartbeat_unix_ms.map(|t| now.saturating_sub(t)),
                        "dropped_invalid": s.dropped_invalid,
                        "last_exit": s.last_exit,
                    })
                })
                .collect()
        })
        .unwrap_or_default();
    json!({
        "running": sup.is_some(),
        "prefix": system.config.ipc.prefix,
        "supervisor_pid": sup,
        "state_age_ms": state.as_ref().map(|s| now.saturating_sub(s.updated_unix_ms)),
        "services": services,
    })
}

/// Human-readable `status`.
pub fn status_text(v: &Value) -> String {
    if v["running"] != json!(true) {
        return format!("homearm (prefix {}) is not running\n", v["prefix"]);
    }
    let mut s = format!(
        "homearm (prefix {}) supervisor pid {}\n",
        v["prefix"], v["supervisor_pid"]
    );
    s.push_str(&format!(
        "{:24} {:>8} {:>6} {:>9} {:>12} {:>8}\n",
        "service", "pid", "alive", "restarts", "heartbeat", "invalid"
    ));
    for x in v["services"].as_array().into_iter().flatten() {
        s.push_str(&format!(
            "{:24} {:>8} {:>6} {:>9} {:>12} {:>8}\n",
            x["name"].as_str().unwrap_or(""),
            x["pid"].to_string(),
            x["alive"].to_string(),
            x["restarts"].to_string(),
            x["last_heartbeat_ms_ago"]
                .as_u64()
                .map(|m| format!("{m} ms ago"))
                .unwrap_or("never".into()),
            x["dropped_invalid"].to_string(),
        ));
    }
    s
}
