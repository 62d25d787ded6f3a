//! OCCT in supervised worker processes.
//!
//! OCCT can crash, hang or exhaust memory on hostile input, and a C++ crash cannot be caught.
//! So OCCT work can run in worker processes (the `cadmesh` binary started as `cadmesh worker`),
//! each serving one request at a time over its stdin/stdout: length-prefixed protobuf frames
//! ([`protocol`]). [`WorkerPool`] implements the engine's [`Kernel`] on top: a request whose
//! worker dies, overruns its time budget or is cancelled fails with a precise message, the
//! worker is replaced, and every other request goes on. [`serve`] is the worker's side.
//!
//! **Boundary**: no OCCT here and no `unsafe`: the worker side takes any [`Kernel`] (the CLI
//! hands it the OCCT bridge); the pool watches each worker's resident memory in `/proc`.
//!
//! [`Kernel`]: cadmesh_engine::kernel::Kernel
#![deny(missing_docs)]

mod convert;
mod pool;
pub mod protocol;
mod worker;

pub use pool::{WorkerCommand, WorkerPool};

/// How much B-rep (by encoded size) a worker keeps decoded between requests, so that tuning a
/// part again and again decodes it once. A few large parts or many small ones.
pub const SHAPE_CACHE_BYTES: usize = 64 << 20;
pub use worker::serve;
