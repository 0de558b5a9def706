//! `homearm-sim`: the simulator as a process. Joint state at 1 kHz, hand range readings at
//! 100 Hz, trajectory status at 50 Hz, depth frames and detections at 30 Hz; executes joint
//! trajectory and hand commands. In real time (the sim clock locked to the wall clock) by
//! default, or as fast as possible and deterministic with `--realtime false`.

use std::path::PathBuf;

use clap::Parser;
use homearm_ipc_types::command::{HandCommand, JointTrajectory};
use homearm_ipc_types::sim::{
    APPLIED_HAND, APPLIED_TRAJECTORY, CommandApplied, DEPTH_HEIGHT, DEPTH_WIDTH, DepthFrame, Detections,
    GroundTruth, HandRange, JointState, TrajectoryStatus,
};
use homearm_ipc_types::system::{Fault, Severity};
use homearm_ipc_types::{Label, Source};
use homearm_runtime::standby::Standby;
use homearm_runtime::{
    Clock, ENV_SERVICE_NAME, IpcConfig, Publisher, Runtime, ServiceResult, Subscriber, service_exit,
};
use homearm_sim::camera::{self, CameraParams, DetectorParams};
use homearm_sim::service::{Output, SimLoop};
use homearm_sim::{Sim, SimParams};

#[derive(Parser)]
#[command(name = "homearm-sim", about = "The homearm hardware simulator")]
struct Args {
    /// Scene file (default: config/scenes/kitchen_table.toml).
    #[arg(long)]
    scene: Option<PathBuf>,
    /// Lock the sim clock to the wall clock (true) or run as fast as possible (false).
    #[arg(long, default_value_t = true, action = clap::ArgAction::Set)]
    realtime: bool,
    /// Named start configuration of both arms.
    #[arg(long, default_value = "hang")]
    start: String,
    /// Neck tilt at start, rad (positive looks down).
    #[arg(long, default_value_t = homearm_urdf::DEFAULT_NECK_RAD)]
    neck: f64,
    /// Joint-state rate, Hz (the physics always steps at 1 kHz).
    #[arg(long, default_value_t = 1000.0)]
    rate_hz: f64,
    /// Seed of sensor noise and detector errors.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Chance that the simulated detector misses a visible object.
    #[arg(long, default_value_t = DetectorParams::default().miss_rate)]
    miss_rate: f64,
    /// Expected false detections per frame.
    #[arg(long, default_value_t = DetectorParams::default().false_positive_rate)]
    false_positive_rate: f64,
    /// Stop after this many simulated seconds (default: run until SIGTERM).
    #[arg(long)]
    duration: Option<f64>,
    /// Configuration folder (robot.toml, scenes/).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Keep the sim's state (joints, hands, objects) in this file, written every few
    /// milliseconds, and resume from it at start (default: `sim.checkpoint` in the folder the
    /// supervisor names in HOMEARM_CHECKPOINT_DIR; none when run alone).
    #[arg(long)]
    checkpoint: Option<PathBuf>,
    /// Start from the scene and the start configuration even when a checkpoint exists (it is
    /// overwritten as the sim runs).
    #[arg(long)]
    fresh: bool,
    /// Rigid-body physics for the objects, collision faults for the robot (default: `physics`
    /// of config/sim.toml, itself on by default); `--physics false`: kinematic objects.
    #[arg(long, action = clap::ArgAction::Set)]
    physics: Option<bool>,
}

/// A checkpoint is written every this many milliseconds of sim time.
const CHECKPOINT_EVERY_MS: u64 = 5;

/// The checkpoint file: `--checkpoint`, else one per service name in the supervisor's folder.
fn checkpoint_path(args: &Args, name: &str) -> Option<PathBuf> {
    args.checkpoint.clone().or_else(|| {
        std::env::var_os(homearm_runtime::ENV_CHECKPOINT_DIR)
            .map(|d| PathBuf::from(d).join(format!("{name}.checkpoint")))
    })
}

/// Resumes `sim` from its checkpoint unless `fresh`, saying how it starts; returns the
/// sequence number the checkpoint writer goes on from.
fn resume(sim: &mut Sim, path: &std::path::Path, fresh: bool, name: &str) -> u64 {
    let (start, seq) = homearm_sim::checkpoint::start_from(sim, path, fresh);
    eprintln!("{name}: {start}");
    seq
}

/// Copies detections into a loaned message, keeping its header.
fn copy_detections(to: &mut Detections, from: &Detections) {
    to.frame_seq = from.frame_seq;
    to.len = from.len;
    to.items = from.items;
}

fn publish_fault(
    faults: &Publisher<Fault>,
    clock: &Clock,
    code: u32,
    text: &str,
) -> Result<(), homearm_runtime::RuntimeError> {
    faults.publish(clock, 0, |f| {
        f.code = code;
        f.severity = Severity::Error as u32;
        f.origin = Label::new("sim");
        f.set_text(text);
    })
}

fn main() -> std::process::ExitCode {
    service_exit("homearm-sim", run(Args::parse()))
}

/// The detector's parameters, once the arguments' ranges are checked.
fn checked_detector(args: &Args) -> Result<DetectorParams, String> {
    if !(args.rate_hz.is_finite() && args.rate_hz > 0.0 && args.rate_hz <= 1000.0) {
        return Err(format!("--rate-hz {}: accepted (0, 1000]", args.rate_hz));
    }
    for (name, v) in [
        ("--miss-rate", args.miss_rate),
        ("--false-positive-rate", args.false_positive_rate),
    ] {
        if !(0.0..=1.0).contains(&v) {
            return Err(format!("{name} {v}: accepted 0..=1"));
        }
    }
    Ok(DetectorParams {
        miss_rate: args.miss_rate,
        false_positive_rate: args.false_positive_rate,
        ..DetectorParams::default()
    })
}

/// The loop's ports. Depth frames and detections are published here only as fast as possible
/// (in real time the camera thread has its own).
struct Ports {
    joint_state: Publisher<JointState>,
    hand_range: Publisher<HandRange>,
    truth: Publisher<GroundTruth>,
    status: Publisher<TrajectoryStatus>,
    faults: Publisher<Fault>,
    applied: Publisher<CommandApplied>,
    trajectories: Subscriber<JointTrajectory>,
    hands: Subscriber<HandCommand>,
    inline_camera: Option<(Publisher<DepthFrame>, Publisher<Detections>)>,
}

impl Ports {
    fn open(rt: &Runtime, realtime: bool) -> Result<Self, homearm_runtime::RuntimeError> {
        let inline_camera = if realtime {
            None
        } else {
            Some((
                rt.publisher(&rt.names.depth_frame())?,
                rt.publisher(&rt.names.detections())?,
            ))
        };
        Ok(Self {
            joint_state: rt.publisher(&rt.names.joint_state())?,
            hand_range: rt.publisher(&rt.names.hand_range())?,
            truth: rt.publisher(&rt.names.ground_truth())?,
            status: rt.publisher(&rt.names.trajectory_status())?,
            faults: rt.publisher(&rt.names.fault())?,
            applied: rt.publisher(&rt.names.command_applied())?,
            trajectories: rt.subscriber(&rt.names.joint_trajectory())?,
            hands: rt.subscriber(&rt.names.hand_command())?,
            inline_camera,
        })
    }
}

/// The camera of a real-time sim: renders on its own thread (and node) so the 1 kHz loop never
/// waits for a frame; a job sent while one renders is dropped by the loop.
fn spawn_camera(
    ipc: IpcConfig,
    name: String,
    cam: CameraParams,
    detector: DetectorParams,
    jobs: std::sync::mpsc::Receiver<camera::RenderJob>,
) -> std::thread::JoinHandle<Result<(), String>> {
    std::thread::spawn(move || -> Result<(), String> {
        let rt = Runtime::new(&ipc, &name, Source::Sim, 1).map_err(|e| e.to_string())?;
        let depth = rt
            .publisher::<DepthFrame>(&rt.names.depth_frame())
            .map_err(|e| e.to_string())?;
        let dets = rt
            .publisher::<Detections>(&rt.names.detections())
            .map_err(|e| e.to_string())?;
        let mut ids = vec![0u8; DEPTH_WIDTH * DEPTH_HEIGHT];
        let clock = Clock::wall();
        let mut seq = 0;
        while let Ok(job) = jobs.recv() {
            seq += 1;
            let mut det: Box<Detections> = homearm_ipc_types::Payload::boxed_zeroed();
            depth
                .publish_reusing(&clock, job.stamp_ns, |d| {
                    camera::render_into(&job, &cam, &detector, &mut ids, d, &mut det, seq)
                })
                .map_err(|e| e.to_string())?;
            dets.publish(&clock, job.stamp_ns, |p| copy_detections(p, &det))
                .map_err(|e| e.to_string())?;
        }
        Ok(())
    })
}

fn run(args: Args) -> ServiceResult {
    let detector = checked_detector(&args)?;
    let dir = homearm_runtime::config_dir(args.config.clone());
    let robot = homearm_urdf::Robot::from_settings(&dir.join("robot.toml"))?;
    let scene_path = homearm_runtime::config_file(&dir, args.scene.clone(), "scenes/kitchen_table.toml");
    let scene = homearm_scene::Scene::load(&scene_path)?;
    let q0 = robot
        .both_arms_at(&args.start, args.neck)
        .map_err(|e| format!("--start: {e}"))?;
    let mut sim = Sim::new(robot, scene, SimParams::default(), &q0, args.seed)?;
    let physics_on = homearm_sim::settings::configure(&mut sim, &dir, args.physics)?;
    let name = std::env::var(ENV_SERVICE_NAME).unwrap_or_else(|_| "sim".into());
    let ipc = IpcConfig::from_env("homearm");
    let mut rt = Runtime::new(&ipc, &name, Source::Sim, 0)?;
    let ports = Ports::open(&rt, args.realtime)?;
    // A warm spare waits here, loaded and connected, until the supervisor needs it. Commands
    // queued meanwhile were for the sim that died: a restarted robot does not act on them.
    match rt.await_promotion()? {
        Standby::Dismissed => return Ok(()),
        Standby::Promoted { .. } => {
            ports.trajectories.receive(|_| {})?;
            ports.hands.receive(|_| {})?;
        }
        Standby::Started => {}
    }
    // Where the dead one was, read now (not when this spare was loaded).
    let checkpoints = match checkpoint_path(&args, &name) {
        Some(path) => {
            let seq = resume(&mut sim, &path, args.fresh, &name);
            Some(homearm_sim::checkpoint::CheckpointWriter::open(&path, seq)?)
        }
        None => None,
    };
    // Sim time runs from the monotonic clock's reading at start. In real time messages carry the
    // wall clock (which the sim clock follows to within the loop's jitter, so the stamps show the
    // loop's real timing); as fast as possible they carry sim time.
    let epoch = homearm_runtime::monotonic_ns();
    let clock = if args.realtime {
        Clock::wall()
    } else {
        Clock::sim(epoch)
    };
    let cam = CameraParams::default();
    let (tx, rx) = std::sync::mpsc::sync_channel::<camera::RenderJob>(1);
    let camera_thread = args
        .realtime
        .then(|| spawn_camera(ipc.clone(), format!("{name}-camera"), cam, detector, rx));
    if args.realtime {
        realtime_priority();
    }
    let mut lp = Loop {
        sim: SimLoop::new(sim, args.rate_hz),
        ports,
        clock,
        epoch,
        dropped_seen: 0,
        ids: vec![0u8; DEPTH_WIDTH * DEPTH_HEIGHT],
        cam,
        detector,
        seed: args.seed,
        camera_jobs: tx,
        step_start_ns: 0,
    };
    let mut deadline = homearm_runtime::monotonic_ns();
    let limit_ms = args.duration.map(|d| (d * 1000.0) as u64);
    let mut due = Vec::new();
    let mut lateness = Lateness::default();
    let mut costs = StepCosts::default();
    while !(rt.termination_requested() || limit_ms.is_some_and(|l| lp.sim.ms() >= l)) {
        lp.take_commands(&rt)?;
        due.clear();
        let start = homearm_runtime::monotonic_ns();
        lp.sim.step(&mut due);
        costs.record(homearm_runtime::monotonic_ns() - start);
        // In real time a joint state's source stamp is its step's start: `homearm latency live`
        // shows the step's cost as the hop to its publish.
        lp.step_start_ns = if args.realtime { start } else { 0 };
        lp.publish(&mut due)?;
        if let Some(w) = &checkpoints
            && lp.sim.ms().is_multiple_of(CHECKPOINT_EVERY_MS)
        {
            w.offer(lp.sim.sim.snapshot());
        }
        rt.heartbeat_if_due()?;
        if args.realtime {
            deadline += 1_000_000;
            sleep_until(deadline, &mut lateness);
            // Far behind (suspended, say): resynchronise instead of racing to catch up.
            let now = homearm_runtime::monotonic_ns();
            if now > deadline + 50_000_000 {
                deadline = now;
            }
        }
    }
    let ms = lp.sim.ms();
    if let Some(w) = checkpoints {
        w.finish(lp.sim.sim.snapshot())?;
    }
    drop(lp);
    if let Some(t) = camera_thread {
        t.join().map_err(|_| "camera thread panicked".to_string())??;
    }
    eprintln!(
        "{name}: step cost (joints, hands, {}sensors) p50 {} us, p99 {} us, max {} us",
        if physics_on { "physics, " } else { "" },
        costs.quantile_us(0.5),
        costs.quantile_us(0.99),
        costs.max_ns / 1000
    );
    eprintln!(
        "{name}: stopped after {ms} ms of sim time; periods woken more than {} us late: {}, stalls over {} us while spinning: {}",
        STALL_NS / 1000,
        lateness.woke_late,
        STALL_NS / 1000,
        lateness.stalled
    );
    Ok(())
}

/// The control loop's state between steps.
struct Loop {
    sim: SimLoop,
    ports: Ports,
    clock: Clock,
    /// The monotonic clock's reading at sim time 0.
    epoch: u64,
    /// Invalid commands already reported with a fault.
    dropped_seen: u64,
    /// The inline renderer's object-id buffer.
    ids: Vec<u8>,
    cam: CameraParams,
    detector: DetectorParams,
    seed: u64,
    camera_jobs: std::sync::mpsc::SyncSender<camera::RenderJob>,
    /// When the last step started (monotonic clock, real time only; 0 as fast as possible).
    step_start_ns: u64,
}

/// The steps' cost (wall time of `SimLoop::step`) as counts per microsecond.
#[derive(Default)]
struct StepCosts {
    counts: Vec<u64>,
    n: u64,
    max_ns: u64,
}

impl StepCosts {
    fn record(&mut self, ns: u64) {
        let us = (ns / 1000).min(100_000) as usize;
        if self.counts.len() <= us {
            self.counts.resize(us + 1, 0);
        }
        self.counts[us] += 1;
        self.n += 1;
        self.max_ns = self.max_ns.max(ns);
    }

    /// The step cost at quantile `q`, us (rounded down to the microsecond).
    fn quantile_us(&self, q: f64) -> usize {
        let want = (q * self.n as f64).ceil() as u64;
        let mut seen = 0;
        for (us, c) in self.counts.iter().enumerate() {
            seen += c;
            if seen >= want.max(1) {
                return us;
            }
        }
        0
    }
}

impl Loop {
    /// Applies the commands that arrived since the last step, each announced with the step it
    /// took effect at; invalid ones (dropped at the edge) are reported with a fault.
    fn take_commands(&mut self, rt: &Runtime) -> Result<(), homearm_runtime::RuntimeError> {
        let p = &self.ports;
        let mut cmds: Vec<Box<JointTrajectory>> = Vec::new();
        p.trajectories.receive(|t| {
            let mut b: Box<JointTrajectory> = homearm_ipc_types::Payload::boxed_zeroed();
            *b = *t;
            cmds.push(b);
        })?;
        let clock = &self.clock;
        let announce = |kind: u32, h: &homearm_ipc_types::Header, ms: u64| {
            p.applied.publish(clock, 0, |a| {
                a.sim_ms = ms;
                a.command_seq = h.seq;
                a.command_pid = h.publisher_pid;
                a.kind = kind;
            })
        };
        for t in cmds {
            self.sim.apply_trajectory(&t);
            announce(APPLIED_TRAJECTORY, &t.header, self.sim.ms())?;
        }
        let mut hcmds = Vec::new();
        p.hands.receive(|h| hcmds.push(*h))?;
        for h in hcmds {
            self.sim.apply_hand(&h);
            announce(APPLIED_HAND, &h.header, self.sim.ms())?;
        }
        let dropped = rt.dropped_invalid();
        if dropped > self.dropped_seen {
            self.dropped_seen = dropped;
            let why = p
                .trajectories
                .last_invalid()
                .or(p.hands.last_invalid())
                .map(|v| v.to_string())
                .unwrap_or_default();
            publish_fault(
                &p.faults,
                clock,
                homearm_sim::fault::INVALID_MESSAGE,
                &format!("command dropped: {why}"),
            )?;
        }
        Ok(())
    }

    /// Publishes what the step made due, the clock advanced to the step's sim time first.
    fn publish(&mut self, due: &mut Vec<Output>) -> Result<(), homearm_runtime::RuntimeError> {
        let now = self.epoch + self.sim.sim.time_ns();
        self.clock.advance_to(now);
        let (p, clock, sim) = (&self.ports, &self.clock, &self.sim);
        for o in due.drain(..) {
            match o {
                Output::Fault(f) => publish_fault(&p.faults, clock, f.code, &f.text)?,
                Output::JointState => p
                    .joint_state
                    .publish(clock, self.step_start_ns, |m| sim.sim.fill_joint_state(m))?,
                Output::HandRange(r) => p.hand_range.publish(clock, 0, |m| r.fill(m))?,
                Output::GroundTruth => p.truth.publish(clock, 0, |m| sim.sim.fill_ground_truth(m))?,
                Output::Status(s) => p.status.publish(clock, 0, |m| s.fill(m))?,
                Output::Camera { frame_seq } => {
                    let job = sim.sim.render_job(now, self.seed ^ frame_seq);
                    match &p.inline_camera {
                        Some((dp, dt)) => {
                            let mut det: Box<Detections> = homearm_ipc_types::Payload::boxed_zeroed();
                            let (cam, detector, ids) = (&self.cam, &self.detector, &mut self.ids);
                            dp.publish_reusing(clock, now, |d| {
                                camera::render_into(&job, cam, detector, ids, d, &mut det, frame_seq)
                            })?;
                            dt.publish(clock, now, |p| copy_detections(p, &det))?;
                        }
                        // A frame still rendering: skip this one rather than block the control loop.
                        None => {
                            let _ = self.camera_jobs.try_send(job);
                        }
                    }
                }
            }
        }
        Ok(())
    }
}

/// Runs the control loop's thread at a real-time (FIFO) priority when allowed, so the 1 kHz
/// period holds while other processes load the machine; without the privilege it runs as is.
fn realtime_priority() {
    if let Err(r) = homearm_runtime::set_fifo_priority(homearm_runtime::SIM_LOOP_PRIORITY) {
        eprintln!("homearm-sim: no real-time priority (error {r}); the 1 kHz loop runs at normal priority");
    }
}

/// How long before a deadline the loop stops sleeping and spins: the VM's timer wake-up is late
/// by up to a few hundred microseconds, more than the 1 kHz loop's jitter budget.
const SPIN_NS: u64 = 250_000;

/// A gap between two clock reads of the spinning loop longer than this means the thread did not
/// run (with SCHED_FIFO: the virtual CPU itself was descheduled), ns.
const STALL_NS: u64 = 100_000;

/// Where the loop's late periods come from, counted over the run (reported at exit).
#[derive(Default)]
struct Lateness {
    /// The timer woke the loop after the deadline.
    woke_late: u64,
    /// The thread stopped running for more than [`STALL_NS`] while it spun.
    stalled: u64,
}

/// Waits until the monotonic clock reads `deadline_ns` (absolute, so periods do not drift):
/// sleeps until shortly before, then spins.
fn sleep_until(deadline_ns: u64, l: &mut Lateness) {
    let wake = deadline_ns.saturating_sub(SPIN_NS);
    if homearm_runtime::monotonic_ns() < wake {
        sleep_absolute(wake);
    }
    let mut last = homearm_runtime::monotonic_ns();
    if last > deadline_ns + STALL_NS {
        l.woke_late += 1;
    }
    while last < deadline_ns {
        std::hint::spin_loop();
        let now = homearm_runtime::monotonic_ns();
        if now - last > STALL_NS {
            l.stalled += 1;
        }
        last = now;
    }
}

fn sleep_absolute(deadline_ns: u64) {
    let ts = libc::timespec {
        tv_sec: (deadline_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (deadline_ns % 1_000_000_000) as libc::c_long,
    };
    // SAFETY: a valid timespec; an interrupted sleep just returns early (the loop checks signals).
    unsafe {
        libc::clock_nanosleep(
            libc::CLOCK_MONOTONIC,
            libc::TIMER_ABSTIME,
            &ts,
            std::ptr::null_mut(),
        );
    }
}
