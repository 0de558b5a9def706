//! Replaying a pick: the trace `homearm pick --record FILE` writes holds the pick's start (its
//! options, as JSON on [`START_TOPIC`]), every input in the order the live policy took it, with
//! its receive time, and every message the pick published. [`PickReplay`] feeds the inputs to a
//! fresh [`PickPolicy`] and gives back what it publishes, for the replay engine to compare.
//!
//! A whole-system recording cannot stand in for the trace: the sim publishes joint states at
//! 1 kHz and the arm settles by tiny amounts between them, and which of them the pick read (its
//! plans start there) only the pick knows.

use homearm_ipc_types::grasp::IkGoals;
use homearm_ipc_types::perception::SceneEstimate;
use homearm_ipc_types::plan::{PlanResult, PoolRace};
use homearm_ipc_types::replay::{ReplayError, ReplayMessage, ReplayService};
use homearm_ipc_types::sim::{GroundTruth, HandRange, JointState, TrajectoryStatus};
use homearm_ipc_types::{Header, Payload, Source};

use crate::io::{Command, Event, Input, Kind, OUTPUT_TOPICS, input_topic};
use crate::policy::{PickModel, PickPolicy, PickStart};

/// The trace's topic (without prefix) of the pick's start: a [`PickStart`] as JSON.
pub const START_TOPIC: &str = "pick/start";

/// The schema names of the trace's start (JSON) and tick (empty) messages: not wire payloads.
pub const PICK_START_TYPE: &str = "homearm::PickStart (JSON)";
pub const PICK_TICK_TYPE: &str = "homearm::PickTick (empty)";

/// The trace's topic (without prefix) of a tick: no message came while the policy waited, and
/// its wait ran out (an empty message).
pub const TICK_TOPIC: &str = "pick/tick";

/// The input a message of `topic` (without prefix) is, if it is one of the pick's and its bytes
/// are a valid message of the topic's type.
pub fn decode(topic: &str, bytes: &[u8]) -> Option<Input> {
    fn valid<T: Payload>(bytes: &[u8]) -> Option<Box<T>> {
        T::from_bytes(bytes).filter(|m| m.validate().is_ok())
    }
    let kind = Kind::ALL.into_iter().find(|&k| input_topic(k) == topic)?;
    Some(match kind {
        Kind::Joints => Input::Joints(valid::<JointState>(bytes)?),
        Kind::Status => Input::Status(valid::<TrajectoryStatus>(bytes)?),
        Kind::Range => Input::Range(valid::<HandRange>(bytes)?),
        Kind::Truth => Input::Truth(valid::<GroundTruth>(bytes)?),
        Kind::Scene => Input::Scene(valid::<SceneEstimate>(bytes)?),
        Kind::Goals => Input::Goals(valid::<IkGoals>(bytes)?),
        Kind::PlanResult => Input::PlanResult(valid::<PlanResult>(bytes)?),
        Kind::PoolRace => Input::PoolRace(valid::<PoolRace>(bytes)?),
    })
}

/// Output sequence numbers per topic, as the live pick's publishers count them (from 1).
#[derive(Debug, Default, Clone)]
pub struct Sequencer([u64; 4]);

impl Sequencer {
    /// Writes the header a pick's publisher gives `c` (all but the send stamp and pid, which
    /// replay does not compare).
    pub fn stamp(&mut self, c: &mut Command) {
        let k = OUTPUT_TOPICS
            .iter()
            .position(|t| *t == c.topic())
            .expect("an output topic");
        self.0[k] += 1;
        let h = c.header_mut();
        *h = Header::answer(Source::Tool, 0, self.0[k], 0, h.source_stamp_ns);
    }
}

/// The pick's logic driven by a recorded trace.
pub struct PickReplay {
    model: PickModel,
    policy: Option<PickPolicy>,
    seq: Sequencer,
}

impl PickReplay {
    pub fn new(model: PickModel) -> Self {
        Self {
            model,
            policy: None,
            seq: Sequencer::default(),
        }
    }

    fn messages(&mut self, commands: Vec<Command>) -> Vec<ReplayMessage> {
        commands
            .into_iter()
            .map(|mut c| {
                self.seq.stamp(&mut c);
                ReplayMessage {
                    topic: c.topic().to_string(),
                    time_ns: 0,
                    data: c.bytes().to_vec(),
                }
            })
            .collect()
    }
}

impl ReplayService for PickReplay {
    fn name(&self) -> &'static str {
        "pick"
    }

    fn inputs(&self) -> Vec<&'static str> {
        [START_TOPIC, TICK_TOPIC]
            .into_iter()
            .chain(Kind::ALL.into_iter().map(input_topic))
            .collect()
    }

    fn outputs(&self) -> Vec<&'static str> {
        OUTPUT_TOPICS.to_vec()
    }

    fn handle(&mut self, m: &ReplayMessage) -> Result<Vec<ReplayMessage>, ReplayError> {
        if m.topic == START_TOPIC {
            let start: PickStart = serde_json::from_slice(&m.data).map_err(|e| {
                ReplayError::input(START_TOPIC, format!("at {} ns: not a pick start: {e}", m.time_ns))
            })?;
            let (policy, out) = PickPolicy::new(self.model.clone(), start, m.time_ns);
            self.policy = Some(policy);
            self.seq = Sequencer::default();
            return Ok(self.messages(out));
        }
        let Some(policy) = self.policy.as_mut() else {
            return Err(ReplayError::Recording(format!(
                "{} at {} ns comes before the trace's {START_TOPIC}: not a pick trace (homearm pick --record)",
                m.topic, m.time_ns
            )));
        };
        let input = if m.topic == TICK_TOPIC {
            Some(Input::Tick)
        } else {
            decode(&m.topic, &m.data)
        };
        let input = input.ok_or_else(|| {
            ReplayError::input(
                &m.topic,
                format!("at {} ns: not a valid message of the topic", m.time_ns),
            )
        })?;
        let out = policy.step(Event {
            now_ns: m.time_ns,
            input,
        });
        Ok(self.messages(out))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use homearm_ipc_types::names::ServiceNames;

    fn message(topic: &str, data: &[u8]) -> ReplayMessage {
        ReplayMessage {
            topic: topic.into(),
            time_ns: 5,
            data: data.to_vec(),
        }
    }

    #[test]
    fn a_trace_that_is_no_pick_trace_is_refused_naming_why() {
        let config = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config");
        let mut r = PickReplay::new(PickModel::load(&config).unwrap());
        let joints = JointState::boxed_zeroed();
        let e = r
            .handle(&message("sim/joint_state", joints.as_bytes()))
            .unwrap_err();
        assert!(
            matches!(&e, ReplayError::Recording(m) if m.contains("before the trace's pick/start")),
            "{e}"
        );
        let e = r.handle(&message(START_TOPIC, b"{\"target\": 3}")).unwrap_err();
        assert!(
            matches!(&e, ReplayError::Input { topic, .. } if topic == START_TOPIC),
            "{e}"
        );
        let start = PickStart {
            target: crate::report::TargetChoice::Nearest,
            arm: Some(homearm_ipc_types::sim::Arm::Left),
            deadline_ms: 100,
            members: vec!["wing".into()],
            id_base: 7,
            place_at: None,
            place_on: None,
            place_into: None,
            bin_taken: Vec::new(),
            relay_on: None,
        };
        let json = serde_json::to_vec(&start).unwrap();
        assert!(String::from_utf8_lossy(&json).contains("\"arm\":\"left\""));
        assert!(
            r.handle(&message(START_TOPIC, &json)).unwrap().is_empty(),
            "a pick first waits for an estimate"
        );
        let e = r.handle(&message("perception/scene", &[0u8; 12])).unwrap_err();
        assert!(
            matches!(&e, ReplayError::Input { topic, .. } if topic == "perception/scene"),
            "{e}"
        );
    }

    #[test]
    fn topics_are_the_systems() {
        let names = ServiceNames::new("p");
        let all: Vec<String> = names.all().into_iter().map(|t| t.name).collect();
        for t in Kind::ALL.into_iter().map(input_topic).chain(OUTPUT_TOPICS) {
            assert!(
                all.contains(&format!("p/{t}")),
                "{t} is not a topic of the system"
            );
        }
    }
}
