//! The sim's control loop as plain functions: commands taken at a step, then one millisecond
//! stepped and what to publish after it. The `homearm-sim` process runs it against the clock;
//! [`SimReplay`] runs it on a recording's commands, at the steps the recording says they took
//! effect, as fast as possible.

use homearm_ipc_types::command::{HandCommand, HandMode, JointTrajectory};
use homearm_ipc_types::replay::{ReplayError, ReplayMessage, ReplayService};
use homearm_ipc_types::sim::{
    APPLIED_HAND, APPLIED_TRAJECTORY, Arm, CommandApplied, GroundTruth, HandRange, JointState,
    TrajectoryStatus,
};
use homearm_ipc_types::{Header, Payload, Source};

use crate::{Sim, SimFault};

/// Camera frame period, ns (30 Hz).
pub const CAMERA_PERIOD_NS: u64 = 1_000_000_000 / 30;

/// What one step asks the process to publish, in this order.
#[derive(Debug, Clone)]
pub enum Output {
    Fault(SimFault),
    /// Fill from [`Sim::fill_joint_state`].
    JointState,
    HandRange(HandReadings),
    /// Fill from [`Sim::fill_ground_truth`].
    GroundTruth,
    Status(Execution),
    /// A depth frame and detections are due (`frame_seq` counts from 1).
    Camera {
        frame_seq: u64,
    },
}

/// The hand range readings of one step (what a `HandRange` message carries), by value: the loop
/// takes them without allocating.
#[derive(Debug, Clone, Copy)]
pub struct HandReadings {
    /// Palm and bottom-of-hand distances per hand (`[R, L]`), `None` when nothing is in range.
    pub palm: [Option<f64>; 2],
    pub bottom: [Option<f64>; 2],
    pub closure_rad: [f64; 2],
    pub holding: [bool; 2],
}

impl HandReadings {
    /// Fills a message's payload (its header is the publisher's).
    pub fn fill(&self, m: &mut HandRange) {
        m.palm_m = self.palm.map(|d| d.unwrap_or(0.0));
        m.bottom_m = self.bottom.map(|d| d.unwrap_or(0.0));
        m.closure_rad = self.closure_rad;
        m.valid = [
            self.palm[0].is_some() as u8,
            self.bottom[0].is_some() as u8,
            self.palm[1].is_some() as u8,
            self.bottom[1].is_some() as u8,
        ];
        m.holding = [self.holding[0] as u8, self.holding[1] as u8, 0, 0];
    }
}

/// The trajectory execution of one step (what a `TrajectoryStatus` message carries).
#[derive(Debug, Clone, Copy)]
pub struct Execution {
    pub trajectory_id: u64,
    pub state: u32,
    pub progress: f64,
    pub tracking_error_rad: f64,
    pub collision_faults: u32,
}

impl Execution {
    /// Fills a message's payload (its header is the publisher's).
    pub fn fill(&self, s: &mut TrajectoryStatus) {
        s.trajectory_id = self.trajectory_id;
        s.state = self.state;
        s.progress = self.progress;
        s.tracking_error_rad = self.tracking_error_rad;
        s.collision_faults = self.collision_faults;
    }
}

/// The loop's state around the simulation: steps taken and the publishing schedule.
pub struct SimLoop {
    pub sim: Sim,
    ms: u64,
    publish_every_ms: u64,
    next_camera_ns: u64,
    frame_seq: u64,
}

impl SimLoop {
    /// `rate_hz`: the joint-state rate (the physics always steps at 1 kHz).
    pub fn new(sim: Sim, rate_hz: f64) -> Self {
        Self {
            sim,
            ms: 0,
            publish_every_ms: (1000.0 / rate_hz).round().max(1.0) as u64,
            next_camera_ns: 0,
            frame_seq: 0,
        }
    }

    /// Milliseconds stepped so far.
    pub fn ms(&self) -> u64 {
        self.ms
    }

    /// Joint states are published every this many steps.
    pub fn publish_every_ms(&self) -> u64 {
        self.publish_every_ms
    }

    /// Takes a (validated) trajectory command; a rejection becomes a fault of the next step.
    pub fn apply_trajectory(&mut self, t: &JointTrajectory) {
        let _ = self.sim.command_trajectory(t);
    }

    /// Takes a (validated) hand command.
    pub fn apply_hand(&mut self, h: &HandCommand) {
        let arm = if h.arm == Arm::Left as u32 {
            Arm::Left
        } else {
            Arm::Right
        };
        let mode = match h.mode {
            0 => HandMode::Open,
            1 => HandMode::Close,
            _ => HandMode::Hold,
        };
        self.sim.command_hand(arm, mode, h.closure_rad);
    }

    /// Steps one millisecond and lists what is due: faults, joint state (at the rate), hand
    /// range (100 Hz), ground truth (10 Hz), trajectory status (50 Hz), camera (30 Hz).
    pub fn step(&mut self, out: &mut Vec<Output>) {
        self.sim.step_ms();
        self.ms += 1;
        let ms = self.ms;
        out.extend(self.sim.take_faults().into_iter().map(Output::Fault));
        if ms.is_multiple_of(self.publish_every_ms) {
            out.push(Output::JointState);
        }
        if ms.is_multiple_of(10) {
            let sim = &mut self.sim;
            let (pr, br) = sim.range_readings(Arm::Right);
            let (pl, bl) = sim.range_readings(Arm::Left);
            let (cr, hr) = sim.hand_state(Arm::Right);
            let (cl, hl) = sim.hand_state(Arm::Left);
            out.push(Output::HandRange(HandReadings {
                palm: [pr, pl],
                bottom: [br, bl],
                closure_rad: [cr, cl],
                holding: [hr.is_some(), hl.is_some()],
            }));
        }
        if ms.is_multiple_of(100) {
            out.push(Output::GroundTruth);
        }
        if ms.is_multiple_of(20) {
            let (id, state, progress, err) = self.sim.execution();
            out.push(Output::Status(Execution {
                trajectory_id: id,
                state: state as u32,
                progress,
                tracking_error_rad: err,
                collision_faults: self.sim.collision_faults().min(u32::MAX as u64) as u32,
            }));
        }
        if self.sim.time_ns() >= self.next_camera_ns {
            self.next_camera_ns += CAMERA_PERIOD_NS;
            self.frame_seq += 1;
            out.push(Output::Camera {
                frame_seq: self.frame_seq,
            });
        }
    }
}

/// A command as recorded, waiting for the step the recording says it took effect.
struct Pending {
    kind: u32,
    seq: u64,
    pid: u32,
    data: Vec<u8>,
}

/// `homearm replay --service sim`: the sim (built as the process builds it by default) re-run on
/// a recording's commands, each applied at the step its `sim/applied` message names, up to the
/// recording's last joint state; compared are the joint states, hand ranges, trajectory statuses,
/// ground truth and applied messages. The recording must start before the sim does (its state is
/// not in the recording) and end after it stops (`--duration`), or the two streams' ends differ.
/// Time stamps are not compared (the wall clock in real time); the sequence numbers and the
/// contents are, so a command applied one step off shows.
pub struct SimReplay {
    sim_loop: Option<SimLoop>,
    commands: Vec<Pending>,
    applied: Vec<CommandApplied>,
    /// Joint-state sequence number of the last recorded joint state.
    last_joint_state: u64,
    first_joint_state: Option<u64>,
}

impl SimReplay {
    pub fn new(sim_loop: SimLoop) -> Self {
        Self {
            sim_loop: Some(sim_loop),
            commands: Vec::new(),
            applied: Vec::new(),
            last_joint_state: 0,
            first_joint_state: None,
        }
    }
}

/// Header of a replayed output: its topic's next sequence number, the sim time as both stamps.
fn header(seq: &mut u64, stamp_ns: u64) -> Header {
    *seq += 1;
    Header::answer(Source::Sim, 0, *seq, stamp_ns, stamp_ns)
}

impl ReplayService for SimReplay {
    fn name(&self) -> &'static str {
        "sim"
    }
    fn inputs(&self) -> Vec<&'static str> {
        vec![
            "sim/cmd/joint_trajectory",
            "sim/cmd/hand",
            "sim/applied",
            "sim/joint_state",
        ]
    }
    fn outputs(&self) -> Vec<&'static str> {
        vec![
            "sim/joint_state",
            "sim/hand_range",
            "sim/ground_truth",
            "sim/trajectory_status",
            "sim/applied",
        ]
    }
    /// Collects the commands, when they took effect and how far the recording runs; the
    /// simulation runs in [`ReplayService::finish`], once the whole schedule is known (the
    /// recorder may log topics out of step order).
    fn handle(&mut self, input: &ReplayMessage) -> Result<Vec<ReplayMessage>, ReplayError> {
        match input.topic.as_str() {
            "sim/cmd/joint_trajectory" => {
                if let Some(t) = JointTrajectory::from_bytes(&input.data).filter(|t| t.validate().is_ok()) {
                    self.commands.push(Pending {
                        kind: APPLIED_TRAJECTORY,
                        seq: t.header.seq,
                        pid: t.header.publisher_pid,
                        data: input.data.clone(),
                    });
                }
            }
            "sim/cmd/hand" => {
                if let Some(h) = HandCommand::from_bytes(&input.data).filter(|h| h.validate().is_ok()) {
                    self.commands.push(Pending {
                        kind: APPLIED_HAND,
                        seq: h.header.seq,
                        pid: h.header.publisher_pid,
                        data: input.data.clone(),
                    });
                }
            }
            "sim/applied" => {
                if let Some(a) = CommandApplied::from_bytes(&input.data).filter(|a| a.validate().is_ok()) {
                    self.applied.push(*a);
                }
            }
            "sim/joint_state" => {
                if let Some(s) = JointState::from_bytes(&input.data) {
                    self.first_joint_state.get_or_insert(s.header.seq);
                    self.last_joint_state = self.last_joint_state.max(s.header.seq);
                }
            }
            _ => {}
        }
        Ok(Vec::new())
    }
    fn finish(&mut self) -> Result<Vec<ReplayMessage>, ReplayError> {
        let Some(mut l) = self.sim_loop.take() else {
            return Ok(Vec::new());
        };
        if let Some(first) = self.first_joint_state.filter(|&f| f != 1) {
            return Err(ReplayError::Recording(format!(
                "the recording starts at the sim's joint state {first}: replaying the sim needs it from the sim's start (record first, then start the sim)"
            )));
        }
        let end_ms = self.last_joint_state * l.publish_every_ms();
        // In the order applied: by step, then by the applied messages' own sequence.
        self.applied.sort_by_key(|a| (a.sim_ms, a.header.seq));
        let mut out = Vec::new();
        let mut seqs = [0u64; 5];
        let mut due = Vec::new();
        let mut applied = self.applied.iter().peekable();
        while l.ms() < end_ms || applied.peek().is_some_and(|a| a.sim_ms == l.ms()) {
            let stamp = l.sim.time_ns();
            while let Some(a) = applied.next_if(|a| a.sim_ms == l.ms()) {
                let c = self
                    .commands
                    .iter()
                    .find(|c| c.kind == a.kind && c.seq == a.command_seq && c.pid == a.command_pid)
                    .ok_or_else(|| {
                        ReplayError::input(
                            "sim/applied",
                            format!(
                                "at {} ms names command seq {} (pid {}), which the recording lacks",
                                a.sim_ms, a.command_seq, a.command_pid
                            ),
                        )
                    })?;
                if c.kind == APPLIED_TRAJECTORY {
                    let t = JointTrajectory::from_bytes(&c.data).expect("validated when recorded");
                    l.apply_trajectory(&t);
                } else {
                    let h = HandCommand::from_bytes(&c.data).expect("validated when recorded");
                    l.apply_hand(&h);
                }
                let mut m = CommandApplied::boxed_zeroed();
                *m = *a;
                m.header = header(&mut seqs[4], stamp);
                out.push(message("sim/applied", m.as_bytes()));
            }
            if applied.peek().is_some_and(|a| a.sim_ms < l.ms()) {
                return Err(ReplayError::input("sim/applied", "messages out of order"));
            }
            if l.ms() >= end_ms {
                break;
            }
            due.clear();
            l.step(&mut due);
            let stamp = l.sim.time_ns();
            for o in &due {
                match o {
                    Output::JointState => {
                        let mut m = JointState::boxed_zeroed();
                        l.sim.fill_joint_state(&mut m);
                        m.header = header(&mut seqs[0], stamp);
                        out.push(message("sim/joint_state", m.as_bytes()));
                    }
                    Output::HandRange(h) => {
                        let mut m = HandRange::boxed_zeroed();
                        h.fill(&mut m);
                        m.header = header(&mut seqs[1], stamp);
                        out.push(message("sim/hand_range", m.as_bytes()));
                    }
                    Output::GroundTruth => {
                        let mut m = GroundTruth::boxed_zeroed();
                        l.sim.fill_ground_truth(&mut m);
                        m.header = header(&mut seqs[2], stamp);
                        out.push(message("sim/ground_truth", m.as_bytes()));
                    }
                    Output::Status(s) => {
                        let mut m = TrajectoryStatus::boxed_zeroed();
                        s.fill(&mut m);
                        m.header = header(&mut seqs[3], stamp);
                        out.push(message("sim/trajectory_status", m.as_bytes()));
                    }
                    Output::Fault(_) | Output::Camera { .. } => {}
                }
            }
        }
        if let Some(a) = applied.next() {
            return Err(ReplayError::input(
                "sim/applied",
                format!(
                    "at {} ms is after the recording's last joint state ({end_ms} ms)",
                    a.sim_ms
                ),
            ));
        }
        Ok(out)
    }
    /// Stamps are not compared: in real time they are the wall clock.
    fn normalize(&self, _topic: &str, data: &mut [u8]) {
        if data.len() >= 24 {
            data[8..24].fill(0);
        }
    }
}

fn message(topic: &str, data: &[u8]) -> ReplayMessage {
    ReplayMessage {
        topic: topic.into(),
        time_ns: 0,
        data: data.to_vec(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    fn replay() -> SimReplay {
        let config = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config");
        let robot = homearm_urdf::Robot::from_settings(&config.join("robot.toml")).unwrap();
        let scene = homearm_scene::Scene::load(&config.join("scenes/kitchen_table.toml")).unwrap();
        let q0 = robot.default_configuration().unwrap();
        let sim = Sim::new(robot, scene, crate::SimParams::default(), &q0, 1).unwrap();
        SimReplay::new(SimLoop::new(sim, 1000.0))
    }

    fn joint_state(seq: u64) -> ReplayMessage {
        let mut m = JointState::boxed_zeroed();
        m.header.seq = seq;
        message("sim/joint_state", m.as_bytes())
    }

    /// Without a recorded command the replay is the sim left alone, up to the last joint state;
    /// a recording that starts mid-stream, or a schedule naming a command it lacks, is an error
    /// that says why.
    #[test]
    fn replay_runs_to_the_recording_end_and_rejects_partial_recordings() {
        let mut r = replay();
        for seq in 1..=30 {
            assert!(r.handle(&joint_state(seq)).unwrap().is_empty());
        }
        let out = r.finish().unwrap();
        let count = |t: &str| out.iter().filter(|m| m.topic == t).count();
        assert_eq!(count("sim/joint_state"), 30);
        assert_eq!(count("sim/hand_range"), 3);
        assert_eq!(count("sim/trajectory_status"), 1);
        assert_eq!(count("sim/applied"), 0);

        let mut r = replay();
        r.handle(&joint_state(7)).unwrap();
        let e = r.finish().unwrap_err();
        assert!(
            matches!(&e, ReplayError::Recording(m) if m.contains("starts at the sim's joint state 7")),
            "{e}"
        );

        let mut r = replay();
        r.handle(&joint_state(1)).unwrap();
        let mut a = CommandApplied::boxed_zeroed();
        a.command_seq = 3;
        r.handle(&message("sim/applied", a.as_bytes())).unwrap();
        let e = r.finish().unwrap_err();
        assert!(
            matches!(&e, ReplayError::Input { why, .. } if why.contains("lacks")),
            "{e}"
        );
    }
}
