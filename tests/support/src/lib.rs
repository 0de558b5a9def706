//! What the tests of every homearm crate share: the repository's paths (its config folder and the
//! vendored third-party robots), unique iceoryx2 prefixes and a watchdog. A dev-dependency only.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// The repository's root (this crate lives in `tests/support/`).
pub fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// The repository's configuration folder (`config/`).
pub fn config_dir() -> PathBuf {
    repo().join("config")
}

/// A file of a vendored third-party robot, e.g. `panda/panda.urdf` or `kuka_iiwa/model.urdf`
/// (`urdf/robots/third_party/`, each with its licence).
pub fn third_party_robot(rel: &str) -> PathBuf {
    repo().join("urdf/robots/third_party").join(rel)
}

/// A prefix no other test (or run) uses: the test tag, the pid and a counter.
pub fn unique_prefix(tag: &str) -> String {
    use std::sync::atomic::{AtomicU32, Ordering};
    static N: AtomicU32 = AtomicU32::new(0);
    format!(
        "t{}_{}_{}",
        tag,
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed)
    )
}

/// Polls `f` until it returns `Some`, or panics with `what` after `limit` (a watchdog, not a
/// timing assertion: the limit is generous and only bounds a hang).
pub fn wait_for<T>(what: &str, limit: Duration, mut f: impl FnMut() -> Option<T>) -> T {
    let t0 = Instant::now();
    loop {
        if let Some(v) = f() {
            return v;
        }
        if t0.elapsed() > limit {
            panic!("watchdog: {what} did not happen within {limit:?}");
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_paths_name_files_of_this_repository() {
        assert!(config_dir().join("robot.toml").is_file());
        assert!(third_party_robot("panda/panda.urdf").is_file());
        assert!(third_party_robot("kuka_iiwa/model.urdf").is_file());
        assert_ne!(unique_prefix("a"), unique_prefix("a"));
    }
}
