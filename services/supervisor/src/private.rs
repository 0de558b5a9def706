//! Owner-only folders and files: a home robot's arm obeys only its owner's processes. The
//! system's IPC root and state folder are created owner-only (0700) and refused when another
//! user owns them or others may write them; the supervisor and its children create files with
//! umask 077.

use std::os::unix::fs::{DirBuilderExt, MetadataExt};
use std::path::{Path, PathBuf};

use crate::System;

/// A folder the system must not use: whose, with which mode, and what is accepted.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error(
    "{what} {}: {problem}; accepted: a folder of uid {uid} that neither its group nor others can write (chmod go-w), or a path that does not exist yet (created 0700)",
    path.display()
)]
pub struct PrivateDirError {
    pub what: String,
    pub path: PathBuf,
    pub problem: String,
    /// This process's effective user id.
    pub uid: u32,
}

/// This process's effective user id.
pub fn effective_uid() -> u32 {
    // SAFETY: geteuid has no preconditions and cannot fail.
    unsafe { libc::geteuid() }
}

/// Makes every file this process (and the children it starts) creates from now on owner-only.
pub fn owner_only_umask() {
    // SAFETY: umask has no preconditions and cannot fail.
    unsafe {
        libc::umask(0o077);
    }
}

/// Makes sure `path` is a folder only this user can change: created 0700 (with its missing
/// parents) when it does not exist; refused when it is no folder, belongs to another user, or
/// its group or others may write it. `what` names it in errors ("state folder").
pub fn private_dir(path: &Path, what: &str) -> Result<(), PrivateDirError> {
    let uid = effective_uid();
    let refuse = |problem: String| PrivateDirError {
        what: what.into(),
        path: path.to_path_buf(),
        problem,
        uid,
    };
    if std::fs::symlink_metadata(path).is_err() {
        std::fs::DirBuilder::new()
            .recursive(true)
            .mode(0o700)
            .create(path)
            .map_err(|e| refuse(format!("cannot be created: {e}")))?;
    }
    let meta = std::fs::metadata(path).map_err(|e| refuse(format!("cannot be read: {e}")))?;
    if !meta.is_dir() {
        return Err(refuse("is not a folder".into()));
    }
    if meta.uid() != uid {
        return Err(refuse(format!("belongs to uid {}", meta.uid())));
    }
    let mode = meta.mode() & 0o7777;
    if mode & 0o022 != 0 {
        return Err(refuse(format!(
            "mode {mode:04o} lets its group or others write it"
        )));
    }
    Ok(())
}

/// Checks (creating them when missing) the system's state folder and IPC root.
pub fn private_folders(system: &System) -> Result<(), PrivateDirError> {
    private_dir(&system.state_dir, "state folder")?;
    private_dir(&system.config.ipc.effective_root(), "IPC root")
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::fs::PermissionsExt;

    fn scratch(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("homearm-private-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    fn mode(p: &Path) -> u32 {
        std::fs::metadata(p).unwrap().mode() & 0o777
    }

    #[test]
    fn missing_folders_are_created_owner_only_with_their_parents() {
        let d = scratch("new");
        let inner = d.join("a/b");
        private_dir(&inner, "state folder").unwrap();
        assert_eq!(
            (mode(&d), mode(&d.join("a")), mode(&inner)),
            (0o700, 0o700, 0o700)
        );
        // An existing private folder is accepted as it is, group-readable included.
        std::fs::set_permissions(&inner, std::fs::Permissions::from_mode(0o750)).unwrap();
        private_dir(&inner, "state folder").unwrap();
        assert_eq!(mode(&inner), 0o750);
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn folders_others_can_write_files_and_foreign_folders_are_refused() {
        let d = scratch("open");
        std::fs::create_dir_all(&d).unwrap();
        std::fs::set_permissions(&d, std::fs::Permissions::from_mode(0o777)).unwrap();
        let e = private_dir(&d, "IPC root").unwrap_err();
        assert_eq!(e.problem, "mode 0777 lets its group or others write it");
        assert!(
            e.to_string()
                .starts_with(&format!("IPC root {}: mode 0777", d.display())),
            "{e}"
        );
        std::fs::set_permissions(&d, std::fs::Permissions::from_mode(0o720)).unwrap();
        assert!(private_dir(&d, "IPC root").is_err(), "group-writable");
        let f = d.join("file");
        std::fs::write(&f, b"").unwrap();
        assert_eq!(
            private_dir(&f, "state folder").unwrap_err().problem,
            "is not a folder"
        );
        // /tmp itself: world-writable (and, for a user other than root, someone else's).
        assert!(private_dir(Path::new("/tmp"), "IPC root").is_err());
        // A folder of another user: one made here and given away (as root), else `/`.
        let (foreign, owner) = if effective_uid() == 0 {
            let g = d.join("given");
            std::fs::create_dir(&g).unwrap();
            std::os::unix::fs::chown(&g, Some(54321), Some(54321)).unwrap();
            std::fs::set_permissions(&g, std::fs::Permissions::from_mode(0o700)).unwrap();
            (g, 54321)
        } else {
            (PathBuf::from("/"), 0)
        };
        let e = private_dir(&foreign, "IPC root").unwrap_err();
        assert_eq!(e.problem, format!("belongs to uid {owner}"));
        std::fs::remove_dir_all(&d).unwrap();
    }
}
