//! Warm spares. The supervisor keeps, beside each running service, a second process of it that has
//! loaded everything it needs (configuration, robot model, collision world), created its node and
//! opened its ports, and waits on a pipe the supervisor holds ([`ENV_STANDBY_FD`]) before its first
//! heartbeat. When the running one dies the supervisor writes the stamp of the dead one's last
//! heartbeat (8 bytes, little-endian nanoseconds of the message clock) and the spare goes live at
//! once: a restart costs a wake-up and the first heartbeat, not a process start, a model load and
//! iceoryx2's node and port creation (20-120 ms here). Input queued while it waited is taken over
//! only where the dead one may not have handled it: what was stamped after that heartbeat
//! ([`crate::Subscriber::skip_stamped_until`]). A spare whose pipe closes before the stamp (the
//! supervisor stopped it, or died) ends quietly.

use std::io::Read;
use std::os::fd::FromRawFd;

use crate::RuntimeError;

/// The file descriptor of the pipe a warm spare waits on, as a decimal number.
pub const ENV_STANDBY_FD: &str = "HOMEARM_STANDBY_FD";
/// The file descriptor of the pipe on which a warm spare says it is ready (one byte, then it
/// closes it), as a decimal number.
pub const ENV_STANDBY_READY_FD: &str = "HOMEARM_STANDBY_READY_FD";

/// What a service does after [`await_promotion`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Standby {
    /// Go on: this process was started to run, not as a spare.
    Started,
    /// Go on: this spare was promoted; input stamped up to `after_ns` (the stamp of the dead
    /// predecessor's last heartbeat, 0 if it was never heard) was the predecessor's to handle.
    Promoted { after_ns: u64 },
    /// The supervisor no longer needs this spare: end without doing anything.
    Dismissed,
}

impl Standby {
    /// The stamp up to which queued input is not this process's to handle (0: none).
    pub fn after_ns(self) -> u64 {
        match self {
            Standby::Promoted { after_ns } => after_ns,
            _ => 0,
        }
    }
}

/// The stamp a supervisor sends to promote a spare whose predecessor was last heard at
/// `last_heard_ns` (0: never).
pub fn promotion_message(last_heard_ns: u64) -> [u8; 8] {
    last_heard_ns.to_le_bytes()
}

/// In a warm spare (started with [`ENV_STANDBY_FD`]), blocks until the supervisor promotes it
/// ([`Standby::Promoted`]) or closes the pipe ([`Standby::Dismissed`]). Returns at once in a process
/// started to run. [`crate::Runtime::await_promotion`] is the call services make.
pub fn await_promotion() -> Result<Standby, RuntimeError> {
    let Some(value) = std::env::var_os(ENV_STANDBY_FD) else {
        return Ok(Standby::Started);
    };
    let fd = standby_fd(ENV_STANDBY_FD, &value.to_string_lossy())?;
    if let Some(ready) = std::env::var_os(ENV_STANDBY_READY_FD) {
        let ready_fd = standby_fd(ENV_STANDBY_READY_FD, &ready.to_string_lossy())?;
        // SAFETY: as below; the file closes when dropped, after the byte.
        let mut ready = unsafe { std::fs::File::from_raw_fd(ready_fd) };
        std::io::Write::write_all(&mut ready, b"r").map_err(|e| RuntimeError::Config {
            field: ENV_STANDBY_READY_FD.into(),
            message: format!("cannot write the ready pipe (fd {ready_fd}): {e}"),
        })?;
    }
    // SAFETY: the descriptor was checked to be open and is not used anywhere else in this
    // process: the supervisor passes it to this process only, for this call.
    wait_on(unsafe { std::fs::File::from_raw_fd(fd) }, fd)
}

/// Reads the promotion from `pipe` (descriptor `fd`): 8 bytes promote, the end of the pipe before
/// them dismisses.
fn wait_on(mut pipe: impl Read, fd: i32) -> Result<Standby, RuntimeError> {
    let mut stamp = [0u8; 8];
    match pipe.read_exact(&mut stamp) {
        Ok(()) => Ok(Standby::Promoted {
            after_ns: u64::from_le_bytes(stamp),
        }),
        Err(e) if e.kind() == std::io::ErrorKind::UnexpectedEof => Ok(Standby::Dismissed),
        Err(e) => Err(RuntimeError::Config {
            field: ENV_STANDBY_FD.into(),
            message: format!("cannot read the standby pipe (fd {fd}): {e}"),
        }),
    }
}

/// The descriptor named by `value` (of variable `var`): a number of an open file descriptor
/// above stderr's.
fn standby_fd(var: &str, value: &str) -> Result<i32, RuntimeError> {
    let bad = |message: String| RuntimeError::Config {
        field: var.into(),
        message,
    };
    let fd: i32 = value
        .trim()
        .parse()
        .map_err(|_| bad(format!("'{value}' is not accepted: a file descriptor number")))?;
    if fd <= 2 {
        return Err(bad(format!(
            "{fd} is not accepted: a descriptor above 2 (stdin, stdout and stderr are not pipes to wait on)"
        )));
    }
    // SAFETY: F_GETFD only reads the descriptor's flags.
    if unsafe { libc::fcntl(fd, libc::F_GETFD) } < 0 {
        return Err(bad(format!("{fd} is not an open file descriptor")));
    }
    Ok(fd)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_standby_descriptor_must_be_an_open_one_above_stderr() {
        for bad in ["x", "", "-1", "2", "0", "999999"] {
            let e = standby_fd(ENV_STANDBY_FD, bad).unwrap_err().to_string();
            assert!(e.contains(ENV_STANDBY_FD), "{bad}: {e}");
        }
        let (r, _w) = std::io::pipe().unwrap();
        let fd = std::os::fd::AsRawFd::as_raw_fd(&r);
        assert_eq!(standby_fd(ENV_STANDBY_FD, &fd.to_string()).unwrap(), fd);
    }

    #[test]
    fn a_stamp_promotes_a_spare_and_a_pipe_closed_before_it_dismisses_it() {
        use std::io::Write;
        let (r, mut w) = std::io::pipe().unwrap();
        w.write_all(&promotion_message(1234)).unwrap();
        assert_eq!(wait_on(r, 3).unwrap(), Standby::Promoted { after_ns: 1234 });
        for cut in [0, 3] {
            let (r, mut w) = std::io::pipe().unwrap();
            w.write_all(&promotion_message(9)[..cut]).unwrap();
            drop(w);
            assert_eq!(wait_on(r, 3).unwrap(), Standby::Dismissed, "{cut} bytes");
        }
    }
}
