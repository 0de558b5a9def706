//! The sim process recorded from its start to its end, in real time, with commands sent while it
//! runs (a trajectory too fast, a good one, hand commands): `homearm replay --service sim
//! --check` re-runs the sim as fast as possible on the recorded commands, each at the step the
//! sim said it took effect, and gives the same joint-state, hand-range, ground-truth and
//! trajectory-status streams.

use homearm_test_support::repo;
use std::process::{Child, Command};
use std::time::{Duration, Instant};

use homearm_e2e::{Scratch, bin_dir, homearm, replay_matches, smooth_trajectory, unique_prefix};
use homearm_ipc_types::Payload;
use homearm_ipc_types::Source;
use homearm_ipc_types::command::{HandCommand, HandMode, JointTrajectory};
use homearm_ipc_types::sim::{Arm, CommandApplied, JointState};
use homearm_runtime::{ENV_PREFIX, IpcConfig, Runtime};

const WATCHDOG: Duration = Duration::from_secs(60);
/// Simulated (and, in real time, wall) seconds the sim runs.
const DURATION_S: f64 = 2.5;

struct Sim(Child);

impl Drop for Sim {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

#[test]
fn sim_replays_its_recorded_stream() {
    let prefix = unique_prefix("simrep");
    let dir = Scratch::new(&prefix);
    let config = repo().join("config");
    let robot = homearm_urdf::Robot::from_settings(&config.join("robot.toml")).unwrap();
    let hang = robot.named_config("right_arm", "hang").unwrap().to_vec();
    let wing = robot.named_config("right_arm", "wing").unwrap().to_vec();
    let rt = Runtime::new(&IpcConfig::new(&prefix), "sim-replay-test", Source::Tool, 0).unwrap();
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
    let file = dir.0.join("sim.mcap");
    let topics = [
        "sim/joint_state",
        "sim/hand_range",
        "sim/ground_truth",
        "sim/trajectory_status",
        "sim/applied",
        "sim/cmd/joint_trajectory",
        "sim/cmd/hand",
    ]
    .map(String::from);
    let mut sim: Option<Sim> = None;
    let (mut last_state, mut applied, mut sent) = (0u64, 0usize, 0usize);
    let last_expected = (DURATION_S * 1000.0) as u64;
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
    homearm_cli::recording::record(&IpcConfig::new(&prefix), &file, &topics, |m| {
        // The recorder listens first; then the sim starts, from its first step on record.
        if sim.is_none() {
            let child = Command::new(bin_dir().join("homearm-sim"))
                .args(["--config", config.to_str().unwrap()])
                .args(["--duration", &DURATION_S.to_string()])
                .env(ENV_PREFIX, &prefix)
                .spawn()
                .expect("homearm-sim starts");
            sim = Some(Sim(child));
        }
        if let Some((topic, bytes)) = m {
            if let Some(h) = homearm_cli::recording::header_of(bytes)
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
        let plan = [(100, 0), (300, 1), (800, 2), (1500, 3)];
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
        if t0.elapsed() > WATCHDOG {
            panic!("watchdog: joint state {last_state}, {applied} commands applied");
        }
        applied == plan.len() && ends.iter().all(|(t, n)| last_seq.get(*t) == Some(n))
    })
    .unwrap();
    // The sim stops by itself after its duration.
    let status = sim.take().unwrap().0.wait().unwrap();
    assert!(status.success(), "{status}");

    let report = replay_matches(&file, "sim", &config);
    assert_eq!(report["produced"]["sim/joint_state"], last_expected, "{report}");
    assert_eq!(report["produced"]["sim/applied"], 4, "{report}");
    assert_eq!(
        report["produced"]["sim/ground_truth"],
        last_expected / 100,
        "{report}"
    );

    // Recorded from mid-run: the replay cannot know the sim's state, says so, exits 2.
    let late = dir.0.join("late.mcap");
    let mut sim = Sim(Command::new(bin_dir().join("homearm-sim"))
        .args(["--config", config.to_str().unwrap(), "--duration", "1"])
        .env(ENV_PREFIX, &prefix)
        .spawn()
        .expect("homearm-sim starts"));
    let states = rt.subscriber::<JointState>(&rt.names.joint_state()).unwrap();
    homearm_e2e::wait_for("the sim under way", WATCHDOG, || {
        states.latest().unwrap().filter(|s| s.header.seq > 50).map(|_| ())
    });
    let t0 = Instant::now();
    homearm_cli::recording::record(&IpcConfig::new(&prefix), &late, &topics, |m| {
        if t0.elapsed() > WATCHDOG {
            panic!("watchdog: recording the late run");
        }
        m.is_some_and(|(t, _)| t.ends_with("sim/joint_state"))
    })
    .unwrap();
    let _ = sim.0.wait();
    let out = homearm(&[
        "replay",
        late.to_str().unwrap(),
        "--service",
        "sim",
        "--check",
        "--config",
        config.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("late.mcap") && err.contains("from the sim's start"),
        "{err}"
    );
    drop((commands, hands, states, rt));
}
