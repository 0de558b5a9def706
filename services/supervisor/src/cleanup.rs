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

/// Cleans up dead nodes through iceoryx2, then removes what [`residue`] still finds, and the
/// per-node folders that held only such files; returns the removed files. Call only when no
/// process of the system runs any more.
pub fn remove_residue(ipc: &IpcConfig) -> Vec<PathBuf> {
    if !residue(ipc).is_empty() {
        let _ = homearm_runtime::cleanup_dead_nodes(ipc);
    }
    let files = residue(ipc);
    let root = ipc.effective_root();
    let removed: Vec<PathBuf> = files
        .into_iter()
        .filter(|p| std::fs::remove_file(p).is_ok())
        .collect();
    for dir in removed.iter().filter_map(|p| p.parent()) {
        // Only folders below the root's own subfolders (iceoryx2's per-node folders); remove_dir
        // fails, harmlessly, on a folder that still holds something.
        if dir.parent().and_then(Path::parent) == Some(root.as_path()) {
            let _ = std::fs::remove_dir(dir);
        }
    }
    removed
}
