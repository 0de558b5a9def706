//! What a running supervisor leaves for the CLI in its state folder: its pid file and its state
//! file (TOML, rewritten atomically about every 50 ms by the reporter thread).

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

/// One service as the state file records it.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct ServiceRecord {
    pub name: String,
    pub pid: Option<u32>,
    pub alive: bool,
    pub restarts: u32,
    pub last_heartbeat_unix_ms: Option<u64>,
    pub dropped_invalid: u64,
    /// How the last instance ended (`exit 0`, `signal 9`), if one did.
    pub last_exit: Option<String>,
    /// The warm spare that takes over when this one dies, if one runs.
    #[serde(default)]
    pub spare_pid: Option<u32>,
    /// Whether that spare is loaded and waiting (else it is still starting).
    #[serde(default)]
    pub spare_ready: bool,
}

/// The supervisor's state file.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct StateFile {
    pub supervisor_pid: u32,
    pub prefix: String,
    pub config: PathBuf,
    pub started_unix_ms: u64,
    pub updated_unix_ms: u64,
    pub services: Vec<ServiceRecord>,
}

impl StateFile {
    /// The file's text.
    pub fn to_text(&self) -> String {
        toml::to_string(self).expect("a state file serialises")
    }
}

pub fn state_path(state_dir: &Path) -> PathBuf {
    state_dir.join("state.toml")
}

pub fn pid_path(state_dir: &Path) -> PathBuf {
    state_dir.join("supervisor.pid")
}

/// Reads the state file, if a readable one exists.
pub fn read_state(state_dir: &Path) -> Option<StateFile> {
    let text = std::fs::read_to_string(state_path(state_dir)).ok()?;
    toml::from_str(&text).ok()
}

/// The pid of the live supervisor whose pid file is in `state_dir`, if any.
pub fn running_supervisor(state_dir: &Path) -> Option<u32> {
    let text = std::fs::read_to_string(pid_path(state_dir)).ok()?;
    let pid: u32 = text.trim().parse().ok()?;
    crate::os::pid_alive(pid).then_some(pid)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_state_file_reads_back_as_written() {
        let s = StateFile {
            supervisor_pid: 12,
            prefix: "p".into(),
            config: "/x/system.toml".into(),
            started_unix_ms: 1,
            updated_unix_ms: 2,
            services: vec![
                ServiceRecord {
                    name: "sim".into(),
                    pid: Some(40),
                    alive: true,
                    restarts: 1,
                    last_heartbeat_unix_ms: Some(3),
                    dropped_invalid: 0,
                    last_exit: Some("signal 9".into()),
                    spare_pid: Some(8),
                    spare_ready: true,
                },
                ServiceRecord {
                    name: "planner-wing".into(),
                    pid: None,
                    alive: false,
                    restarts: 0,
                    last_heartbeat_unix_ms: None,
                    dropped_invalid: 5,
                    last_exit: None,
                    spare_pid: None,
                    spare_ready: false,
                },
            ],
        };
        let dir = std::env::temp_dir().join(format!("homearm-state-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        crate::os::write_atomic(&state_path(&dir), s.to_text().as_bytes()).unwrap();
        assert_eq!(read_state(&dir), Some(s));
        assert_eq!(running_supervisor(&dir), None, "no pid file");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
