//! `homearm-supervisor --system FILE`: supervises the system of one system file until SIGTERM or
//! SIGINT (`homearm up` starts it; `homearm down` stops it). Its own log lines go to stderr.
//! Exit 0 after a clean stop, 1 when it could not run, 2 on unusable arguments or files.

use std::path::PathBuf;
use std::process::ExitCode;

use homearm_supervisor::state::running_supervisor;
use homearm_supervisor::{Supervisor, System};

const USAGE: &str = "usage: homearm-supervisor --system FILE";

/// The system file from the arguments, or the line that says what is accepted.
fn system_file(args: &[String]) -> Result<PathBuf, String> {
    match args {
        [flag, file] if flag == "--system" => Ok(PathBuf::from(file)),
        [flag] if flag == "--help" || flag == "-h" => Err(USAGE.into()),
        _ => Err(format!("unusable arguments {args:?}; {USAGE}")),
    }
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let path = match system_file(&args) {
        Ok(p) => p,
        Err(e) => {
            eprintln!("homearm-supervisor: {e}");
            return ExitCode::from(2);
        }
    };
    let system = match System::load(&path) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("homearm-supervisor: {e}");
            return ExitCode::from(2);
        }
    };
    // Owner-only: the folders, and every file this process and its children create.
    homearm_supervisor::private::owner_only_umask();
    if let Err(e) = homearm_supervisor::private::private_folders(&system) {
        eprintln!("homearm-supervisor: {e}");
        return ExitCode::from(2);
    }
    if let Some(pid) = running_supervisor(&system.state_dir) {
        eprintln!(
            "homearm-supervisor: a supervisor for prefix '{}' already runs (pid {pid}); `homearm down` first",
            system.config.ipc.prefix
        );
        return ExitCode::from(1);
    }
    match Supervisor::new(system, Box::new(std::io::stderr())).and_then(Supervisor::run) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("homearm-supervisor: {e}");
            ExitCode::from(1)
        }
    }
}
