//! Local security: a system's IPC root and state folder are owner-only, so are its
//! shared-memory files, and a process of another user can neither open them nor reach the sim
//! (publish a command, read the camera); the owner's own probe can, which shows the probe works.

use std::os::unix::fs::MetadataExt;
use std::path::Path;
use std::process::Command;
use std::time::Duration;

use homearm_e2e::{Scratch, bin_dir, homearm, repo, unique_prefix, wait_for};
use serde_json::Value;

const WATCHDOG: Duration = Duration::from_secs(20);
/// The other user: any unprivileged uid and gid with no groups (no account needed).
const OTHER: u32 = 54321;

fn mode(p: &Path) -> u32 {
    std::fs::metadata(p).unwrap().mode() & 0o7777
}

/// Runs the probe against the system (as `uid`, through setpriv, when given); its JSON line.
fn probe(prefix: &str, root: &Path, uid: Option<u32>) -> Value {
    let exe = bin_dir().join("homearm-probe");
    let mut cmd = match uid {
        Some(u) => {
            let mut c = Command::new("setpriv");
            c.args([
                format!("--reuid={u}"),
                format!("--regid={u}"),
                "--clear-groups".into(),
            ])
            .arg(&exe);
            c
        }
        None => Command::new(&exe),
    };
    let out = cmd
        .env("HOMEARM_PREFIX", prefix)
        .env("HOMEARM_IPC_ROOT", root)
        .env("IOX2_LOG_LEVEL", "Fatal")
        .output()
        .expect("the probe runs");
    let text = String::from_utf8_lossy(&out.stdout);
    serde_json::from_str(text.trim()).unwrap_or_else(|e| {
        panic!(
            "probe as {uid:?}: {e}: {text} {}",
            String::from_utf8_lossy(&out.stderr)
        )
    })
}

#[test]
fn another_user_can_neither_open_the_segments_nor_reach_the_sim() {
    let prefix = unique_prefix("sec");
    let dir = Scratch::new(&prefix);
    let root = dir.0.join("ipc");
    let config = repo().join("config");
    let scene = config.join("scenes/kitchen_table.toml");
    let system = dir.0.join("system.toml");
    std::fs::write(
        &system,
        format!(
            "[ipc]\nprefix = \"{prefix}\"\nroot_path = {root:?}\n[supervisor]\nstate_dir = \"state\"\n\
             [[process]]\nname = \"sim\"\nbinary = \"homearm-sim\"\nargs = [\"--config\", {config:?}, \"--scene\", {scene:?}]\n"
        ),
    )
    .unwrap();
    let system = system.to_str().unwrap();
    let up = homearm(&["up", "--detach", "--system", system]);
    assert!(up.status.success(), "{}", String::from_utf8_lossy(&up.stderr));
    let out = homearm(&["status", "--system", system, "--json"]);
    let status: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(status["ipc_root"], root.display().to_string());
    let state_dir = dir.0.join("state");
    assert_eq!(status["state_dir"], state_dir.display().to_string());
    assert_eq!(
        (mode(&root), mode(&state_dir)),
        (0o700, 0o700),
        "created owner-only"
    );

    // The owner's probe reaches everything: the probe can tell.
    let own = wait_for("the owner's probe to read a depth frame", WATCHDOG, || {
        let v = probe(&prefix, &root, None);
        (v["depth_frames"].as_u64().unwrap_or(0) > 0).then_some(v)
    });
    assert_eq!(own["node"], "ok", "{own}");
    assert_eq!(own["publish_trajectory"], "ok", "{own}");
    let files = own["shm_files"].as_u64().unwrap();
    assert!(files > 0 && own["shm_files_opened"] == files, "{own}");

    // Every shared-memory file of the system is owner-only (iceoryx2's world-writable global
    // management segment included), and every file and folder under the root and the state.
    let pat = format!("hma_{prefix}_");
    for e in std::fs::read_dir("/dev/shm").unwrap().flatten() {
        if e.file_name().to_string_lossy().starts_with(&pat) {
            let m = e.metadata().unwrap().mode() & 0o777;
            assert_eq!(m & 0o077, 0, "{} is mode {m:04o}", e.path().display());
        }
    }
    let mut stack = vec![root.clone(), state_dir.clone()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap().flatten() {
            let m = e.metadata().unwrap().mode() & 0o777;
            assert_eq!(m & 0o022, 0, "{} is mode {m:04o}", e.path().display());
            if e.file_type().unwrap().is_dir() {
                stack.push(e.path());
            }
        }
    }

    // Another user, run the same way, reaches nothing.
    let uid = homearm_supervisor::private::effective_uid();
    if uid == 0 {
        let other = probe(&prefix, &root, Some(OTHER));
        assert_eq!(other["uid"], OTHER, "{other}");
        assert!(other["shm_files"].as_u64().unwrap() >= files, "{other}");
        assert_eq!(other["shm_files_opened"], 0, "{other}");
        assert_ne!(other["node"], "ok", "{other}");
        assert_ne!(other["publish_trajectory"], "ok", "{other}");
        assert!(other["depth_frames"].as_u64().unwrap_or(0) == 0, "{other}");
    } else {
        eprintln!("not root (uid {uid}): the other-user probe needs root to switch users; skipped");
    }
    assert!(homearm(&["down", "--system", system]).status.success());
}

/// `homearm up` refuses a state folder or IPC root that others may write or that belongs to
/// another user: exit 2, one line naming the folder, and nothing started.
#[test]
fn up_refuses_folders_others_can_change() {
    use std::os::unix::fs::PermissionsExt;
    let prefix = unique_prefix("secdir");
    let dir = Scratch::new(&prefix);
    let open = dir.0.join("open");
    std::fs::create_dir(&open).unwrap();
    std::fs::set_permissions(&open, std::fs::Permissions::from_mode(0o777)).unwrap();
    let cases = [
        (
            format!("root_path = {open:?}\n[supervisor]\nstate_dir = \"state\""),
            format!(
                "IPC root {}: mode 0777 lets its group or others write it",
                open.display()
            ),
        ),
        (
            format!("[supervisor]\nstate_dir = {open:?}"),
            format!(
                "state folder {}: mode 0777 lets its group or others write it",
                open.display()
            ),
        ),
    ];
    for (body, expected) in cases {
        let system = dir.0.join("system.toml");
        std::fs::write(
            &system,
            format!(
                "[ipc]\nprefix = \"{prefix}\"\n{body}\n[[process]]\nname = \"talker\"\nbinary = \"homearm-standin\"\nargs = [\"talk\"]\n"
            ),
        )
        .unwrap();
        let out = homearm(&["up", "--detach", "--system", system.to_str().unwrap()]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{err}");
        assert!(
            err.starts_with(&format!("homearm: error: {expected}; accepted: ")),
            "{err}"
        );
        assert_eq!(err.lines().count(), 1, "{err}");
    }
}
