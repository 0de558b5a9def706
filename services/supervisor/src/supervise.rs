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
    /// The last heartbeat's send stamp (message clock): a spare promoted after this process
    /// dies handles the input sent after it. For a race's loser, the moment it was killed:
    /// every request sent before had been answered by the winner, so the spare plans none of
    /// them again (heartbeats pause while a member plans, so the last one is older than the
    /// request it lost).
    last_heartbeat_stamp_ns: Option<u64>,
    dropped_invalid: u64,
    last_exit: Option<String>,
    /// Consecutive quick deaths, for restart backoff.
    quick_deaths: u32,
    restart_at: Option<Instant>,
    done: bool,
    /// The warm spare: loaded, waiting to be promoted when `child` dies.
    spare: Option<Spare>,
    /// When a (new) spare may be started; spares that die young back off.
    spare_at: Option<Instant>,
    /// Consecutive spares that died before being promoted.
    spare_deaths: u32,
}

/// A warm spare of a service (see [`homearm_runtime::standby`]): started with the read end of a
/// pipe, it loads, connects, says so on `ready_pipe` and waits; the promotion message on
/// `promote` makes it go live, closing `promote` ends it.
struct Spare {
    child: Child,
    promote: std::io::PipeWriter,
    /// Non-blocking; a byte arrives when the spare waits, loaded.
    ready_pipe: std::io::PipeReader,
    ready: bool,
}

impl Spare {
    /// Ends the spare at once (closing its pipe, SIGKILL) and reaps it.
    fn end(mut self) {
        drop(self.promote);
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// The ends of a spare's two pipes it gets: promotion's read end, readiness's write end.
type StandbyEnds<'a> = (&'a std::io::PipeReader, &'a std::io::PipeWriter);

/// The wait before the next start after `deaths` consecutive quick deaths: none after one (a
/// process killed soon after it started is not a crash loop yet), then 50 ms doubling up to
/// [`MAX_BACKOFF`].
fn backoff(deaths: u32) -> Duration {
    if deaths <= 1 {
        Duration::ZERO
    } else {
        (Duration::from_millis(50) * 2u32.pow(deaths.min(8) - 2)).min(MAX_BACKOFF)
    }
}

/// Makes reads from `pipe` return at once when it is empty.
fn set_nonblocking(pipe: &std::io::PipeReader) -> std::io::Result<()> {
    let fd = std::os::fd::AsRawFd::as_raw_fd(pipe);
    // SAFETY: fcntl on a descriptor this process owns; only its status flags change.
    let flags = unsafe { libc::fcntl(fd, libc::F_GETFL) };
    if flags < 0 || unsafe { libc::fcntl(fd, libc::F_SETFL, flags | libc::O_NONBLOCK) } < 0 {
        return Err(std::io::Error::last_os_error());
    }
    Ok(())
}

/// Waits up to `timeout` for `children` to exit, then SIGKILLs and reaps the rest.
fn reap_within(mut children: Vec<Child>, timeout: Duration) {
    let t0 = Instant::now();
    while !children.is_empty() && t0.elapsed() < timeout {
        children.retain_mut(|c| matches!(c.try_wait(), Ok(None)));
        std::thread::sleep(Duration::from_millis(2));
    }
    for mut c in children {
        let _ = c.kill();
        let _ = c.wait();
    }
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

/// Starts `inst`; with `standby` as a warm spare that waits on those pipes.
fn spawn(
    inst: &Instance,
    log: &File,
    ipc: &IpcConfig,
    dirs: (&Path, &Path),
    standby: Option<StandbyEnds>,
) -> std::io::Result<Child> {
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
    use std::os::fd::AsRawFd;
    let standby_fds = standby.map(|(promote, ready)| (promote.as_raw_fd(), ready.as_raw_fd()));
    if let Some((promote, ready)) = standby_fds {
        cmd.env(homearm_runtime::standby::ENV_STANDBY_FD, promote.to_string())
            .env(homearm_runtime::standby::ENV_STANDBY_READY_FD, ready.to_string());
    }
    // SAFETY: only async-signal-safe calls between fork and exec.
    unsafe {
        cmd.pre_exec(move || {
            // The spare's ends of its pipes survive the exec (the supervisor's copies do not).
            if let Some((promote, ready)) = standby_fds
                && (libc::fcntl(promote, libc::F_SETFD, 0) < 0 || libc::fcntl(ready, libc::F_SETFD, 0) < 0)
            {
                return Err(std::io::Error::last_os_error());
            }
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
                last_heartbeat_stamp_ns: None,
                dropped_invalid: 0,
                last_exit: None,
                quick_deaths: 0,
                restart_at: None,
                done: false,
                spare: None,
                spare_at: None,
                spare_deaths: 0,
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
                    spare_pid: s.spare.as_ref().map(|p| p.child.id()),
                    spare_ready: s.spare.as_ref().is_some_and(|p| p.ready),
                })
                .collect(),
        }
    }

    /// Starts slot `k`'s process: promotes its warm spare if it has a live one, else spawns.
    fn start(&mut self, k: usize) {
        if self.promote_spare(k) {
            return;
        }
        let ipc = &self.system.config.ipc;
        let s = &mut self.slots[k];
        match spawn(
            &s.instance,
            &s.log,
            ipc,
            (&self.system.config_dir, &self.system.state_dir),
            None,
        ) {
            Ok(child) => {
                s.started = Instant::now();
                s.last_heartbeat_at = None;
                s.last_heartbeat_stamp_ns = None;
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

    /// Tells slot `k`'s spare to go live and makes it the slot's process; false if it has none
    /// or the spare is gone (then reaped).
    fn promote_spare(&mut self, k: usize) -> bool {
        let s = &mut self.slots[k];
        let Some(mut spare) = s.spare.take() else {
            return false;
        };
        let alive = matches!(spare.child.try_wait(), Ok(None));
        let message = homearm_runtime::standby::promotion_message(s.last_heartbeat_stamp_ns.unwrap_or(0));
        if !(alive && std::io::Write::write_all(&mut spare.promote, &message).is_ok()) {
            spare.end();
            self.reporter.say(format!(
                "the spare of {} was gone: starting anew",
                s.instance.name
            ));
            return false;
        }
        s.started = Instant::now();
        s.last_heartbeat_at = None;
        s.last_heartbeat_stamp_ns = None;
        s.spare_deaths = 0;
        self.reporter.say(format!(
            "promoted the spare of {} (pid {})",
            s.instance.name,
            spare.child.id()
        ));
        // The pipe's end closes with `spare.promote` here: the process is promoted already.
        s.child = Some(spare.child);
        true
    }

    /// Starts a warm spare for slot `k` when the system keeps spares, its process runs and has
    /// been heard from, and none waits yet (the loop calls it once the whole system is heard).
    fn keep_spare(&mut self, k: usize) {
        let s = &mut self.slots[k];
        let due = s.spare_at.is_none_or(|t| Instant::now() >= t);
        if !self.system.keeps_spare(&s.instance)
            || s.done
            || s.spare.is_some()
            || s.child.is_none()
            || s.last_heartbeat_at.is_none()
            || !due
        {
            return;
        }
        let dirs = (self.system.config_dir.as_path(), self.system.state_dir.as_path());
        let started = std::io::pipe().and_then(|(read, promote)| {
            let (ready_pipe, ready_end) = std::io::pipe()?;
            set_nonblocking(&ready_pipe)?;
            let ends = Some((&read, &ready_end));
            let child = spawn(&s.instance, &s.log, &self.system.config.ipc, dirs, ends)?;
            Ok(Spare {
                child,
                promote,
                ready_pipe,
                ready: false,
            })
        });
        match started {
            Ok(spare) => s.spare = Some(spare),
            Err(e) => {
                s.spare_at = Some(Instant::now() + MAX_BACKOFF);
                self.reporter
                    .say(format!("cannot start a spare of {}: {e}", s.instance.name));
            }
        }
    }

    /// Reaps slot `k`'s spare if it died while waiting, and backs off its next one.
    fn check_spare(&mut self, k: usize) {
        let s = &mut self.slots[k];
        let Some(spare) = s.spare.as_mut() else { return };
        if !spare.ready {
            let mut byte = [0u8; 1];
            spare.ready = matches!(std::io::Read::read(&mut spare.ready_pipe, &mut byte), Ok(1));
        }
        let how = match spare.child.try_wait() {
            Ok(None) => return,
            Ok(Some(status)) => describe_exit(status),
            Err(e) => format!("wait failed: {e}"),
        };
        s.spare = None;
        s.spare_deaths += 1;
        let backoff = backoff(s.spare_deaths);
        s.spare_at = Some(Instant::now() + backoff);
        self.reporter.say(format!(
            "the spare of {} ended ({how}) before it was needed; another in {} ms",
            s.instance.name,
            backoff.as_millis()
        ));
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
                let busy = self.slots[k]
                    .child
                    .as_ref()
                    .and_then(|c| judge.busy_until(c.id()));
                self.check(k, hb_timeout, busy);
                self.check_spare(k);
            }
            // Spares load once the system is whole, so their start never slows a recovery.
            if self.slots.iter().all(|s| s.done || s.last_heartbeat_at.is_some()) {
                for k in 0..self.slots.len() {
                    self.keep_spare(k);
                }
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
                s.last_heartbeat_stamp_ns = Some(h.header.stamp_ns);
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
        let decided_ns = homearm_runtime::monotonic_ns();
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
                slot.last_heartbeat_stamp_ns = Some(decided_ns);
                slot.restart_at = Some(Instant::now());
            }
        }
    }

    /// Slot `k`: restarts it when due; kills it when hung, silent past `hb_timeout` (a pool
    /// member planning a request, `busy_until` (monotonic ns), past that deadline plus the
    /// timeout).
    fn check(&mut self, k: usize, hb_timeout: Duration, busy_until: Option<u64>) {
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
            let grace = busy_until.map(|t| t.saturating_add(hb_timeout.as_nanos() as u64));
            let planning = grace.is_some_and(|t| homearm_runtime::monotonic_ns() < t);
            if since.elapsed() > hb_timeout && !planning {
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
        let backoff = backoff(s.quick_deaths);
        let name = &s.instance.name;
        if restart {
            s.restart_at = Some(Instant::now() + backoff);
            self.reporter.say(format!(
                "{name} ended ({how}); restarting in {} ms",
                backoff.as_millis()
            ));
        } else {
            s.done = true;
            if let Some(spare) = s.spare.take() {
                spare.end();
            }
            self.reporter
                .say(format!("{name} ended ({how}); not restarted (policy)"));
        }
        s.last_exit = Some(how);
    }

    /// Ends every spare: its pipe closes (a waiting spare ends at once) and it gets SIGTERM (one
    /// still loading ends too). Returns them, to be reaped.
    fn dismiss_spares(&mut self) -> Vec<Child> {
        let mut spares = Vec::new();
        for s in &mut self.slots {
            if let Some(Spare { child, promote, .. }) = s.spare.take() {
                drop(promote);
                signal(child.id(), libc::SIGTERM);
                spares.push(child);
            }
        }
        spares
    }

    fn stop_all(&mut self) {
        let timeout = Duration::from_millis(self.system.config.supervisor.stop_timeout_ms);
        let spares = self.dismiss_spares();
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
        reap_within(spares, timeout.saturating_sub(t0.elapsed()));
        for s in &mut self.slots {
            s.done = true;
            if let Some(e) = exits.remove(&s.instance.name) {
                s.last_exit = Some(e);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_quick_death_restarts_at_once_and_a_crash_loop_backs_off() {
        let ms = |d: u32| backoff(d).as_millis();
        assert_eq!((ms(0), ms(1), ms(2), ms(3), ms(4)), (0, 0, 50, 100, 200));
        assert_eq!(ms(40), MAX_BACKOFF.as_millis());
    }
}
