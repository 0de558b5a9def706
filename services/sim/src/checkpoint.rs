//! The sim's state kept across restarts: joints, hands (the closure, each finger, the held
//! object) and every object's pose, written every few milliseconds to a checkpoint file and read
//! back by the next sim, so a restarted sim goes on where the killed one stopped instead of
//! jumping back to its start configuration and scene.
//!
//! The file holds two slots written in turn, each a header (magic, sequence number, length,
//! FNV-1a checksum) and the state as JSON: a write cut short by `kill -9` leaves the other slot
//! whole, and the reader takes the valid slot with the higher sequence number. Writes go through
//! a thread of their own, so the 1 kHz loop never waits for the file.

use std::fs::File;
use std::os::unix::fs::{FileExt, OpenOptionsExt};
use std::path::{Path, PathBuf};
use std::sync::mpsc::{Receiver, SyncSender};

use homearm_urdf::acm::{FNV_OFFSET, fnv1a};
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};
use serde::{Deserialize, Serialize};

/// Bytes of one slot (header and state).
pub const SLOT_BYTES: usize = 64 * 1024;
const HEADER_BYTES: usize = 32;
const MAGIC: &[u8; 8] = b"HMACKPT1";

/// A pose as `[x, y, z, qx, qy, qz, qw]`.
pub type PoseArray = [f64; 7];

/// Converts a pose to its array form.
pub fn pose_array(p: &Isometry3<f64>) -> PoseArray {
    let (t, q) = (p.translation.vector, p.rotation.quaternion());
    [t.x, t.y, t.z, q.i, q.j, q.k, q.w]
}

/// The pose an array holds, `None` unless finite with a quaternion of norm about 1.
pub fn array_pose(a: &PoseArray) -> Option<Isometry3<f64>> {
    let q = Quaternion::new(a[6], a[3], a[4], a[5]);
    let ok = a.iter().all(|v| v.is_finite()) && (q.norm() - 1.0).abs() < 1e-6;
    ok.then(|| {
        Isometry3::from_parts(
            Translation3::new(a[0], a[1], a[2]),
            UnitQuaternion::new_normalize(q),
        )
    })
}

/// One hand's state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HandSnapshot {
    /// The commanded closure, rad.
    pub target: f64,
    /// Each finger's own closure (a, b, thumb), rad.
    pub fingers: [f64; 3],
    /// Fingers stopped on contact, and the object each stopped on.
    pub blocked: [bool; 3],
    pub contact: [Option<u32>; 3],
    /// The held object and its pose in the hand frame.
    pub holding: Option<(u32, PoseArray)>,
}

/// One object's pose (base frame).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObjectSnapshot {
    pub id: u32,
    pub pose: PoseArray,
}

/// Everything a restarted sim needs to go on where the last one stopped.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SimState {
    /// The robot model's and the scene's fingerprints: a state resumes only in the same model
    /// and scene.
    pub model_fingerprint: u64,
    pub scene_fingerprint: u64,
    /// Sim time when taken (of the process that took it), ns.
    pub time_ns: u64,
    /// Position and velocity of every model variable.
    pub q: Vec<f64>,
    pub qd: Vec<f64>,
    /// Right, left.
    pub hands: [HandSnapshot; 2],
    pub objects: Vec<ObjectSnapshot>,
}

/// Why a checkpoint was not read, written or resumed from.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{path}: not a checkpoint ({why})")]
    Corrupt { path: PathBuf, why: String },
    /// The state is of another robot model or scene, or does not fit this one.
    #[error("the checkpoint does not fit: {0}")]
    Mismatch(String),
}

/// A checkpoint read from a file, with the sequence number of the slot it came from.
#[derive(Debug, Clone, PartialEq)]
pub struct Checkpoint {
    pub state: SimState,
    pub seq: u64,
}

fn io_error(path: &Path) -> impl FnOnce(std::io::Error) -> CheckpointError + '_ {
    move |source| CheckpointError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Encodes one slot: the header and the state's JSON.
fn encode_slot(state: &SimState, seq: u64) -> Result<Vec<u8>, String> {
    let json = serde_json::to_vec(state).map_err(|e| e.to_string())?;
    if json.len() > SLOT_BYTES - HEADER_BYTES {
        return Err(format!(
            "the state takes {} bytes, a slot holds {}",
            json.len(),
            SLOT_BYTES - HEADER_BYTES
        ));
    }
    let mut slot = Vec::with_capacity(HEADER_BYTES + json.len());
    slot.extend_from_slice(MAGIC);
    slot.extend_from_slice(&seq.to_le_bytes());
    slot.extend_from_slice(&(json.len() as u64).to_le_bytes());
    slot.extend_from_slice(&fnv1a(&json, FNV_OFFSET).to_le_bytes());
    slot.extend_from_slice(&json);
    Ok(slot)
}

/// Decodes one slot: `Ok(None)` for an empty (never written) slot.
fn decode_slot(bytes: &[u8]) -> Result<Option<Checkpoint>, String> {
    if bytes.len() < HEADER_BYTES || bytes.iter().all(|&b| b == 0) {
        return Ok(None);
    }
    if &bytes[..8] != MAGIC {
        return Err("bad magic".into());
    }
    let word = |i: usize| u64::from_le_bytes(bytes[i..i + 8].try_into().expect("8 bytes"));
    let (seq, len, sum) = (word(8), word(16) as usize, word(24));
    let json = bytes
        .get(HEADER_BYTES..HEADER_BYTES.saturating_add(len))
        .ok_or_else(|| format!("a length of {len} bytes past the slot's end"))?;
    if fnv1a(json, FNV_OFFSET) != sum {
        return Err("checksum mismatch (a write cut short)".into());
    }
    let state = serde_json::from_slice(json).map_err(|e| e.to_string())?;
    Ok(Some(Checkpoint { state, seq }))
}

/// Reads the newest whole state of a checkpoint file: `Ok(None)` when there is no file or
/// nothing was written to it yet; an error when it is not a checkpoint or neither slot is whole.
pub fn read(path: &Path) -> Result<Option<Checkpoint>, CheckpointError> {
    let meta = match std::fs::metadata(path) {
        Ok(m) => m,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(io_error(path)(e)),
    };
    let corrupt = |why: String| CheckpointError::Corrupt {
        path: path.to_path_buf(),
        why,
    };
    if !meta.is_file() || meta.len() > 2 * SLOT_BYTES as u64 {
        return Err(corrupt(format!(
            "a checkpoint is a regular file of at most {} bytes",
            2 * SLOT_BYTES
        )));
    }
    let bytes = std::fs::read(path).map_err(io_error(path))?;
    let slots: Vec<_> = bytes.chunks(SLOT_BYTES).map(decode_slot).collect();
    let newest = slots
        .iter()
        .filter_map(|s| s.as_ref().ok().cloned().flatten())
        .max_by_key(|c| c.seq);
    match (newest, slots.iter().find_map(|s| s.as_ref().err())) {
        (Some(c), _) => Ok(Some(c)),
        (None, Some(why)) => Err(corrupt(why.clone())),
        (None, None) => Ok(None),
    }
}

/// Writes states to a checkpoint file on a thread of its own; [`CheckpointWriter::offer`] never
/// blocks (a state offered while the last one is being written is dropped: the next one is a
/// few milliseconds newer).
pub struct CheckpointWriter {
    tx: Option<SyncSender<SimState>>,
    thread: Option<std::thread::JoinHandle<Result<(), CheckpointError>>>,
}

impl CheckpointWriter {
    /// Opens (creating it owner-only) `path` for writing; the first state written gets
    /// sequence number `next_seq` (one past the newest read from it, so the slot a resumed
    /// state came from is overwritten last).
    pub fn open(path: &Path, next_seq: u64) -> Result<Self, CheckpointError> {
        let file = std::fs::OpenOptions::new()
            .create(true)
            .write(true)
            .truncate(false)
            .mode(0o600)
            .open(path)
            .map_err(io_error(path))?;
        let (tx, rx) = std::sync::mpsc::sync_channel(1);
        let path = path.to_path_buf();
        let thread = std::thread::spawn(move || write_states(&file, &path, next_seq, rx));
        Ok(Self {
            tx: Some(tx),
            thread: Some(thread),
        })
    }

    /// Hands a state to the writer thread, unless it is still writing the last one.
    pub fn offer(&self, state: SimState) {
        // Full: still writing; disconnected: the thread ended on an error, which `finish` reports.
        if let Some(tx) = &self.tx {
            let _ = tx.try_send(state);
        }
    }

    /// Writes `last` (waiting for the writer) and reports the first write error, if any.
    pub fn finish(mut self, last: SimState) -> Result<(), CheckpointError> {
        if let Some(tx) = self.tx.take() {
            let _ = tx.send(last);
        }
        match self.thread.take().map(|t| t.join()) {
            Some(Ok(r)) => r,
            Some(Err(_)) => Err(CheckpointError::Mismatch("the checkpoint thread panicked".into())),
            None => Ok(()),
        }
    }
}

fn write_states(
    file: &File,
    path: &Path,
    mut seq: u64,
    rx: Receiver<SimState>,
) -> Result<(), CheckpointError> {
    while let Ok(state) = rx.recv() {
        let slot = encode_slot(&state, seq).map_err(|why| CheckpointError::Corrupt {
            path: path.to_path_buf(),
            why,
        })?;
        let at = (seq % 2) * SLOT_BYTES as u64;
        file.write_all_at(&slot, at).map_err(io_error(path))?;
        seq += 1;
    }
    Ok(())
}

/// How a sim started, given its checkpoint file.
#[derive(Debug, Clone, PartialEq)]
pub enum Start {
    /// No checkpoint yet: from the scene and the start configuration.
    Fresh,
    /// From the scene, as asked (`--fresh`), though a checkpoint exists.
    FreshAsAsked,
    /// From the checkpoint, taken at this sim time of the last sim.
    Resumed { time_ns: u64 },
    /// From the scene: the checkpoint could not be read or does not fit (why).
    Refused(String),
}

impl std::fmt::Display for Start {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Start::Fresh => write!(f, "no checkpoint yet: starting from the scene"),
            Start::FreshAsAsked => write!(f, "--fresh: starting from the scene, not the checkpoint"),
            Start::Resumed { time_ns } => write!(
                f,
                "resumed from the checkpoint taken at {} ms of the last sim's time",
                time_ns / 1_000_000
            ),
            Start::Refused(why) => write!(f, "{why}; starting from the scene"),
        }
    }
}

/// Resumes `sim` from the checkpoint at `path` unless `fresh`. A checkpoint that cannot be read
/// or does not fit leaves the sim as built (a checkpoint is a cache of the sim's state, not an
/// input to refuse: the file is overwritten as the new sim runs). Returns how it started and the
/// sequence number a [`CheckpointWriter`] of the same file goes on from.
pub fn start_from(sim: &mut crate::Sim, path: &Path, fresh: bool) -> (Start, u64) {
    let c = match read(path) {
        Ok(Some(c)) => c,
        Ok(None) => return (Start::Fresh, 1),
        Err(e) => return (Start::Refused(e.to_string()), 1),
    };
    let start = if fresh {
        Start::FreshAsAsked
    } else {
        match sim.resume(&c.state) {
            Ok(()) => Start::Resumed {
                time_ns: c.state.time_ns,
            },
            Err(e) => Start::Refused(format!("{}: {e}", path.display())),
        }
    };
    (start, c.seq + 1)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state(t: u64) -> SimState {
        let hand = HandSnapshot {
            target: 1.0,
            fingers: [0.5, 0.6, 0.7],
            blocked: [true, false, true],
            contact: [Some(3), None, Some(3)],
            holding: Some((3, [0.0, 0.0, 0.1, 0.0, 0.0, 0.0, 1.0])),
        };
        SimState {
            model_fingerprint: 7,
            scene_fingerprint: 9,
            time_ns: t,
            q: vec![0.1, -0.2, 0.3],
            qd: vec![0.0; 3],
            hands: [hand.clone(), hand],
            objects: vec![ObjectSnapshot {
                id: 3,
                pose: [0.5, 0.1, 0.8, 0.0, 0.0, 0.0, 1.0],
            }],
        }
    }

    fn scratch(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("homearm-ckpt-{}-{name}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        dir.join("sim.checkpoint")
    }

    #[test]
    fn the_newest_whole_slot_is_read_back() {
        let path = scratch("newest");
        assert!(read(&path).unwrap().is_none(), "no file: nothing to resume");
        let w = CheckpointWriter::open(&path, 1).unwrap();
        w.finish(state(5)).unwrap();
        let w = CheckpointWriter::open(&path, 2).unwrap();
        w.finish(state(6)).unwrap();
        let c = read(&path).unwrap().unwrap();
        assert_eq!((c.seq, c.state.clone()), (2, state(6)));
        // A write of slot 0 (seq 2) cut short: slot 1 (seq 1) is taken.
        let mut bytes = std::fs::read(&path).unwrap();
        bytes[HEADER_BYTES + 10] ^= 0xff;
        std::fs::write(&path, &bytes).unwrap();
        let c = read(&path).unwrap().unwrap();
        assert_eq!((c.seq, c.state.time_ns), (1, 5));
        std::fs::remove_dir_all(path.parent().unwrap()).unwrap();
    }

    #[test]
    fn files_that_are_not_checkpoints_are_refused() {
        let path = scratch("refused");
        std::fs::write(&path, b"not a checkpoint at all, but longer than one header").unwrap();
        let e = read(&path).unwrap_err().to_string();
        assert!(e.contains("not a checkpoint (bad magic)"), "{e}");
        std::fs::write(&path, vec![1u8; 3 * SLOT_BYTES]).unwrap();
        let e = read(&path).unwrap_err().to_string();
        assert!(e.contains("at most"), "{e}");
        let mut slot = encode_slot(&state(1), 1).unwrap();
        slot[16] = 0xff; // a length past the end
        std::fs::write(&path, &slot).unwrap();
        let e = read(&path).unwrap_err().to_string();
        assert!(e.contains("past the slot's end"), "{e}");
        let e = read(path.parent().unwrap()).unwrap_err().to_string();
        assert!(e.contains("regular file"), "{e}");
        std::fs::remove_dir_all(path.parent().unwrap()).unwrap();
    }

    #[test]
    fn poses_round_trip_and_bad_quaternions_are_refused() {
        let p = Isometry3::new(
            nalgebra::Vector3::new(0.1, 0.2, 0.3),
            nalgebra::Vector3::new(0.3, -0.2, 0.1),
        );
        let back = array_pose(&pose_array(&p)).unwrap();
        assert!((back.to_homogeneous() - p.to_homogeneous()).abs().max() < 1e-12);
        assert!(array_pose(&[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 2.0]).is_none());
        assert!(array_pose(&[f64::NAN, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]).is_none());
    }
}
