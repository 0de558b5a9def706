//! Reading a file that comes from outside (settings, scene, URDF, mesh, recording, problem): only
//! regular files, and none larger than its kind's limit, so that `/dev/urandom`, a FIFO or a
//! runaway file is refused with one line naming the file and the limit instead of being read
//! until the kernel kills the reader.

use std::io::Read;
use std::path::{Path, PathBuf};

const MIB: u64 = 1 << 20;

/// The kinds of input file, each with its size limit.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InputKind {
    /// A TOML settings or system file.
    Settings,
    /// A scene file.
    Scene,
    /// A problem file (JSON).
    Problem,
    /// A URDF or SRDF file.
    Urdf,
    /// A collision or visual mesh (OBJ, STL).
    Mesh,
    /// An MCAP recording.
    Recording,
}

impl InputKind {
    /// The largest file of this kind that is read, in bytes.
    pub const fn limit(self) -> u64 {
        match self {
            Self::Settings | Self::Scene => 4 * MIB,
            Self::Problem => 64 * MIB,
            Self::Urdf => 32 * MIB,
            Self::Mesh => 256 * MIB,
            Self::Recording => 8192 * MIB,
        }
    }

    /// What errors call a file of this kind.
    pub const fn name(self) -> &'static str {
        match self {
            Self::Settings => "settings",
            Self::Scene => "scene",
            Self::Problem => "problem",
            Self::Urdf => "URDF",
            Self::Mesh => "mesh",
            Self::Recording => "recording",
        }
    }
}

/// An input file that cannot be read: the file, and what is wrong with it.
#[derive(Debug, thiserror::Error)]
#[error("{}: {problem}", path.display())]
pub struct InputFileError {
    pub path: PathBuf,
    pub problem: InputProblem,
}

/// What is wrong with an input file, saying what is accepted.
#[derive(Debug, thiserror::Error)]
pub enum InputProblem {
    #[error("not a regular file ({what}); a {} file must be a regular file", kind.name())]
    NotRegular { kind: InputKind, what: &'static str },
    #[error("{size} bytes is larger than the {} MiB accepted for a {} file", kind.limit() / MIB, kind.name())]
    TooLarge { kind: InputKind, size: u64 },
    #[error("cannot read: {0}")]
    Io(std::io::Error),
    #[error("not UTF-8 text: {0}")]
    NotText(std::string::FromUtf8Error),
}

impl InputFileError {
    /// The message without the leading file name (for errors that name the file themselves).
    pub fn reason(&self) -> String {
        self.problem.to_string()
    }
}

/// What a file that is not regular is.
fn file_type_name(t: std::fs::FileType) -> &'static str {
    use std::os::unix::fs::FileTypeExt;
    if t.is_dir() {
        "a directory"
    } else if t.is_char_device() {
        "a character device"
    } else if t.is_block_device() {
        "a block device"
    } else if t.is_fifo() {
        "a FIFO"
    } else if t.is_socket() {
        "a socket"
    } else {
        "not a file"
    }
}

/// The bytes of the regular file at `path` (symlinks followed), at most `kind`'s limit.
/// A file that grows past the limit while it is read is refused as well.
pub fn read_bytes(path: &Path, kind: InputKind) -> Result<Vec<u8>, InputFileError> {
    let fail = |problem| InputFileError {
        path: path.to_path_buf(),
        problem,
    };
    // Checked before opening: opening a FIFO for reading blocks until a writer comes.
    let meta = std::fs::metadata(path).map_err(|e| fail(InputProblem::Io(e)))?;
    if !meta.file_type().is_file() {
        let what = file_type_name(meta.file_type());
        return Err(fail(InputProblem::NotRegular { kind, what }));
    }
    let too_large = |size| fail(InputProblem::TooLarge { kind, size });
    if meta.len() > kind.limit() {
        return Err(too_large(meta.len()));
    }
    let file = std::fs::File::open(path).map_err(|e| fail(InputProblem::Io(e)))?;
    let mut bytes = Vec::with_capacity(meta.len() as usize);
    file.take(kind.limit() + 1)
        .read_to_end(&mut bytes)
        .map_err(|e| fail(InputProblem::Io(e)))?;
    if bytes.len() as u64 > kind.limit() {
        return Err(too_large(bytes.len() as u64));
    }
    Ok(bytes)
}

/// The text of the regular file at `path`, at most `kind`'s limit; not UTF-8 is an error.
pub fn read_text(path: &Path, kind: InputKind) -> Result<String, InputFileError> {
    String::from_utf8(read_bytes(path, kind)?).map_err(|e| InputFileError {
        path: path.to_path_buf(),
        problem: InputProblem::NotText(e),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("homearm-input-{}-{name}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    #[test]
    fn devices_directories_and_fifos_are_refused_before_reading() {
        let e = read_text(Path::new("/dev/urandom"), InputKind::Scene).unwrap_err();
        assert_eq!(
            e.to_string(),
            "/dev/urandom: not a regular file (a character device); a scene file must be a regular file"
        );
        let dir = scratch("dir");
        let e = read_text(&dir, InputKind::Settings).unwrap_err();
        assert!(e.to_string().contains("(a directory)"), "{e}");
        let fifo = dir.join("fifo");
        let made = std::process::Command::new("mkfifo").arg(&fifo).status().unwrap();
        assert!(made.success());
        // Would block forever if it were opened.
        let e = read_bytes(&fifo, InputKind::Recording).unwrap_err();
        assert!(e.to_string().contains("(a FIFO)"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn files_over_the_limit_are_refused_and_files_at_it_read() {
        let dir = scratch("size");
        let big = dir.join("big.toml");
        let f = std::fs::File::create(&big).unwrap();
        f.set_len(InputKind::Settings.limit() + 1).unwrap();
        let e = read_text(&big, InputKind::Settings).unwrap_err();
        assert_eq!(
            e.to_string(),
            format!(
                "{}: 4194305 bytes is larger than the 4 MiB accepted for a settings file",
                big.display()
            )
        );
        assert_eq!(
            e.reason(),
            "4194305 bytes is larger than the 4 MiB accepted for a settings file"
        );
        f.set_len(InputKind::Settings.limit()).unwrap();
        assert_eq!(
            read_bytes(&big, InputKind::Settings).unwrap().len() as u64,
            4 * MIB
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn missing_files_and_bad_text_name_the_file() {
        let e = read_text(Path::new("/nonexistent/x.toml"), InputKind::Settings).unwrap_err();
        assert!(
            e.to_string().starts_with("/nonexistent/x.toml: cannot read: "),
            "{e}"
        );
        let dir = scratch("utf8");
        let bin = dir.join("bin.urdf");
        std::fs::write(&bin, [0xff, 0xfe, 0x00]).unwrap();
        let e = read_text(&bin, InputKind::Urdf).unwrap_err();
        assert!(e.to_string().contains("not UTF-8 text"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
