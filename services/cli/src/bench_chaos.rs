//! `homearm bench chaos`: picks on generated scenes, each with a random victim (the sim,
//! perception, grasp-ik, a planner member or the supervisor) `kill -9`ed at a random moment of a
//! random stage. Measures the pick's outcome, the time from the kill until the system is whole
//! again (every service alive with a heartbeat after the kill), hangs (picks past their time
//! limit), processes and shared-memory files left after `homearm down`, the next undisturbed
//! pick, and for a sim killed during a move the time from the new sim's first message to the
//! pick's `HardwareRestarted`.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::mpsc::{Receiver, RecvTimeoutError};
use std::time::{Duration, Instant};

use rand::{Rng, SeedableRng};
use serde::Serialize;

use homearm_ipc_types::Source;
use homearm_ipc_types::sim::JointState;
use homearm_ipc_types::system::Heartbeat;
use homearm_runtime::{Runtime, Subscriber, monotonic_ns};
use homearm_supervisor::os::{pid_alive, signal};

use crate::InputError;
use crate::lifecycle::{LifecycleError, down, running_supervisor, status, up_detached};
use crate::pick::{PickOptions, PickOutcome, TargetChoice, pick};
use crate::report::{quantile, sorted};
use crate::system::System;

/// What can be killed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Victim {
    /// Nobody: the baseline (the pick and the next one undisturbed).
    Nobody,
    Sim,
    Perception,
    GraspIk,
    Planner,
    Supervisor,
}

impl Victim {
    pub const ALL: [Victim; 6] = [
        Victim::Nobody,
        Victim::Sim,
        Victim::Perception,
        Victim::GraspIk,
        Victim::Planner,
        Victim::Supervisor,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Victim::Nobody => "none",
            Victim::Sim => "sim",
            Victim::Perception => "perception",
            Victim::GraspIk => "grasp-ik",
            Victim::Planner => "planner",
            Victim::Supervisor => "supervisor",
        }
    }
}

/// `--victims a,b,...`: each at most once, from [`Victim::ALL`].
pub fn parse_victims(s: &str) -> Result<Vec<Victim>, InputError> {
    let mut out = Vec::new();
    for part in s.split(',') {
        let v = Victim::ALL
            .into_iter()
            .find(|v| v.name() == part.trim())
            .ok_or_else(|| {
                InputError(format!(
                    "--victims: '{part}' is not a victim; accepted none (the baseline), sim, perception, grasp-ik, planner, supervisor"
                ))
            })?;
        if out.contains(&v) {
            return Err(InputError(format!("--victims: '{part}' given twice")));
        }
        out.push(v);
    }
    Ok(out)
}

/// The stages a kill is aimed at (the pick's [`crate::pick::STAGES`] names).
pub const KILL_STAGES: [&str; 5] = ["perceive", "grasp_ik", "plan", "execute", "approach"];

/// What one run does.
#[derive(Debug, Clone)]
pub struct Options {
    pub picks: usize,
    pub seed: u64,
    pub victims: Vec<Victim>,
    /// Objects per generated scene.
    pub objects: usize,
    /// Planning time allowed per pick.
    pub deadline: Duration,
    /// A pick still running this long after it started is a hang.
    pub pick_limit: Duration,
}

/// The median and largest of some durations, ms (`null` when none).
#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct Spread {
    pub p50: Option<f64>,
    pub max: Option<f64>,
    pub n: usize,
}

impl Spread {
    fn of(v: Vec<f64>) -> Self {
        let v = sorted(v);
        Self {
            p50: quantile(&v, 0.5),
            max: v.last().copied(),
            n: v.len(),
        }
    }
}

/// One chaos pick.
#[derive(Debug, Clone, Serialize)]
pub struct ChaosRun {
    pub scene_seed: u64,
    pub victim: &'static str,
    /// The stage the kill was aimed at, and the stage the pick was in when it came (one of the
    /// pick's stages or "ready", the move to ready; `null`: the pick ended before the aimed
    /// stage, nothing was killed).
    pub aimed_stage: &'static str,
    pub killed_stage: Option<&'static str>,
    pub killed_pid: Option<u32>,
    pub outcome: &'static str,
    pub detail: String,
    pub whole_again_ms: Option<f64>,
    pub hang: bool,
    /// The restarted victim's uptime (since its IPC node was made) at its first heartbeat: the
    /// part of `whole_again_ms` it spent after connecting (the rest: noticing the death,
    /// starting the process, loading its models).
    pub restarted_uptime_ms: Option<f64>,
    /// A sim killed during a move: from the new sim's first message to the pick seeing it.
    pub restart_to_outcome_ms: Option<f64>,
    pub next_pick: Option<&'static str>,
    pub next_pick_detail: Option<String>,
    pub orphans: usize,
    pub files_left: usize,
}

/// Per victim.
#[derive(Debug, Clone, Serialize, Default)]
pub struct VictimReport {
    pub picks: usize,
    pub kills: usize,
    pub outcomes: BTreeMap<&'static str, usize>,
    /// Outcomes by the stage the kill came in.
    pub by_stage: BTreeMap<&'static str, BTreeMap<&'static str, usize>>,
    pub whole_again_ms: Option<Spread>,
    pub hangs: usize,
    pub next_pick_success: Option<f64>,
}

/// `homearm bench chaos --json`.
#[derive(Debug, Clone, Serialize)]
pub struct ChaosReport {
    pub picks: usize,
    pub seed: u64,
    pub hangs: usize,
    pub orphans: usize,
    pub files_left: usize,
    /// Every victim but the supervisor (whose time includes starting the system again).
    pub whole_again_ms: Spread,
    pub by_victim: BTreeMap<&'static str, VictimReport>,
    /// Picks that succeeded, of those where the sim did not die during a move (killed itself,
    /// or with the supervisor, during execute, approach or the move to ready).
    pub success_rate_not_sim_moving: Option<f64>,
    pub restart_to_outcome_ms: Spread,
    pub runs: Vec<ChaosRun>,
}

/// Runs the benchmark; `progress` gets each run as it ends.
pub fn bench_chaos(
    system: &System,
    config_dir: &Path,
    o: &Options,
    mut progress: impl FnMut(&ChaosRun),
) -> Result<ChaosReport, LifecycleError> {
    check_options(system, o)?;
    std::fs::create_dir_all(&system.state_dir)
        .map_err(|e| LifecycleError::Failed(format!("{}: {e}", system.state_dir.display())))?;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(o.seed);
    let mut runs = Vec::new();
    for i in 0..o.picks {
        let victim = o.victims[rng.random_range(0..o.victims.len())];
        let stage = KILL_STAGES[rng.random_range(0..KILL_STAGES.len())];
        let delay = Duration::from_millis(rng.random_range(0..40));
        let seed = o.seed.wrapping_add(i as u64);
        let run = chaos_pick(system, config_dir, o, seed, (victim, stage, delay))?;
        progress(&run);
        runs.push(run);
    }
    Ok(summarise(o, runs))
}

impl Options {
    /// Refuses counts of 0 and an empty victim list.
    pub fn check(&self) -> Result<(), InputError> {
        if self.picks == 0 || self.objects == 0 || self.victims.is_empty() {
            return Err(InputError(
                "--picks, --objects and --victims must not be 0 or empty".into(),
            ));
        }
        Ok(())
    }
}

fn check_options(system: &System, o: &Options) -> Result<(), LifecycleError> {
    o.check()?;
    if running_supervisor(system).is_some() {
        return Err(InputError(format!(
            "a system runs for prefix '{}': the benchmark starts its own per pick; `homearm down` first",
            system.config.ipc.prefix
        ))
        .into());
    }
    Ok(())
}

/// The aim of one run: the victim, the stage and how far into it.
type Aim = (Victim, &'static str, Duration);

/// One pick on a freshly started system on scene `seed`, with the victim killed as `aim` says;
/// then the next pick undisturbed, and the system stopped (whatever happened before).
fn chaos_pick(
    system: &System,
    config_dir: &Path,
    o: &Options,
    seed: u64,
    aim: Aim,
) -> Result<ChaosRun, LifecycleError> {
    let scene = homearm_scene::generate(seed, o.objects).map_err(|e| InputError(e.to_string()))?;
    let scene_file = system.state_dir.join("bench-chaos-scene.toml");
    homearm_supervisor::os::write_atomic(&scene_file, scene.to_toml().as_bytes())
        .map_err(|e| LifecycleError::Failed(format!("{}: {e}", scene_file.display())))?;
    let sys = crate::system::with_scene(system, &scene_file).map_err(LifecycleError::Input)?;
    // Returns in the steady state a kill meets on a system that has run a while: spares waiting.
    up_detached(&sys, Duration::from_secs(30))?;
    let run = Watch::new(&sys)
        .map_err(|e| LifecycleError::Failed(e.to_string()))
        .and_then(|watch| disturbed_pick(&sys, config_dir, o, aim, &watch));
    down(&sys, Duration::from_secs(10))?;
    let (mut run, done) = run?;
    if run.hang {
        // A hung pick: give it the system's absence to notice, then leave its thread.
        let _ = done.recv_timeout(Duration::from_secs(30));
    }
    (run.orphans, run.files_left) = leftovers(&sys);
    run.scene_seed = seed;
    Ok(run)
}

/// A pick's result from its thread: its report, or the error that ended it.
type PickDone = std::sync::mpsc::Receiver<Result<crate::pick::PickReport, String>>;

/// Runs the pick on a thread, kills the victim at the aimed stage, watches the system become
/// whole again, waits for the pick (a hang past the limit), then runs the next pick.
fn disturbed_pick(
    sys: &System,
    config_dir: &Path,
    o: &Options,
    (victim, stage, delay): Aim,
    watch: &Watch,
) -> Result<(ChaosRun, PickDone), LifecycleError> {
    let options = |stages| PickOptions {
        target: TargetChoice::Nearest,
        deadline: o.deadline,
        arm: None,
        trace: None,
        stages,
        place_at: None,
        place_on: None,
        place_into: None,
        bin_taken: Vec::new(),
        relay_on: None,
    };
    let (tx, stages) = std::sync::mpsc::channel();
    let (done_tx, done) = std::sync::mpsc::channel();
    let (sys2, dir2, opts) = (sys.clone(), config_dir.to_path_buf(), options(Some(tx)));
    let started = Instant::now();
    std::thread::spawn(move || {
        let _ = done_tx.send(pick(&sys2, &dir2, &opts).map_err(|e| e.to_string()));
    });
    let sim_before = victim_pid(sys, Victim::Sim, 0);
    let killed = kill_at_stage(sys, victim, stage, delay, &stages);
    let mut seen = AfterKill::default();
    if let Some(k) = &killed {
        // The processes whose heartbeats do not count: the one killed, and with the
        // supervisor every service it ran.
        let mut gone = vec![k.pid];
        if victim == Victim::Supervisor {
            restart_after_supervisor(sys, &k.services)?;
            gone.extend(&k.services);
        }
        seen = watch.after_kill(sys, &gone, sim_before, k.at_ns, Duration::from_secs(10));
    }
    let report = done
        .recv_timeout(o.pick_limit.saturating_sub(started.elapsed()))
        .ok();
    let next = report.is_some().then(|| pick(sys, config_dir, &options(None)));
    let ok = report.as_ref().and_then(|r| r.as_ref().ok());
    let run = ChaosRun {
        scene_seed: 0,
        victim: victim.name(),
        aimed_stage: stage,
        killed_stage: killed.as_ref().map(|k| k.stage),
        killed_pid: killed.as_ref().map(|k| k.pid),
        outcome: match &report {
            None => "Hang",
            Some(Err(_)) => "Error",
            Some(Ok(r)) => r.outcome.name(),
        },
        detail: match &report {
            None => String::new(),
            Some(Err(e)) => e.clone(),
            Some(Ok(r)) => r.detail.clone(),
        },
        whole_again_ms: seen.whole_again_ms,
        restarted_uptime_ms: killed
            .as_ref()
            .and_then(|k| seen.fresh.get(k.name.as_ref()?))
            .map(|f| f.1 as f64 / 1e6),
        hang: report.is_none(),
        restart_to_outcome_ms: ok
            .and_then(|r| Some((r.sim_restart_seen_ns?, seen.first_new_sim_ns?)))
            .map(|(seen, first)| seen.saturating_sub(first) as f64 / 1e6),
        next_pick: next
            .as_ref()
            .map(|r| r.as_ref().map_or("Error", |r| r.outcome.name())),
        next_pick_detail: next.map(|r| r.map_or_else(|e| e.to_string(), |r| r.detail)),
        orphans: 0,
        files_left: 0,
    };
    Ok((run, done))
}

/// A kill: the stage it came in, the pid killed, its service's name (none for the
/// supervisor), when (monotonic ns), and the pids of every service just before.
#[derive(Debug, Clone)]
struct Kill {
    stage: &'static str,
    pid: u32,
    name: Option<String>,
    at_ns: u64,
    /// Every process of the system at the kill: the services and their spares.
    services: Vec<u32>,
}

/// Waits for the pick to enter `stage`, waits `delay` more, and kills the victim. `None` when
/// the pick ended first (or the victim was not running).
fn kill_at_stage(
    sys: &System,
    victim: Victim,
    stage: &'static str,
    delay: Duration,
    stages: &Receiver<&'static str>,
) -> Option<Kill> {
    let mut now_in = "";
    while now_in != stage {
        match stages.recv_timeout(Duration::from_millis(50)) {
            Ok(s) => now_in = s,
            Err(RecvTimeoutError::Disconnected) => return None,
            Err(RecvTimeoutError::Timeout) => {}
        }
    }
    std::thread::sleep(delay);
    while let Ok(s) = stages.try_recv() {
        now_in = s;
    }
    // A pool member's pid changes with every race it loses: the status of now.
    let services = status(sys).services;
    let pid = victim_pid(sys, victim, delay.as_nanos() as usize)?;
    signal(pid, libc::SIGKILL);
    Some(Kill {
        stage: now_in,
        pid,
        name: services
            .iter()
            .find(|s| s.pid == Some(pid))
            .map(|s| s.name.clone()),
        at_ns: monotonic_ns(),
        // With their spares: a service manager starts a unit again once all of it is gone.
        services: services
            .iter()
            .flat_map(|s| s.pid.into_iter().chain(s.spare_pid))
            .collect(),
    })
}

/// The pid of the victim: the service of that name (a planner: one of the pool members, chosen
/// by `pick`), or the supervisor.
fn victim_pid(sys: &System, victim: Victim, pick: usize) -> Option<u32> {
    match victim {
        Victim::Nobody => return None,
        Victim::Supervisor => return running_supervisor(sys),
        _ => {}
    }
    let st = status(sys);
    let names: Vec<_> = st
        .services
        .iter()
        .filter(|s| match victim {
            Victim::Planner => s.name.starts_with("planner"),
            v => s.name == v.name(),
        })
        .filter_map(|s| s.pid)
        .collect();
    (!names.is_empty()).then(|| names[pick % names.len()])
}

/// After the supervisor's `kill -9`: its children die with it (PDEATHSIG); the system is then
/// started again, as a service manager would.
fn restart_after_supervisor(sys: &System, before: &[u32]) -> Result<(), LifecycleError> {
    let t0 = Instant::now();
    while before.iter().any(|&p| pid_alive(p)) && t0.elapsed() < Duration::from_secs(5) {
        std::thread::sleep(Duration::from_millis(2));
    }
    up_detached(sys, Duration::from_secs(30)).map(|_| ())
}

/// Processes of the system still running, and its shared-memory files left, after `down`.
fn leftovers(sys: &System) -> (usize, usize) {
    reap_children();
    let marker = format!("{}={}", homearm_runtime::ENV_PREFIX, sys.config.ipc.prefix);
    let me = std::process::id();
    let orphans = std::fs::read_dir("/proc")
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| e.file_name().to_str()?.parse::<u32>().ok())
        .filter(|&pid| pid != me)
        .filter(|pid| {
            let env = std::fs::read(format!("/proc/{pid}/environ")).unwrap_or_default();
            let cmd = std::fs::read(format!("/proc/{pid}/cmdline")).unwrap_or_default();
            let has = |hay: &[u8], needle: &[u8]| hay.split(|&b| b == 0).any(|w| w == needle);
            has(&env, marker.as_bytes()) || has(&cmd, sys.path.as_os_str().as_encoded_bytes())
        })
        .count();
    (
        orphans,
        homearm_supervisor::cleanup::residue(&sys.config.ipc).len(),
    )
}

/// Reaps the supervisors this process started (each `up` spawns one and does not wait for it).
fn reap_children() {
    // SAFETY: waitpid with WNOHANG on any child; no memory is passed.
    while unsafe { libc::waitpid(-1, std::ptr::null_mut(), libc::WNOHANG) } > 0 {}
}

/// Heartbeats and the sim's joint states, watched from the bench's own node.
struct Watch {
    rt: Runtime,
    heartbeats: Subscriber<Heartbeat>,
    joints: Subscriber<JointState>,
}

/// What the watch saw after a kill.
#[derive(Debug, Clone, Default)]
struct AfterKill {
    /// Ms from the kill until every service had sent a heartbeat after it.
    whole_again_ms: Option<f64>,
    /// The stamp of the first joint state of a sim other than the one before the kill.
    first_new_sim_ns: Option<u64>,
    /// The first fresh heartbeat of each service: its stamp and the sender's uptime then.
    fresh: BTreeMap<String, (u64, u64)>,
}

impl Watch {
    fn new(sys: &System) -> Result<Self, homearm_runtime::RuntimeError> {
        let rt = Runtime::new(&sys.config.ipc, "bench-chaos", Source::Tool, 0)?;
        Ok(Self {
            heartbeats: rt.subscriber(&rt.names.heartbeat())?,
            joints: rt.subscriber(&rt.names.joint_state())?,
            rt,
        })
    }

    /// Watches from the kill at `at_ns` until every service of the system has sent a heartbeat
    /// after it from a process not `gone` (or `limit` passes); `sim_before` is the sim's pid
    /// before the kill.
    fn after_kill(
        &self,
        sys: &System,
        gone: &[u32],
        sim_before: Option<u32>,
        at_ns: u64,
        limit: Duration,
    ) -> AfterKill {
        let names: Vec<&str> = sys.instances.iter().map(|i| i.name.as_str()).collect();
        let mut seen = AfterKill::default();
        let t0 = Instant::now();
        while t0.elapsed() < limit && seen.whole_again_ms.is_none() {
            let _ = self.rt.node().wait(Duration::from_millis(1));
            let _ = self.joints.receive(|m| {
                let new = Some(m.header.publisher_pid) != sim_before && m.header.stamp_ns > at_ns;
                if new && seen.first_new_sim_ns.is_none() {
                    seen.first_new_sim_ns = Some(m.header.stamp_ns);
                }
            });
            let fresh = &mut seen.fresh;
            let _ = self.heartbeats.receive(|h| {
                if !gone.contains(&h.pid) && h.header.stamp_ns > at_ns {
                    let name = h.name.as_str().unwrap_or("").to_string();
                    fresh.entry(name).or_insert((h.header.stamp_ns, h.uptime_ns));
                }
            });
            if names.iter().all(|n| fresh.contains_key(*n)) {
                let last = fresh.values().map(|f| f.0).max().unwrap_or(at_ns);
                seen.whole_again_ms = Some(last.saturating_sub(at_ns) as f64 / 1e6);
            }
        }
        seen
    }
}

fn summarise(o: &Options, runs: Vec<ChaosRun>) -> ChaosReport {
    let mut by_victim: BTreeMap<&'static str, VictimReport> = BTreeMap::new();
    let mut wholes: BTreeMap<&'static str, Vec<f64>> = BTreeMap::new();
    let mut nexts: BTreeMap<&'static str, (usize, usize)> = BTreeMap::new();
    for r in &runs {
        let v = by_victim.entry(r.victim).or_default();
        v.picks += 1;
        v.kills += r.killed_stage.is_some() as usize;
        *v.outcomes.entry(r.outcome).or_default() += 1;
        let stage = r.killed_stage.unwrap_or("none");
        *v.by_stage.entry(stage).or_default().entry(r.outcome).or_default() += 1;
        v.hangs += r.hang as usize;
        wholes.entry(r.victim).or_default().extend(r.whole_again_ms);
        if let Some(n) = r.next_pick {
            let e = nexts.entry(r.victim).or_default();
            (e.0, e.1) = (e.0 + (n == "Success") as usize, e.1 + 1);
        }
    }
    for (name, v) in by_victim.iter_mut() {
        v.whole_again_ms = Some(Spread::of(wholes.get(name).cloned().unwrap_or_default()));
        v.next_pick_success = nexts.get(name).map(|&(s, n)| s as f64 / n as f64);
    }
    let top: Vec<f64> = runs
        .iter()
        .filter(|r| r.victim != Victim::Supervisor.name())
        .filter_map(|r| r.whole_again_ms)
        .collect();
    // The sim dies in a move when it is the victim, or the supervisor is (it takes the sim).
    let sim_moving = |r: &ChaosRun| {
        matches!(r.victim, "sim" | "supervisor")
            && matches!(r.killed_stage, Some("execute" | "approach" | "ready"))
    };
    let counted: Vec<&ChaosRun> = runs.iter().filter(|r| !sim_moving(r)).collect();
    let ok = counted
        .iter()
        .filter(|r| r.outcome == PickOutcome::Success.name())
        .count();
    ChaosReport {
        picks: runs.len(),
        seed: o.seed,
        hangs: runs.iter().filter(|r| r.hang).count(),
        orphans: runs.iter().map(|r| r.orphans).sum(),
        files_left: runs.iter().map(|r| r.files_left).sum(),
        whole_again_ms: Spread::of(top),
        by_victim,
        success_rate_not_sim_moving: (!counted.is_empty()).then(|| ok as f64 / counted.len() as f64),
        restart_to_outcome_ms: Spread::of(runs.iter().filter_map(|r| r.restart_to_outcome_ms).collect()),
        runs,
    }
}

impl std::fmt::Display for ChaosReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let ms = |s: &Spread| {
            format!(
                "p50 {} max {}",
                crate::report::or_dash(s.p50, 0, " ms"),
                crate::report::or_dash(s.max, 0, " ms")
            )
        };
        writeln!(
            f,
            "{} picks: {} hangs, {} orphans, {} files left; whole again {}; success (victim not the sim in a move) {}",
            self.picks,
            self.hangs,
            self.orphans,
            self.files_left,
            ms(&self.whole_again_ms),
            self.success_rate_not_sim_moving
                .map_or("-".into(), |r| format!("{:.0}%", r * 100.0))
        )?;
        for (name, v) in &self.by_victim {
            let outcomes: Vec<String> = v.outcomes.iter().map(|(k, n)| format!("{k} {n}")).collect();
            writeln!(
                f,
                "  {name}: {} kills of {} picks; {}; whole again {}; next pick {}",
                v.kills,
                v.picks,
                outcomes.join(", "),
                v.whole_again_ms.as_ref().map_or("-".into(), ms),
                v.next_pick_success
                    .map_or("-".into(), |r| format!("{:.0}%", r * 100.0))
            )?;
        }
        Ok(())
    }
}
