//! Removing a system's iceoryx2 files after it stopped, including those a `kill -9` left behind.

use std::path::{Path, PathBuf};

use homearm_runtime::IpcConfig;

/// iceoryx2's shared-memory folder on Linux.
pub const SHM_DIR: &str = "/dev/shm";

fn walk(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(rd) = std::fs::read_dir(dir) else { return };
    for e in rd.flatten() {
        let p = e.path();
        if p.is_dir() {
            walk(&p, out);
        } else {
            out.push(p);
        }
    }
}

/// Files of this system (named with its iceoryx2 prefix) in `/dev/shm` and under the root path.
pub fn residue(ipc: &IpcConfig) -> Vec<PathBuf> {
    let prefix = ipc.file_prefix();
    let mut files = Vec::new();
    walk(Path::new(SHM_DIR), &mut files);
    walk(&ipc.effective_root(), &mut files);
    files
        .into_iter()
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with(&prefix))
        })
        .collect()
}

/// Whether iceoryx2 is still creating this file: it creates shared memory owner-write-only
/// and gives it its final permissions once initialised.
fn half_created(p: &Path) -> bool {
    use std::os::unix::fs::PermissionsExt;
    std::fs::metadata(p).is_ok_and(|m| m.permissions().mode() & 0o777 == 0o200)
}

/// Removes this system's files that a process killed while creating them left half-created
/// (iceoryx2's dead-node cleanup waits for such a file to be initialised, for ever: a planner
/// killed by a race while it opened a connection hung `homearm down` on one). Returns them.
/// Call only when no process of the system runs any more.
pub fn remove_half_created(ipc: &IpcConfig) -> Vec<PathBuf> {
    residue(ipc)
        .into_iter()
        .filter(|p| half_created(p) && std::fs::remove_file(p).is_ok())
        .collect()
}

/// Removes half-created files, cleans up dead nodes through iceoryx2, then removes what
/// [`residue`] still finds, and the per-node folders that held only such files; returns the
/// removed files. Call only when no process of the system runs any more.
pub fn remove_residue(ipc: &IpcConfig) -> Vec<PathBuf> {
    let mut removed = remove_half_created(ipc);
    if !residue(ipc).is_empty() {
        let _ = homearm_runtime::cleanup_dead_nodes(ipc);
    }
    let files = residue(ipc);
    let root = ipc.effective_root();
    removed.extend(files.into_iter().filter(|p| std::fs::remove_file(p).is_ok()));
    for dir in removed.iter().filter_map(|p| p.parent()) {
        // Only folders below the root's own subfolders (iceoryx2's per-node folders); remove_dir
        // fails, harmlessly, on a folder that still holds something.
        if dir.parent().and_then(Path::parent) == Some(root.as_path()) {
            let _ = std::fs::remove_dir(dir);
        }
    }
    removed
}

#[cfg(test)]
mod tests {
    use std::os::unix::fs::PermissionsExt;

    use super::*;

    #[test]
    fn half_created_files_go_first_and_residue_after() {
        let ipc = IpcConfig::new(&format!("tcleanup{}", std::process::id()));
        let dir = Path::new(SHM_DIR);
        let half = dir.join(format!("{}x.connection", ipc.file_prefix()));
        let done = dir.join(format!("{}y.connection", ipc.file_prefix()));
        for (p, mode) in [(&half, 0o200), (&done, 0o600)] {
            std::fs::write(p, b"").unwrap();
            std::fs::set_permissions(p, std::fs::Permissions::from_mode(mode)).unwrap();
        }
        assert_eq!(remove_half_created(&ipc), vec![half.clone()]);
        assert!(!half.exists() && done.exists());
        // (With iceoryx2's own cleanup node's file.)
        assert!(remove_residue(&ipc).contains(&done));
        assert!(residue(&ipc).is_empty());
    }
}
