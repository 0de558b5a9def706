//! Golden recordings (`tests/golden/*.mcap`): small recordings of each replayable service's inputs
//! and outputs, made once and checked in, replayed with `homearm replay --check`. Same-run replay
//! tests prove determinism; these catch a change of behaviour: a deliberate one regenerates them
//! with
//!
//! ```sh
//! cargo test --release -p homearm-e2e --test golden -- --ignored regenerate_golden_recordings
//! ```
//!
//! which records a short sim run (`sim.mcap`) and a whole default pick, from which it keeps, for
//! each other service, its own topics and heartbeats up to its first outputs; the pick's own
//! trace (`homearm pick --record`) is `pick.mcap`.

use std::path::{Path, PathBuf};

use homearm_cli::recording::{Recorded, read_recording, registry, strip_prefix, write_recording};
use homearm_e2e::{
    Scratch, pick_trace, record_default_pick, record_sim_run, replay_matches, repo, unique_prefix,
};
use homearm_ipc_types::Payload;
use homearm_ipc_types::replay::ReplayService;
use homearm_ipc_types::system::Heartbeat;

/// The services a golden recording is cut from a whole pick for, with how many of their first
/// outputs (on their first output topic) it keeps. The planner members' goldens are those of the
/// members that answered the pick's race (the loser may have been killed first).
const SLICED: [(&str, usize); 4] = [
    ("perception", 2),
    ("grasp-ik", 1),
    ("planner-straight", 1),
    ("planner-wing", 1),
];

fn golden_dir() -> PathBuf {
    repo().join("tests/golden")
}

/// Every golden recording in `dir`, by service (the file's stem).
fn goldens(dir: &Path) -> Vec<(String, PathBuf)> {
    let mut v: Vec<(String, PathBuf)> = std::fs::read_dir(dir)
        .expect("the golden folder exists")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "mcap"))
        .map(|p| (p.file_stem().unwrap().to_string_lossy().to_string(), p))
        .collect();
    v.sort();
    v
}

#[test]
fn golden_recordings_replay_clean() {
    check_goldens(&golden_dir());
}

/// Every service's golden recording in `dir` is there and replays clean to some output.
fn check_goldens(dir: &Path) {
    let config = repo().join("config");
    let all = goldens(dir);
    let names: Vec<&str> = all.iter().map(|(n, _)| n.as_str()).collect();
    for needed in ["sim", "perception", "grasp-ik", "pick"] {
        assert!(
            names.contains(&needed),
            "no golden recording of {needed}: regenerate (see this file's doc)"
        );
    }
    assert!(
        names.iter().any(|n| n.starts_with("planner-")),
        "no planner member's golden"
    );
    for (service, file) in &all {
        let report = replay_matches(file, service, &config);
        let produced: u64 = report["produced"]
            .as_object()
            .unwrap()
            .values()
            .map(|n| n.as_u64().unwrap())
            .sum();
        assert!(
            produced > 0,
            "{service}: the golden recording replays to nothing: {report}"
        );
    }
}

/// Slack on the cut's source stamp, ns: more than perception's joint-state match (5 ms), less than
/// a frame period.
const CUT_SLACK_NS: u64 = 10_000_000;

fn source_stamp(m: &Recorded) -> u64 {
    homearm_ipc_types::Header::read_from(&m.data).map_or(u64::MAX, |h| h.source_stamp_ns)
}

/// The part of a whole recording that replays `service` up to its `keep`-th output (on its first
/// output topic): its input and output messages whose source stamp (the sensor data or request
/// they derive from) is at most that output's (plus [`CUT_SLACK_NS`]), and its own heartbeats
/// until a little after them (so the instance is not taken to have ended). Replay then produces
/// exactly the outputs kept. `None` when the service published fewer outputs.
fn slice(recording: &[Recorded], svc: &dyn ReplayService, keep: usize) -> Option<Vec<Recorded>> {
    let service = svc.name();
    let (inputs, outputs) = (svc.inputs(), svc.outputs());
    let cut = recording
        .iter()
        .filter(|m| strip_prefix(&m.topic) == outputs[0] && svc.owns(outputs[0], &m.data))
        .nth(keep - 1)
        .map(source_stamp)?
        + CUT_SLACK_NS;
    let mine = |m: &Recorded| {
        let t = strip_prefix(&m.topic);
        (inputs.contains(&t) || outputs.contains(&t)) && source_stamp(m) <= cut
    };
    let last = recording.iter().filter(|m| mine(m)).map(|m| m.log_time).max()?;
    let own_heartbeat = |m: &Recorded| {
        strip_prefix(&m.topic) == "system/heartbeat"
            && Heartbeat::from_bytes(&m.data).is_some_and(|h| h.name.as_str() == Some(service))
            && m.log_time <= last + 100_000_000
    };
    Some(
        recording
            .iter()
            .filter(|m| mine(m) || own_heartbeat(m))
            .cloned()
            .collect(),
    )
}

#[test]
#[ignore = "regenerates tests/golden/ after a deliberate behaviour change (see the file's doc)"]
fn regenerate_golden_recordings() {
    // The recorder can miss a large message under load (an obstacle mesh, in about one run of
    // eight: its subscriber holds two), which the replay of that cut then reports as an output
    // the recording lacks: such a recording is made again, up to three times.
    for attempt in 1..=3 {
        let made = std::panic::catch_unwind(make_goldens);
        match made {
            Ok(()) => return,
            Err(_) if attempt < 3 => eprintln!("attempt {attempt} failed (above): recording again"),
            Err(e) => std::panic::resume_unwind(e),
        }
    }
}

/// Records and cuts every golden recording in a scratch folder, checks them there, and only then
/// puts them in tests/golden (a failed run leaves it as it was).
fn make_goldens() {
    let prefix = unique_prefix("golden");
    let dir = Scratch::new(&prefix);
    let fresh = dir.0.join("golden");
    std::fs::create_dir_all(&fresh).unwrap();
    record_sim_run(&prefix, &fresh.join("sim.mcap"), 1.0);
    let whole = read_recording(&record_default_pick(&prefix, &dir.0)).unwrap();
    std::fs::copy(pick_trace(&dir.0), fresh.join("pick.mcap")).unwrap();
    let services = registry(&repo().join("config")).unwrap();
    for (service, keep) in SLICED {
        let svc = services
            .iter()
            .find(|s| s.name() == service)
            .expect("a replayable service");
        let part = slice(&whole, svc.as_ref(), keep);
        assert!(
            part.is_some() || service.starts_with("planner-"),
            "{service} published nothing"
        );
        if let Some(part) = part {
            write_recording(&fresh.join(format!("{service}.mcap")), &part).unwrap();
        }
    }
    check_goldens(&fresh);
    std::fs::create_dir_all(golden_dir()).unwrap();
    for (_, old) in goldens(&golden_dir()) {
        std::fs::remove_file(old).unwrap();
    }
    for (service, file) in goldens(&fresh) {
        std::fs::copy(&file, golden_dir().join(format!("{service}.mcap"))).unwrap();
    }
}
