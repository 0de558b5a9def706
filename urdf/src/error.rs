//! The one error type of the robot-model crate.

use std::path::PathBuf;

/// Why a robot model, a chain or a robot settings file could not be built.
///
/// Every variant names the file and the element involved, so a user can find what to fix.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// The URDF file could not be read at all (missing, not a regular file, too large).
    #[error(transparent)]
    Input(#[from] homearm_settings::InputFileError),
    /// The URDF is not well-formed XML or does not follow the URDF schema.
    #[error("{path}: not a valid URDF document: {message}")]
    Parse { path: PathBuf, message: String },
    /// A structural problem with the kinematic tree (unknown link, cycle, several roots, ...).
    #[error("{path}: {element}: {message}")]
    Structure {
        path: PathBuf,
        element: String,
        message: String,
    },
    /// A number in the URDF (axis, limit, origin, geometry size) is unusable.
    #[error("{path}: {element}: {message}")]
    Value {
        path: PathBuf,
        element: String,
        message: String,
    },
    /// A collision mesh is missing, unreadable, empty or degenerate.
    #[error("{path}: link '{link}': mesh '{mesh}': {message}")]
    Mesh {
        path: PathBuf,
        link: String,
        mesh: String,
        message: String,
    },
    /// A requested link, joint or group does not exist or does not form a chain.
    #[error("{message}")]
    Lookup { message: String },
    /// The robot settings file (groups, named configurations) is unusable.
    #[error("{path}: {field}: {message}")]
    Settings {
        path: PathBuf,
        field: String,
        message: String,
    },
}

impl ModelError {
    pub(crate) fn lookup(message: impl Into<String>) -> Self {
        Self::Lookup {
            message: message.into(),
        }
    }
}
