//! The runtime's error type.

/// What went wrong setting up or using iceoryx2.
#[derive(Debug, thiserror::Error)]
pub enum RuntimeError {
    /// The IPC configuration (prefix, root path) is unusable.
    #[error("ipc config: {field}: {message}")]
    Config { field: String, message: String },
    /// The iceoryx2 node could not be created.
    #[error("cannot create the iceoryx2 node: {0}")]
    Node(String),
    /// A service could not be opened or created (e.g. its payload type differs from ours).
    #[error("service '{service}': {message}")]
    Service { service: String, message: String },
    /// A port (publisher, subscriber, notifier, listener) could not be created.
    #[error("service '{service}': cannot create a {port}: {message}")]
    Port {
        service: String,
        port: &'static str,
        message: String,
    },
    /// Sending or receiving failed.
    #[error("service '{service}': {message}")]
    Transfer { service: String, message: String },
    /// The WaitSet could not be created or run.
    #[error("waitset: {0}")]
    WaitSet(String),
}
