//! Helpers for end-to-end tests: unique prefixes, scratch folders, the `homearm` binary, watchdogs.

use std::path::{Path, PathBuf};

use homearm_ipc_types::Payload;
use homearm_ipc_types::replay::{ReplayMessage, ReplayService};
use homearm_ipc_types::system::Ping;
use std::process::{Command, Output};

pub use homearm_test_support::{config_dir, repo, third_party_robot, unique_prefix, wait_for};

/// The folder holding the workspace's binaries (`target/release`), from this test's own path.
pub fn bin_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    // target/release/deps/<test>-<hash> -> target/release
    exe.parent()
        .and_then(Path::parent)
        .expect("target dir")
        .to_path_buf()
}

/// Runs `homearm` with arguments.
pub fn homearm(args: &[&str]) -> Output {
    Command::new(bin_dir().join("homearm"))
        .args(args)
        .output()
        .expect("homearm runs")
}

/// A system file for the whole pipeline (sim, perception, grasp-ik, the straight and wing
/// planner seeds) under its own prefix, on `scene`, in `dir`; its path.
pub fn pipeline_system(dir: &Path, prefix: &str, scene: &Path) -> String {
    let config = repo().join("config").display().to_string();
    let scene = scene.display().to_string();
    let path = dir.join("system.toml");
    std::fs::write(
        &path,
        format!(
            "[ipc]\nprefix = \"{prefix}\"\n[supervisor]\nstate_dir = \"state\"\n\
             [[process]]\nname = \"sim\"\nbinary = \"homearm-sim\"\nargs = [\"--config\", {config:?}, \"--scene\", {scene:?}]\n\
             [[process]]\nname = \"perception\"\nbinary = \"homearm-perception\"\nargs = [\"--config\", {config:?}]\n\
             [[process]]\nname = \"grasp-ik\"\nbinary = \"homearm-grasp-ik\"\nargs = [\"--config\", {config:?}, \"--scene\", {scene:?}]\n\
             [[process]]\nname = \"planner\"\nbinary = \"homearm-planner\"\nargs = [\"--config\", {config:?}, \"--scene\", {scene:?}]\n\
             seeds = [\"straight\", \"wing\"]\n"
        ),
    )
    .unwrap();
    path.display().to_string()
}

/// A scratch folder removed on drop.
pub struct Scratch(pub PathBuf);

impl Scratch {
    pub fn new(prefix: &str) -> Self {
        let d = std::env::temp_dir().join(format!("homearm-e2e-{prefix}"));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).expect("scratch dir");
        Self(d)
    }
}

impl Drop for Scratch {
    /// Stops the system of the folder's `system.toml`, if one still runs (a test that failed
    /// before its `homearm down`), then removes the folder.
    fn drop(&mut self) {
        let system = self.0.join("system.toml");
        if system.exists() {
            let _ = homearm(&["down", "--system", &system.to_string_lossy()]);
        }
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// The stand-in relay's logic: a pong whose payload is the ping's, with element 1 set to the sum
/// of the ping's elements. Plain function, used by the live stand-in and by replay alike.
pub fn relay_step(ping: &Ping, pong: &mut Ping) {
    pong.payload = ping.payload;
    pong.payload[1] = ping.payload.iter().fold(0u64, |a, b| a.wrapping_add(*b));
}

/// The relay as a replayable service: `tool/ping` in, `tool/pong` out, stamped with the sim clock
/// (the ping's stamp), as the live relay does.
pub struct RelayReplay {
    seq: u64,
}

impl RelayReplay {
    pub fn new() -> Self {
        Self { seq: 0 }
    }
}

impl Default for RelayReplay {
    fn default() -> Self {
        Self::new()
    }
}

impl ReplayService for RelayReplay {
    fn name(&self) -> &'static str {
        "standin-relay"
    }
    fn inputs(&self) -> Vec<&'static str> {
        vec!["tool/ping"]
    }
    fn outputs(&self) -> Vec<&'static str> {
        vec!["tool/pong"]
    }
    fn handle(&mut self, input: &ReplayMessage) -> Result<Vec<ReplayMessage>, String> {
        let ping = Ping::from_bytes(&input.data).ok_or("not a ping")?;
        if ping.validate().is_err() {
            return Ok(Vec::new());
        }
        let mut pong = Ping::boxed_zeroed();
        self.seq += 1;
        pong.header = homearm_ipc_types::Header {
            seq: self.seq,
            stamp_ns: ping.header.stamp_ns,
            source_stamp_ns: ping.header.stamp_ns,
            source: homearm_ipc_types::Source::Tool as u32,
            instance: 0,
            publisher_pid: 0,
            _pad: 0,
        };
        relay_step(&ping, &mut pong);
        Ok(vec![ReplayMessage {
            topic: "tool/pong".into(),
            time_ns: input.time_ns,
            data: pong.as_bytes().to_vec(),
        }])
    }
}

/// `homearm replay FILE --service NAME --check --json --config CONFIG`, which must succeed with no
/// differences: its report.
pub fn replay_matches(file: &Path, service: &str, config: &Path) -> serde_json::Value {
    let out = homearm(&[
        "replay",
        file.to_str().expect("utf-8 path"),
        "--service",
        service,
        "--check",
        "--json",
        "--config",
        config.to_str().expect("utf-8 path"),
    ]);
    let report: serde_json::Value = serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&out.stderr)));
    assert!(out.status.success(), "{report}");
    assert_eq!(report["differences"], serde_json::json!([]), "{report}");
    report
}

/// A smooth (cubic) right-arm trajectory from `from` to `to` (group order) over `secs`, 60 points.
pub fn smooth_trajectory(
    id: u64,
    from: &[f64],
    to: &[f64],
    secs: f64,
    t: &mut homearm_ipc_types::command::JointTrajectory,
) {
    t.trajectory_id = id;
    t.group = homearm_ipc_types::command::Group::RightArm as u32;
    t.n_joints = 7;
    let n = 60;
    t.n_points = n as u32;
    for i in 0..n {
        let u = i as f64 / (n - 1) as f64;
        let s = 3.0 * u * u - 2.0 * u * u * u;
        let ds = (6.0 * u - 6.0 * u * u) / secs;
        t.time_s[i] = u * secs;
        for k in 0..7 {
            t.positions[i][k] = from[k] + (to[k] - from[k]) * s;
            t.velocities[i][k] = (to[k] - from[k]) * ds;
        }
    }
}
