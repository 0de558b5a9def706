//! Grasping: the paper's grasp heuristic (Algorithm 1) and multi-solution numerical IK ranked by
//! the weighted distance to the natural configuration (Algorithm 2, lines 1-7). Plain functions;
//! a service binary wires them to iceoryx2.

pub mod collision;
pub mod grasp;
pub mod ik;
pub mod replay;
pub mod request;
pub mod settings;
pub mod wire;

/// Where cached data (the allowed-collision matrix) lives: `$XDG_CACHE_HOME/homearm`, else
/// `~/.cache/homearm`, else the temporary folder.
pub fn cache_dir() -> std::path::PathBuf {
    use std::path::PathBuf;
    if let Some(x) = std::env::var_os("XDG_CACHE_HOME") {
        return PathBuf::from(x).join("homearm");
    }
    if let Some(h) = std::env::var_os("HOME") {
        return PathBuf::from(h).join(".cache/homearm");
    }
    std::env::temp_dir().join("homearm-cache")
}
