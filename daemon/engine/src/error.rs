//! The engine's error type. Every variant names what failed (file, part, field) so that the
//! CLI can print it as is and the daemon can map it to one precise status code.

use crate::export::ExportError;
use crate::import::NoGeometry;
use crate::kernel::KernelError;
use crate::source::SourceError;
use crate::store::StoreError;
use crate::tessellation::ParamsError;
use cadmesh_geometry::uv::UvOptionError;

/// Result with the engine's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Why a part has no mesh.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PartFailure {
    /// Refused before meshing: the triangle budget would be exceeded.
    OverBudget,
    /// Meshing overran the part's time budget.
    OverTime,
    /// The kernel failed (or the cache did).
    Kernel,
    /// Meshing needed more memory than allowed.
    OutOfMemory,
    /// The part's geometry is damaged (sizes or areas out of any believable range).
    BadGeometry,
}

/// What can go wrong in the engine.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// UV options out of range; the error names the option.
    #[error(transparent)]
    UvOptions(#[from] UvOptionError),
    /// A chart id that the part does not have.
    #[error("part {part} has no chart {chart} (it has {count})")]
    UnknownChart {
        /// The part's id.
        part: String,
        /// The chart asked for.
        chart: u32,
        /// How many charts it has.
        count: usize,
    },
    /// Charts that cannot become one chart; nothing was changed.
    #[error("charts {charts:?} of part {part} do not flatten as one chart without folding, or do not touch; nothing changed")]
    UnmergeableCharts {
        /// The part's id.
        part: String,
        /// The charts asked for.
        charts: Vec<u32>,
    },
    /// The input file cannot be read or is not STEP.
    #[error(transparent)]
    Source(#[from] SourceError),
    /// The kernel failed to read the file.
    #[error("cannot import {file}: {source}")]
    Import {
        /// The file.
        file: String,
        /// The kernel's failure.
        source: KernelError,
    },
    /// Reading the file overran its share of the import budget (a read that hangs, or a file
    /// far slower to read than its size suggests).
    #[error("reading {file} ({megabytes:.1} MB) took longer than its {:.0} s: a file gets 1/20 of the import budget ({:.0} s) plus 1/300 of it per MB; raise --import-time-budget for files this slow to read", budget.as_secs_f64(), cap.as_secs_f64())]
    ReadTooSlow {
        /// The file.
        file: String,
        /// Its size (decompressed), MB.
        megabytes: f64,
        /// The time it was given.
        budget: std::time::Duration,
        /// The import budget it was a share of.
        cap: std::time::Duration,
    },
    /// A multi-file assembly refers to files that are not beside it.
    #[error("{file} refers to {} that {} not beside it: {} (put them in its directory, upload them with it in one zip, or import the rest with --allow-missing-refs)", if names.len() == 1 { "a file" } else { "files" }, if names.len() == 1 { "is" } else { "are" }, names.join(", "))]
    MissingReferences {
        /// The main file.
        file: String,
        /// The names it gives the missing files.
        names: Vec<String>,
    },
    /// The file's assembly structure cannot be translated (found before OCCT reads it).
    #[error("cannot import {file}: {problem}")]
    Structure {
        /// The file.
        file: String,
        /// What is wrong.
        problem: crate::structure_scan::AssemblyCycle,
    },
    /// The file holds nothing to mesh.
    #[error(transparent)]
    NoGeometry(#[from] NoGeometry),
    /// Tessellation parameters out of range (not specific to one part).
    #[error(transparent)]
    Params(#[from] ParamsError),
    /// One part cannot be tessellated with the requested parameters, or the kernel failed on it.
    #[error("part '{name}' ({id}): {reason}")]
    Part {
        /// The part's id.
        id: String,
        /// The part's name.
        name: String,
        /// What kind of failure.
        kind: PartFailure,
        /// Why, in words.
        reason: String,
    },
    /// No part asked for produced a mesh.
    #[error("no part of {file} could be tessellated; first failure: {first}")]
    NothingMeshed {
        /// The file.
        file: String,
        /// The first part failure's kind.
        kind: PartFailure,
        /// The first part failure.
        first: String,
    },
    /// The cache failed.
    #[error(transparent)]
    Store(#[from] StoreError),
    /// A scene whose import is under way (read part by part): only its parts so far exist.
    #[error("scene {scene} is still being imported ({} of {} parts read): its parts can be listed and meshed, but exports and edits wait for the import to end", state.parts_read, state.parts_total)]
    StillImporting {
        /// The scene.
        scene: String,
        /// How far its import is.
        state: crate::store::ImportState,
    },
    /// A scene id that the cache does not hold.
    #[error("no scene with id {0} in the cache")]
    UnknownScene(String),
    /// The scene was deleted (by another client, or evicted) while this request worked on it.
    #[error("scene {0} was deleted while this request worked on it (by another client, or evicted to keep the cache under its limit)")]
    SceneDeleted(String),
    /// An export profile the scene does not have.
    #[error("scene {scene} has no export profile '{name}' (it has: {})", if known.is_empty() { "none".to_owned() } else { known.join(", ") })]
    UnknownProfile {
        /// The scene.
        scene: String,
        /// The name asked for.
        name: String,
        /// The names it has.
        known: Vec<String>,
    },
    /// A part id that the scene does not hold.
    #[error("scene {scene} has no part with id {part}")]
    UnknownPart {
        /// The scene.
        scene: String,
        /// The part id asked for.
        part: String,
    },
    /// A part with no faces has nothing to mesh.
    #[error("part '{name}' ({id}) has no faces to mesh")]
    EmptyPart {
        /// The part's id.
        id: String,
        /// The part's name.
        name: String,
    },
    /// The scene refers to a B-rep the cache lacks (the cache was damaged).
    #[error("the cache lacks the B-rep of part '{0}'; re-import the file")]
    MissingBrep(String),
    /// Writing the output failed.
    #[error(transparent)]
    Export(#[from] ExportError),
    /// An export option out of range (the message names it).
    #[error("{0}")]
    InvalidOption(String),
    /// The caller cancelled.
    #[error("cancelled")]
    Cancelled,
    /// A newer request for the same parts, from the same client, arrived while this one waited.
    #[error("superseded by a newer request for the same parts")]
    Superseded,
    /// Too many bulk requests wait already.
    #[error("the server is busy: {waiting} bulk requests are waiting (limit {limit}); retry in a few seconds")]
    Busy {
        /// Bulk requests admitted and not finished.
        waiting: usize,
        /// The limit.
        limit: usize,
    },
}

impl From<crate::schedule::Refusal> for Error {
    fn from(r: crate::schedule::Refusal) -> Error {
        use crate::schedule::Refusal;
        match r {
            Refusal::Superseded => Error::Superseded,
            Refusal::Cancelled => Error::Cancelled,
            Refusal::Busy { waiting, limit } => Error::Busy { waiting, limit },
        }
    }
}

/// What kind of failure an [`Error`] is: the one classification every edge maps from — the
/// daemon to a gRPC code, the CLI to an exit code — so the same failure looks the same embedded
/// and through the daemon (`cadmesh_proto::convert::kind_to_code` / `code_to_kind` round-trip).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ErrorKind {
    /// A request or option out of range, naming the field.
    BadArgument,
    /// A scene, part, chart or file that does not exist.
    NotFound,
    /// A path the caller may not read.
    Denied,
    /// An input that cannot be used as asked: not STEP, no geometry, a merge that would fold.
    BadInput,
    /// A budget (triangles, memory, size) would be exceeded, or the server's queue is full
    /// (retry later).
    Exhausted,
    /// A time budget ran out.
    TooSlow,
    /// The kernel, the mesher or a writer failed.
    Failed,
    /// The cache failed or is damaged.
    Cache,
    /// The caller cancelled, or went away.
    Cancelled,
    /// A newer request from the same client made this one moot.
    Superseded,
}

impl Error {
    /// The kind of this failure.
    pub fn kind(&self) -> ErrorKind {
        use crate::kernel::KernelError;
        use crate::source::SourceError;
        match self {
            Error::Source(SourceError::Io { source, .. })
                if source.kind() == std::io::ErrorKind::NotFound =>
            {
                ErrorKind::NotFound
            }
            Error::Source(SourceError::Io { source, .. })
                if source.kind() == std::io::ErrorKind::PermissionDenied =>
            {
                ErrorKind::Denied
            }
            Error::Source(SourceError::Reference { .. }) => ErrorKind::Denied,
            Error::MissingReferences { .. } => ErrorKind::NotFound,
            Error::Source(_)
            | Error::NoGeometry(_)
            | Error::UnmergeableCharts { .. }
            | Error::EmptyPart { .. } => ErrorKind::BadInput,
            Error::ReadTooSlow { .. } => ErrorKind::TooSlow,
            Error::StillImporting { .. } => ErrorKind::BadInput,
            Error::Structure { .. } => ErrorKind::BadInput,
            Error::Import { source, .. } => match source {
                KernelError::Failed(_) => ErrorKind::BadInput,
                KernelError::Crashed(_) => ErrorKind::Failed,
                KernelError::Cancelled => ErrorKind::Cancelled,
                KernelError::TimedOut => ErrorKind::TooSlow,
                KernelError::OutOfMemory { .. } => ErrorKind::Exhausted,
            },
            Error::Params(_) | Error::UvOptions(_) | Error::InvalidOption(_) => {
                ErrorKind::BadArgument
            }
            Error::UnknownChart { .. }
            | Error::UnknownScene(_)
            | Error::SceneDeleted(_)
            | Error::UnknownPart { .. }
            | Error::UnknownProfile { .. } => ErrorKind::NotFound,
            Error::Part { kind, .. } | Error::NothingMeshed { kind, .. } => match kind {
                PartFailure::OverBudget | PartFailure::OutOfMemory => ErrorKind::Exhausted,
                PartFailure::OverTime => ErrorKind::TooSlow,
                PartFailure::Kernel => ErrorKind::Failed,
                PartFailure::BadGeometry => ErrorKind::BadInput,
            },
            Error::Store(e) if e.is_disk_full() => ErrorKind::Exhausted,
            Error::Store(_) | Error::MissingBrep(_) => ErrorKind::Cache,
            Error::Export(crate::export::ExportError::TooLarge(_)) => ErrorKind::Exhausted,
            Error::Export(_) => ErrorKind::Failed,
            Error::Cancelled => ErrorKind::Cancelled,
            Error::Superseded => ErrorKind::Superseded,
            Error::Busy { .. } => ErrorKind::Exhausted,
        }
    }
}

impl From<crate::select::UnknownPart> for Error {
    fn from(e: crate::select::UnknownPart) -> Error {
        Error::UnknownPart {
            scene: e.scene,
            part: e.part,
        }
    }
}
