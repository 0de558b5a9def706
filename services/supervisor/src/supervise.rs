//! The supervisor: starts every process of the system, restarts the dead, watches heartbeats,
//! publishes its state for `status`, stops everything cleanly and leaves no IPC residue.

use std::collections::BTreeMap;
use std::io::Write;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use homearm_ipc_types::Source;
use homearm_ipc_types::system::Heartbeat;
use homearm_runtime::{ENV_CONFIG, ENV_IPC_ROOT, ENV_PREFIX, ENV_SERVICE_NAME, IpcConfig, Runtime};
use serde::{Deserialize, Serialize};

use crate::system_config::{Instance, RestartPolicy, System};

/// Milliseconds since the Unix epoch.
pub fn unix_ms() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_millis() as u64)
        .unwrap_or(0)
}

/// One service as the state file records it.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct ServiceRecord {
    pub name: String,
    pub pid: Option<u32>,
    pub alive: bool,
    pub restarts: u32,
    pub last_heartbeat_unix_ms: Option<u64>,
    pub dropped_invalid: u64,
    /// How the last instance ended (`exit 0`, `signal 9`), if one did.
    pub last_exit: Option<String>,
}

/// The supervisor's state file.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct StateFile {
    pub supervisor_pid: u32,
    pub prefix: String,
    pub config: PathBuf,
    pub started_unix_ms: u64,
    pub updated_unix_ms: u64,
    pub services: Vec<ServiceRecord>,
}

pub fn state_path(state_dir: &Path) -> PathBuf {
    state_dir.join("state.json")
}

pub fn pid_path(state_dir: &Path) -> PathBuf {
    state_dir.join("supervisor.pid")
}

/// Writes a file atomically (temporary file, then rename), so readers never see half of it.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let tmp = path.with_extension(format!("tmp{}", std::process::id()));
    {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
    }
    std::fs::rename(&tmp, path)
}

/// Reads the state file, if a readable one exists.
pub fn read_state(state_dir: &Path) -> Option<StateFile> {
    let text = std::fs::read_to_string(state_path(state_dir)).ok()?;
    serde_json::from_str(&text).ok()
}

/// Whether a process with this pid exists (and is not a zombie we could reap).
pub fn pid_alive(pid: u32) -> bool {
    // SAFETY: signal 0 only checks for existence and permission.
    let r = unsafe { libc::kill(pid as libc::pid_t, 0) };
    if r != 0 {
        return false;
    }
    // A zombie still answers kill(0); look at /proc to tell.
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Ok(s) => !s
            .rsplit(')')
            .next()
            .is_some_and(|rest| rest.trim_start().starts_with('Z')),
        Err(_) => false,
    }
}

/// Sends a signal to a pid.
pub fn signal(pid: u32, sig: libc::c_int) {
    // SAFETY: plain kill(2) on a pid we started.
    unsafe {
        libc::kill(pid as libc::pid_t, sig);
    }
}

struct Slot {
    instance: Instance,
    child: Option<Child>,
    restarts: u32,
    started: Instant,
    last_heartbeat_unix_ms: Option<u64>,
    last_heartbeat_at: Option<Instant>,
    dropped_invalid: u64,
    last_exit: Option<String>,
    /// Consecutive quick deaths, for restart backoff.
    quick_deaths: u32,
    restart_at: Option<Instant>,
    done: bool,
}

/// A process that lived shorter than this before dying counts as a quick death (backoff grows).
const QUICK_DEATH: Duration = Duration::from_secs(1);
/// Longest restart backoff.
const MAX_BACKOFF: Duration = Duration::from_secs(2);
/// How often the state file is rewritten.
const STATE_PERIOD: Duration = Duration::from_millis(50);

fn describe_exit(status: std::process::ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    match (status.code(), status.signal()) {
        (Some(c), _) => format!("exit {c}"),
        (None, Some(s)) => format!("signal {s}"),
        _ => "unknown".into(),
    }
}

fn spawn(inst: &Instance, ipc: &IpcConfig, logs: &Path, config_dir: &Path) -> std::io::Result<Child> {
    let log = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(logs.join(format!("{}.log", inst.name)))?;
    let mut cmd = Command::new(&inst.binary);
    cmd.args(&inst.args)
        .env(ENV_PREFIX, &ipc.prefix)
        .env(ENV_SERVICE_NAME, &inst.name)
        .env(ENV_CONFIG, config_dir)
        .stdin(Stdio::null())
        .stdout(log.try_clone()?)
        .stderr(log);
    if let Some(r) = &ipc.root_path {
        cmd.env(ENV_IPC_ROOT, r);
    }
    // SAFETY: only async-signal-safe calls between fork and exec.
    unsafe {
        cmd.pre_exec(|| {
            // Own process group: a terminal's Ctrl-C reaches the supervisor only, which then
            // stops the children in order. And die with the supervisor, even by SIGKILL.
            libc::setpgid(0, 0);
            libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
            // The supervisor's loop may run real-time; its children start ordinary.
            homearm_runtime::reset_to_ordinary_scheduling();
            Ok(())
        });
    }
    cmd.spawn()
}

/// The running supervisor.
pub struct Supervisor {
    system: System,
    slots: Vec<Slot>,
    started_unix_ms: u64,
    log: Box<dyn Write>,
}

impl Supervisor {
    pub fn new(system: System, log: Box<dyn Write>) -> Self {
        let slots = system
            .instances
            .iter()
            .map(|i| Slot {
                instance: i.clone(),
                child: None,
                restarts: 0,
                started: Instant::now(),
                last_heartbeat_unix_ms: None,
                last_heartbeat_at: None,
                dropped_invalid: 0,
                last_exit: None,
                quick_deaths: 0,
                restart_at: None,
                done: false,
            })
            .collect();
        Self {
            system,
            slots,
            started_unix_ms: unix_ms(),
            log,
        }
    }

    /// The planner settings each pool member reads: `planner.toml` of its `--config` folder,
    /// else of the system's. Settings that cannot be read (the member then fails to start and
    /// says why) count every TrajOpt seed in portfolio races.
    fn pool_settings(&mut self) -> std::collections::BTreeMap<String, homearm_planner::PlannerSettings> {
        let mut out = std::collections::BTreeMap::new();
        let mut problems = Vec::new();
        for inst in self.system.instances.iter().filter(|i| pool_method(i).is_some()) {
            let dir = flag_value(&inst.args, "--config")
                .map(std::path::PathBuf::from)
                .unwrap_or_else(|| self.system.config_dir.clone());
            let settings =
                homearm_planner::PlannerSettings::load(&dir.join("planner.toml")).unwrap_or_else(|e| {
                    problems.push(format!("pool race, {}: {e}", inst.name));
                    Default::default()
                });
            out.insert(inst.name.clone(), settings);
        }
        for p in problems {
            self.say(&p);
        }
        out
    }

    fn say(&mut self, msg: &str) {
        let _ = writeln!(self.log, "[homearm up] {msg}");
        let _ = self.log.flush();
    }

    fn state(&self) -> StateFile {
        StateFile {
            supervisor_pid: std::process::id(),
            prefix: self.system.config.ipc.prefix.clone(),
            config: self.system.path.clone(),
            started_unix_ms: self.started_unix_ms,
            updated_unix_ms: unix_ms(),
            services: self
                .slots
                .iter()
                .map(|s| ServiceRecord {
                    name: s.instance.name.clone(),
                    pid: s.child.as_ref().map(|c| c.id()),
                    alive: s.child.is_some(),
                    restarts: s.restarts,
                    last_heartbeat_unix_ms: s.last_heartbeat_unix_ms,
                    dropped_invalid: s.dropped_invalid,
                    last_exit: s.last_exit.clone(),
                })
                .collect(),
        }
    }

    fn write_state(&self) {
        let s = serde_json::to_vec_pretty(&self.state()).expect("state serialises");
        let _ = write_atomic(&state_path(&self.system.state_dir), &s);
    }

    fn start(&mut self, k: usize) {
        let logs = self.system.state_dir.join("logs");
        let ipc = self.system.config.ipc.clone();
        let config_dir = self.system.config_dir.clone();
        match spawn(&self.slots[k].instance, &ipc, &logs, &config_dir) {
            Ok(child) => {
                let s = &mut self.slots[k];
                s.started = Instant::now();
                s.last_heartbeat_at = None;
                let msg = format!("started {} (pid {})", s.instance.name, child.id());
                s.child = Some(child);
                self.say(&msg);
            }
            Err(e) => {
                let msg = format!("cannot start {}: {e}", self.slots[k].instance.name);
                self.slots[k].restart_at = Some(Instant::now() + MAX_BACKOFF);
                self.say(&msg);
            }
        }
    }

    /// Runs until SIGTERM/SIGINT: starts everything, then supervises. Stops everything before
    /// returning, and removes the IPC residue of the system.
    pub fn run(mut self) -> Result<(), String> {
        let dir = self.system.state_dir.clone();
        std::fs::create_dir_all(dir.join("logs"))
            .map_err(|e| format!("{}: cannot create: {e}", dir.display()))?;
        let ipc = self.system.config.ipc.clone();
        let rt = Runtime::new(&ipc, "supervisor", Source::Supervisor, 0).map_err(|e| e.to_string())?;
        let heartbeats = rt
            .subscriber::<Heartbeat>(&rt.names.heartbeat())
            .map_err(|e| e.to_string())?;
        let mut race = PoolRaceJudge::new(&rt, self.pool_settings())?;
        let priority = self.system.config.supervisor.realtime_priority;
        if priority > 0
            && let Err(e) = homearm_runtime::set_fifo_priority(priority)
        {
            self.say(&format!(
                "no real-time priority {priority} (error {e}): the loop runs at ordinary priority"
            ));
        }
        write_atomic(&pid_path(&dir), std::process::id().to_string().as_bytes())
            .map_err(|e| format!("{}: {e}", pid_path(&dir).display()))?;
        for k in 0..self.slots.len() {
            self.start(k);
        }
        self.write_state();
        let poll = Duration::from_millis(self.system.config.supervisor.poll_ms);
        let hb_timeout = Duration::from_millis(self.system.config.supervisor.heartbeat_timeout_ms);
        let mut last_state = Instant::now();
        // A SIGTERM/SIGINT is the shutdown request. Between polls the loop sleeps until a plan
        // result arrives, so a pool race's losers die as soon as its winner reports.
        while !rt.termination_requested() {
            if race.results.listener().timed_wait(|_| {}, poll).is_err() {
                // Interrupted (a signal) or broken: never spin, at real-time priority least of all.
                std::thread::sleep(poll);
            }
            let mut seen: Vec<(String, u64)> = Vec::new();
            let _ = heartbeats.receive(|h: &Heartbeat| {
                if let Some(n) = h.name.as_str() {
                    seen.push((n.to_string(), h.dropped_invalid));
                }
            });
            let now_ms = unix_ms();
            for (name, dropped) in seen {
                if let Some(s) = self.slots.iter_mut().find(|s| s.instance.name == name) {
                    s.last_heartbeat_unix_ms = Some(now_ms);
                    s.last_heartbeat_at = Some(Instant::now());
                    s.dropped_invalid = dropped;
                }
            }
            if let Err(e) = race.poll(&rt, &mut self) {
                self.say(&format!("pool race: {e}"));
            }
            for k in 0..self.slots.len() {
                self.check(k, hb_timeout);
            }
            if last_state.elapsed() >= STATE_PERIOD {
                self.write_state();
                last_state = Instant::now();
            }
        }
        self.say("stopping");
        self.stop_all();
        self.write_state();
        let _ = rt.node().try_cleanup_dead_nodes();
        drop(heartbeats);
        drop(race);
        drop(rt);
        let removed = crate::cleanup::remove_residue(&ipc);
        if !removed.is_empty() {
            let msg = format!("removed {} stale iceoryx2 files", removed.len());
            self.say(&msg);
        }
        let _ = std::fs::remove_file(state_path(&dir));
        let _ = std::fs::remove_file(pid_path(&dir));
        self.say("stopped");
        Ok(())
    }

    fn check(&mut self, k: usize, hb_timeout: Duration) {
        let exited = match self.slots[k].child.as_mut().map(|c| c.try_wait()) {
            Some(Ok(Some(status))) => Some(describe_exit(status)),
            Some(Err(e)) => Some(format!("wait failed: {e}")),
            _ => None,
        };
        if let Some(how) = exited {
            let s = &mut self.slots[k];
            s.child = None;
            let failed = how != "exit 0";
            s.last_exit = Some(how.clone());
            let restart = match s.instance.restart {
                RestartPolicy::Always => true,
                RestartPolicy::OnFailure => failed,
                RestartPolicy::Never => false,
            };
            if s.started.elapsed() < QUICK_DEATH {
                s.quick_deaths += 1;
            } else {
                s.quick_deaths = 0;
            }
            let backoff = if s.quick_deaths == 0 {
                Duration::ZERO
            } else {
                (Duration::from_millis(50) * 2u32.pow(s.quick_deaths.min(6) - 1)).min(MAX_BACKOFF)
            };
            let name = s.instance.name.clone();
            if restart {
                s.restart_at = Some(Instant::now() + backoff);
                self.say(&format!(
                    "{name} ended ({how}); restarting in {} ms",
                    backoff.as_millis()
                ));
            } else {
                s.done = true;
                self.say(&format!("{name} ended ({how}); not restarted (policy)"));
            }
        }
        let s = &mut self.slots[k];
        if s.child.is_none() && !s.done && s.restart_at.is_some_and(|t| Instant::now() >= t) {
            s.restart_at = None;
            s.restarts += 1;
            self.start(k);
            return;
        }
        // Hung: alive but silent past the timeout (measured from the start if it never spoke).
        let s = &mut self.slots[k];
        if let Some(child) = &s.child {
            let since = s.last_heartbeat_at.unwrap_or(s.started);
            if since.elapsed() > hb_timeout {
                let (name, pid) = (s.instance.name.clone(), child.id());
                signal(pid, libc::SIGKILL);
                self.say(&format!(
                    "{name} (pid {pid}) sent no heartbeat for {} ms: killed",
                    hb_timeout.as_millis()
                ));
            }
        }
    }

    fn stop_all(&mut self) {
        let timeout = Duration::from_millis(self.system.config.supervisor.stop_timeout_ms);
        for s in &self.slots {
            if let Some(c) = &s.child {
                signal(c.id(), libc::SIGTERM);
            }
        }
        let t0 = Instant::now();
        let mut exits: BTreeMap<String, String> = BTreeMap::new();
        loop {
            let mut running = 0;
            for s in &mut self.slots {
                if let Some(c) = s.child.as_mut() {
                    match c.try_wait() {
                        Ok(Some(st)) => {
                            exits.insert(s.instance.name.clone(), describe_exit(st));
                            s.child = None;
                        }
                        _ => running += 1,
                    }
                }
            }
            if running == 0 {
                break;
            }
            if t0.elapsed() > timeout {
                for s in &mut self.slots {
                    if let Some(mut c) = s.child.take() {
                        let _ = c.kill();
                        let _ = c.wait();
                        exits.insert(s.instance.name.clone(), "killed after the stop timeout".into());
                    }
                }
                break;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        for s in &mut self.slots {
            s.done = true;
            if let Some(e) = exits.remove(&s.instance.name) {
                s.last_exit = Some(e);
            }
        }
    }
}

/// The pool member's method from its arguments (`--seed NAME`), if it is a pool member.
pub fn pool_method(inst: &Instance) -> Option<homearm_planner::Method> {
    let is_planner = inst.binary.file_name().is_some_and(|n| n == "homearm-planner");
    let seed = flag_value(&inst.args, "--seed")?;
    is_planner.then_some(match seed {
        "birrt" => homearm_planner::Method::BiRrt,
        _ => homearm_planner::Method::TrajOpt {
            seed: seed.to_string(),
        },
    })
}

/// The value after `flag` in `args`.
fn flag_value<'a>(args: &'a [String], flag: &str) -> Option<&'a str> {
    args.windows(2).find(|w| w[0] == flag).map(|w| w[1].as_str())
}

/// Watches plan requests and results; on the first valid success of a request, SIGKILLs the
/// pool members still working on it, reaps them, has them restarted at once, and reports.
struct PoolRaceJudge {
    requests: homearm_runtime::Subscriber<homearm_ipc_types::plan::PlanRequest>,
    results: homearm_runtime::Subscriber<homearm_ipc_types::plan::PlanResult>,
    reports: homearm_runtime::Publisher<homearm_ipc_types::plan::PoolRace>,
    /// Per open request: its planner code and the pids that have answered.
    open: std::collections::BTreeMap<u64, (u32, Vec<u32>)>,
    /// Each pool member's planner settings (by instance name): which seeds run in portfolio
    /// races.
    settings: std::collections::BTreeMap<String, homearm_planner::PlannerSettings>,
}

/// Requests remembered at most (oldest forgotten first).
const OPEN_REQUESTS: usize = 64;

impl PoolRaceJudge {
    fn new(
        rt: &Runtime,
        settings: std::collections::BTreeMap<String, homearm_planner::PlannerSettings>,
    ) -> Result<Self, String> {
        Ok(Self {
            settings,
            requests: rt
                .subscriber(&rt.names.plan_request())
                .map_err(|e| e.to_string())?,
            results: rt
                .subscriber(&rt.names.plan_result())
                .map_err(|e| e.to_string())?,
            reports: rt.publisher(&rt.names.pool_race()).map_err(|e| e.to_string())?,
            open: Default::default(),
        })
    }

    fn poll(&mut self, rt: &Runtime, sup: &mut Supervisor) -> Result<(), String> {
        let kill_priority = sup.system.config.supervisor.realtime_priority;
        let mut new = Vec::new();
        self.requests
            .receive(|r| new.push((r.request_id, r.planner)))
            .map_err(|e| e.to_string())?;
        for (id, planner) in new {
            self.open.insert(id, (planner, Vec::new()));
            while self.open.len() > OPEN_REQUESTS {
                self.open.pop_first();
            }
        }
        let mut results = Vec::new();
        self.results
            .receive(|r| {
                results.push((
                    r.request_id,
                    r.header.publisher_pid,
                    r.outcome,
                    r.valid,
                    r.seed,
                    r.header.stamp_ns,
                ))
            })
            .map_err(|e| e.to_string())?;
        for (id, pid, outcome, valid, seed, sent_ns) in results {
            // From the winner's send (members stamp on the machine's monotonic clock).
            let read_ns = homearm_runtime::monotonic_ns();
            let since_ns = sent_ns.min(read_ns);
            let Some((planner, answered)) = self.open.get_mut(&id) else {
                continue;
            };
            answered.push(pid);
            if outcome != homearm_ipc_types::plan::PlanOutcome::Success as u32 || valid != 1 {
                continue;
            }
            let (planner, answered) = (*planner, answered.clone());
            self.open.remove(&id);
            let mut killed = Vec::new();
            for slot in sup.slots.iter_mut() {
                let Some(m) = pool_method(&slot.instance) else {
                    continue;
                };
                let Some(settings) = self.settings.get(&slot.instance.name) else {
                    continue;
                };
                let Some(child) = slot.child.as_mut() else {
                    continue;
                };
                let cpid = child.id();
                if cpid == pid
                    || answered.contains(&cpid)
                    || !homearm_planner::wire::answers(&m, planner, settings)
                {
                    continue;
                }
                // Dying takes CPU time too (the exit's teardown): the loser gets the supervisor's
                // real-time priority for it, so ordinary work cannot delay its death.
                if kill_priority > 0 {
                    let _ = homearm_runtime::set_process_fifo_priority(cpid, kill_priority);
                }
                signal(cpid, libc::SIGKILL);
                killed.push(cpid);
            }
            for slot in sup.slots.iter_mut() {
                if let Some(child) = slot.child.as_mut()
                    && killed.contains(&child.id())
                {
                    let _ = child.wait();
                    slot.child = None;
                    slot.last_exit = Some(format!("killed: lost race {id}"));
                    slot.restart_at = Some(Instant::now());
                }
            }
            let kill_ns = homearm_runtime::monotonic_ns() - since_ns;
            sup.say(&format!(
                "race {id}: pid {pid} won; {} losers dead {:.2} ms after its result ({:.2} ms to read it)",
                killed.len(),
                kill_ns as f64 / 1e6,
                (read_ns - since_ns) as f64 / 1e6
            ));
            self.reports
                .publish(&rt.clock, 0, |r| {
                    r.request_id = id;
                    r.kill_losers_ns = kill_ns;
                    r.winner_pid = pid;
                    r.winner_seed = seed;
                    r.n_killed = killed.len().min(homearm_ipc_types::plan::MAX_POOL_LOSERS) as u32;
                    r.killed_pids = [0; homearm_ipc_types::plan::MAX_POOL_LOSERS];
                    for (k, p) in killed
                        .iter()
                        .take(homearm_ipc_types::plan::MAX_POOL_LOSERS)
                        .enumerate()
                    {
                        r.killed_pids[k] = *p;
                    }
                })
                .map_err(|e| e.to_string())?;
        }
        Ok(())
    }
}
