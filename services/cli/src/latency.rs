//! `homearm latency transport`: ping-pong between two processes over iceoryx2, small payload and a
//! full depth frame, busy-poll and WaitSet, round trips in an HDR histogram.

use std::collections::BTreeMap;
use std::fmt;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use hdrhistogram::Histogram;
use homearm_ipc_types::sim::DepthFrame;
use homearm_ipc_types::system::Ping;
use homearm_ipc_types::{Payload, Source};
use homearm_runtime::{Control, IpcConfig, LoopMode, Publisher, Runtime, RuntimeError, Subscriber, run_loop};
use serde::Serialize;

/// Which payload travels.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Probe {
    Small,
    Depth,
}

impl Probe {
    pub fn name(self) -> &'static str {
        match self {
            Probe::Small => "small",
            Probe::Depth => "depth",
        }
    }
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "small" => Some(Probe::Small),
            "depth" => Some(Probe::Depth),
            _ => None,
        }
    }
}

pub fn mode_name(m: LoopMode) -> &'static str {
    match m {
        LoopMode::BusyPoll => "busy",
        LoopMode::WaitSet => "waitset",
    }
}

pub fn parse_mode(s: &str) -> Option<LoopMode> {
    match s {
        "busy" => Some(LoopMode::BusyPoll),
        "waitset" => Some(LoopMode::WaitSet),
        _ => None,
    }
}

/// Pins the calling process to one CPU.
pub fn pin_to_cpu(cpu: usize) {
    // SAFETY: a zeroed cpu_set_t is a valid empty set; CPU_SET writes within it.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_SET(cpu, &mut set);
        libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set);
    }
}

/// A probe payload: what the pinger writes besides the header so the message validates. Only a few
/// fields are written; the depth pixels stay as they are in shared memory (zero-copy).
trait ProbePayload: Payload {
    fn prepare(&mut self);
}

impl ProbePayload for Ping {
    fn prepare(&mut self) {}
}

impl ProbePayload for DepthFrame {
    fn prepare(&mut self) {
        self.fx = 554.0;
        self.fy = 554.0;
        self.cx = 320.0;
        self.cy = 240.0;
        self.width = homearm_ipc_types::sim::DEPTH_WIDTH as u32;
        self.height = homearm_ipc_types::sim::DEPTH_HEIGHT as u32;
        self.base_from_camera_position = [0.0; 3];
        self.base_from_camera_quat = [0.0, 0.0, 0.0, 1.0];
    }
}

/// Round-trip percentiles in microseconds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct RttStats {
    pub n: u64,
    pub p50_us: f64,
    pub p90_us: f64,
    pub p99_us: f64,
    pub max_us: f64,
}

impl RttStats {
    fn from(h: &Histogram<u64>) -> Self {
        let us = |q: f64| h.value_at_quantile(q) as f64 / 1000.0;
        Self {
            n: h.len(),
            p50_us: us(0.5),
            p90_us: us(0.9),
            p99_us: us(0.99),
            max_us: h.max() as f64 / 1000.0,
        }
    }
}

/// Why a latency measurement could not be made.
#[derive(Debug, thiserror::Error)]
pub enum LatencyError {
    #[error(transparent)]
    Runtime(#[from] RuntimeError),
    #[error("the echo process: {0}")]
    Echo(String),
    #[error("the histogram: {0}")]
    Histogram(String),
    #[error(transparent)]
    Plot(#[from] crate::plots::PlotError),
}

/// The echo side: answers every ping with a pong carrying the ping's stamp as its source stamp.
/// Runs until SIGTERM/SIGINT.
pub fn pong(ipc: &IpcConfig, probe: Probe, mode: LoopMode) -> Result<(), LatencyError> {
    let rt = Runtime::new(ipc, "latency-pong", Source::Tool, 0)?;
    match probe {
        Probe::Small => echo::<Ping>(&rt, &rt.names.ping(), &rt.names.pong(), mode),
        Probe::Depth => echo::<DepthFrame>(&rt, &rt.names.ping_depth(), &rt.names.pong_depth(), mode),
    }
}

fn echo<T: ProbePayload>(rt: &Runtime, ping: &str, pong: &str, mode: LoopMode) -> Result<(), LatencyError> {
    let sub: Subscriber<T> = rt.subscriber(ping)?;
    let publ: Publisher<T> = rt.publisher(pong)?;
    publ.set_notify(mode == LoopMode::WaitSet);
    run_loop(rt, &[&sub], None, mode, |_| {
        let mut stamps = Vec::new();
        sub.receive(|p| stamps.push(p.header().stamp_ns))?;
        for s in stamps {
            // The frame is not rewritten: zero-copy, only the header changes.
            publ.publish_reusing(&rt.clock, s, T::prepare)?;
        }
        Ok(Control::Continue)
    })?;
    Ok(())
}

/// The timing side, in this process: `n` round trips after a warm-up. A round trip runs from just
/// before the ping's loan to the pong's arrival.
fn ping_run<T: ProbePayload>(
    rt: &Runtime,
    ping: &str,
    pong: &str,
    mode: LoopMode,
    n: usize,
) -> Result<RttStats, LatencyError> {
    let publ: Publisher<T> = rt.publisher(ping)?;
    // Busy-polling peers need no wake-up: skip the notification's system call.
    publ.set_notify(mode == LoopMode::WaitSet);
    let sub: Subscriber<T> = rt.subscriber(pong)?;
    let mut hist = Histogram::<u64>::new_with_bounds(1, 60_000_000_000, 3)
        .map_err(|e| LatencyError::Histogram(e.to_string()))?;
    // Warm-up: until the echo process answers, then a few hundred more round trips.
    let t0 = Instant::now();
    let mut answered = 0;
    while answered < 200 {
        publ.publish_reusing(&rt.clock, 0, T::prepare)?;
        if wait_for_any(&sub, mode, Duration::from_millis(20))? {
            answered += 1;
        }
        if t0.elapsed() > Duration::from_secs(10) {
            return Err(LatencyError::Echo("did not answer within 10 s".into()));
        }
    }
    for _ in 0..n {
        let before = rt.clock.now_ns();
        publ.publish_reusing(&rt.clock, 0, T::prepare)?;
        if !wait_for_any(&sub, mode, Duration::from_secs(1))? {
            return Err(LatencyError::Echo("a ping got no pong within 1 s".into()));
        }
        let rtt = rt.clock.now_ns() - before;
        hist.record(rtt.max(1))
            .map_err(|e| LatencyError::Histogram(e.to_string()))?;
    }
    Ok(RttStats::from(&hist))
}

/// Waits until at least one message arrives (consuming everything queued).
fn wait_for_any<T: Payload>(
    sub: &Subscriber<T>,
    mode: LoopMode,
    limit: Duration,
) -> Result<bool, RuntimeError> {
    let t0 = Instant::now();
    loop {
        if sub.receive(|_| {})? > 0 {
            return Ok(true);
        }
        if t0.elapsed() > limit {
            return Ok(false);
        }
        if mode == LoopMode::WaitSet {
            let _ = sub.listener().timed_wait(|_| {}, Duration::from_millis(5));
        } else {
            std::hint::spin_loop();
        }
    }
}

/// One measured case: the payload, the loop mode, and the CPUs of the two processes.
#[derive(Debug, Clone, Copy)]
pub struct Case {
    pub key: &'static str,
    pub probe: Probe,
    pub mode: LoopMode,
    pub ping_cpu: usize,
    pub pong_cpu: usize,
}

/// The cases `latency transport` reports: busy poll across the two CPUs, WaitSet on one CPU (the
/// design target) and, for comparison, across CPUs.
pub const CASES: [Case; 5] = [
    Case {
        key: "small_busy",
        probe: Probe::Small,
        mode: LoopMode::BusyPoll,
        ping_cpu: 0,
        pong_cpu: 1,
    },
    Case {
        key: "small_waitset",
        probe: Probe::Small,
        mode: LoopMode::WaitSet,
        ping_cpu: 0,
        pong_cpu: 0,
    },
    Case {
        key: "depth_busy",
        probe: Probe::Depth,
        mode: LoopMode::BusyPoll,
        ping_cpu: 0,
        pong_cpu: 1,
    },
    Case {
        key: "depth_waitset",
        probe: Probe::Depth,
        mode: LoopMode::WaitSet,
        ping_cpu: 0,
        pong_cpu: 0,
    },
    Case {
        key: "small_waitset_cross_core",
        probe: Probe::Small,
        mode: LoopMode::WaitSet,
        ping_cpu: 0,
        pong_cpu: 1,
    },
];

struct EchoProcess(Child);

impl Drop for EchoProcess {
    fn drop(&mut self) {
        homearm_supervisor::os::signal(self.0.id(), libc::SIGTERM);
        let t0 = Instant::now();
        while t0.elapsed() < Duration::from_secs(2) {
            if let Ok(Some(_)) = self.0.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Measures one case with a fresh echo process under its own prefix; returns the statistics.
pub fn measure(case: &Case, n: usize) -> Result<RttStats, LatencyError> {
    // Online CPUs, not `available_parallelism` (which shrinks to 1 once this process is pinned).
    // SAFETY: sysconf has no preconditions.
    let cpus = unsafe { libc::sysconf(libc::_SC_NPROCESSORS_ONLN) }.max(1) as usize;
    let (ping_cpu, pong_cpu) = (case.ping_cpu % cpus, case.pong_cpu % cpus);
    let prefix = format!("lat{}_{}", std::process::id(), case.key);
    let ipc = IpcConfig::new(&prefix);
    let exe =
        std::env::current_exe().map_err(|e| LatencyError::Echo(format!("cannot find this program: {e}")))?;
    let child = Command::new(exe)
        .args([
            "latency",
            "pong",
            "--prefix",
            &prefix,
            "--probe",
            case.probe.name(),
            "--mode",
            mode_name(case.mode),
            "--cpu",
            &pong_cpu.to_string(),
        ])
        .stdin(Stdio::null())
        .spawn()
        .map_err(|e| LatencyError::Echo(format!("cannot start: {e}")))?;
    let echo = EchoProcess(child);
    pin_to_cpu(ping_cpu);
    let result = {
        let rt = Runtime::new(&ipc, "latency-ping", Source::Tool, 0)?;
        match case.probe {
            Probe::Small => ping_run::<Ping>(&rt, &rt.names.ping(), &rt.names.pong(), case.mode, n),
            Probe::Depth => {
                ping_run::<DepthFrame>(&rt, &rt.names.ping_depth(), &rt.names.pong_depth(), case.mode, n)
            }
        }
    };
    drop(echo);
    homearm_supervisor::cleanup::remove_residue(&ipc);
    result
}

/// `homearm latency transport`: round-trip percentiles per case, and how the cases were set up.
#[derive(Debug, Clone, PartialEq)]
pub struct TransportReport {
    /// Per case measured, in [`CASES`] order: its key and round trips.
    pub cases: Vec<(String, RttStats)>,
}

/// The setup of the transport cases (the `setup` object of the JSON).
#[derive(Serialize)]
struct TransportSetup {
    payload_bytes: BTreeMap<&'static str, usize>,
    cpus: BTreeMap<&'static str, &'static str>,
}

impl Serialize for TransportReport {
    /// One object per case key, and `setup`.
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeMap;
        let mut m = s.serialize_map(Some(self.cases.len() + 1))?;
        for (k, stats) in &self.cases {
            m.serialize_entry(k, stats)?;
        }
        let setup = TransportSetup {
            payload_bytes: [
                ("small", std::mem::size_of::<Ping>()),
                ("depth", std::mem::size_of::<DepthFrame>()),
            ]
            .into(),
            cpus: [
                ("busy", "ping on CPU 0, echo on CPU 1"),
                ("waitset", "both on CPU 0"),
                ("small_waitset_cross_core", "ping on CPU 0, echo on CPU 1"),
            ]
            .into(),
        };
        m.serialize_entry("setup", &setup)?;
        m.end()
    }
}

impl fmt::Display for TransportReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "{:26} {:>9} {:>9} {:>9} {:>9}",
            "round trip (us)", "p50", "p90", "p99", "max"
        )?;
        for (k, s) in &self.cases {
            writeln!(
                f,
                "{k:26} {:9.2} {:9.2} {:9.2} {:9.2}",
                s.p50_us, s.p90_us, s.p99_us, s.max_us
            )?;
        }
        Ok(())
    }
}

/// Measures every one of [`CASES`] (or `only`).
pub fn transport(
    n_small: usize,
    n_depth: usize,
    only: Option<&str>,
    mut progress: impl FnMut(&str),
) -> Result<TransportReport, LatencyError> {
    let mut cases = Vec::new();
    for c in CASES.iter().filter(|c| only.is_none_or(|o| o == c.key)) {
        progress(c.key);
        let n = if c.probe == Probe::Depth { n_depth } else { n_small };
        cases.push((c.key.to_string(), measure(c, n)?));
    }
    Ok(TransportReport { cases })
}

/// Draws p50/p90/p99/max per case, log scale.
pub fn plot(path: &std::path::Path, rows: &[(String, RttStats)]) -> Result<(), crate::plots::PlotError> {
    use crate::plots::{Series, grouped_bars_log};
    let cats: Vec<String> = rows.iter().map(|(k, _)| k.clone()).collect();
    let pick = |f: fn(&RttStats) -> f64| rows.iter().map(|(_, s)| f(s)).collect();
    grouped_bars_log(
        path,
        "iceoryx2 round trip between two processes",
        "round trip (us)",
        &cats,
        &[
            Series {
                name: "p50",
                values: pick(|s| s.p50_us),
            },
            Series {
                name: "p90",
                values: pick(|s| s.p90_us),
            },
            Series {
                name: "p99",
                values: pick(|s| s.p99_us),
            },
            Series {
                name: "max",
                values: pick(|s| s.max_us),
            },
        ],
    )
}

/// What a spinning real-time thread sees of its CPU (`homearm latency spin`): how often, and for
/// how long, it does not run at all. A 1 kHz loop cannot be on time through such a gap, whatever
/// it does, so this is the floor under the sim loop's missed periods on a machine.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpinFloor {
    /// Whether the thread got SCHED_FIFO (priority 50, as the sim's loop).
    pub realtime: bool,
    pub cpu: Option<usize>,
    /// Time spent spinning (the measured time), seconds.
    pub spinning_s: f64,
    pub clock_reads: u64,
    /// Gaps between consecutive clock reads longer than 100 us (the sim counts these as stalls),
    /// longer than 500 us (half a 1 kHz period), and the longest.
    pub gaps_over_100us: u64,
    pub gaps_over_500us: u64,
    pub max_gap_us: f64,
    /// Summed length of the gaps over 100 us, ms.
    pub lost_ms: f64,
}

impl SpinFloor {
    pub fn gaps_over_500us_per_minute(&self) -> f64 {
        self.gaps_over_500us as f64 * 60.0 / self.spinning_s.max(1e-9)
    }
}

impl Serialize for SpinFloor {
    /// Its fields and `gaps_over_500us_per_minute`.
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        #[derive(Serialize)]
        struct Shown {
            realtime: bool,
            cpu: Option<usize>,
            spinning_s: f64,
            clock_reads: u64,
            gaps_over_100us: u64,
            gaps_over_500us: u64,
            gaps_over_500us_per_minute: f64,
            max_gap_us: f64,
            lost_ms: f64,
        }
        Shown {
            realtime: self.realtime,
            cpu: self.cpu,
            spinning_s: self.spinning_s,
            clock_reads: self.clock_reads,
            gaps_over_100us: self.gaps_over_100us,
            gaps_over_500us: self.gaps_over_500us,
            gaps_over_500us_per_minute: self.gaps_over_500us_per_minute(),
            max_gap_us: self.max_gap_us,
            lost_ms: self.lost_ms,
        }
        .serialize(s)
    }
}

impl fmt::Display for SpinFloor {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "spun {:.1} s{} ({}): {} gaps over 100 us, {} over 500 us (half a 1 kHz period), longest {:.0} us, {:.1} ms lost",
            self.spinning_s,
            self.cpu.map(|c| format!(" on CPU {c}")).unwrap_or_default(),
            if self.realtime {
                "SCHED_FIFO 50"
            } else {
                "normal priority: no real-time privilege"
            },
            self.gaps_over_100us,
            self.gaps_over_500us,
            self.max_gap_us,
            self.lost_ms
        )
    }
}

/// Spinning windows and the pause between them: the kernel throttles real-time threads that run
/// more than `sched_rt_runtime_us` (default 950 ms) of every second; pausing avoids measuring that.
const SPIN_WINDOW: Duration = Duration::from_millis(800);
const SPIN_PAUSE: Duration = Duration::from_millis(200);

/// Spins a thread (SCHED_FIFO when allowed, on `cpu` when given) reading the monotonic clock for
/// `spinning` in total, in windows of [`SPIN_WINDOW`]; gaps between reads are what it measures.
pub fn spin_floor(spinning: Duration, cpu: Option<usize>) -> SpinFloor {
    std::thread::spawn(move || {
        if let Some(c) = cpu {
            pin_to_cpu(c);
        }
        // The sim loop's priority: the floor that loop sees. Failure only means no real-time priority.
        let realtime = homearm_runtime::set_fifo_priority(homearm_runtime::SIM_LOOP_PRIORITY).is_ok();
        let mut f = SpinFloor {
            realtime,
            cpu,
            spinning_s: 0.0,
            clock_reads: 0,
            gaps_over_100us: 0,
            gaps_over_500us: 0,
            max_gap_us: 0.0,
            lost_ms: 0.0,
        };
        let mut left = spinning;
        while !left.is_zero() {
            let window = left.min(SPIN_WINDOW);
            let start = Instant::now();
            let mut last = start;
            while last - start < window {
                std::hint::spin_loop();
                let now = Instant::now();
                let gap_us = (now - last).as_secs_f64() * 1e6;
                f.clock_reads += 1;
                f.max_gap_us = f.max_gap_us.max(gap_us);
                if gap_us > 100.0 {
                    f.gaps_over_100us += 1;
                    f.lost_ms += gap_us / 1e3;
                }
                if gap_us > 500.0 {
                    f.gaps_over_500us += 1;
                }
                last = now;
            }
            f.spinning_s += (last - start).as_secs_f64();
            left = left.saturating_sub(window);
            if !left.is_zero() {
                std::thread::sleep(SPIN_PAUSE);
            }
        }
        f
    })
    .join()
    .expect("the spinning thread does not panic")
}
