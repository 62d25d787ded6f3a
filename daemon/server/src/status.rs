//! Every status the daemon sends is made here, and logged here once, in the span of its
//! request: engine errors by their kind (`cadmesh_proto::convert::kind_to_code`, the same
//! mapping the CLI reads back), and the handful of refusals that happen before the engine is
//! asked (a bad field, a path outside the allowed directories, an upload too large).

use cadmesh_engine::Error;
use cadmesh_proto::convert::{kind_to_code, BadField};
use tonic::{Code, Status};

fn logged(code: Code, message: String) -> Status {
    tracing::warn!(?code, "{message}");
    Status::new(code, message)
}

/// The status for an engine error: the code says what kind of failure it is, the message (the
/// engine's, which names the file, part or field) says which.
pub fn status(e: Error) -> Status {
    let busy = matches!(e, Error::Busy { .. });
    let mut status = logged(kind_to_code(e.kind()), e.to_string());
    if busy {
        // How long a client should wait before trying again (gRPC has no standard field for
        // it outside its retry policy; the message says it in words too).
        status.metadata_mut().insert(
            "retry-after-seconds",
            tonic::metadata::MetadataValue::from_static("5"),
        );
    }
    status
}

/// A request field out of range or missing.
pub fn bad_field(e: BadField) -> Status {
    logged(Code::InvalidArgument, e.0)
}

/// A request that is malformed in a way the message explains (naming the field).
pub fn invalid(message: impl Into<String>) -> Status {
    logged(Code::InvalidArgument, message.into())
}

/// A scene, part or file that does not exist.
pub fn not_found(message: impl Into<String>) -> Status {
    logged(Code::NotFound, message.into())
}

/// A path the daemon may not read.
pub fn denied(message: impl Into<String>) -> Status {
    logged(Code::PermissionDenied, message.into())
}

/// A request that does not fit the state it is made in (the message says what would).
pub fn failed(message: impl Into<String>) -> Status {
    logged(Code::FailedPrecondition, message.into())
}

/// Data that arrived damaged (an upload whose hash does not match).
pub fn data_loss(message: impl Into<String>) -> Status {
    logged(Code::DataLoss, message.into())
}

/// A service the daemon depends on (the NATS server) cannot be reached; try again.
pub fn unavailable(message: impl Into<String>) -> Status {
    logged(Code::Unavailable, message.into())
}

/// A request over one of the daemon's limits.
pub fn too_large(message: impl Into<String>) -> Status {
    logged(Code::ResourceExhausted, message.into())
}

/// Work that broke inside the daemon (a panic on a blocking thread): the request fails, the
/// daemon does not.
pub fn broken(message: impl Into<String>) -> Status {
    logged(Code::Internal, message.into())
}
