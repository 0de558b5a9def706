//! The replay contract on a real whole-system recording, as the README shows it: every topic
//! recorded while the system starts, picks the bottle and stops; then each service that ran
//! (sim, perception, grasp-ik, both planner seeds) replays clean with `homearm replay --check`:
//! what its live instances saw, dropped, or were killed before finishing is part of the contract.
//! The pick itself replays from the trace `homearm pick --record` wrote.

use homearm_e2e::{Scratch, homearm, pick_trace, record_default_pick, replay_matches, repo, unique_prefix};

#[test]
fn a_recorded_pick_replays_clean_for_every_service() {
    let prefix = unique_prefix("wholereplay");
    let dir = Scratch::new(&prefix);
    let config = repo().join("config");
    let cfg = config.to_str().unwrap();
    let file = record_default_pick(&prefix, &dir.0);
    let file = file.to_str().unwrap();
    let mut lives_of_members = 0;
    for service in [
        "sim",
        "perception",
        "grasp-ik",
        "planner-straight",
        "planner-wing",
    ] {
        let r = replay_matches(std::path::Path::new(file), service, &config);
        let produced: u64 = r["produced"]
            .as_object()
            .unwrap()
            .values()
            .map(|n| n.as_u64().unwrap())
            .sum();
        assert!(produced > 0, "{service} replayed to nothing: {r}");
        if service.starts_with("planner") {
            lives_of_members += r["lives"].as_u64().unwrap();
        }
    }
    let r = replay_matches(&pick_trace(&dir.0), "pick", &config);
    for topic in [
        "grasp_ik/request",
        "planner/request",
        "sim/cmd/hand",
        "sim/cmd/joint_trajectory",
    ] {
        assert!(
            r["produced"][topic].as_u64().unwrap_or(0) > 0,
            "pick published no {topic}: {r}"
        );
    }
    // Each member lived at least once (twice when it lost the race while still working: killed,
    // then restarted).
    assert!(lives_of_members >= 2, "{lives_of_members}");
    // A service that did not run while recording is refused, not compared.
    let out = homearm(&[
        "--config",
        cfg,
        "replay",
        file,
        "--service",
        "planner-birrt",
        "--check",
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("did not run while recording"));
}
