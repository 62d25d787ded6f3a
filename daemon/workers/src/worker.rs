//! The worker's side: read requests from stdin, run them on a kernel, answer on stdout.

use crate::convert;
use crate::protocol::{self, request, response, ProgressReport, Request, Response};
use cadmesh_engine::kernel::{Kernel, KernelMeshParams, Reference};
use cadmesh_engine::progress::Progress;
use std::io::{self, BufReader, BufWriter, Write};
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// Serves requests from `input` on `kernel` until `input` closes. Progress goes out as it comes
/// (from the kernel's threads too, hence the shared writer). Memory is the pool's to watch.
pub fn serve(
    kernel: &dyn Kernel,
    input: impl io::Read,
    output: impl Write + Send + 'static,
) -> io::Result<()> {
    let mut input = BufReader::new(input);
    let output = Arc::new(Mutex::new(BufWriter::new(output)));
    while let Some(request) = protocol::read_frame::<Request>(&mut input)? {
        let id = request.id;
        let sink = output.clone();
        let progress = Progress::new(move |e| {
            let report = Response {
                id,
                body: Some(response::Body::Progress(ProgressReport {
                    phase: e.phase.clone(),
                    fraction: e.fraction,
                })),
            };
            // The pool may have gone; the final answer's write reports that.
            let _ = protocol::write_frame(&mut *lock(&sink), &report);
        });
        if request.budget_ms > 0 {
            progress.set_budget(Some(Duration::from_millis(request.budget_ms)));
        }
        let body = match request.body {
            Some(request::Body::ReadStep(r)) => {
                crash_if_told(&r.file_name);
                let references: Vec<Reference> = r
                    .references
                    .into_iter()
                    .map(|r| Reference {
                        name: r.name,
                        data: r.data,
                    })
                    .collect();
                match kernel.read_step(&r.data, &r.file_name, &references, &progress) {
                    Ok(doc) => response::Body::Document(convert::document_to_wire(&doc)),
                    Err(e) => response::Body::Error(convert::error_to_wire(&e)),
                }
            }
            Some(request::Body::Tessellate(t)) => {
                let params = KernelMeshParams {
                    deflection: t.deflection,
                    angle: t.angle,
                    min_size: t.min_size,
                    max_edge: t.max_edge,
                    planar_minimal: t.planar_minimal,
                    parallel: t.parallel,
                    measure: t.measure,
                    refine_faces: t.refine_faces,
                };
                match kernel.tessellate(&t.brep, &params, &progress) {
                    Ok(mesh) => response::Body::PartMesh(convert::mesh_to_wire(&mesh)),
                    Err(e) => response::Body::Error(convert::error_to_wire(&e)),
                }
            }
            None => response::Body::Error(protocol::ErrorReport {
                kind: 0,
                message: "empty request".into(),
            }),
        };
        protocol::write_frame(
            &mut *lock(&output),
            &Response {
                id,
                body: Some(body),
            },
        )?;
    }
    Ok(())
}

/// Fault injection for the crash tests: a worker whose environment has
/// `CADMESH_FAULT_CRASH_READING=<text>` aborts (SIGABRT, the way a kernel crash ends it) when
/// asked to read a file whose name contains `<text>`. Real files that crash OCCT every time
/// are rare and get fixed upstream; the pool, the daemon and the farm must be tested against
/// the crash itself, in the real process.
fn crash_if_told(file_name: &str) {
    if let Some(text) = std::env::var_os("CADMESH_FAULT_CRASH_READING") {
        let text = text.to_string_lossy();
        if !text.is_empty() && file_name.contains(text.as_ref()) {
            eprintln!("cadmesh worker: CADMESH_FAULT_CRASH_READING matches {file_name}: aborting");
            std::process::abort();
        }
    }
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}
