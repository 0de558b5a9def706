//! The simulator as a process under the supervisor: joint state and depth frames over iceoryx2,
//! a trajectory command executed, bad commands rejected with faults and counted.

use homearm_test_support::repo;
use std::time::Duration;

use homearm_e2e::{Scratch, homearm, smooth_trajectory, unique_prefix, wait_for};
use homearm_ipc_types::Source;
use homearm_ipc_types::command::JointTrajectory;
use homearm_ipc_types::sim::{DepthFrame, ExecutionState, JointState, TrajectoryStatus};
use homearm_ipc_types::system::Fault;
use homearm_runtime::{IpcConfig, Runtime};

const WATCHDOG: Duration = Duration::from_secs(30);

/// A system of one sim in the kitchen scene, with `extra` arguments, started; its system file.
fn start_sim(prefix: &str, dir: &Scratch, extra: &str) -> String {
    let system = dir.0.join("system.toml");
    let scene = repo().join("config/scenes/kitchen_table.toml");
    std::fs::write(
        &system,
        format!(
            "[ipc]\nprefix = \"{prefix}\"\n[supervisor]\nstate_dir = \"state\"\n\
             [[process]]\nname = \"sim\"\nbinary = \"homearm-sim\"\nargs = [\"--scene\", {:?}, \"--config\", {:?}{extra}]\n",
            scene.display().to_string(),
            repo().join("config").display().to_string()
        ),
    )
    .unwrap();
    let system = system.to_str().unwrap().to_string();
    let out = homearm(&["up", "--detach", "--system", &system]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    system
}

/// The test's ports on a sim system (the runtime last, so it is dropped after them).
struct Ports {
    states: homearm_runtime::Subscriber<JointState>,
    status: homearm_runtime::Subscriber<TrajectoryStatus>,
    faults: homearm_runtime::Subscriber<Fault>,
    commands: homearm_runtime::Publisher<JointTrajectory>,
    rt: Runtime,
}

impl Ports {
    fn open(prefix: &str) -> Self {
        let rt = Runtime::new(&IpcConfig::new(prefix), "sim-test", Source::Tool, 0).unwrap();
        Self {
            states: rt.subscriber(&rt.names.joint_state()).unwrap(),
            status: rt.subscriber(&rt.names.trajectory_status()).unwrap(),
            faults: rt.subscriber(&rt.names.fault()).unwrap(),
            commands: rt.publisher(&rt.names.joint_trajectory()).unwrap(),
            rt,
        }
    }
}

#[test]
fn sim_process_streams_state_and_executes_commands() {
    let prefix = unique_prefix("sim");
    let dir = Scratch::new(&prefix);
    // Kinematic objects: straight from hang to wing the open fingers sweep the table's edge,
    // which with physics (the next test) is a collision.
    let system = start_sim(&prefix, &dir, ", \"--physics\", \"false\"");
    let system = system.as_str();

    let robot = homearm_urdf::Robot::from_settings(&repo().join("config/robot.toml")).unwrap();
    let arm = robot.group("right_arm").unwrap();
    let Ports {
        states,
        status,
        faults,
        commands,
        rt,
    } = Ports::open(&prefix);
    let depth = rt.subscriber::<DepthFrame>(&rt.names.depth_frame()).unwrap();

    let state = wait_for("a joint state", WATCHDOG, || states.latest().unwrap());
    assert_eq!(state.len as usize, robot.model.dof());
    let here = arm.gather(&state.position[..state.len as usize]);
    let hang = robot.named_config("right_arm", "hang").unwrap();
    assert!(
        here.iter().zip(hang).all(|(a, b)| (a - b).abs() < 0.01),
        "starts at hang: {here:?}"
    );

    let frame = wait_for("a depth frame", WATCHDOG, || depth.latest().unwrap());
    let valid = frame.depth_mm.iter().filter(|&&d| d > 0).count();
    assert!(valid > frame.depth_mm.len() / 2, "{valid} valid pixels");

    // A trajectory that moves too fast: rejected with a fault that says why.
    let wing = robot.named_config("right_arm", "wing").unwrap();
    commands
        .publish(&rt.clock, 0, |t| smooth_trajectory(1, &here, wing, 0.2, t))
        .unwrap();
    let f = wait_for("a rejection fault", WATCHDOG, || {
        let mut got = None;
        faults.receive(|f| got = Some(f.text().to_string())).unwrap();
        got
    });
    assert!(f.contains("rad/s"), "{f}");

    // NaN: dropped at the edge, counted, and said in a fault.
    commands
        .publish(&rt.clock, 0, |t| {
            smooth_trajectory(2, &here, wing, 3.0, t);
            t.positions[5][1] = f64::NAN;
        })
        .unwrap();
    let f = wait_for("an invalid-message fault", WATCHDOG, || {
        let mut got = None;
        faults.receive(|f| got = Some(f.text().to_string())).unwrap();
        got
    });
    assert!(f.contains("dropped") && f.contains("positions[5]"), "{f}");

    // A good one: executed to the end.
    commands
        .publish(&rt.clock, 0, |t| smooth_trajectory(3, &here, wing, 2.0, t))
        .unwrap();
    wait_for("trajectory 3 to succeed", WATCHDOG, || {
        let mut done = None;
        status
            .receive(|s| {
                if s.trajectory_id == 3 && s.state == ExecutionState::Succeeded as u32 {
                    done = Some(());
                }
            })
            .unwrap();
        done
    });
    let end = states.latest().unwrap().unwrap();
    let q = arm.gather(&end.position[..end.len as usize]);
    assert!(
        q.iter().zip(wing).all(|(a, b)| (a - b).abs() < 0.02),
        "at wing: {q:?}"
    );
    let v: serde_json::Value =
        serde_json::from_slice(&homearm(&["status", "--system", system, "--json"]).stdout).unwrap();
    assert!(v["services"][0]["dropped_invalid"].as_u64().unwrap() >= 1, "{v}");

    // kill -9: the supervisor's new sim resumes from the checkpoint, at wing (not back at hang).
    let old = v["services"][0]["pid"].as_u64().unwrap() as i32;
    // SAFETY: kill(2) of the sim this test's system started.
    assert_eq!(unsafe { libc::kill(old, libc::SIGKILL) }, 0);
    let first = first_state_of_a_new_sim(&states, old as u32);
    let q = arm.gather(&first.position[..first.len as usize]);
    assert!(
        q.iter().zip(wing).all(|(a, b)| (a - b).abs() < 0.02),
        "the restarted sim resumed at wing: {q:?}"
    );
    let log = std::fs::read_to_string(dir.0.join("state/logs/sim.log")).unwrap();
    assert!(log.contains("resumed from the checkpoint"), "{log}");
    drop((states, status, faults, depth, commands, rt));
    assert!(homearm(&["down", "--system", system]).status.success());

    // A system started anew starts from its scene and start configuration.
    assert!(homearm(&["up", "--detach", "--system", system]).status.success());
    let rt = Runtime::new(&IpcConfig::new(&prefix), "sim-test", Source::Tool, 0).unwrap();
    let states = rt.subscriber::<JointState>(&rt.names.joint_state()).unwrap();
    let first = first_state_of_a_new_sim(&states, old as u32);
    let q = arm.gather(&first.position[..first.len as usize]);
    assert!(
        q.iter().zip(hang).all(|(a, b)| (a - b).abs() < 0.01),
        "a new system starts at hang: {q:?}"
    );
    drop((states, rt));
    assert!(homearm(&["down", "--system", system]).status.success());
}

/// The first joint state published by a sim other than `old_pid`.
fn first_state_of_a_new_sim(
    states: &homearm_runtime::Subscriber<JointState>,
    old_pid: u32,
) -> Box<JointState> {
    wait_for("a joint state of a new sim", WATCHDOG, || {
        let mut got = None;
        states
            .receive(|m| {
                if got.is_none() && m.header.publisher_pid != old_pid {
                    let mut b: Box<JointState> = homearm_ipc_types::Payload::boxed_zeroed();
                    *b = *m;
                    got = Some(b);
                }
            })
            .unwrap();
        got
    })
}

/// With physics (the default) the same straight move from hang to wing runs the fingers into
/// the kitchen table: a collision fault naming the link and the table, the trajectory aborted,
/// the fault counted in the status.
#[test]
fn sim_process_with_physics_faults_a_move_into_the_table() {
    let prefix = unique_prefix("simphys");
    let dir = Scratch::new(&prefix);
    let system = start_sim(&prefix, &dir, "");
    let robot = homearm_urdf::Robot::from_settings(&repo().join("config/robot.toml")).unwrap();
    let arm = robot.group("right_arm").unwrap();
    let Ports {
        states,
        status,
        faults,
        commands,
        rt,
    } = Ports::open(&prefix);
    let state = wait_for("a joint state", WATCHDOG, || states.latest().unwrap());
    let here = arm.gather(&state.position[..state.len as usize]);
    let wing = robot.named_config("right_arm", "wing").unwrap();
    commands
        .publish(&rt.clock, 0, |t| smooth_trajectory(3, &here, wing, 2.0, t))
        .unwrap();
    let f = wait_for("a collision fault", WATCHDOG, || {
        let mut got = None;
        faults
            .receive(|f| got = got.take().or(Some(f.text().to_string())))
            .unwrap();
        got
    });
    assert!(
        f.starts_with("collision: right_") && f.contains("with table"),
        "{f}"
    );
    assert!(f.contains("trajectory 3 aborted"), "{f}");
    wait_for("the abort and the count in the status", WATCHDOG, || {
        let mut done = None;
        status
            .receive(|s| {
                if s.trajectory_id == 3
                    && s.state == ExecutionState::Aborted as u32
                    && s.collision_faults >= 1
                {
                    done = Some(());
                }
            })
            .unwrap();
        done
    });
    drop((states, status, faults, commands, rt));
    assert!(homearm(&["down", "--system", &system]).status.success());
}
