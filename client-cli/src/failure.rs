//! Failures of a command, each with its exit code: the one place where kinds of failure become
//! exit codes, for errors of the embedded engine and statuses of a daemon alike (a status code
//! maps back to the engine's kind of failure first, `cadmesh_proto::convert::code_to_kind`), so
//! the same failure exits the same way with or without `--server`.

use cadmesh_engine::error::ErrorKind;
use cadmesh_engine::store::StoreError;
use cadmesh_engine::Error;

/// Bad arguments (clap uses the same).
pub const EXIT_USAGE: i32 = 2;
/// Input unusable: missing, not STEP, no geometry, a part or chart that does not exist.
pub const EXIT_INPUT: i32 = 3;
/// Output unwritable.
pub const EXIT_OUTPUT: i32 = 4;
/// Conversion failed (kernel, meshing, export, a budget).
pub const EXIT_CONVERT: i32 = 5;
/// Cache failure.
pub const EXIT_CACHE: i32 = 6;
/// Daemon unreachable or refusing us.
pub const EXIT_SERVER: i32 = 7;
/// Interrupted (Ctrl-C).
pub const EXIT_INTERRUPTED: i32 = 130;

/// A failed command: the message to print and the process's exit code.
#[derive(Debug)]
pub struct Failure {
    pub code: i32,
    pub message: String,
    /// A daemon that refused the call as busy says when to try again.
    pub retry_after: Option<std::time::Duration>,
}

impl Failure {
    pub fn new(code: i32, message: impl Into<String>) -> Failure {
        Failure {
            code,
            message: message.into(),
            retry_after: None,
        }
    }
}

/// The exit code of a kind of failure.
pub fn exit_code(kind: ErrorKind) -> i32 {
    match kind {
        ErrorKind::BadArgument => EXIT_USAGE,
        ErrorKind::NotFound | ErrorKind::Denied | ErrorKind::BadInput => EXIT_INPUT,
        ErrorKind::Exhausted | ErrorKind::TooSlow | ErrorKind::Failed | ErrorKind::Superseded => {
            EXIT_CONVERT
        }
        ErrorKind::Cache => EXIT_CACHE,
        ErrorKind::Cancelled => EXIT_INTERRUPTED,
    }
}

impl From<Error> for Failure {
    fn from(e: Error) -> Failure {
        Failure::new(exit_code(e.kind()), e.to_string())
    }
}

impl From<StoreError> for Failure {
    fn from(e: StoreError) -> Failure {
        // Through the engine's kinds, so that a full disk exits as it does with --server.
        Failure::from(Error::from(e))
    }
}

impl From<crate::args::BadArgument> for Failure {
    fn from(e: crate::args::BadArgument) -> Failure {
        Failure::new(EXIT_USAGE, e.0)
    }
}

/// A gRPC status as a CLI failure: the daemon's message, the exit code of its kind.
pub fn status_failure(s: tonic::Status) -> Failure {
    // Transport failures arrive as statuses too, and only they carry a source error (a status
    // the daemon sent has none): they are the connection's fault, not the file's.
    if std::error::Error::source(&s).is_some() {
        return Failure::new(
            EXIT_SERVER,
            format!(
                "the connection to cadmeshd failed: {} (an http:// URL for a daemon that serves TLS? use https://)",
                s.message()
            ),
        );
    }
    let code = match cadmesh_proto::convert::code_to_kind(s.code()) {
        Some(kind) => exit_code(kind),
        None => match s.code() {
            tonic::Code::Unavailable | tonic::Code::Unauthenticated => EXIT_SERVER,
            _ => EXIT_CONVERT,
        },
    };
    let mut failure = Failure::new(code, format!("{} ({:?})", s.message(), s.code()));
    failure.retry_after = s
        .metadata()
        .get("retry-after-seconds")
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.parse::<u64>().ok())
        .map(std::time::Duration::from_secs);
    failure
}
