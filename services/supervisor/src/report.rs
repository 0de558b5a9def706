//! The supervisor's non-real-time side: a thread of ordinary priority that writes its log lines
//! and its state file, so the (possibly SCHED_FIFO) loop never waits on a file.

use std::io::Write;
use std::path::PathBuf;
use std::sync::mpsc::{Receiver, Sender, channel};
use std::thread::JoinHandle;

use crate::state::StateFile;

/// What the loop hands to the reporter thread.
enum Report {
    Line(String),
    State(Box<StateFile>),
}

/// The sending side, owned by the loop. Sends never block; [`Reporter::finish`] waits until
/// everything sent is written.
pub struct Reporter {
    tx: Option<Sender<Report>>,
    thread: Option<JoinHandle<()>>,
}

impl Reporter {
    /// Starts the thread. Call it before raising the calling thread's priority: the new thread
    /// inherits the scheduling policy of its creator.
    pub fn start(log: Box<dyn Write + Send>, state_file: PathBuf) -> Self {
        let (tx, rx) = channel();
        let thread = std::thread::Builder::new()
            .name("supervisor-report".into())
            .spawn(move || write_reports(rx, log, state_file))
            .expect("a thread can be started");
        Self {
            tx: Some(tx),
            thread: Some(thread),
        }
    }

    /// A log line (`[homearm up] ...`).
    pub fn say(&self, line: impl Into<String>) {
        self.send(Report::Line(line.into()));
    }

    /// The state file's next content.
    pub fn state(&self, s: StateFile) {
        self.send(Report::State(Box::new(s)));
    }

    fn send(&self, r: Report) {
        if let Some(tx) = &self.tx {
            // The thread only ends after `finish`; a send cannot fail before.
            let _ = tx.send(r);
        }
    }

    /// Writes everything sent so far, then ends the thread.
    pub fn finish(mut self) {
        self.stop();
    }

    fn stop(&mut self) {
        self.tx = None;
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Drop for Reporter {
    fn drop(&mut self) {
        self.stop();
    }
}

/// The thread: lines in order; of the states queued at once only the newest is written.
fn write_reports(rx: Receiver<Report>, mut log: Box<dyn Write + Send>, state_file: PathBuf) {
    while let Ok(first) = rx.recv() {
        let mut state = None;
        for r in std::iter::once(first).chain(rx.try_iter()) {
            match r {
                Report::Line(l) => {
                    let _ = writeln!(log, "[homearm up] {l}");
                }
                Report::State(s) => state = Some(s),
            }
        }
        let _ = log.flush();
        if let Some(s) = state {
            let _ = crate::os::write_atomic(&state_file, s.to_text().as_bytes());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::{Arc, Mutex};

    struct Shared(Arc<Mutex<Vec<u8>>>);
    impl Write for Shared {
        fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
            self.0.lock().unwrap().extend_from_slice(b);
            Ok(b.len())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    #[test]
    fn lines_and_the_newest_state_are_written_by_finish() {
        let dir = std::env::temp_dir().join(format!("homearm-report-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = crate::state::state_path(&dir);
        let buf = Arc::new(Mutex::new(Vec::new()));
        let r = Reporter::start(Box::new(Shared(buf.clone())), file.clone());
        let state = |n| StateFile {
            supervisor_pid: n,
            prefix: "p".into(),
            config: "s.toml".into(),
            started_unix_ms: 0,
            updated_unix_ms: 0,
            services: vec![],
        };
        r.say("one");
        r.state(state(1));
        r.say("two");
        r.state(state(2));
        r.finish();
        let text = String::from_utf8(buf.lock().unwrap().clone()).unwrap();
        assert_eq!(text, "[homearm up] one\n[homearm up] two\n");
        assert_eq!(crate::state::read_state(&dir).unwrap().supervisor_pid, 2);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
