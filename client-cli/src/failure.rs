//! Failures of a command, each with its exit code.

use cadmesh_engine::store::StoreError;
use cadmesh_engine::Error;

/// Input unusable: missing, not STEP, no geometry.
pub const EXIT_INPUT: i32 = 3;
/// Output unwritable.
pub const EXIT_OUTPUT: i32 = 4;
/// Conversion failed (kernel, meshing, export).
pub const EXIT_CONVERT: i32 = 5;
/// Cache failure.
pub const EXIT_CACHE: i32 = 6;
/// Interrupted (Ctrl-C).
pub const EXIT_INTERRUPTED: i32 = 130;
/// Bad arguments (clap uses the same).
pub const EXIT_USAGE: i32 = 2;

/// A failed command: the message to print and the process's exit code.
#[derive(Debug)]
pub struct Failure {
    pub code: i32,
    pub message: String,
}

impl Failure {
    pub fn new(code: i32, message: impl Into<String>) -> Failure {
        Failure {
            code,
            message: message.into(),
        }
    }
}

impl From<Error> for Failure {
    fn from(e: Error) -> Failure {
        let code = match &e {
            Error::Source(_) | Error::NoGeometry(_) | Error::Import { .. } => EXIT_INPUT,
            Error::Params(_)
            | Error::UvOptions(_)
            | Error::UnknownChart { .. }
            | Error::UnmergeableCharts { .. } => EXIT_USAGE,
            Error::Part { .. } | Error::NothingMeshed { .. } | Error::MissingBrep(_) => {
                EXIT_CONVERT
            }
            Error::Export(_) => EXIT_OUTPUT,
            Error::Store(_) | Error::UnknownScene(_) | Error::UnknownPart { .. } => EXIT_CACHE,
            Error::Cancelled => EXIT_INTERRUPTED,
        };
        Failure::new(code, e.to_string())
    }
}

impl From<StoreError> for Failure {
    fn from(e: StoreError) -> Failure {
        Failure::new(EXIT_CACHE, e.to_string())
    }
}

impl From<crate::args::BadArgument> for Failure {
    fn from(e: crate::args::BadArgument) -> Failure {
        Failure::new(EXIT_USAGE, e.0)
    }
}
