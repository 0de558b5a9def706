//! Which iceoryx2 instance a system lives in: a prefix for every file and service, and a root path.

use std::path::PathBuf;

use iceoryx2::prelude::*;
use serde::Deserialize;

use crate::RuntimeError;

/// Environment variable through which the supervisor passes the prefix to its children.
pub const ENV_PREFIX: &str = "HOMEARM_PREFIX";
/// Environment variable through which the supervisor passes the iceoryx2 root path.
pub const ENV_IPC_ROOT: &str = "HOMEARM_IPC_ROOT";
/// Environment variable through which the supervisor names each child (`planner-2`, say).
pub const ENV_SERVICE_NAME: &str = "HOMEARM_SERVICE_NAME";
/// Environment variable through which the supervisor passes the folder where services keep
/// state across their restarts (the sim's checkpoint), emptied when the system starts.
pub const ENV_CHECKPOINT_DIR: &str = "HOMEARM_CHECKPOINT_DIR";

/// The `[ipc]` section of `config/system.toml`.
#[derive(Debug, Clone, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IpcConfig {
    /// Prefix of every service name and of iceoryx2's files (ASCII letters, digits, `_`, `-`).
    /// Tests give each run its own, so systems never meet.
    pub prefix: String,
    /// iceoryx2's root path (node and service descriptions). Default: iceoryx2's (`/tmp/iceoryx2/`).
    #[serde(default)]
    pub root_path: Option<PathBuf>,
}

impl IpcConfig {
    pub fn new(prefix: &str) -> Self {
        Self {
            prefix: prefix.to_string(),
            root_path: None,
        }
    }

    /// From `HOMEARM_PREFIX` / `HOMEARM_IPC_ROOT`, falling back to `default_prefix`.
    pub fn from_env(default_prefix: &str) -> Self {
        Self {
            prefix: std::env::var(ENV_PREFIX).unwrap_or_else(|_| default_prefix.to_string()),
            root_path: std::env::var_os(ENV_IPC_ROOT).map(PathBuf::from),
        }
    }

    /// Checks the prefix and root path.
    pub fn validate(&self) -> Result<(), RuntimeError> {
        if !homearm_ipc_types::ServiceNames::valid_prefix(&self.prefix) {
            return Err(RuntimeError::Config {
                field: "prefix".into(),
                message: format!(
                    "'{}' is not accepted: 1-40 ASCII letters, digits, '_' or '-'",
                    self.prefix
                ),
            });
        }
        if let Some(r) = &self.root_path
            && !r.is_absolute()
        {
            return Err(RuntimeError::Config {
                field: "root_path".into(),
                message: format!("'{}' must be an absolute path", r.display()),
            });
        }
        Ok(())
    }

    /// The iceoryx2 file prefix: `hma_<prefix>_`.
    pub fn file_prefix(&self) -> String {
        format!("hma_{}_", self.prefix)
    }

    /// Makes this system's iceoryx2 global management segment (a node counter in `/dev/shm`,
    /// which iceoryx2 creates world-writable) owner-only; every other file iceoryx2 creates is
    /// owner-only already. A segment of another user is left alone (its chmod fails).
    pub fn restrict_global_segment(&self) {
        use std::os::unix::fs::PermissionsExt;
        let prefix = self.file_prefix();
        let Ok(dir) = std::fs::read_dir("/dev/shm") else {
            return;
        };
        for e in dir.flatten() {
            let name = e.file_name();
            let name = name.to_string_lossy();
            if name.starts_with(&prefix)
                && name.ends_with(".global_mgmt")
                && e.metadata().is_ok_and(|m| m.permissions().mode() & 0o077 != 0)
            {
                let _ = std::fs::set_permissions(e.path(), std::fs::Permissions::from_mode(0o600));
            }
        }
    }

    /// The root path in force (ours or iceoryx2's default).
    pub fn effective_root(&self) -> PathBuf {
        self.root_path
            .clone()
            .unwrap_or_else(|| PathBuf::from(Config::default().global.root_path().to_string()))
    }

    /// The iceoryx2 configuration for this system.
    pub fn iceoryx2_config(&self) -> Result<Config, RuntimeError> {
        self.validate()?;
        let mut config = Config::default();
        config.global.prefix =
            FileName::new(self.file_prefix().as_bytes()).map_err(|e| RuntimeError::Config {
                field: "prefix".into(),
                message: format!("cannot be an iceoryx2 file prefix: {e:?}"),
            })?;
        if let Some(root) = &self.root_path {
            let mut s = root.display().to_string();
            if !s.ends_with('/') {
                s.push('/');
            }
            let p = Path::new(s.as_bytes()).map_err(|e| RuntimeError::Config {
                field: "root_path".into(),
                message: format!("'{s}' is not a usable path: {e:?}"),
            })?;
            config.global.set_root_path(&p);
        }
        Ok(config)
    }
}

/// Environment variable naming the configuration folder (set by the supervisor for its children).
pub const ENV_CONFIG: &str = "HOMEARM_CONFIG";

/// The configuration folder of every homearm program: `--config DIR`, else `$HOMEARM_CONFIG`,
/// else a `config/` folder holding `robot.toml` in the current directory or above it, else the
/// source tree's `config/` (of the tree the binary was built from).
pub fn config_dir(flag: Option<PathBuf>) -> PathBuf {
    if let Some(p) = flag.or_else(|| std::env::var_os(ENV_CONFIG).map(PathBuf::from)) {
        return p;
    }
    if let Ok(mut d) = std::env::current_dir() {
        loop {
            if d.join("config").join("robot.toml").is_file() {
                return d.join("config");
            }
            if !d.pop() {
                break;
            }
        }
    }
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config")
}

/// A file named on the command line: as given if it exists (or is absolute), else relative to
/// the configuration folder; `default` (relative to it) when not given.
pub fn config_file(dir: &std::path::Path, given: Option<PathBuf>, default: &str) -> PathBuf {
    match given {
        Some(p) if p.is_relative() && !p.exists() => dir.join(p),
        Some(p) => p,
        None => dir.join(default),
    }
}
