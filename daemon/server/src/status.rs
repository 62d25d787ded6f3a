//! The one mapping from engine errors to gRPC status codes.

use cadmesh_engine::error::PartFailure;
use cadmesh_engine::kernel::KernelError;
use cadmesh_engine::source::SourceError;
use cadmesh_engine::Error;
use tonic::{Code, Status};

/// The status for an engine error: the code says what kind of failure it is, the message (the
/// engine's, which names the file, part or field) says which. Logged once here, in the span
/// of the request.
pub fn status(e: Error) -> Status {
    let code = match &e {
        Error::Source(SourceError::Io { source, .. })
            if source.kind() == std::io::ErrorKind::NotFound =>
        {
            Code::NotFound
        }
        Error::Source(SourceError::Io { .. }) => Code::Unavailable,
        Error::Source(SourceError::NotStep { .. } | SourceError::Gzip { .. }) => {
            Code::FailedPrecondition
        }
        Error::NoGeometry(_) => Code::FailedPrecondition,
        Error::Import { source, .. } => kernel_code(source),
        Error::Params(_) | Error::UvOptions(_) => Code::InvalidArgument,
        Error::UnknownChart { .. } => Code::NotFound,
        Error::UnmergeableCharts { .. } => Code::FailedPrecondition,
        Error::Part { kind, .. } | Error::NothingMeshed { kind, .. } => match kind {
            PartFailure::OverBudget | PartFailure::OutOfMemory => Code::ResourceExhausted,
            PartFailure::OverTime => Code::DeadlineExceeded,
            PartFailure::Kernel => Code::Internal,
        },
        Error::Store(_) | Error::MissingBrep(_) => Code::Internal,
        Error::UnknownScene(_) | Error::UnknownPart { .. } => Code::NotFound,
        Error::Export(_) => Code::Internal,
        Error::Cancelled => Code::Cancelled,
    };
    tracing::warn!(?code, "{e}");
    Status::new(code, e.to_string())
}

fn kernel_code(e: &KernelError) -> Code {
    match e {
        KernelError::Failed(_) => Code::FailedPrecondition,
        KernelError::Cancelled => Code::Cancelled,
        KernelError::TimedOut => Code::DeadlineExceeded,
        KernelError::OutOfMemory { .. } => Code::ResourceExhausted,
    }
}
