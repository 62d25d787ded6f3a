//! Kinds of failure as gRPC codes and back: one code per [`ErrorKind`], so a client that reads
//! a status knows the same kind the engine would have told it embedded (the CLI turns kinds
//! into exit codes; `tests` round-trip every kind).

use cadmesh_engine::error::ErrorKind;
use tonic::Code;

/// The code for a kind of failure.
pub fn kind_to_code(kind: ErrorKind) -> Code {
    match kind {
        ErrorKind::BadArgument => Code::InvalidArgument,
        ErrorKind::NotFound => Code::NotFound,
        ErrorKind::Denied => Code::PermissionDenied,
        ErrorKind::BadInput => Code::FailedPrecondition,
        ErrorKind::Exhausted => Code::ResourceExhausted,
        ErrorKind::TooSlow => Code::DeadlineExceeded,
        ErrorKind::Failed => Code::Internal,
        ErrorKind::Cache => Code::DataLoss,
        ErrorKind::Cancelled => Code::Cancelled,
        ErrorKind::Superseded => Code::Aborted,
    }
}

/// The kind of failure a code stands for; `None` for codes the engine never produces (the
/// transport's own: UNAVAILABLE, UNAUTHENTICATED, UNIMPLEMENTED, ...).
pub fn code_to_kind(code: Code) -> Option<ErrorKind> {
    Some(match code {
        Code::InvalidArgument => ErrorKind::BadArgument,
        Code::NotFound => ErrorKind::NotFound,
        Code::PermissionDenied => ErrorKind::Denied,
        Code::FailedPrecondition => ErrorKind::BadInput,
        Code::ResourceExhausted => ErrorKind::Exhausted,
        Code::DeadlineExceeded => ErrorKind::TooSlow,
        Code::Internal => ErrorKind::Failed,
        Code::DataLoss => ErrorKind::Cache,
        Code::Cancelled => ErrorKind::Cancelled,
        Code::Aborted => ErrorKind::Superseded,
        _ => return None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_kind_survives_the_wire() {
        use ErrorKind::*;
        let all = [
            BadArgument,
            NotFound,
            Denied,
            BadInput,
            Exhausted,
            TooSlow,
            Failed,
            Cache,
            Cancelled,
            Superseded,
        ];
        for kind in all {
            assert_eq!(code_to_kind(kind_to_code(kind)), Some(kind));
        }
        assert_eq!(code_to_kind(Code::Unavailable), None);
    }
}
