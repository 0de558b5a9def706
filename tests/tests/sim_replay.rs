//! The sim process recorded from its start to its end, in real time, with commands sent while it
//! runs (a trajectory too fast, a good one, hand commands): `homearm replay --service sim
//! --check` re-runs the sim as fast as possible on the recorded commands, each at the step the
//! sim said it took effect, and gives the same joint-state, hand-range, ground-truth and
//! trajectory-status streams.

use std::process::Command;
use std::time::{Duration, Instant};

use homearm_e2e::{
    SIM_TOPICS, Scratch, SimProcess, bin_dir, homearm, record_sim_run, replay_matches, repo, unique_prefix,
};
use homearm_ipc_types::Source;
use homearm_ipc_types::sim::JointState;
use homearm_runtime::{ENV_PREFIX, IpcConfig, Runtime};

const WATCHDOG: Duration = Duration::from_secs(60);
/// Simulated (and, in real time, wall) seconds the sim runs.
const DURATION_S: f64 = 2.5;

#[test]
fn sim_replays_its_recorded_stream() {
    let prefix = unique_prefix("simrep");
    let dir = Scratch::new(&prefix);
    let config = repo().join("config");
    let file = dir.0.join("sim.mcap");
    let last_expected = (DURATION_S * 1000.0) as u64;
    record_sim_run(&prefix, &file, DURATION_S);

    let report = replay_matches(&file, "sim", &config);
    assert_eq!(report["produced"]["sim/joint_state"], last_expected, "{report}");
    assert_eq!(report["produced"]["sim/applied"], 4, "{report}");
    assert_eq!(
        report["produced"]["sim/ground_truth"],
        last_expected / 100,
        "{report}"
    );

    // Recorded from mid-run: the replay cannot know the sim's state, says so, exits 2.
    let rt = Runtime::new(&IpcConfig::new(&prefix), "sim-replay-test", Source::Tool, 0).unwrap();
    let topics = SIM_TOPICS.map(String::from);
    let late = dir.0.join("late.mcap");
    let mut sim = SimProcess(
        Command::new(bin_dir().join("homearm-sim"))
            .args(["--config", config.to_str().unwrap(), "--duration", "1"])
            .env(ENV_PREFIX, &prefix)
            .spawn()
            .expect("homearm-sim starts"),
    );
    let states = rt.subscriber::<JointState>(&rt.names.joint_state()).unwrap();
    homearm_e2e::wait_for("the sim under way", WATCHDOG, || {
        states.latest().unwrap().filter(|s| s.header.seq > 50).map(|_| ())
    });
    let t0 = Instant::now();
    homearm_cli::recording::record(&IpcConfig::new(&prefix), &late, &topics, None, |m| {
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
    drop((states, rt));
    // iceoryx2's global management segment outlives the nodes: remove this test's files.
    homearm_supervisor::cleanup::remove_residue(&IpcConfig::new(&prefix));
}
