//! A file written with disk space kept in reserve ahead of what is written, so that a
//! recording that runs out of space (a full filesystem, ENOSPC, or the file-size limit, EFBIG)
//! can still be finished as a valid MCAP: the space for the chunk being written and the summary
//! is allocated before it is needed. When the reserve can no longer be extended the file says
//! so ([`Reserve::full`]); the recorder then stops taking messages and finishes into the reserve.

use std::cell::RefCell;
use std::fs::File;
use std::io::{Seek, SeekFrom, Write};
use std::os::fd::AsRawFd;
use std::rc::Rc;

/// Space kept allocated beyond what is written: more than a chunk (the MCAP writer's chunks are
/// at most [`CHUNK_BYTES`] before compression) and a summary (chunk indexes, statistics, a few
/// hundred kB for the longest recording).
pub const RESERVE_BYTES: u64 = 8 << 20;
/// The MCAP chunk size the recorder writes with.
pub const CHUNK_BYTES: u64 = 1 << 20;
/// The smallest reserve a file starts with (an empty recording's header and summary fit).
const MIN_RESERVE_BYTES: u64 = 64 << 10;

/// Allocates `len` bytes of `file` from `offset` (the file grows to cover them).
pub type Allocate = fn(&File, u64, u64) -> std::io::Result<()>;

/// `posix_fallocate`: the blocks exist afterwards, so writes within them cannot run out of
/// space (glibc writes zeros where the filesystem cannot allocate).
pub fn fallocate(file: &File, offset: u64, len: u64) -> std::io::Result<()> {
    // SAFETY: a valid open file descriptor; the call reads no memory of ours.
    let r = unsafe { libc::posix_fallocate(file.as_raw_fd(), offset as libc::off_t, len as libc::off_t) };
    match r {
        0 => Ok(()),
        e => Err(std::io::Error::from_raw_os_error(e)),
    }
}

/// What the file and its writer share.
#[derive(Debug, Default)]
pub struct Reserve {
    /// Why the reserve could not be extended (the recording must end), once it could not.
    pub full: Option<std::io::Error>,
    /// The furthest byte written: the file's length once finished.
    pub end: u64,
}

/// The file: [`Write`] and [`Seek`] as the MCAP writer needs, allocating ahead.
pub struct ReservedFile {
    file: File,
    pos: u64,
    allocated: u64,
    allocate: Allocate,
    shared: Rc<RefCell<Reserve>>,
}

impl ReservedFile {
    /// Takes `file` (empty), allocating the reserve (halved down to a small one when the space
    /// is short). `Err` when not even that fits.
    pub fn new(file: File, allocate: Allocate) -> std::io::Result<(Self, Rc<RefCell<Reserve>>)> {
        let shared = Rc::new(RefCell::new(Reserve::default()));
        let mut want = RESERVE_BYTES;
        loop {
            match allocate(&file, 0, want) {
                Ok(()) => break,
                Err(e) if want <= MIN_RESERVE_BYTES => return Err(e),
                Err(e) => {
                    shared.borrow_mut().full.get_or_insert(e);
                    want /= 2;
                }
            }
        }
        let f = Self {
            file,
            pos: 0,
            allocated: want,
            allocate,
            shared: shared.clone(),
        };
        Ok((f, shared))
    }

    /// Keeps [`RESERVE_BYTES`] allocated beyond `need`; once that fails, says the file is full
    /// (what is allocated stays usable).
    fn keep_reserve(&mut self, need: u64) {
        let mut shared = self.shared.borrow_mut();
        if shared.full.is_some() || need + RESERVE_BYTES <= self.allocated {
            return;
        }
        // Ahead by two reserves, else by just one.
        for to in [need + 2 * RESERVE_BYTES, need + RESERVE_BYTES] {
            match (self.allocate)(&self.file, self.allocated, to - self.allocated) {
                Ok(()) => {
                    self.allocated = to;
                    shared.full = None;
                    return;
                }
                Err(e) => shared.full = Some(e),
            }
        }
    }
}

impl Write for ReservedFile {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let need = self.pos + buf.len() as u64;
        self.keep_reserve(need);
        if need > self.allocated {
            return Err(std::io::Error::new(
                std::io::ErrorKind::StorageFull,
                "the recording's reserve is used up",
            ));
        }
        let n = self.file.write(buf)?;
        self.pos += n as u64;
        let mut shared = self.shared.borrow_mut();
        shared.end = shared.end.max(self.pos);
        Ok(n)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.file.flush()
    }
}

impl Seek for ReservedFile {
    /// The end is the end of what was written, not of the allocation.
    fn seek(&mut self, to: SeekFrom) -> std::io::Result<u64> {
        let to = match to {
            SeekFrom::End(off) => {
                let end = self.shared.borrow().end as i64;
                SeekFrom::Start(end.checked_add(off).filter(|&p| p >= 0).ok_or_else(|| {
                    std::io::Error::new(std::io::ErrorKind::InvalidInput, "seek before the file's start")
                })? as u64)
            }
            other => other,
        };
        self.pos = self.file.seek(to)?;
        Ok(self.pos)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Allocation fails past 20 MiB, as on a filesystem with that much free.
    fn limited(file: &File, offset: u64, len: u64) -> std::io::Result<()> {
        if offset + len > 20 << 20 {
            return Err(std::io::Error::from_raw_os_error(libc::ENOSPC));
        }
        fallocate(file, offset, len)
    }

    fn scratch(name: &str) -> (std::path::PathBuf, File) {
        let p = std::env::temp_dir().join(format!("homearm-reserved-{}-{name}", std::process::id()));
        let f = std::fs::OpenOptions::new()
            .create(true)
            .truncate(true)
            .read(true)
            .write(true)
            .open(&p)
            .unwrap();
        (p, f)
    }

    #[test]
    fn a_full_disk_is_said_while_the_reserve_still_takes_the_rest() {
        let (path, file) = scratch("full");
        let (mut f, shared) = ReservedFile::new(file, limited).unwrap();
        let block = vec![7u8; 1 << 20];
        let mut written = 0u64;
        while shared.borrow().full.is_none() {
            f.write_all(&block).unwrap();
            written += block.len() as u64;
        }
        assert!(written <= 20 << 20, "{written}");
        let e = shared.borrow().full.as_ref().unwrap().raw_os_error();
        assert_eq!(e, Some(libc::ENOSPC));
        // What the recorder writes after (its last chunk and the summary) fits the reserve:
        // kept ahead of the write before, it holds the reserve less that write.
        let left = RESERVE_BYTES / block.len() as u64 - 1;
        for _ in 0..left {
            f.write_all(&block).unwrap();
        }
        assert!(f.write_all(&block).is_err(), "nothing beyond what is allocated");
        assert_eq!(shared.borrow().end, written + left * block.len() as u64);
        assert_eq!(shared.borrow().end, 20 << 20);
        // The end is what was written, not the allocation.
        assert_eq!(f.seek(SeekFrom::End(0)).unwrap(), 20 << 20);
        std::fs::remove_file(path).unwrap();
    }

    #[test]
    fn short_space_gives_a_smaller_reserve_or_no_file() {
        fn tiny(file: &File, offset: u64, len: u64) -> std::io::Result<()> {
            if offset + len > 100 << 10 {
                return Err(std::io::Error::from_raw_os_error(libc::EFBIG));
            }
            fallocate(file, offset, len)
        }
        fn none(_: &File, _: u64, _: u64) -> std::io::Result<()> {
            Err(std::io::Error::from_raw_os_error(libc::ENOSPC))
        }
        let (path, file) = scratch("short");
        let (_, shared) = ReservedFile::new(file, tiny).unwrap();
        assert_eq!(
            shared.borrow().full.as_ref().unwrap().raw_os_error(),
            Some(libc::EFBIG)
        );
        let (_, file) = scratch("short");
        assert!(ReservedFile::new(file, none).is_err());
        std::fs::remove_file(path).unwrap();
    }
}
