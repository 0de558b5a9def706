//! The policy's plain inputs and outputs, and the exchange its steps read them through.
//!
//! The policy is written as an `async` function so its steps read in order; it runs on no
//! executor and does no I/O. [`crate::PickPolicy::step`] hands it one [`Event`] and polls it once
//! (with a no-op waker): it runs until it waits for its next input, and what it sent meanwhile
//! is the step's [`Command`]s. The compiler turns it into the state machine.

use std::cell::RefCell;
use std::future::Future;
use std::pin::Pin;
use std::rc::Rc;
use std::task::{Context, Poll};

use homearm_ipc_types::command::{HandCommand, JointTrajectory};
use homearm_ipc_types::grasp::{GraspRequest, IkGoals};
use homearm_ipc_types::perception::SceneEstimate;
use homearm_ipc_types::plan::{PlanRequest, PlanResult, PoolRace};
use homearm_ipc_types::sim::{GroundTruth, HandRange, JointState, TrajectoryStatus};
use homearm_ipc_types::{Header, Payload, PublisherId, RestartWatch};

/// One input of the policy: a message it received, or time passing.
#[derive(Debug, Clone)]
pub enum Input {
    Joints(Box<JointState>),
    Status(Box<TrajectoryStatus>),
    Range(Box<HandRange>),
    Truth(Box<GroundTruth>),
    Scene(Box<SceneEstimate>),
    Goals(Box<IkGoals>),
    PlanResult(Box<PlanResult>),
    PoolRace(Box<PoolRace>),
    /// Nothing arrived; only the time matters (a wait may have run out).
    Tick,
}

/// The kinds of input, as bits of a mask of what the policy waits for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    Joints = 1,
    Status = 2,
    Range = 4,
    Truth = 8,
    Scene = 16,
    Goals = 32,
    PlanResult = 64,
    PoolRace = 128,
}

impl Kind {
    pub const ALL: [Kind; 8] = [
        Kind::Joints,
        Kind::Status,
        Kind::Range,
        Kind::Truth,
        Kind::Scene,
        Kind::Goals,
        Kind::PlanResult,
        Kind::PoolRace,
    ];

    /// Whether `mask` holds this kind.
    pub fn in_mask(self, mask: u32) -> bool {
        mask & self as u32 != 0
    }
}

impl Input {
    /// The header of a message of the sim (the hardware), whose restart ends a pick.
    pub fn sim_header(&self) -> Option<&Header> {
        match self {
            Input::Joints(m) => Some(&m.header),
            Input::Status(m) => Some(&m.header),
            Input::Range(m) => Some(&m.header),
            Input::Truth(m) => Some(&m.header),
            _ => None,
        }
    }

    /// The message's payload type name and bytes (`None`: a tick).
    pub fn message(&self) -> Option<(&'static str, &[u8])> {
        Some(match self {
            Input::Joints(m) => (JointState::TYPE_NAME, m.as_bytes()),
            Input::Status(m) => (TrajectoryStatus::TYPE_NAME, m.as_bytes()),
            Input::Range(m) => (HandRange::TYPE_NAME, m.as_bytes()),
            Input::Truth(m) => (GroundTruth::TYPE_NAME, m.as_bytes()),
            Input::Scene(m) => (SceneEstimate::TYPE_NAME, m.as_bytes()),
            Input::Goals(m) => (IkGoals::TYPE_NAME, m.as_bytes()),
            Input::PlanResult(m) => (PlanResult::TYPE_NAME, m.as_bytes()),
            Input::PoolRace(m) => (PoolRace::TYPE_NAME, m.as_bytes()),
            Input::Tick => return None,
        })
    }

    /// The input's kind (`None`: a tick).
    pub fn kind(&self) -> Option<Kind> {
        Some(match self {
            Input::Joints(_) => Kind::Joints,
            Input::Status(_) => Kind::Status,
            Input::Range(_) => Kind::Range,
            Input::Truth(_) => Kind::Truth,
            Input::Scene(_) => Kind::Scene,
            Input::Goals(_) => Kind::Goals,
            Input::PlanResult(_) => Kind::PlanResult,
            Input::PoolRace(_) => Kind::PoolRace,
            Input::Tick => return None,
        })
    }
}

/// An input with the time it was received, ns of the system clock.
#[derive(Debug, Clone)]
pub struct Event {
    pub now_ns: u64,
    pub input: Input,
}

/// One output of the policy: a message to publish (its header but the source stamp is the
/// publisher's to write).
#[derive(Debug, Clone)]
pub enum Command {
    Trajectory(Box<JointTrajectory>),
    Hand(Box<HandCommand>),
    Grasp(Box<GraspRequest>),
    Plan(Box<PlanRequest>),
}

/// The topic (without prefix) of each input kind.
pub fn input_topic(k: Kind) -> &'static str {
    match k {
        Kind::Joints => "sim/joint_state",
        Kind::Status => "sim/trajectory_status",
        Kind::Range => "sim/hand_range",
        Kind::Truth => "sim/ground_truth",
        Kind::Scene => "perception/scene",
        Kind::Goals => "grasp_ik/goals",
        Kind::PlanResult => "planner/result",
        Kind::PoolRace => "supervisor/pool_race",
    }
}

/// The topics (without prefix) the pick publishes on.
pub const OUTPUT_TOPICS: [&str; 4] = [
    "sim/cmd/joint_trajectory",
    "sim/cmd/hand",
    "grasp_ik/request",
    "planner/request",
];

impl Command {
    /// The topic (without prefix) the command is published on.
    pub fn topic(&self) -> &'static str {
        match self {
            Command::Trajectory(_) => OUTPUT_TOPICS[0],
            Command::Hand(_) => OUTPUT_TOPICS[1],
            Command::Grasp(_) => OUTPUT_TOPICS[2],
            Command::Plan(_) => OUTPUT_TOPICS[3],
        }
    }

    /// The message, header included.
    pub fn header_mut(&mut self) -> &mut Header {
        match self {
            Command::Trajectory(m) => m.header_mut(),
            Command::Hand(m) => m.header_mut(),
            Command::Grasp(m) => m.header_mut(),
            Command::Plan(m) => m.header_mut(),
        }
    }

    /// The message's payload type name.
    pub fn type_name(&self) -> &'static str {
        match self {
            Command::Trajectory(_) => JointTrajectory::TYPE_NAME,
            Command::Hand(_) => HandCommand::TYPE_NAME,
            Command::Grasp(_) => GraspRequest::TYPE_NAME,
            Command::Plan(_) => PlanRequest::TYPE_NAME,
        }
    }

    /// The message's bytes, header included.
    pub fn bytes(&self) -> &[u8] {
        match self {
            Command::Trajectory(m) => m.as_bytes(),
            Command::Hand(m) => m.as_bytes(),
            Command::Grasp(m) => m.as_bytes(),
            Command::Plan(m) => m.as_bytes(),
        }
    }
}

impl PartialEq for Command {
    /// The same message, byte for byte.
    fn eq(&self, other: &Self) -> bool {
        self.bytes() == other.bytes()
    }
}

/// What the policy waits for now: a mask of [`Kind`]s, and until when (ns).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Wants {
    pub mask: u32,
    pub until_ns: u64,
}

/// The sim restarting under a pick: the process before and the new one.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Restart {
    pub before: PublisherId,
    pub after: PublisherId,
    /// When the pick saw the new process's first message (its input time), ns.
    pub seen_ns: u64,
}

#[derive(Default)]
struct Exchange {
    event: Option<Event>,
    out: Vec<Command>,
    wants: Option<Wants>,
    now_ns: u64,
    /// Who publishes the sim's messages, and a restart not yet taken by the pick.
    sim: RestartWatch,
    restart: Option<Restart>,
    /// A trajectory the sim executes for the pick: a restart now cuts it short. At rest a
    /// restarted sim (resumed from its checkpoint) is taken in stride.
    moving: bool,
    /// Restarts of the sim taken in stride (at rest).
    restarts_at_rest: u32,
    /// The stage the pick is in (one of [`crate::STAGES`] or [`crate::READY_STAGE`]; "" before
    /// the first).
    stage: &'static str,
}

/// The policy's side of the exchange.
#[derive(Clone, Default)]
pub(crate) struct Io(Rc<RefCell<Exchange>>);

impl Io {
    pub(crate) fn send(&self, c: Command) {
        self.0.borrow_mut().out.push(c);
    }

    /// The time of the latest input, ns.
    pub(crate) fn now(&self) -> u64 {
        self.0.borrow().now_ns
    }

    /// The next input of a kind in `mask`; `None` once an input arrives at or after `until_ns`
    /// without one.
    pub(crate) fn next(&self, mask: u32, until_ns: u64) -> NextInput<'_> {
        self.0.borrow_mut().wants = Some(Wants { mask, until_ns });
        NextInput { io: self }
    }

    /// The driver's side: hands over an event. A sim message from a new process while a move
    /// executes is a restart that cut it short: from then on every wait ends at once (with
    /// nothing) until the pick takes it. At rest it is counted and the pick goes on.
    pub(crate) fn put(&self, e: Event) {
        let mut x = self.0.borrow_mut();
        x.now_ns = x.now_ns.max(e.now_ns);
        if let Some(h) = e.input.sim_header()
            && let Some(before) = x.sim.observe(h)
        {
            if x.moving {
                x.restart.get_or_insert(Restart {
                    before,
                    after: h.publisher(),
                    seen_ns: e.now_ns,
                });
            } else {
                x.restarts_at_rest += 1;
            }
        }
        x.event = Some(e);
    }

    /// Whether a trajectory of the pick is executing (see [`Exchange::moving`]).
    pub(crate) fn set_moving(&self, moving: bool) {
        self.0.borrow_mut().moving = moving;
    }

    /// Enters a stage (see [`Exchange::stage`]).
    pub(crate) fn set_stage(&self, stage: &'static str) {
        self.0.borrow_mut().stage = stage;
    }

    pub(crate) fn stage(&self) -> &'static str {
        self.0.borrow().stage
    }

    /// Restarts of the sim taken in stride so far.
    pub(crate) fn restarts_at_rest(&self) -> u32 {
        self.0.borrow().restarts_at_rest
    }

    /// The sim's restart seen since the last call, if any (waits work again after).
    pub(crate) fn take_restart(&self) -> Option<Restart> {
        self.0.borrow_mut().restart.take()
    }

    /// The driver's side: the commands sent since the last call.
    pub(crate) fn take_out(&self) -> Vec<Command> {
        std::mem::take(&mut self.0.borrow_mut().out)
    }

    pub(crate) fn wants(&self) -> Option<Wants> {
        self.0.borrow().wants
    }

    pub(crate) fn set_now(&self, now_ns: u64) {
        self.0.borrow_mut().now_ns = now_ns;
    }
}

/// The future of [`Io::next`].
pub(crate) struct NextInput<'a> {
    io: &'a Io,
}

impl Future for NextInput<'_> {
    type Output = Option<Input>;

    fn poll(self: Pin<&mut Self>, _: &mut Context<'_>) -> Poll<Option<Input>> {
        let mut x = self.io.0.borrow_mut();
        let Some(wants) = x.wants else {
            return Poll::Pending;
        };
        if x.restart.is_some() {
            (x.wants, x.event) = (None, None);
            return Poll::Ready(None);
        }
        let Some(e) = x.event.take() else {
            return Poll::Pending;
        };
        if e.input.kind().is_some_and(|k| k.in_mask(wants.mask)) {
            x.wants = None;
            return Poll::Ready(Some(e.input));
        }
        if e.now_ns >= wants.until_ns {
            x.wants = None;
            return Poll::Ready(None);
        }
        Poll::Pending
    }
}
