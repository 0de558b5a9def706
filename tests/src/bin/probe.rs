//! `homearm-probe`: what a process may do to a running system (prefix and IPC root from
//! `HOMEARM_PREFIX` / `HOMEARM_IPC_ROOT`), tried step by step and printed as one JSON line:
//! open the system's shared-memory files, create a node, publish a joint trajectory command to
//! the sim (a zeroed, invalid one: the sim drops and counts it), read depth frames. The
//! security test runs it as the owner (everything works) and as another user (nothing does).

use std::time::{Duration, Instant};

use homearm_ipc_types::Source;
use homearm_ipc_types::command::JointTrajectory;
use homearm_ipc_types::sim::DepthFrame;
use homearm_runtime::{IpcConfig, Runtime};
use serde_json::{Value, json};

/// How long the probe waits for a depth frame (the sim sends 30 a second).
const FRAME_WAIT: Duration = Duration::from_secs(3);

/// The system's files in /dev/shm, and how many of them this process could open for reading.
fn shm_files(ipc: &IpcConfig) -> (usize, usize) {
    let prefix = ipc.file_prefix();
    let files: Vec<_> = std::fs::read_dir("/dev/shm")
        .into_iter()
        .flatten()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().starts_with(&prefix))
        .map(|e| e.path())
        .collect();
    let opened = files.iter().filter(|f| std::fs::File::open(f).is_ok()).count();
    (files.len(), opened)
}

/// The steps over IPC: a node, a trajectory command published, depth frames read.
fn over_ipc(ipc: &IpcConfig, out: &mut serde_json::Map<String, Value>) {
    let err = |e: homearm_runtime::RuntimeError| Value::String(format!("error: {e}"));
    let rt = match Runtime::new(ipc, "probe", Source::Tool, 0) {
        Ok(rt) => rt,
        Err(e) => {
            out.insert("node".into(), err(e));
            return;
        }
    };
    out.insert("node".into(), "ok".into());
    let published = rt
        .publisher::<JointTrajectory>(&rt.names.joint_trajectory())
        .and_then(|p| p.publish(&rt.clock, 0, |_| {}));
    out.insert(
        "publish_trajectory".into(),
        published.map_or_else(err, |_| "ok".into()),
    );
    let frames = rt.subscriber::<DepthFrame>(&rt.names.depth_frame()).map(|sub| {
        let t0 = Instant::now();
        let mut n = 0;
        while n == 0 && t0.elapsed() < FRAME_WAIT {
            let _ = rt.node().wait(Duration::from_millis(10));
            n += sub.receive(|_| {}).unwrap_or(0);
        }
        n
    });
    out.insert("depth_frames".into(), frames.map_or_else(err, |n| json!(n)));
}

fn main() {
    let ipc = IpcConfig::from_env("probe");
    let (files, opened) = shm_files(&ipc);
    let mut out = serde_json::Map::new();
    out.insert("uid".into(), json!(homearm_supervisor::private::effective_uid()));
    out.insert("shm_files".into(), json!(files));
    out.insert("shm_files_opened".into(), json!(opened));
    over_ipc(&ipc, &mut out);
    println!("{}", Value::Object(out));
}
