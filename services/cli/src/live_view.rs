//! `homearm view`: the view channels ([`crate::view`]) of the running system, served live over
//! the Foxglove WebSocket protocol (the `foxglove` crate's server) on the local host only, so
//! the Foxglove app connected to `ws://localhost:PORT` shows the robot moving, the point cloud,
//! perceived objects and each plan as it is made.

use std::collections::BTreeMap;
use std::sync::Arc;
use std::time::{Duration, Instant};

use foxglove::{ChannelBuilder, Context, PartialMetadata, RawChannel, Schema, WebSocketServer};
use homearm_runtime::{IpcConfig, Runtime};

use crate::recording::{Tap, strip_prefix, tap};
use crate::view::{Deriver, View};

/// How often `/robot_description` is sent again, for clients that connect later.
const DESCRIPTION_PERIOD: Duration = Duration::from_secs(1);

/// What a live view served.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct ServeSummary {
    pub port: u16,
    /// Messages sent per view topic (to however many clients were subscribed).
    pub sent: BTreeMap<String, u64>,
    /// Messages of viewed topics left out, by topic and reason.
    pub skipped: BTreeMap<String, u64>,
}

/// Why a live view could not run.
#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    /// The port cannot be listened on (in use, or privileged).
    #[error("--port {port}: cannot listen on 127.0.0.1:{port}: {reason}")]
    Port { port: u16, reason: String },
    #[error(transparent)]
    Runtime(#[from] homearm_runtime::RuntimeError),
    #[error("{0}")]
    Server(String),
}

/// The view channels on one context, built once.
fn channels(ctx: &Arc<Context>) -> Result<BTreeMap<View, Arc<RawChannel>>, ServeError> {
    View::ALL
        .iter()
        .map(|&v| {
            let s = v.schema();
            let channel = ChannelBuilder::new(v.topic())
                .context(ctx)
                .message_encoding(s.message_encoding)
                .schema(Schema::new(s.name, s.encoding, s.data))
                .build_raw()
                .map_err(|e| ServeError::Server(e.to_string()))?;
            Ok((v, channel))
        })
        .collect()
}

/// Serves the system under `ipc` on `port` (0: any free one) until `stop` says so or SIGINT /
/// SIGTERM arrives; `ready(port)` is called once clients can connect.
pub fn serve(
    ipc: &IpcConfig,
    mut deriver: Deriver,
    port: u16,
    ready: impl FnOnce(u16),
    mut stop: impl FnMut() -> bool,
) -> Result<ServeSummary, ServeError> {
    homearm_runtime::log_only_iceoryx2_errors();
    let ctx = Context::new();
    let server = WebSocketServer::new()
        .name("homearm")
        .bind("127.0.0.1", port)
        .context(&ctx)
        .start_blocking()
        .map_err(|e| ServeError::Port {
            port,
            reason: e.to_string(),
        })?;
    let chans = channels(&ctx)?;
    let rt = Runtime::new(
        ipc,
        &format!("view-{}", std::process::id()),
        homearm_ipc_types::Source::Tool,
        0,
    )?;
    let taps: Vec<Box<dyn Tap>> = rt
        .names
        .all()
        .iter()
        .map(|t| tap(&rt, t))
        .collect::<Result<_, _>>()?;
    let mut summary = ServeSummary {
        port: server.port(),
        ..Default::default()
    };
    ready(summary.port);
    let mut described = Instant::now();
    while !stop() && rt.node().wait(Duration::from_micros(500)).is_ok() {
        // Rendering the camera's views costs a few ms a frame: only while someone looks.
        deriver.skip_camera = ![View::Depth, View::Points].iter().any(|v| chans[v].has_sinks());
        if described.elapsed() >= DESCRIPTION_PERIOD {
            described = Instant::now();
            deriver.describe_again();
        }
        for tp in &taps {
            tp.drain(&mut |bytes, ok| {
                if !ok {
                    return;
                }
                let topic = strip_prefix(&tp.topic().name);
                match deriver.derive(topic, bytes, rt.clock.now_ns()) {
                    Ok(views) => {
                        for v in views {
                            let meta = PartialMetadata {
                                log_time: Some(v.stamp_ns),
                            };
                            chans[&v.view].log_with_meta(&v.data, meta);
                            *summary.sent.entry(v.view.topic().to_string()).or_default() += 1;
                        }
                    }
                    Err(e) => deriver.note(topic, &e.to_string()),
                }
            })?;
        }
    }
    summary.skipped = deriver.skipped.clone();
    server.stop().wait_blocking();
    Ok(summary)
}
