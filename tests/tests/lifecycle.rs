//! The supervisor end to end: `up --detach`, `status --json`, a service killed with -9 is restarted
//! while its peers carry on, `down` leaves no iceoryx2 residue, and bad system files exit 2.

use std::path::Path;
use std::time::Duration;

use homearm_e2e::{Scratch, homearm, unique_prefix, wait_for};
use serde_json::Value;

const WATCHDOG: Duration = Duration::from_secs(20);

fn write_system(dir: &Path, prefix: &str, body: &str) -> String {
    let p = dir.join("system.toml");
    std::fs::write(
        &p,
        format!("[ipc]\nprefix = \"{prefix}\"\n\n[supervisor]\nstate_dir = \"state\"\n\n{body}"),
    )
    .unwrap();
    p.display().to_string()
}

fn status(system: &str) -> Value {
    let out = homearm(&["status", "--system", system, "--json"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).expect("status --json prints JSON")
}

fn service<'a>(v: &'a Value, name: &str) -> &'a Value {
    v["services"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["name"] == name)
        .unwrap_or_else(|| panic!("{name} in {v}"))
}

/// Files of the system left in /dev/shm or under the iceoryx2 root.
fn residue(prefix: &str) -> Vec<String> {
    let pat = format!("hma_{prefix}_");
    let mut out = Vec::new();
    let mut stack = vec![
        std::path::PathBuf::from("/dev/shm"),
        std::path::PathBuf::from("/tmp/iceoryx2"),
    ];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).into_iter().flatten().flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else if p.file_name().unwrap().to_string_lossy().starts_with(&pat) {
                out.push(p.display().to_string());
            }
        }
    }
    out
}

const PROCESSES: &str = r#"
[[process]]
name = "talker"
binary = "homearm-standin"
args = ["talk", "--invalid-every", "5", "--rate-hz", "200"]

[[process]]
name = "listener"
binary = "homearm-standin"
args = ["listen"]

[[process]]
name = "once"
binary = "homearm-standin"
args = ["listen"]
restart = "never"

[[process]]
name = "pool"
binary = "homearm-standin"
args = ["listen"]
seeds = ["straight", "wing"]
"#;

#[test]
fn up_kill_restart_down_leaves_no_residue() {
    let prefix = unique_prefix("life");
    let dir = Scratch::new(&prefix);
    let system = write_system(&dir.0, &prefix, PROCESSES);

    let out = homearm(&["up", "--detach", "--system", &system, "--json"]);
    assert!(
        out.status.success(),
        "up: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let up: Value = serde_json::from_slice(&out.stdout).unwrap();
    let names: Vec<&str> = up["services"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["name"].as_str().unwrap())
        .collect();
    assert_eq!(
        names,
        ["talker", "listener", "once", "pool-straight", "pool-wing"]
    );

    // Everyone alive, heartbeating; the listener counts the talker's invalid pings.
    let v = wait_for("heartbeats and dropped invalid messages", WATCHDOG, || {
        let v = status(&system);
        let ok = v["services"]
            .as_array()
            .unwrap()
            .iter()
            .all(|s| s["alive"] == true && s["last_heartbeat_ms_ago"].is_u64())
            && service(&v, "listener")["dropped_invalid"].as_u64().unwrap() > 0;
        ok.then_some(v)
    });
    for s in v["services"].as_array().unwrap() {
        for k in [
            "name",
            "pid",
            "alive",
            "restarts",
            "last_heartbeat_ms_ago",
            "dropped_invalid",
        ] {
            assert!(s.get(k).is_some(), "status lacks {k}");
        }
    }
    let talker_pid = service(&v, "talker")["pid"].as_u64().unwrap();
    let listener_pid = service(&v, "listener")["pid"].as_u64().unwrap();
    // The supervisor's loop runs real-time where allowed (root, as on these machines); its
    // children start with ordinary scheduling.
    // SAFETY: sched_getscheduler(2) reads a pid's policy.
    let policy = |pid: u64| unsafe { libc::sched_getscheduler(pid as i32) };
    assert_eq!(policy(talker_pid), libc::SCHED_OTHER);
    assert_eq!(policy(listener_pid), libc::SCHED_OTHER);
    // SAFETY: geteuid(2) has no preconditions.
    if unsafe { libc::geteuid() } == 0 {
        assert_eq!(
            policy(v["supervisor_pid"].as_u64().unwrap()),
            libc::SCHED_FIFO,
            "{v}"
        );
    }
    // Every service gets a warm spare once it runs: a process of its own, waiting.
    let v = wait_for("a warm spare of every service", WATCHDOG, || {
        let v = status(&system);
        // ... but the one never restarted, which needs none.
        let all = v["services"]
            .as_array()
            .unwrap()
            .iter()
            .all(|s| (s["spare_pid"].is_u64() && s["spare_ready"] == true) == (s["name"] != "once"));
        all.then_some(v)
    });
    let spare_pid = service(&v, "talker")["spare_pid"].as_u64().unwrap();
    assert!(Path::new(&format!("/proc/{spare_pid}")).exists());
    assert_ne!(spare_pid, talker_pid);
    let dropped_before = service(&v, "listener")["dropped_invalid"].as_u64().unwrap();

    // kill -9 the talker: its spare takes over (restarted, with the spare's pid), and a new spare
    // follows; the listener is not restarted and keeps receiving from the new talker.
    // SAFETY: kill(2) on a pid this test started through the supervisor.
    unsafe { libc::kill(talker_pid as i32, libc::SIGKILL) };
    wait_for(
        "the talker's spare promoted and the listener hearing it",
        WATCHDOG,
        || {
            let v = status(&system);
            let t = service(&v, "talker");
            let l = service(&v, "listener");
            (t["restarts"] == 1
                && t["alive"] == true
                && t["pid"].as_u64() == Some(spare_pid)
                && t["spare_pid"].as_u64().is_some_and(|p| p != spare_pid)
                && l["pid"].as_u64() == Some(listener_pid)
                && l["restarts"] == 0
                && l["dropped_invalid"].as_u64().unwrap() > dropped_before + 2)
                .then_some(())
        },
    );
    // A spare that dies while waiting is replaced; the service it stands beside carries on.
    let v = status(&system);
    let listener_spare = service(&v, "listener")["spare_pid"].as_u64().unwrap();
    // SAFETY: as above.
    unsafe { libc::kill(listener_spare as i32, libc::SIGKILL) };
    let v = wait_for("the listener's spare replaced", WATCHDOG, || {
        let v = status(&system);
        let l = service(&v, "listener");
        (l["spare_pid"].as_u64().is_some_and(|p| p != listener_spare)
            && l["pid"].as_u64() == Some(listener_pid)
            && l["restarts"] == 0)
            .then_some(v)
    });
    let spares: Vec<u64> = v["services"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|s| s["spare_pid"].as_u64())
        .collect();

    // kill -9 the one that is never restarted: it stays dead, its node is left behind.
    let v = status(&system);
    let once_pid = service(&v, "once")["pid"].as_u64().unwrap();
    // SAFETY: as above.
    unsafe { libc::kill(once_pid as i32, libc::SIGKILL) };
    wait_for("'once' seen dead and not restarted", WATCHDOG, || {
        let v = status(&system);
        let o = service(&v, "once");
        (o["alive"] == false && o["restarts"] == 0).then_some(())
    });

    let out = homearm(&["down", "--system", &system, "--json"]);
    assert!(
        out.status.success(),
        "down: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let down: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(down["was_running"], true);
    assert_eq!(down["residue"], serde_json::json!([]));
    assert_eq!(residue(&prefix), Vec::<String>::new());
    // The spares went with the system (reaped by the supervisor: no process, not even a zombie).
    for p in spares {
        assert!(
            !Path::new(&format!("/proc/{p}")).exists(),
            "spare {p} outlived down"
        );
    }
    let v = status(&system);
    assert_eq!(v["running"], false);
    assert_eq!(v["services"], serde_json::json!([]));
    // down twice is harmless.
    assert!(homearm(&["down", "--system", &system]).status.success());
}

#[test]
fn bad_system_files_exit_2_naming_the_field() {
    let prefix = unique_prefix("bad");
    let dir = Scratch::new(&prefix);
    let cases: [(&str, &[&str]); 7] = [
        // A path, not a bare name: a bare name missing next to `homearm` in a cargo target
        // folder makes `homearm up` build the workspace's binaries first (minutes in CI, and
        // rewriting binaries other tests are running).
        (
            "[[process]]\nname = \"x\"\nbinary = \"/nonexistent/homearm-no-such-binary\"\n",
            &["process[0] ('x').binary", "not found"],
        ),
        ("colour = 3\n", &["colour"]),
        (
            "[[process]]\nname = \"x\"\nbinary = \"homearm-standin\"\nrestart = \"sometimes\"\n",
            &["restart", "sometimes"],
        ),
        (
            "[[process]]\nname = \"x\"\nbinary = \"homearm-standin\"\ncount = 0\n",
            &["count", "1..=32"],
        ),
        (
            "[[process]]\nname = \"x\"\nbinary = \"homearm-standin\"\n[[process]]\nname = \"x\"\nbinary = \"homearm-standin\"\n",
            &["used twice"],
        ),
        (
            "[[process]]\nname = \"x\"\nbinary = \"homearm-standin\"\nrate_hz = -5\n",
            &["rate_hz"],
        ),
        (
            // The body lands in write_system's [supervisor] table.
            "realtime_priority = 50\n",
            &["supervisor.realtime_priority", "0 (ordinary scheduling) to 49"],
        ),
    ];
    for (body, needles) in cases {
        let system = write_system(&dir.0, &prefix, body);
        for cmd in ["up", "status"] {
            let out = homearm(&[cmd, "--system", &system]);
            assert_eq!(out.status.code(), Some(2), "{cmd} with {body}");
            let err = String::from_utf8_lossy(&out.stderr);
            assert!(err.contains("system.toml"), "{err}");
            for n in needles {
                assert!(err.contains(n), "'{n}' missing in: {err}");
            }
        }
    }
    let bad_prefix = dir.0.join("p.toml");
    std::fs::write(&bad_prefix, "[ipc]\nprefix = \"a/b\"\n").unwrap();
    let out = homearm(&["status", "--system", bad_prefix.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("prefix"));
    let out = homearm(&["status", "--system", "/no/such/system.toml"]);
    assert_eq!(out.status.code(), Some(2));
}

#[test]
fn foreground_up_stops_everything_on_ctrl_c() {
    let prefix = unique_prefix("fg");
    let dir = Scratch::new(&prefix);
    let system = write_system(
        &dir.0,
        &prefix,
        "[[process]]\nname = \"talker\"\nbinary = \"homearm-standin\"\nargs = [\"talk\"]\n\
         [[process]]\nname = \"listener\"\nbinary = \"homearm-standin\"\nargs = [\"listen\"]\n",
    );
    let mut sup = std::process::Command::new(homearm_e2e::bin_dir().join("homearm"))
        .args(["up", "--system", &system])
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let pids: Vec<u64> = wait_for("both services heartbeating", WATCHDOG, || {
        let v = status(&system);
        let s = v["services"].as_array()?;
        (s.len() == 2 && s.iter().all(|x| x["last_heartbeat_ms_ago"].is_u64()))
            .then(|| s.iter().map(|x| x["pid"].as_u64().unwrap()).collect())
    });
    // SAFETY: SIGINT to the supervisor this test started, as a terminal's Ctrl-C would.
    unsafe { libc::kill(sup.id() as i32, libc::SIGINT) };
    let code = wait_for("the supervisor to exit", WATCHDOG, || sup.try_wait().unwrap());
    assert!(code.success(), "exit status {code:?}");
    let mut err = String::new();
    std::io::Read::read_to_string(sup.stderr.as_mut().unwrap(), &mut err).unwrap();
    assert!(err.contains("stopped"), "{err}");
    for p in pids {
        assert!(
            !std::path::Path::new(&format!("/proc/{p}")).exists(),
            "service {p} still runs"
        );
    }
    // The services shut down cleanly on SIGTERM (exit 0), as their logs say.
    let log = std::fs::read_to_string(dir.0.join("state/logs/talker.log")).unwrap();
    assert!(log.contains("stopped (Signal)"), "{log}");
    assert_eq!(residue(&prefix), Vec::<String>::new());
}
