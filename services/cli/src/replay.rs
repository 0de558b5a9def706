//! The replay engine: a service's recorded inputs fed to its logic in order, and its outputs
//! compared with the recorded ones, as the live service produced them.
//!
//! A whole-system recording holds the lives of the live service: each process instance (by pid,
//! from the heartbeats carrying the service's name) from its first heartbeat until it ended
//! (its last heartbeat says `Stopping`, a pool race's report names it a killed loser, or it went
//! silent three heartbeat periods before the recording ends).
//! Inputs go to the logic of the instance alive when they arrived; at a restart the logic takes a
//! fresh process's state ([`ReplayService::restart`]); inputs while no instance lived are not
//! fed. Each instance's outputs are compared with those it published. An instance that ended
//! may have been working when it did: what replay produces beyond that instance's last published
//! output, from the input that output answered on, is then excused, and listed as such, not
//! counted a difference.
//! The recorder may miss messages: a recorded output's sequence gap excuses the replayed one in
//! its place, and a recorded output that answers an input the recording lacks (its source stamp
//! is no recorded input's) is excused while the recorder demonstrably missed inputs (their
//! publishers' sequence numbers skip), no more of them than it missed.
//! A recording without the service's heartbeats is one life that never ended: every output must
//! match.

use std::collections::BTreeMap;

use homearm_ipc_types::plan::PoolRace;
use homearm_ipc_types::replay::{ReplayError, ReplayMessage, ReplayService};
use homearm_ipc_types::system::{Heartbeat, ServiceState};
use homearm_ipc_types::{Header, Payload};

use crate::recording::{Recorded, strip_prefix};

/// One live instance of the replayed service.
#[derive(Debug, Clone, PartialEq)]
pub struct Life {
    /// The instance's pid (None: the recording has no heartbeats of the service).
    pub pid: Option<u32>,
    pub first_ns: u64,
    /// The last time it can have received an input (log time).
    pub end_ns: u64,
    /// Whether the recording shows it ended (killed or gone silent).
    pub ended: bool,
}

/// Heartbeat period of every service (see `homearm_runtime::HEARTBEAT_PERIOD`), ns.
const HEARTBEAT_NS: u64 = 20_000_000;

/// How long after a `Stopping` heartbeat the recorder may still log what the instance sent
/// before it, ns (one recorder pass takes well under this).
const STOP_GRACE_NS: u64 = HEARTBEAT_NS;

/// The lives of service `name` in a recording, in order.
pub fn lives(recording: &[Recorded], name: &str) -> Vec<Life> {
    let mut lives: Vec<Life> = Vec::new();
    let mut killed: BTreeMap<u32, u64> = BTreeMap::new();
    let mut stopped: BTreeMap<u32, u64> = BTreeMap::new();
    let last = recording.last().map_or(0, |m| m.log_time);
    for m in recording {
        match strip_prefix(&m.topic) {
            "system/heartbeat" => {
                let Some(h) = Heartbeat::from_bytes(&m.data).filter(|h| h.name.as_str() == Some(name)) else {
                    continue;
                };
                let pid = h.header.publisher_pid;
                if h.state == ServiceState::Stopping as u32 {
                    stopped.entry(pid).or_insert(m.log_time);
                }
                match lives.iter_mut().find(|l| l.pid == Some(pid)) {
                    Some(l) => l.end_ns = m.log_time,
                    None => lives.push(Life {
                        pid: Some(pid),
                        first_ns: m.log_time,
                        end_ns: m.log_time,
                        ended: false,
                    }),
                }
            }
            "supervisor/pool_race" => {
                if let Some(r) = PoolRace::from_bytes(&m.data) {
                    for &p in &r.killed_pids[..(r.n_killed as usize).min(r.killed_pids.len())] {
                        killed.entry(p).or_insert(m.log_time);
                    }
                }
            }
            _ => {}
        }
    }
    for l in &mut lives {
        let pid = l.pid.expect("heartbeat lives have pids");
        // A clean stop's last messages were sent before its `Stopping` heartbeat, but the
        // recorder, draining topic by topic, may log them just after it: they are still its.
        let end = [
            killed.get(&pid).copied(),
            stopped.get(&pid).map(|&t| t + STOP_GRACE_NS),
        ]
        .into_iter()
        .flatten()
        .filter(|&t| t >= l.first_ns)
        .min();
        if let Some(t) = end {
            l.end_ns = t;
            l.ended = true;
        } else if l.end_ns + 3 * HEARTBEAT_NS < last {
            l.end_ns += HEARTBEAT_NS;
            l.ended = true;
        } else {
            l.end_ns = u64::MAX;
        }
    }
    if lives.is_empty() {
        lives.push(Life {
            pid: None,
            first_ns: 0,
            end_ns: u64::MAX,
            ended: false,
        });
    }
    // The first life takes inputs from the recording's start (the service may subscribe before
    // its first heartbeat, and a recording may start after it).
    lives[0].first_ns = 0;
    lives
}

/// The life an input at `t` reaches, if one lives then.
fn life_at(lives: &[Life], t: u64) -> Option<usize> {
    lives
        .iter()
        .rposition(|l| l.first_ns <= t)
        .filter(|&k| t <= lives[k].end_ns)
}

/// The outcome of a replay.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct ReplayReport {
    pub service: String,
    pub inputs: u64,
    /// Produced messages per output topic.
    pub produced: BTreeMap<String, u64>,
    /// Recorded messages per output topic.
    pub recorded: BTreeMap<String, u64>,
    /// Human-readable differences (empty: outputs match byte for byte).
    pub differences: Vec<String>,
    /// Live instances of the service the recording shows (1 without its heartbeats).
    pub lives: usize,
    /// Replayed outputs not compared, each with why: an instance ended before publishing them.
    pub excused: Vec<String>,
}

impl std::fmt::Display for ReplayReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            f,
            "replayed {} inputs to {}: produced {:?}",
            self.inputs, self.service, self.produced
        )?;
        self.differences.iter().try_for_each(|d| writeln!(f, "  {d}"))
    }
}

/// One replayed or recorded output: its comparable bytes and the log time of the input that
/// caused it (replayed) or of its recording (recorded).
#[derive(Clone)]
struct Output {
    bytes: Vec<u8>,
    time_ns: u64,
}

/// Outputs by topic and life.
type ByLife = BTreeMap<String, Vec<Vec<Output>>>;

/// Feeds `recording`'s messages on the service's input topics to it, in order, and (with
/// `check`) compares its outputs with the recorded outputs, instance by instance, byte for byte
/// but for the send stamp and the publisher's pid.
pub fn replay(
    service: &mut dyn ReplayService,
    recording: &[Recorded],
    check: bool,
) -> Result<ReplayReport, ReplayError> {
    let any_heartbeat = recording
        .iter()
        .any(|m| strip_prefix(&m.topic) == "system/heartbeat" && Heartbeat::from_bytes(&m.data).is_some());
    let lives = lives(recording, service.name());
    if any_heartbeat && lives[0].pid.is_none() {
        return Err(ReplayError::Recording(format!(
            "the recording holds heartbeats, none of {}: it did not run while recording",
            service.name()
        )));
    }
    let (produced, recorded, n_inputs, unseen) = feed(service, recording, &lives)?;
    let mut report = ReplayReport {
        service: service.name().to_string(),
        inputs: n_inputs,
        produced: counts(&produced),
        recorded: counts(&recorded),
        differences: Vec::new(),
        lives: lives.len(),
        excused: unseen
            .iter()
            .map(|(topic, n)| format!("{topic}: {n} input(s) not fed: the live instance never received them"))
            .collect(),
    };
    if check {
        let inputs = RecordedInputs::of(&*service, recording);
        for topic in service.outputs() {
            compare(topic, &lives, &produced, &recorded, &inputs, &mut report);
        }
    }
    Ok(report)
}

/// What the recording holds of each of the service's input topics (per publisher): the
/// recorded messages' (sequence number, stamp, source stamp), in order of number; an output
/// names an input by either stamp (a sensor message's source stamp is its capture time). A number the recorded ones
/// skip was sent and not recorded.
struct RecordedInputs {
    topics: Vec<Vec<Sent>>,
}

/// A recorded input's (sequence number, stamp, source stamp).
type Sent = (u64, u64, u64);

impl RecordedInputs {
    fn of(service: &dyn ReplayService, recording: &[Recorded]) -> Self {
        let inputs = service.inputs();
        let mut by: BTreeMap<(&str, u32), Vec<Sent>> = BTreeMap::new();
        for m in recording {
            let topic = strip_prefix(&m.topic);
            if let Some(h) = Header::read_from(&m.data).filter(|_| inputs.contains(&topic)) {
                by.entry((topic, h.publisher_pid))
                    .or_default()
                    .push((h.seq, h.stamp_ns, h.source_stamp_ns));
            }
        }
        let mut topics: Vec<Vec<Sent>> = by.into_values().collect();
        topics.iter_mut().for_each(|t| t.sort_unstable());
        Self { topics }
    }

    /// Recorded outputs that answer an input the recording lacks: replay cannot produce them.
    /// For each input topic the outputs answer (most of their source stamps are its stamps)
    /// whose recorded numbers skip some: the outputs whose source stamp is none of that topic's
    /// recorded stamps but lies between the stamps around a skip, when they are no more than the
    /// topic's skipped numbers (a service whose source stamps name no input is compared whole).
    /// Judged by stamps, not by counts: a missing answer and an extra one (work a stopping
    /// instance never published) leave the counts equal.
    fn unanswerable(&self, want: &[Output]) -> Vec<usize> {
        use std::collections::{BTreeSet, HashSet};
        let stamps: Vec<Option<u64>> = want
            .iter()
            .map(|o| Header::read_from(&o.bytes).map(|h| h.source_stamp_ns))
            .collect();
        let mut out = BTreeSet::new();
        for t in &self.topics {
            let own: HashSet<u64> = t.iter().map(|m| m.1).collect();
            let source: HashSet<u64> = t.iter().map(|m| m.2).collect();
            let count = |set: &HashSet<u64>| stamps.iter().flatten().filter(|s| set.contains(s)).count();
            // The stamp the outputs name (a sensor message's: its source stamp), and only a
            // topic the outputs answer: most of their source stamps are its stamps.
            let (by_source, named) = (count(&source) > count(&own), count(&own).max(count(&source)));
            if named * 2 < want.len() {
                continue;
            }
            let stamp = |m: &Sent| if by_source { m.2 } else { m.1 };
            let set = if by_source { &source } else { &own };
            let gaps: Vec<(u64, u64, usize)> = t
                .windows(2)
                .filter(|w| w[1].0 > w[0].0 + 1)
                .map(|w| (stamp(&w[0]), stamp(&w[1]), (w[1].0 - w[0].0 - 1) as usize))
                .collect();
            let missed: usize = gaps.iter().map(|g| g.2).sum();
            let in_gap = |s: u64| !set.contains(&s) && gaps.iter().any(|&(lo, hi, _)| lo < s && s < hi);
            let hits: Vec<usize> = (0..want.len())
                .filter(|&i| stamps[i].is_some_and(in_gap))
                .collect();
            if hits.len() <= missed {
                out.extend(hits);
            }
        }
        out.into_iter().collect()
    }

    /// Skipped numbers over every input topic.
    fn missed(&self) -> usize {
        self.topics
            .iter()
            .flat_map(|t| {
                t.windows(2)
                    .map(|w| w[1].0.saturating_sub(w[0].0).saturating_sub(1) as usize)
            })
            .sum()
    }
}

fn counts(by: &ByLife) -> BTreeMap<String, u64> {
    by.iter()
        .map(|(k, v)| (k.clone(), v.iter().map(Vec::len).sum::<usize>() as u64))
        .filter(|(_, n)| *n > 0)
        .collect()
}

/// The source stamps of the service's recorded outputs (see [`ReplayService::received_live`]).
fn answered(service: &dyn ReplayService, recording: &[Recorded]) -> std::collections::BTreeSet<u64> {
    let outputs = service.outputs();
    recording
        .iter()
        .filter(|m| {
            let topic = strip_prefix(&m.topic);
            outputs.contains(&topic) && service.owns(topic, &m.data)
        })
        .filter_map(|m| Header::read_from(&m.data).map(|h| h.source_stamp_ns))
        .collect()
}

/// Runs the service over the recording: what it produced and what the recording holds, by topic
/// and life, how many inputs it was given, and per topic how many the live service never got.
fn feed(
    service: &mut dyn ReplayService,
    recording: &[Recorded],
    lives: &[Life],
) -> Result<(ByLife, ByLife, u64, BTreeMap<String, u64>), ReplayError> {
    let (inputs, outputs) = (service.inputs(), service.outputs());
    let answered = answered(service, recording);
    let mut unseen = BTreeMap::new();
    let mut produced = ByLife::new();
    let mut recorded = ByLife::new();
    let mut n_inputs = 0;
    let mut current = 0;
    for m in recording {
        let topic = strip_prefix(&m.topic);
        if outputs.contains(&topic) && service.owns(topic, &m.data) {
            let pid = Header::read_from(&m.data).map(|h| h.publisher_pid);
            let k = lives.iter().position(|l| l.pid.is_none() || l.pid == pid);
            if let Some(k) = k {
                push_output(
                    &mut recorded,
                    lives.len(),
                    &*service,
                    topic,
                    k,
                    &m.data,
                    m.log_time,
                );
            }
        }
        if !inputs.contains(&topic) {
            continue;
        }
        let Some(k) = life_at(lives, m.log_time) else {
            continue;
        };
        if k != current {
            service.restart()?;
            current = k;
        }
        let msg = ReplayMessage {
            topic: topic.to_string(),
            time_ns: m.log_time,
            data: m.data.clone(),
        };
        if !service.received_live(&msg, &answered) {
            *unseen.entry(msg.topic).or_insert(0) += 1;
            continue;
        }
        n_inputs += 1;
        for out in service.handle(&msg)? {
            push_output(
                &mut produced,
                lives.len(),
                &*service,
                &out.topic,
                k,
                &out.data,
                m.log_time,
            );
        }
    }
    for out in service.finish()? {
        push_output(
            &mut produced,
            lives.len(),
            &*service,
            &out.topic,
            current,
            &out.data,
            u64::MAX,
        );
    }
    Ok((produced, recorded, n_inputs, unseen))
}

/// Adds an output of life `k` (of `n_lives`) on `topic`, in the form compared.
fn push_output(
    by: &mut ByLife,
    n_lives: usize,
    service: &dyn ReplayService,
    topic: &str,
    k: usize,
    data: &[u8],
    time_ns: u64,
) {
    let mut bytes = comparable(data);
    service.normalize(topic, &mut bytes);
    by.entry(topic.to_string())
        .or_insert_with(|| (0..n_lives).map(|_| Vec::new()).collect())[k]
        .push(Output { bytes, time_ns });
}

/// Compares one topic life by life into the report.
fn compare(
    topic: &str,
    lives: &[Life],
    produced: &ByLife,
    recorded: &ByLife,
    inputs: &RecordedInputs,
    report: &mut ReplayReport,
) {
    let none: Vec<Vec<Output>> = (0..lives.len()).map(|_| Vec::new()).collect();
    let got_all = produced.get(topic).unwrap_or(&none);
    let want_all = recorded.get(topic).unwrap_or(&none);
    for (k, life) in lives.iter().enumerate() {
        let who = life.pid.map_or(String::new(), |p| format!(" of pid {p}"));
        let (got, missed) = without_recorder_gaps(&got_all[k], &want_all[k]);
        if missed > 0 {
            report.excused.push(format!(
                "{topic}: {missed} replayed message(s){who} not compared: the recording skips their sequence numbers (the recorder missed them)"
            ));
        }
        // After the gaps above (those are judged by the recorded outputs' own numbering).
        let unanswerable = inputs.unanswerable(&want_all[k]);
        if !unanswerable.is_empty() {
            report.excused.push(format!(
                "{topic}: {} recorded message(s){who} not compared: they answer inputs the recording lacks (the recorder missed {} input(s))",
                unanswerable.len(),
                inputs.missed()
            ));
        }
        // The live publisher numbered the unanswerable ones too: the later ones' numbers move
        // down by as many, as if they had never been.
        let want: Vec<Output> = want_all[k]
            .iter()
            .enumerate()
            .filter(|(i, _)| !unanswerable.contains(i))
            .map(|(i, o)| {
                let before = unanswerable.iter().filter(|&&u| u < i).count() as u64;
                let mut o = o.clone();
                if let Some(seq) = o.bytes.get_mut(..8) {
                    let n = u64::from_le_bytes(seq.try_into().expect("8 bytes")).wrapping_sub(before);
                    seq.copy_from_slice(&n.to_le_bytes());
                }
                o
            })
            .collect();
        let want = &want;
        let got = &got;
        let mut n = got.len();
        if got.len() > want.len() && life.ended {
            // Work the instance was doing when it ended: produced from inputs from the one its
            // last published output answered on (the replayed output in its place came from
            // it), which it may have received while it still worked on earlier ones.
            let last = match want.len() {
                0 => life.first_ns,
                n => got[n - 1].time_ns,
            };
            let extra = &got[want.len()..];
            if extra.iter().all(|o| o.time_ns >= last) {
                report.excused.push(format!(
                    "{topic}: {} replayed message(s){who} not compared: the instance ended before publishing them",
                    extra.len()
                ));
                n = want.len();
            }
        }
        if n != want.len() {
            report.differences.push(format!(
                "{topic}{who}: replay produced {n} messages, the recording holds {}",
                want.len()
            ));
        }
        let (mut g, mut w): (Vec<Vec<u8>>, Vec<Vec<u8>>) = (
            got[..n].iter().map(|o| o.bytes.clone()).collect(),
            want.iter().map(|o| o.bytes.clone()).collect(),
        );
        renumber(&mut g);
        renumber(&mut w);
        for (i, (a, b)) in g.iter().zip(&w).enumerate() {
            if a != b {
                report.differences.push(describe_difference(topic, i, a, b));
                if report.differences.len() >= 20 {
                    report.differences.push("(further differences not shown)".into());
                    return;
                }
            }
        }
    }
}

/// `got` without the outputs the recorder missed: a publisher numbers its messages one by one, so
/// a sequence number the recorded messages skip (between the first and the last recorded) was
/// sent and not recorded. Returns the rest and how many were left out.
fn without_recorder_gaps<'a>(got: &'a [Output], want: &[Output]) -> (Vec<&'a Output>, usize) {
    let seq = |o: &Output| Header::read_from(&o.bytes).map(|h| h.seq);
    let (Some(first_want), Some(first_got)) = (want.first().and_then(seq), got.first().and_then(seq)) else {
        return (got.iter().collect(), 0);
    };
    let recorded: std::collections::BTreeSet<u64> = want
        .iter()
        .filter_map(seq)
        .map(|s| s.wrapping_sub(first_want))
        .collect();
    let last = recorded.last().copied().unwrap_or(0);
    let kept: Vec<&Output> = got
        .iter()
        .filter(|o| {
            let rel = seq(o).map_or(0, |s| s.wrapping_sub(first_got));
            rel > last || recorded.contains(&rel)
        })
        .collect();
    let missed = got.len() - kept.len();
    (kept, missed)
}

fn describe_difference(topic: &str, index: usize, got: &[u8], want: &[u8]) -> String {
    let at = got
        .iter()
        .zip(want)
        .position(|(a, b)| a != b)
        .unwrap_or(got.len().min(want.len()));
    let (hg, hw) = (Header::read_from(got), Header::read_from(want));
    let field = if at < std::mem::size_of::<Header>() {
        format!("in the header (replayed {hg:?}, recorded {hw:?})")
    } else {
        format!(
            "at byte {at} of the payload (replayed {:02x?}, recorded {:02x?})",
            &got[at..(at + 8).min(got.len())],
            &want[at..(at + 8).min(want.len())]
        )
    };
    format!("{topic} message #{index}: differs {field}")
}

/// The bytes compared by replay: the payload with the header's `stamp_ns`, `publisher_pid` and
/// `epoch` zeroed. When a message was sent and by which process are not part of a service's output
/// contract; its content, source stamp and sequence number are (the latter counted from the
/// first message of the recording, see [`renumber`], since a recording may start mid-stream).
fn comparable(bytes: &[u8]) -> Vec<u8> {
    let mut b = bytes.to_vec();
    if b.len() >= 40 {
        b[8..16].fill(0);
        b[32..40].fill(0);
    }
    b
}

/// Rewrites the sequence numbers of a topic's messages relative to the first one.
fn renumber(messages: &mut [Vec<u8>]) {
    let Some(first) = messages.first().and_then(|m| Header::read_from(m)).map(|h| h.seq) else {
        return;
    };
    for m in messages.iter_mut().filter(|m| m.len() >= 8) {
        let seq = u64::from_le_bytes(m[0..8].try_into().expect("8 bytes")).wrapping_sub(first);
        m[0..8].copy_from_slice(&seq.to_le_bytes());
    }
}
