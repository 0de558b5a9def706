//! The `homearm-supervisor` binary's own input handling (the system it runs is tested end to end
//! through `homearm up` in tests/tests/lifecycle.rs).

use std::process::Command;

fn supervisor(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_homearm-supervisor"))
        .args(args)
        .output()
        .expect("homearm-supervisor runs")
}

#[test]
fn bad_arguments_and_system_files_exit_2_with_one_line() {
    let dir = std::env::temp_dir().join(format!("homearm-supervisor-bin-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bad = dir.join("system.toml");
    std::fs::write(&bad, "[ipc]\nprefix = \"ok\"\n[supervisor]\npoll_ms = 0\n").unwrap();
    let bad = bad.to_string_lossy().to_string();
    let missing = dir.join("missing.toml").to_string_lossy().to_string();
    for (args, needle) in [
        (vec![], "usage: homearm-supervisor --system FILE"),
        (vec!["--system"], "usage"),
        (vec!["--sistem", "x.toml"], "usage"),
        (vec!["--system", missing.as_str()], "file: cannot read"),
        (
            vec!["--system", bad.as_str()],
            "supervisor.poll_ms: 0 is not accepted: 1..=1000",
        ),
    ] {
        let out = supervisor(&args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert_eq!(err.lines().count(), 1, "{args:?}: one line: {err}");
        assert!(err.contains(needle), "{args:?}: {err}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}
