//! The supervisor's loop: starts every process of the system, restarts the dead, kills the hung,
//! kills a pool race's losers, and stops everything cleanly, leaving no IPC residue. Logs and the
//! state file go through the [`Reporter`] thread; the loop itself does no file I/O once running.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::Write;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use homearm_ipc_types::Source;
use homearm_ipc_types::system::Heartbeat;
use homearm_runtime::{
    ENV_CHECKPOINT_DIR, ENV_CONFIG, ENV_IPC_ROOT, ENV_PREFIX, ENV_SERVICE_NAME, IpcConfig, Runtime,
};

use crate::os::{describe_exit, signal, unix_ms, write_atomic};
use crate::race::{PoolRaceJudge, RaceWon};
use crate::report::Reporter;
use crate::state::{ServiceRecord, StateFile, pid_path, state_path};
use crate::system::{Instance, RestartPolicy, System};

/// A process that lived shorter than this before dying counts as a quick death (backoff grows).
const QUICK_DEATH: Duration = Duration::from_secs(1);
/// Longest restart backoff.
const MAX_BACKOFF: Duration = Duration::from_secs(2);
/// How often the state file is rewritten.
const STATE_PERIOD: Duration = Duration::from_millis(50);

/// Why the supervisor could not run.
#[derive(Debug, thiserror::Error)]
pub enum SuperviseError {
    /// The state folder, a log or the pid file could not be made.
    #[error("{path}: {message}")]
    File { path: String, message: String },
    /// iceoryx2 refused the supervisor's node or ports.
    #[error(transparent)]
    Ipc(#[from] homearm_runtime::RuntimeError),
}

struct Slot {
    instance: Instance,
    /// The child's log (opened once, before the loop).
    log: File,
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

/// Where the children keep state across their restarts (the sim's checkpoint).
fn checkpoint_dir(state_dir: &Path) -> PathBuf {
    state_dir.join("checkpoints")
}

/// Empties the checkpoint folder: a system stopped cleanly starts from its scene next time;
/// one that died (the supervisor killed) resumes where it was when a service manager starts it
/// again.
fn clear_checkpoints(state_dir: &Path) -> std::io::Result<()> {
    let Ok(entries) = std::fs::read_dir(checkpoint_dir(state_dir)) else {
        return Ok(());
    };
    for e in entries {
        let e = e?;
        if e.file_type()?.is_file() {
            std::fs::remove_file(e.path())?;
        }
    }
    Ok(())
}

fn spawn(inst: &Instance, log: &File, ipc: &IpcConfig, dirs: (&Path, &Path)) -> std::io::Result<Child> {
    let (config_dir, state_dir) = dirs;
    let mut cmd = Command::new(&inst.binary);
    cmd.args(&inst.args)
        .env(ENV_PREFIX, &ipc.prefix)
        .env(ENV_SERVICE_NAME, &inst.name)
        .env(ENV_CONFIG, config_dir)
        .env(ENV_CHECKPOINT_DIR, checkpoint_dir(state_dir))
        .stdin(Stdio::null())
        .stdout(log.try_clone()?)
        .stderr(log.try_clone()?);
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

/// The supervisor of one system.
pub struct Supervisor {
    system: System,
    slots: Vec<Slot>,
    started_unix_ms: u64,
    reporter: Reporter,
}

impl Supervisor {
    /// Creates the state folder and the children's logs, and starts the reporter thread (at the
    /// caller's priority: call this before anything raises it). `log` takes the supervisor's
    /// own lines.
    pub fn new(system: System, log: Box<dyn Write + Send>) -> Result<Self, SuperviseError> {
        let logs = system.state_dir.join("logs");
        let file_error = |path: &Path, e: std::io::Error| SuperviseError::File {
            path: path.display().to_string(),
            message: e.to_string(),
        };
        std::fs::create_dir_all(&logs).map_err(|e| file_error(&logs, e))?;
        let checkpoints = checkpoint_dir(&system.state_dir);
        std::fs::create_dir_all(&checkpoints).map_err(|e| file_error(&checkpoints, e))?;
        let mut slots = Vec::new();
        for i in &system.instances {
            let path = logs.join(format!("{}.log", i.name));
            let log = std::fs::OpenOptions::new()
                .create(true)
                .append(true)
                .open(&path)
                .map_err(|e| file_error(&path, e))?;
            slots.push(Slot {
                instance: i.clone(),
                log,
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
            });
        }
        let pid_file = pid_path(&system.state_dir);
        write_atomic(&pid_file, std::process::id().to_string().as_bytes())
            .map_err(|e| file_error(&pid_file, e))?;
        let reporter = Reporter::start(log, state_path(&system.state_dir));
        Ok(Self {
            system,
            slots,
            started_unix_ms: unix_ms(),
            reporter,
        })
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

    fn start(&mut self, k: usize) {
        let ipc = &self.system.config.ipc;
        let s = &mut self.slots[k];
        match spawn(
            &s.instance,
            &s.log,
            ipc,
            (&self.system.config_dir, &self.system.state_dir),
        ) {
            Ok(child) => {
                s.started = Instant::now();
                s.last_heartbeat_at = None;
                self.reporter
                    .say(format!("started {} (pid {})", s.instance.name, child.id()));
                s.child = Some(child);
            }
            Err(e) => {
                s.restart_at = Some(Instant::now() + MAX_BACKOFF);
                self.reporter
                    .say(format!("cannot start {}: {e}", s.instance.name));
            }
        }
    }

    /// Runs until SIGTERM/SIGINT: starts everything, then supervises. Stops everything before
    /// returning, and removes the IPC residue of the system.
    pub fn run(mut self) -> Result<(), SuperviseError> {
        let ipc = self.system.config.ipc.clone();
        let rt = Runtime::new(&ipc, "supervisor", Source::Supervisor, 0)?;
        let heartbeats = rt.subscriber::<Heartbeat>(&rt.names.heartbeat())?;
        let mut judge = PoolRaceJudge::new(&rt)?;
        let priority = self.system.config.supervisor.realtime_priority;
        if priority > 0
            && let Err(e) = homearm_runtime::set_fifo_priority(priority)
        {
            self.reporter.say(format!(
                "no real-time priority {priority} (error {e}): the loop runs at ordinary priority"
            ));
        }
        for k in 0..self.slots.len() {
            self.start(k);
        }
        self.reporter.state(self.state());
        self.supervise(&rt, &heartbeats, &mut judge);
        self.reporter.say("stopping");
        self.stop_all();
        self.reporter.state(self.state());
        // Every child is stopped: a file one left half-created would hang the cleanup.
        let half = crate::cleanup::remove_half_created(&ipc);
        let _ = rt.node().try_cleanup_dead_nodes();
        drop((heartbeats, judge, rt));
        let mut removed = crate::cleanup::remove_residue(&ipc);
        removed.extend(half);
        if !removed.is_empty() {
            self.reporter
                .say(format!("removed {} stale iceoryx2 files", removed.len()));
        }
        let dir = self.system.state_dir.clone();
        if let Err(e) = clear_checkpoints(&dir) {
            self.reporter
                .say(format!("{}: {e}", checkpoint_dir(&dir).display()));
        }
        self.reporter.say("stopped");
        self.reporter.finish();
        let _ = std::fs::remove_file(state_path(&dir));
        let _ = std::fs::remove_file(pid_path(&dir));
        Ok(())
    }

    /// The loop, until a SIGTERM/SIGINT. Between polls it sleeps until a plan result arrives, so
    /// a pool race's losers die as soon as its winner reports.
    fn supervise(
        &mut self,
        rt: &Runtime,
        heartbeats: &homearm_runtime::Subscriber<Heartbeat>,
        judge: &mut PoolRaceJudge,
    ) {
        let poll = Duration::from_millis(self.system.config.supervisor.poll_ms);
        let hb_timeout = Duration::from_millis(self.system.config.supervisor.heartbeat_timeout_ms);
        let mut last_state = Instant::now();
        while !rt.termination_requested() {
            if judge.results().listener().timed_wait(|_| {}, poll).is_err() {
                // Interrupted (a signal) or broken: never spin, at real-time priority least of all.
                std::thread::sleep(poll);
            }
            self.read_heartbeats(heartbeats, judge);
            if let Err(e) = self.judge_races(rt, judge) {
                self.reporter.say(format!("pool race: {e}"));
            }
            for k in 0..self.slots.len() {
                self.check(k, hb_timeout);
            }
            if last_state.elapsed() >= STATE_PERIOD {
                self.reporter.state(self.state());
                last_state = Instant::now();
            }
        }
    }

    fn read_heartbeats(
        &mut self,
        heartbeats: &homearm_runtime::Subscriber<Heartbeat>,
        judge: &mut PoolRaceJudge,
    ) {
        let now_ms = unix_ms();
        let slots = &mut self.slots;
        let _ = heartbeats.receive(|h: &Heartbeat| {
            judge.heard(h.header.publisher_pid, h.answers_planners);
            let Some(name) = h.name.as_str() else { return };
            if let Some(s) = slots.iter_mut().find(|s| s.instance.name == name) {
                s.last_heartbeat_unix_ms = Some(now_ms);
                s.last_heartbeat_at = Some(Instant::now());
                s.dropped_invalid = h.dropped_invalid;
            }
        });
    }

    /// Kills, reaps and schedules the restart of every race's losers, then reports the race.
    fn judge_races(
        &mut self,
        rt: &Runtime,
        judge: &mut PoolRaceJudge,
    ) -> Result<(), homearm_runtime::RuntimeError> {
        let live: Vec<u32> = self
            .slots
            .iter()
            .filter_map(|s| s.child.as_ref().map(Child::id))
            .collect();
        for won in judge.poll(&live)? {
            self.kill_losers(&won);
            let kill_ns = homearm_runtime::monotonic_ns() - won.since_ns;
            self.reporter.say(format!(
                "race {}: pid {} won; {} losers dead {:.2} ms after its result ({:.2} ms to read it)",
                won.request_id,
                won.winner_pid,
                won.losers.len(),
                kill_ns as f64 / 1e6,
                (won.read_ns - won.since_ns) as f64 / 1e6
            ));
            judge.report(rt, &won, kill_ns)?;
        }
        Ok(())
    }

    fn kill_losers(&mut self, won: &RaceWon) {
        let kill_priority = self.system.config.supervisor.realtime_priority;
        for &pid in &won.losers {
            // Dying takes CPU time too (the exit's teardown): the loser gets the supervisor's
            // real-time priority for it, so ordinary work cannot delay its death.
            if kill_priority > 0 {
                let _ = homearm_runtime::set_process_fifo_priority(pid, kill_priority);
            }
            signal(pid, libc::SIGKILL);
        }
        for slot in &mut self.slots {
            if let Some(child) = slot.child.as_mut()
                && won.losers.contains(&child.id())
            {
                let _ = child.wait();
                slot.child = None;
                slot.last_exit = Some(format!("killed: lost race {}", won.request_id));
                slot.restart_at = Some(Instant::now());
            }
        }
    }

    fn check(&mut self, k: usize, hb_timeout: Duration) {
        let exited = match self.slots[k].child.as_mut().map(|c| c.try_wait()) {
            Some(Ok(Some(status))) => Some(describe_exit(status)),
            Some(Err(e)) => Some(format!("wait failed: {e}")),
            _ => None,
        };
        if let Some(how) = exited {
            self.ended(k, how);
        }
        let s = &mut self.slots[k];
        if s.child.is_none() && !s.done && s.restart_at.is_some_and(|t| Instant::now() >= t) {
            s.restart_at = None;
            s.restarts += 1;
            self.start(k);
            return;
        }
        // Hung: alive but silent past the timeout (measured from the start if it never spoke).
        if let Some(child) = &s.child {
            let since = s.last_heartbeat_at.unwrap_or(s.started);
            if since.elapsed() > hb_timeout {
                let (name, pid) = (&s.instance.name, child.id());
                signal(pid, libc::SIGKILL);
                self.reporter.say(format!(
                    "{name} (pid {pid}) sent no heartbeat for {} ms: killed",
                    hb_timeout.as_millis()
                ));
            }
        }
    }

    /// Slot `k`'s child ended (`how`): schedule its restart as its policy says, with backoff
    /// for repeated quick deaths.
    fn ended(&mut self, k: usize, how: String) {
        let s = &mut self.slots[k];
        s.child = None;
        let failed = how != "exit 0";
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
        let name = &s.instance.name;
        if restart {
            s.restart_at = Some(Instant::now() + backoff);
            self.reporter.say(format!(
                "{name} ended ({how}); restarting in {} ms",
                backoff.as_millis()
            ));
        } else {
            s.done = true;
            self.reporter
                .say(format!("{name} ended ({how}); not restarted (policy)"));
        }
        s.last_exit = Some(how);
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
