//! Helpers for end-to-end tests: unique prefixes, scratch folders, the `homearm` binary, watchdogs.

use std::path::{Path, PathBuf};

use homearm_ipc_types::Payload;
use homearm_ipc_types::replay::{ReplayError, ReplayMessage, ReplayService};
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

/// A system of the sim (on the kitchen table) and perception alone, without warm spares, under
/// its own prefix in `dir`; its path.
pub fn sim_and_perception_system(dir: &Path, prefix: &str) -> String {
    let config = repo().join("config").display().to_string();
    let scene = repo()
        .join("config/scenes/kitchen_table.toml")
        .display()
        .to_string();
    let path = dir.join("system.toml");
    std::fs::write(
        &path,
        format!(
            "[ipc]\nprefix = \"{prefix}\"\n[supervisor]\nstate_dir = \"state\"\nwarm_spares = false\n\
             [[process]]\nname = \"sim\"\nbinary = \"homearm-sim\"\nargs = [\"--config\", {config:?}, \"--scene\", {scene:?}]\n\
             [[process]]\nname = \"perception\"\nbinary = \"homearm-perception\"\nargs = [\"--config\", {config:?}]\n"
        ),
    )
    .unwrap();
    path.display().to_string()
}

/// The topics a sim replay reads and compares.
pub const SIM_TOPICS: [&str; 7] = [
    "sim/joint_state",
    "sim/hand_range",
    "sim/ground_truth",
    "sim/trajectory_status",
    "sim/applied",
    "sim/cmd/joint_trajectory",
    "sim/cmd/hand",
];

/// Watchdog of [`record_sim_run`].
const SIM_RUN_WATCHDOG: std::time::Duration = std::time::Duration::from_secs(60);

/// A `homearm-sim` process that is killed if still running when dropped.
pub struct SimProcess(pub std::process::Child);

impl Drop for SimProcess {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Records a `homearm-sim` run under `prefix` into `file`, from before its start to after its
/// end (it runs `duration_s` in real time), with commands sent while it runs: a too-fast
/// trajectory (rejected), a good one, the hand closing on nothing and opening while the arm moves
/// (at 4, 12, 32 and 60% of the run). Returns when the sim has stopped.
pub fn record_sim_run(prefix: &str, file: &Path, duration_s: f64) {
    use homearm_ipc_types::Source;
    use homearm_ipc_types::command::{HandCommand, HandMode, JointTrajectory};
    use homearm_ipc_types::sim::{Arm, CommandApplied, JointState};
    use homearm_runtime::{ENV_PREFIX, IpcConfig, Runtime};
    use std::process::Command;
    use std::time::Instant;
    let config = repo().join("config");
    let robot = homearm_urdf::Robot::from_settings(&config.join("robot.toml")).unwrap();
    let hang = robot.named_config("right_arm", "hang").unwrap().to_vec();
    let wing = robot.named_config("right_arm", "wing").unwrap().to_vec();
    let rt = Runtime::new(&IpcConfig::new(prefix), "sim-run-recorder", Source::Tool, 0).unwrap();
    let commands = rt
        .publisher::<JointTrajectory>(&rt.names.joint_trajectory())
        .unwrap();
    let hands = rt.publisher::<HandCommand>(&rt.names.hand_command()).unwrap();
    let hand = |mode: HandMode| {
        hands
            .publish(&rt.clock, 0, |h| {
                h.arm = Arm::Right as u32;
                h.mode = mode as u32;
                h.closure_rad = if mode == HandMode::Open { -0.3 } else { 1.4 };
                h.max_effort_nm = 1.0;
            })
            .unwrap()
    };
    let topics = SIM_TOPICS.map(String::from);
    let mut sim: Option<SimProcess> = None;
    let (mut last_state, mut applied, mut sent) = (0u64, 0usize, 0usize);
    let last_expected = (duration_s * 1000.0) as u64;
    // The last message of each periodic topic the run publishes (joint state 1 kHz, hand range
    // 100 Hz, ground truth 10 Hz, status 50 Hz): the recording is complete when all are in.
    let mut last_seq = std::collections::BTreeMap::<String, u64>::new();
    let ends = [
        ("sim/joint_state", last_expected),
        ("sim/hand_range", last_expected / 10),
        ("sim/ground_truth", last_expected / 100),
        ("sim/trajectory_status", last_expected / 20),
    ];
    let t0 = Instant::now();
    homearm_cli::recording::record(&IpcConfig::new(prefix), file, &topics, None, |m| {
        // The recorder listens first; then the sim starts, from its first step on record.
        if sim.is_none() {
            let child = Command::new(bin_dir().join("homearm-sim"))
                .args(["--config", config.to_str().unwrap()])
                .args(["--duration", &duration_s.to_string()])
                .env(ENV_PREFIX, prefix)
                .spawn()
                .expect("homearm-sim starts");
            sim = Some(SimProcess(child));
        }
        if let Some((topic, bytes)) = m {
            if let Some(h) = homearm_ipc_types::Header::read_from(bytes)
                && let Some((t, _)) = ends.iter().find(|(t, _)| topic.ends_with(t))
            {
                let e = last_seq.entry(t.to_string()).or_default();
                *e = (*e).max(h.seq);
            }
            if topic.ends_with("sim/joint_state") {
                last_state = JointState::from_bytes(bytes).expect("a joint state").header.seq;
            }
            if topic.ends_with("sim/applied") {
                assert!(CommandApplied::from_bytes(bytes).is_some_and(|a| a.validate().is_ok()));
                applied += 1;
            }
        }
        // Commands at points of the run: a too-fast trajectory (rejected), a good one, the hand
        // closing on nothing and opening while the arm moves.
        let at = |share: f64| (share * duration_s * 1000.0) as u64;
        let plan = [(at(0.04), 0), (at(0.12), 1), (at(0.32), 2), (at(0.6), 3)];
        if sent < plan.len() && last_state >= plan[sent].0 {
            match plan[sent].1 {
                0 => commands
                    .publish(&rt.clock, 0, |t| smooth_trajectory(1, &hang, &wing, 0.1, t))
                    .unwrap(),
                1 => commands
                    .publish(&rt.clock, 0, |t| smooth_trajectory(2, &hang, &wing, 1.5, t))
                    .unwrap(),
                2 => hand(HandMode::Close),
                _ => hand(HandMode::Open),
            }
            sent += 1;
        }
        if t0.elapsed() > SIM_RUN_WATCHDOG {
            panic!("watchdog: joint state {last_state}, {applied} commands applied");
        }
        applied == plan.len() && ends.iter().all(|(t, n)| last_seq.get(*t) == Some(n))
    })
    .unwrap();
    // The sim stops by itself after its duration.
    let status = sim.take().unwrap().0.wait().unwrap();
    assert!(status.success(), "{status}");

    drop((commands, hands, rt));
}

/// Where [`record_default_pick`] writes the pick's own trace (`homearm pick --record`).
pub fn pick_trace(dir: &Path) -> PathBuf {
    dir.join("pick-trace.mcap")
}

/// Records every topic of a system under `prefix` (its files in `dir`) while it starts, picks the
/// default kitchen table's bottle (asserted lifted) and stops: a whole-system recording as the
/// README makes one, and the pick's own trace at [`pick_trace`]. Returns the recording's path.
pub fn record_default_pick(prefix: &str, dir: &Path) -> PathBuf {
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::sync::{Arc, mpsc};
    let config = repo().join("config");
    let sys = pipeline_system(dir, prefix, &config.join("scenes/kitchen_table.toml"));
    let file = dir.join("pick.mcap");
    // The recorder subscribes to every topic before the system starts, and stops after it did.
    let stop = Arc::new(AtomicBool::new(false));
    let (ready_tx, ready_rx) = mpsc::channel();
    let recorder = {
        let (stop, file) = (stop.clone(), file.clone());
        let ipc = homearm_runtime::IpcConfig::new(prefix);
        std::thread::spawn(move || {
            let mut told = false;
            homearm_cli::recording::record(&ipc, &file, &[], None, |_| {
                if !told {
                    told = ready_tx.send(()).is_ok();
                }
                stop.load(Ordering::Relaxed)
            })
        })
    };
    ready_rx
        .recv_timeout(std::time::Duration::from_secs(60))
        .expect("watchdog: the recorder started");
    let cfg = config.to_str().expect("utf-8 path");
    assert!(homearm(&["up", "--detach", "--system", &sys]).status.success());
    let trace = pick_trace(dir);
    let trace = trace.to_str().expect("utf-8 path");
    let plot = dir.join("pick.png");
    let out = homearm(&[
        "pick",
        "--system",
        &sys,
        "--config",
        cfg,
        "--json",
        "--record",
        trace,
        "--plot",
        plot.to_str().expect("utf-8 path"),
    ]);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("pick prints JSON");
    assert_eq!(v["outcome"], "Success", "{v}");
    let (w, h) = png_size(&plot);
    assert!(w >= 1200 && h >= 600, "{w} x {h}");
    assert!(homearm(&["down", "--system", &sys]).status.success());
    stop.store(true, Ordering::Relaxed);
    recorder
        .join()
        .expect("the recorder thread")
        .expect("the recording is written");
    file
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
    /// before its `homearm down`), then removes the folder; a failed test's folder stays when
    /// `HOMEARM_E2E_KEEP` is set (for looking at its recordings).
    fn drop(&mut self) {
        let system = self.0.join("system.toml");
        if system.exists() {
            let _ = homearm(&["down", "--system", &system.to_string_lossy()]);
        }
        if std::thread::panicking() && std::env::var_os("HOMEARM_E2E_KEEP").is_some() {
            eprintln!("kept {}", self.0.display());
            return;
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
    fn handle(&mut self, input: &ReplayMessage) -> Result<Vec<ReplayMessage>, ReplayError> {
        let ping =
            Ping::from_bytes(&input.data).ok_or_else(|| ReplayError::input(&input.topic, "not a ping"))?;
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
            epoch: 0,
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

/// Width and height of a PNG file (from its IHDR chunk).
pub fn png_size(path: &Path) -> (u32, u32) {
    let b = std::fs::read(path).expect("the PNG is written");
    assert_eq!(&b[1..4], b"PNG", "{} is a PNG", path.display());
    let be = |o: usize| u32::from_be_bytes(b[o..o + 4].try_into().expect("4 bytes"));
    (be(16), be(20))
}
