//! The OCCT bridge: the only crate of cadmesh with C++ and `unsafe`.
//!
//! OpenCascade 7.8.1 is built once per target directory by `occt-sys` (static libraries, see
//! `build.rs`), and the project's own C++ in `cpp/` talks to it: XCAF STEP import flattened to
//! plain structs in one call (`step_import.cpp`), B-reps to and from memory with BinTools
//! (`brep.cpp`), tessellation with per-face arrays and edge polylines (`tessellate.cpp`), and a
//! writer of generated test assemblies (`fixtures.cpp`). [`OcctKernel`] implements the engine's
//! [`Kernel`] trait on top.
//!
//! **Boundary**: OCCT exceptions never cross into Rust as unwinding; every entry point catches
//! `Standard_Failure` and returns an error with OCCT's message. What OCCT can still do — crash
//! or hang on hostile input — is why the daemon runs this crate in worker processes.
//!
//! ```no_run
//! use cadmesh_engine::{kernel::Kernel, progress::Progress};
//! let kernel = cadmesh_occt::OcctKernel::default();
//! let data = std::fs::read("fixtures/plate_with_holes.step").unwrap();
//! let doc = kernel.read_step(&data, "plate_with_holes.step", &[], &Progress::silent()).unwrap();
//! assert_eq!(doc.prototypes.len(), 1);
//! ```
#![deny(missing_docs)]

mod bridge;
mod convert;
mod fill;
pub mod fixtures;
mod progress;
mod references;
mod shapes;

use cadmesh_engine::kernel::{
    ImportedDocument, Kernel, KernelError, KernelMeshParams, RawPartMesh, Reference,
};
use cadmesh_engine::progress::{Progress, StopReason};
pub use progress::ProgressSink;
use shapes::ShapeCache;
use std::sync::Arc;

/// The stack a STEP read runs on: room for assemblies some 100,000 levels deep (virtual
/// memory; pages are only committed as deep recursion touches them).
const READ_STACK: usize = 1 << 30;

/// The in-process OCCT kernel.
#[derive(Clone, Default)]
pub struct OcctKernel {
    shapes: Option<Arc<ShapeCache>>,
}

impl OcctKernel {
    /// A kernel that keeps recently meshed shapes decoded, up to `max_bytes` of their
    /// encoding, so that re-tessellating them skips decoding (for long-lived workers).
    pub fn with_shape_cache(max_bytes: usize) -> OcctKernel {
        OcctKernel {
            shapes: Some(Arc::new(ShapeCache::new(max_bytes))),
        }
    }
}

impl std::fmt::Debug for OcctKernel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OcctKernel")
            .field("shape_cache", &self.shapes.is_some())
            .finish()
    }
}

/// OCCT's version string, e.g. "7.8.1".
pub fn occt_version() -> String {
    bridge::ffi::occt_version()
}

/// The bridge's error as a kernel error: OCCT's (or the bridge's) message.
fn kernel_error(e: cxx::Exception) -> KernelError {
    KernelError::Failed(e.what().to_owned())
}

/// A result the bridge flagged as stopped: the progress said stop, and knows whether that was
/// the caller or the time budget.
fn stopped(progress: &Progress) -> KernelError {
    match progress.stop_reason() {
        Some(StopReason::TimedOut) => KernelError::TimedOut,
        _ => KernelError::Cancelled,
    }
}

impl Kernel for OcctKernel {
    fn read_step(
        &self,
        data: &[u8],
        file_name: &str,
        references: &[Reference],
        progress: &Progress,
    ) -> Result<ImportedDocument, KernelError> {
        // OCCT opens a multi-file assembly's parts itself, by name, beside the name the main
        // file is read under: a private directory holding exactly the files read for it (and
        // nothing for a single file), so it never opens a file of the daemon's own directory.
        let staged = references::Staged::new(references).map_err(|e| {
            KernelError::Failed(format!(
                "cannot stage the files {file_name} refers to in a temporary directory: {e}"
            ))
        })?;
        let directory = staged.path().to_string_lossy().into_owned();
        // OCCT's STEP translator recurses once per assembly level (two frames of
        // STEPControl_ActorRead::TransferEntity each): a 10,000-level assembly overflowed the
        // main thread's 8 MiB. The read gets a stack of its own, only as much of it resident
        // as the file's depth touches.
        let read = || {
            let sink = ProgressSink::new(progress);
            bridge::ffi::read_step(data, file_name, &directory, &sink)
        };
        let doc = std::thread::scope(|scope| {
            std::thread::Builder::new()
                .name("step-read".into())
                .stack_size(READ_STACK)
                .spawn_scoped(scope, read)
                .map(|reader| reader.join())
        });
        let doc = match doc {
            Ok(Ok(doc)) => doc.map_err(kernel_error)?,
            Ok(Err(panic)) => std::panic::resume_unwind(panic),
            Err(e) => {
                return Err(KernelError::Failed(format!(
                    "cannot start a thread to read {file_name}: {e}"
                )))
            }
        };
        if doc.stopped {
            return Err(stopped(progress));
        }
        Ok(convert::document(doc))
    }

    fn tessellate(
        &self,
        brep: &[u8],
        params: &KernelMeshParams,
        progress: &Progress,
    ) -> Result<RawPartMesh, KernelError> {
        let sink = ProgressSink::new(progress);
        let p = bridge::ffi::XMeshParams {
            deflection: params.deflection,
            angle: params.angle,
            min_size: params.min_size,
            max_edge: params.max_edge,
            planar_minimal: params.planar_minimal,
            parallel: params.parallel,
            measure: params.measure,
            refine_faces: params.refine_faces,
        };
        progress.report("decode", 0.0);
        let mesh = match &self.shapes {
            None => {
                let mut shape = bridge::ffi::decode_brep(brep).map_err(kernel_error)?;
                bridge::ffi::tessellate_shape(shape.pin_mut(), &p, &sink).map_err(kernel_error)?
            }
            Some(cache) => {
                let mut cached = cache.take_or_decode(brep).map_err(kernel_error)?;
                let mesh = bridge::ffi::tessellate_shape(cached.shape.pin_mut(), &p, &sink);
                // After a failure or a stop the shape may hold a half-built triangulation: not
                // worth keeping.
                if mesh.as_ref().is_ok_and(|m| !m.stopped) {
                    cache.put_back(cached);
                }
                mesh.map_err(kernel_error)?
            }
        };
        if mesh.stopped {
            return Err(stopped(progress));
        }
        Ok(convert::part_mesh(mesh))
    }

    fn version(&self) -> String {
        format!("OCCT {}", occt_version())
    }
}
