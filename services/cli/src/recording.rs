//! `homearm record` and `homearm replay`: MCAP recordings of a running system's traffic, and the
//! replay engine that feeds a service's recorded inputs to its logic and checks its outputs.

use std::cell::RefCell;
use std::collections::BTreeMap;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::rc::Rc;
use std::time::{Duration, Instant};

use homearm_ipc_types::names::Topic;
use homearm_ipc_types::replay::ReplayService;
use homearm_ipc_types::{Header, Payload, Source};
use homearm_runtime::{IpcConfig, Runtime, RuntimeError, Subscriber};

use crate::InputError;
use crate::reserved::{Reserve, ReservedFile};

/// Message encoding of every channel: the payload's `#[repr(C)]` bytes, little endian.
pub const MESSAGE_ENCODING: &str = "homearm-repr-c";

/// A subscriber of any payload type, handing out raw bytes.
pub trait Tap {
    /// Calls `f(bytes, valid)` for every queued message.
    fn drain(&self, f: &mut dyn FnMut(&[u8], bool)) -> Result<usize, RuntimeError>;
    fn topic(&self) -> &Topic;
}

struct TypedTap<T: Payload> {
    sub: Subscriber<T>,
    topic: Topic,
}

impl<T: Payload> Tap for TypedTap<T> {
    fn drain(&self, f: &mut dyn FnMut(&[u8], bool)) -> Result<usize, RuntimeError> {
        self.sub.receive_raw(|m, ok| f(m.as_bytes(), ok))
    }
    fn topic(&self) -> &Topic {
        &self.topic
    }
}

fn typed<T: Payload>(rt: &Runtime, topic: &Topic) -> Result<Box<dyn Tap>, RuntimeError> {
    Ok(Box::new(TypedTap::<T> {
        sub: rt.recording_subscriber::<T>(&topic.name)?,
        topic: topic.clone(),
    }))
}

/// A raw subscriber for one of the system's topics, by its payload type name.
pub fn tap(rt: &Runtime, topic: &Topic) -> Result<Box<dyn Tap>, RuntimeError> {
    macro_rules! by_type {
        ($($t:ty),*) => {
            $(if topic.type_name == <$t as Payload>::TYPE_NAME { return typed::<$t>(rt, topic); })*
        };
    }
    homearm_ipc_types::with_all_payloads!(by_type);
    Err(RuntimeError::Service {
        service: topic.name.clone(),
        message: format!("no payload type {}", topic.type_name),
    })
}

/// Resolves `--topics` short names (`joint_state`, `sim/joint_state`) against the system's topics.
pub fn select_topics(all: Vec<Topic>, wanted: &[String]) -> Result<Vec<Topic>, InputError> {
    if wanted.is_empty() {
        return Ok(all);
    }
    wanted
        .iter()
        .map(|w| {
            all.iter()
                .find(|t| t.name.ends_with(&format!("/{w}")))
                .cloned()
                .ok_or_else(|| {
                    InputError(format!(
                        "--topics: '{w}' is not a topic; topics: {}",
                        all.iter()
                            .map(|t| t.name.split_once('/').map(|x| x.1).unwrap_or(&t.name).to_string())
                            .collect::<Vec<_>>()
                            .join(", ")
                    ))
                })
        })
        .collect()
}

/// What a recording holds, per topic.
#[derive(Debug, Clone, Default, PartialEq, Eq, serde::Serialize)]
pub struct RecordSummary {
    pub messages: BTreeMap<String, u64>,
    pub invalid: BTreeMap<String, u64>,
    pub file: PathBuf,
    /// With `--view`: derived messages per view topic (see [`crate::view`]).
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub views: BTreeMap<String, u64>,
}

impl std::fmt::Display for RecordSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let total: u64 = self.messages.values().sum();
        writeln!(
            f,
            "recorded {total} messages on {} topics to {}",
            self.messages.len(),
            self.file.display()
        )
    }
}

/// Why a recording could not be made or written.
#[derive(Debug, thiserror::Error)]
pub enum RecordingError {
    #[error(transparent)]
    Runtime(#[from] homearm_runtime::RuntimeError),
    /// Bad input: a topic asked for that the system does not have, or a recording (exported)
    /// that cannot be read.
    #[error(transparent)]
    Input(#[from] InputError),
    #[error("{path}: {source}")]
    File {
        path: std::path::PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// The disk filled (or the file-size limit was reached) while recording: the file holds
    /// the messages that fit, finished as a valid MCAP.
    #[error(
        "{path}: out of space ({source}): recording stopped; the file is complete and holds the {} messages that fit",
        summary.messages.values().sum::<u64>()
    )]
    Full {
        path: std::path::PathBuf,
        #[source]
        source: std::io::Error,
        summary: Box<RecordSummary>,
    },
    #[error("{path}: writing MCAP: {source}")]
    Mcap {
        path: std::path::PathBuf,
        #[source]
        source: mcap::McapError,
    },
}

impl RecordingError {
    pub(crate) fn mcap(path: &Path) -> impl FnOnce(mcap::McapError) -> Self + '_ {
        move |source| Self::Mcap {
            path: path.to_path_buf(),
            source,
        }
    }
}

/// A recorder pass later than this after the one before found the machine busy (see [`record`]).
const STALL_NS: u64 = 5_000_000;

/// Records `topics` of the system under `ipc` into `out` until `stop` says so or SIGINT /
/// SIGTERM arrives. `stop` is called once per poll cycle with `None` (the first call comes once
/// every topic is subscribed) and once per recorded message with its topic and bytes. Whatever is
/// queued when recording ends is drained into the file. The file is written under a temporary
/// name and renamed when complete, so an interrupted or failed recording never leaves a
/// half-written file under `out`.
pub fn record(
    ipc: &IpcConfig,
    out: &Path,
    topics: &[String],
    mut view: Option<&mut crate::view::Deriver>,
    mut stop: impl FnMut(Option<(&str, &[u8])>) -> bool,
) -> Result<RecordSummary, RecordingError> {
    homearm_runtime::log_only_iceoryx2_errors();
    let rt = Runtime::new(ipc, &format!("recorder-{}", std::process::id()), Source::Tool, 0)?;
    let chosen = select_topics(rt.names.all(), topics)?;
    let taps: Vec<Box<dyn Tap>> = chosen.iter().map(|t| tap(&rt, t)).collect::<Result<_, _>>()?;
    let tmp = out.with_extension("mcap.partial");
    // The file-size limit (`ulimit -f`) makes the kernel kill a process that writes past it
    // (SIGXFSZ); ignored, the write fails with EFBIG, which ends the recording cleanly.
    // SAFETY: setting a signal's disposition to SIG_IGN.
    unsafe { libc::signal(libc::SIGXFSZ, libc::SIG_IGN) };
    let mut rec = create_writer(&tmp)?;
    let mut channels = Vec::new();
    for t in &chosen {
        channels.push(
            add_channel(&mut rec.w, &t.name, t.type_name, &ipc.prefix).map_err(RecordingError::mcap(&tmp))?,
        );
    }
    let mut summary = RecordSummary {
        file: out.to_path_buf(),
        ..Default::default()
    };
    // Subscribers receive the last sample published before they existed (iceoryx2's history):
    // a recording holds the traffic from its start on, so older samples are left out.
    let started_ns = rt.clock.now_ns();
    let mut seq = 0u32;
    let mut views = crate::export::ViewChannels::default();
    let result: Result<(), RecordingError> = (|| {
        let mut done = false;
        let mut last_pass = false;
        let mut last_pass_ns = rt.clock.now_ns();
        loop {
            // `node.wait` errs on SIGINT/SIGTERM: the end of the recording.
            if !done && (stop(None) || rt.node().wait(Duration::from_micros(200)).is_err()) {
                done = true;
            }
            if last_pass {
                break;
            }
            // One more drain after the end, so nothing already delivered is lost.
            last_pass = done;
            // Everything queued, topic by topic: in the order it arrived, as the services saw it
            // (a pass runs every 0.2 ms). After a stall of this thread (the machine busy) that
            // order is lost: then it is written in the order it was sent (header stamps), or a
            // depth frame drained before the joint states sent ahead of it would replay against
            // older joint states.
            let pass_ns = rt.clock.now_ns();
            let stalled = pass_ns.saturating_sub(last_pass_ns) > STALL_NS;
            last_pass_ns = pass_ns;
            let mut pending: Vec<(usize, Vec<u8>, bool)> = Vec::new();
            for (k, tp) in taps.iter().enumerate() {
                tp.drain(&mut |bytes, ok| pending.push((k, bytes.to_vec(), ok)))?;
            }
            if stalled {
                pending.sort_by_key(|(_, b, _)| Header::read_from(b).map_or(0, |h| h.stamp_ns));
            }
            for (k, bytes, ok) in pending {
                let (name, bytes) = (&taps[k].topic().name, bytes.as_slice());
                let h = Header::read_from(bytes).unwrap_or_default();
                if h.stamp_ns < started_ns {
                    continue;
                }
                let now = rt.clock.now_ns();
                seq = seq.wrapping_add(1);
                let header = mcap::records::MessageHeader {
                    channel_id: channels[k],
                    sequence: seq,
                    log_time: now,
                    publish_time: h.stamp_ns,
                };
                rec.w
                    .write_to_known_channel(&header, bytes)
                    .map_err(RecordingError::mcap(&tmp))?;
                if ok && let Some(d) = view.as_deref_mut() {
                    let topic = strip_prefix(name);
                    match d.derive(topic, bytes, now) {
                        Ok(derived) => {
                            for v in &derived {
                                seq = seq.wrapping_add(1);
                                views
                                    .write(&mut rec.w, v, now, seq)
                                    .map_err(RecordingError::mcap(&tmp))?;
                            }
                        }
                        Err(e) => d.note(topic, &e.to_string()),
                    }
                }
                // Out of space: what is queued now is the last; the reserve takes it and the
                // summary.
                if rec.reserve.borrow().full.is_some() {
                    done = true;
                }
                *summary.messages.entry(name.clone()).or_default() += 1;
                if !ok {
                    *summary.invalid.entry(name.clone()).or_default() += 1;
                }
                if stop(Some((name, bytes))) {
                    done = true;
                }
            }
        }
        Ok(())
    })();
    summary.views = views.written;
    let full = rec.reserve.borrow_mut().full.take();
    let finished = result.and_then(|()| rec.finish(&tmp));
    match finished {
        Ok(()) => {
            std::fs::rename(&tmp, &summary.file).map_err(|source| RecordingError::File {
                path: summary.file.clone(),
                source,
            })?;
            match full {
                Some(source) => Err(RecordingError::Full {
                    path: summary.file.clone(),
                    source,
                    summary: Box::new(summary),
                }),
                None => Ok(summary),
            }
        }
        Err(e) => {
            let _ = std::fs::remove_file(&tmp);
            Err(e)
        }
    }
}

pub(crate) type McapWriter = mcap::Writer<BufWriter<ReservedFile>>;

/// A recording being written: the MCAP writer, what its file says of its reserve, and the file
/// (to cut the unused reserve off once finished).
pub(crate) struct Output {
    pub(crate) w: McapWriter,
    pub(crate) reserve: Rc<RefCell<Reserve>>,
    file: std::fs::File,
}

/// A recording's writer on a new file `path` (chunked, zstd, indexed), with space kept in
/// reserve (see [`crate::reserved`]).
pub(crate) fn create_writer(path: &Path) -> Result<Output, RecordingError> {
    let file_error = |source| RecordingError::File {
        path: path.to_path_buf(),
        source,
    };
    let file = std::fs::File::create(path).map_err(file_error)?;
    let handle = file.try_clone().map_err(file_error)?;
    let (reserved, reserve) = ReservedFile::new(file, crate::reserved::fallocate).map_err(file_error)?;
    let w = mcap::WriteOptions::new()
        .profile("homearm")
        .library(concat!("homearm ", env!("CARGO_PKG_VERSION")))
        .chunk_size(Some(crate::reserved::CHUNK_BYTES))
        .create(BufWriter::new(reserved))
        .map_err(RecordingError::mcap(path))?;
    Ok(Output {
        w,
        reserve,
        file: handle,
    })
}

impl Output {
    /// Finishes the MCAP (summary, footer) and cuts the file to what was written.
    pub(crate) fn finish(self, path: &Path) -> Result<(), RecordingError> {
        let Output { mut w, reserve, file } = self;
        w.finish().map_err(RecordingError::mcap(path))?;
        drop(w);
        let end = reserve.borrow().end;
        file.set_len(end).map_err(|source| RecordingError::File {
            path: path.to_path_buf(),
            source,
        })
    }
}

/// A channel for `topic` (full name) of payload `type_name`; its id.
fn add_channel(
    w: &mut McapWriter,
    topic: &str,
    type_name: &str,
    prefix: &str,
) -> Result<u16, mcap::McapError> {
    let schema_text = format!(
        "{} ({} bytes, #[repr(C)], little endian; see ipc-types)",
        type_name,
        payload_size(type_name)
    );
    let sid = w.add_schema(type_name, MESSAGE_ENCODING, schema_text.as_bytes())?;
    let meta = BTreeMap::from([("prefix".to_string(), prefix.to_string())]);
    w.add_channel(sid, topic, MESSAGE_ENCODING, &meta)
}

/// Writes `messages` (read from a recording, a part of one, say) as a recording at `out`: in the
/// same format as [`record`], complete or not at all.
pub fn write_recording(out: &Path, messages: &[Recorded]) -> Result<(), RecordingError> {
    write_complete(out, |tmp, out| {
        let w = &mut out.w;
        let mut channels = BTreeMap::new();
        for (seq, m) in messages.iter().enumerate() {
            let id = channel_for(w, &mut channels, m).map_err(RecordingError::mcap(tmp))?;
            let header = mcap::records::MessageHeader {
                channel_id: id,
                sequence: seq as u32 + 1,
                log_time: m.log_time,
                publish_time: m.publish_time,
            };
            w.write_to_known_channel(&header, &m.data)
                .map_err(RecordingError::mcap(tmp))?;
        }
        Ok(())
    })
}

/// The channel of `m`'s topic in `channels` (full topic name -> id), added on first use.
pub(crate) fn channel_for(
    w: &mut McapWriter,
    channels: &mut BTreeMap<String, u16>,
    m: &Recorded,
) -> Result<u16, mcap::McapError> {
    if let Some(id) = channels.get(&m.topic) {
        return Ok(*id);
    }
    let prefix = m.topic.split_once('/').map_or("", |x| x.0);
    let id = add_channel(w, &m.topic, &m.type_name, prefix)?;
    channels.insert(m.topic.clone(), id);
    Ok(id)
}

/// Writes a recording at `out` with `write(temporary path, output)`, complete or not at all: it
/// goes to a temporary file, finished and renamed once `write` succeeded, removed otherwise (a
/// write past the reserve fails, and the file goes).
pub(crate) fn write_complete(
    out: &Path,
    write: impl FnOnce(&Path, &mut Output) -> Result<(), RecordingError>,
) -> Result<(), RecordingError> {
    let tmp = out.with_extension("mcap.partial");
    let written = (|| -> Result<(), RecordingError> {
        let mut output = create_writer(&tmp)?;
        write(&tmp, &mut output)?;
        output.finish(&tmp)
    })();
    match written {
        Ok(()) => std::fs::rename(&tmp, out).map_err(|source| RecordingError::File {
            path: out.to_path_buf(),
            source,
        }),
        Err(e) => {
            let _ = std::fs::remove_file(&tmp);
            Err(e)
        }
    }
}

fn payload_size(type_name: &str) -> usize {
    macro_rules! size {
        ($($t:ty),*) => {
            $(if type_name == <$t as Payload>::TYPE_NAME { return std::mem::size_of::<$t>(); })*
        };
    }
    homearm_ipc_types::with_all_payloads!(size);
    0
}

/// One recorded message.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Recorded {
    pub topic: String,
    pub type_name: String,
    pub log_time: u64,
    pub publish_time: u64,
    pub data: Vec<u8>,
}

use homearm_pick::replay::{PICK_START_TYPE, PICK_TICK_TYPE};

/// Reads an MCAP file whole and hands `each` its messages in order; a file that cannot be read,
/// is no MCAP, is corrupt or truncated, or a message `each` refuses (its reason) is an error
/// naming the file.
pub fn for_each_mcap_message(
    path: &Path,
    mut each: impl FnMut(mcap::Message<'_>) -> Result<(), String>,
) -> Result<(), InputError> {
    let fail = |m: String| InputError(format!("{}: {m}", path.display()));
    let bytes = homearm_settings::input::read_bytes(path, homearm_settings::InputKind::Recording)
        .map_err(|e| fail(e.reason()))?;
    // The sans-io reader with a bound on every record and chunk: `mcap::MessageStream` sets
    // none on chunk contents (mcap 0.26), so a corrupt length inside a chunk made it allocate
    // that much (found by `homearm fuzz mcap`: an abort, or a capacity-overflow panic).
    let limit = bytes.len().saturating_mul(MAX_CHUNK_EXPANSION).max(1 << 20);
    let mut reader = mcap::sans_io::MessageReader::new_with_options(
        mcap::sans_io::LinearReaderOptions::default().with_record_length_limit(limit),
    );
    let (mut rest, mut read) = (&bytes[..], 0usize);
    while let Some(event) = reader.next_event() {
        match event {
            Ok(mcap::sans_io::MessageReadEvent::ReadRequest(n)) => {
                let n = n.min(rest.len());
                reader.insert(n).copy_from_slice(&rest[..n]);
                reader.notify_read(n);
                rest = &rest[n..];
            }
            Ok(mcap::sans_io::MessageReadEvent::Message(m)) => {
                read += 1;
                each(m).map_err(fail)?;
            }
            Err(e @ mcap::McapError::BadMagic) if read == 0 => {
                return Err(fail(format!("not a readable MCAP file: {e}")));
            }
            Err(e) => {
                return Err(fail(format!(
                    "corrupt or truncated MCAP ({read} messages read before the fault): {e}"
                )));
            }
        }
    }
    Ok(())
}

/// How much larger than the whole file a chunk's records may be once decompressed.
const MAX_CHUNK_EXPANSION: usize = 64;

/// Reads a whole recording, checking it fully first: a corrupt or truncated file is an error
/// naming the file, and nothing is returned from it.
pub fn read_recording(path: &Path) -> Result<Vec<Recorded>, InputError> {
    let (mut out, mut foreign) = (Vec::new(), 0usize);
    for_each_mcap_message(path, |m| {
        match checked(&m, out.len() + foreign)? {
            Some(r) => out.push(r),
            None => foreign += 1,
        }
        Ok(())
    })?;
    if out.is_empty() && foreign > 0 {
        return Err(InputError(format!(
            "{}: no {MESSAGE_ENCODING} channel ({foreign} messages in other encodings): not a homearm recording",
            path.display()
        )));
    }
    Ok(out)
}

/// A recorded message of a `homearm-repr-c` channel, checked (its schema a homearm payload type,
/// its size that type's); `None` for channels in other encodings (the views `homearm export`
/// and `record --view` add). `index`: how many messages came before it, for the error.
pub(crate) fn checked(m: &mcap::Message<'_>, index: usize) -> Result<Option<Recorded>, String> {
    if m.channel.message_encoding != MESSAGE_ENCODING {
        return Ok(None);
    }
    let type_name = m
        .channel
        .schema
        .as_ref()
        .map(|s| s.name.clone())
        .unwrap_or_default();
    let size = payload_size(&type_name);
    let pick_trace = [PICK_START_TYPE, PICK_TICK_TYPE].contains(&type_name.as_str());
    if size == 0 && !pick_trace {
        return Err(format!(
            "channel '{}' has schema '{type_name}', not a homearm payload type",
            m.channel.topic
        ));
    }
    if m.data.len() != size && !pick_trace {
        return Err(format!(
            "message {index} on '{}' has {} bytes; a {type_name} has {size}",
            m.channel.topic,
            m.data.len()
        ));
    }
    Ok(Some(Recorded {
        topic: m.channel.topic.clone(),
        type_name,
        log_time: m.log_time,
        publish_time: m.publish_time,
        data: m.data.to_vec(),
    }))
}

/// The topic without its system prefix: `p/sim/joint_state` -> `sim/joint_state`.
pub fn strip_prefix(topic: &str) -> &str {
    topic.split_once('/').map(|x| x.1).unwrap_or(topic)
}

/// The services `homearm replay --service` knows (each service issue adds its own), built from
/// the configuration folder: `grasp-ik` on the default scene, as the service runs by default;
/// `perception`; `sim` as it starts by default; `pick` (from a `homearm pick --record` trace);
/// every planner pool member.
pub fn registry(config_dir: &Path) -> Result<Vec<Box<dyn ReplayService>>, InputError> {
    let robot = homearm_urdf::Robot::from_settings(&config_dir.join("robot.toml"))
        .map_err(|e| InputError(e.to_string()))?;
    let scene = homearm_scene::Scene::load(&config_dir.join("scenes/kitchen_table.toml"))
        .map_err(|e| InputError(e.to_string()))?;
    let options = homearm_grasp_ik::settings::load(&config_dir.join("grasp.toml"))?;
    let pool_robot = robot.clone();
    let grasper = homearm_grasp_ik::request::Grasper::new(robot, options, &homearm_urdf::cache_dir())?;
    let grasp = homearm_grasp_ik::replay::GraspReplay::new(grasper, scene.clone())?;
    let perception_settings =
        homearm_perception::settings::PerceptionSettings::load(&config_dir.join("perception.toml"))
            .map_err(|e| InputError(e.to_string()))?;
    let kinematics = homearm_perception::service::CameraKinematics::new(
        pool_robot.model.clone(),
        homearm_perception::CAMERA_LINK,
    )?;
    let perception = homearm_perception::service::PerceptionService::new(perception_settings, kinematics);
    // The sim as `homearm-sim` starts by default: the default scene, both arms hanging, seed 1,
    // joint states at 1 kHz.
    let q0 = pool_robot
        .default_configuration()
        .map_err(|e| InputError(e.to_string()))?;
    let mut sim = homearm_sim::Sim::new(
        pool_robot.clone(),
        scene.clone(),
        homearm_sim::SimParams::default(),
        &q0,
        1,
    )?;
    homearm_sim::settings::configure(&mut sim, config_dir, None).map_err(|e| InputError(e.to_string()))?;
    let sim = homearm_sim::service::SimReplay::new(homearm_sim::service::SimLoop::new(sim, 1000.0));
    let pick = homearm_pick::PickModel::load(config_dir).map_err(|e| InputError(e.to_string()))?;
    let pick = homearm_pick::replay::PickReplay::new(pick);
    let mut services: Vec<Box<dyn ReplayService>> = vec![
        Box::new(grasp),
        Box::new(perception),
        Box::new(sim),
        Box::new(pick),
    ];
    // Every pool member of the default pool: each TrajOpt seed and BiRRT.
    let settings = homearm_planner::PlannerSettings::load(&config_dir.join("planner.toml"))
        .map_err(|e| InputError(e.to_string()))?;
    let seeds: Vec<String> = settings
        .seeds
        .iter()
        .map(|s| s.name.clone())
        .chain(["birrt".to_string()])
        .collect();
    for seed in seeds {
        let member = homearm_planner::member::PoolMember::new(
            pool_robot.clone(),
            settings.clone(),
            scene.clone(),
            &seed,
            &homearm_urdf::cache_dir(),
        )
        .map_err(|e| InputError(e.to_string()))?;
        services.push(Box::new(homearm_planner::member::PlannerReplay::new(member)));
    }
    Ok(services)
}

/// Observes every topic of a running system for `duration` (or until SIGINT): the input of
/// `latency live`.
pub fn observe(
    ipc: &IpcConfig,
    duration: Duration,
) -> Result<BTreeMap<String, Vec<crate::traffic::Observation>>, String> {
    let rt = Runtime::new(
        ipc,
        &format!("latency-live-{}", std::process::id()),
        Source::Tool,
        0,
    )
    .map_err(|e| e.to_string())?;
    let taps: Vec<Box<dyn Tap>> = rt
        .names
        .all()
        .iter()
        .map(|t| tap(&rt, t))
        .collect::<Result<_, _>>()
        .map_err(|e| e.to_string())?;
    let mut out: BTreeMap<String, Vec<crate::traffic::Observation>> = BTreeMap::new();
    let t0 = Instant::now();
    // Busy-ish polling keeps receive stamps close to arrival; `wait` also catches SIGINT.
    while t0.elapsed() < duration && rt.node().wait(Duration::from_micros(50)).is_ok() {
        for tp in &taps {
            tp.drain(&mut |bytes, _| {
                let recv_ns = rt.clock.now_ns();
                if let Some(header) = Header::read_from(bytes) {
                    out.entry(tp.topic().name.clone())
                        .or_default()
                        .push(crate::traffic::Observation { recv_ns, header });
                }
            })
            .map_err(|e| e.to_string())?;
        }
    }
    Ok(out)
}

/// Observations from a recording: receive time is the log time, the header is in the payload.
pub fn observations(recording: &[Recorded]) -> BTreeMap<String, Vec<crate::traffic::Observation>> {
    let mut out: BTreeMap<String, Vec<crate::traffic::Observation>> = BTreeMap::new();
    for m in recording {
        if let Some(header) = Header::read_from(&m.data) {
            out.entry(m.topic.clone())
                .or_default()
                .push(crate::traffic::Observation {
                    recv_ns: m.log_time,
                    header,
                });
        }
    }
    out
}
