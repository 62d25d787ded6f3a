//! Meshing that keeps its promise: the kernel measures every face it meshed against the exact
//! surface (see `check.rs`). A part with a face over the chord tolerance is meshed again with
//! those faces made finer alone (the kernel splits their inside edges, keeping the nodes on
//! their boundary, so they still weld to their neighbours): the triangles go only where the
//! error was. Faces that stay over (the subdivision refused, or the error is not the chord's)
//! get the old remedy: the whole part meshed again at a chord scaled down by how far over it
//! was, until every face is within or a bound is hit. The whole part there, because one meshing
//! run discretizes each shared edge once for both of its faces.
//!
//! The first run is measured without subdivision: its figures are the mesher's alone, which
//! `cadmesh check` reports beside ours. The mesh handed on has its edges' copies conformed
//! (`cadmesh_geometry::conform`): a node one face put on an edge and its neighbour did not
//! (where the fallback split crossing discretizations) is added to the neighbour, so the weld
//! leaves no T-junction.

use super::Engine;
use crate::kernel::{KernelError, KernelMeshParams, RawPartMesh};
use crate::progress::Progress;
use cadmesh_geometry::conform::conform_edges;
use tracing::debug;

/// Meshing runs after the first, at most.
const ROUNDS: usize = 3;
/// A re-mesh aims this far inside the tolerance (the error does not scale exactly with the
/// chord asked for).
const MARGIN: f64 = 0.95;
/// Never ask for less than this fraction of the first chord, nor let a refinement grow the
/// part past this many times its first triangle count.
const MIN_CHORD_FRACTION: f64 = 0.1;
const MAX_GROWTH: usize = 8;
/// Far over the tolerance, a round must bring the worst error below this fraction of what it
/// was, or it is undone.
const CONVERGING: f64 = 0.98;
/// How far over the tolerance (as a ratio) an error must be for [`CONVERGING`] to apply.
const FAR_OVER: f64 = 2.5;

/// A measured mesh and what refining it took.
pub(super) struct Refined {
    pub raw: RawPartMesh,
    /// The chord the final mesh was made at (the tolerance itself when no refinement ran).
    pub chord: f64,
    /// Meshing runs after the first.
    pub rounds: usize,
    /// Faces (with triangles) still over the tolerance when a bound stopped the refinement.
    pub faces_over: usize,
    /// The first meshing's faces over the tolerance: the mesher alone.
    pub first_faces_over: usize,
    /// The first meshing's triangles.
    pub first_triangles: usize,
}

/// Faces over `tolerance` and the worst ratio of error to tolerance (faces without triangles
/// are holes, not errors: a refinement cannot fill them).
fn over(raw: &RawPartMesh, tolerance: f64) -> (usize, f64) {
    let ratios = raw
        .checks
        .iter()
        .flatten()
        .map(|c| c.chord_error / tolerance);
    ratios.fold((0, 0.0), |(n, worst), r| {
        (n + usize::from(r > 1.0 + 1e-6), f64::max(worst, r))
    })
}

fn triangles(raw: &RawPartMesh) -> usize {
    raw.faces.iter().map(|f| f.triangles.len()).sum()
}

impl Engine {
    /// Meshes `brep` at `params` (measured), refining as the module says.
    pub(super) fn mesh_to_tolerance(
        &self,
        brep: &[u8],
        params: &KernelMeshParams,
        progress: &Progress,
    ) -> Result<Refined, KernelError> {
        let tolerance = params.deflection;
        let measured = KernelMeshParams {
            measure: true,
            refine_faces: false,
            ..*params
        };
        let mut raw = self.kernel.tessellate(brep, &measured, progress)?;
        let (mut faces_over, mut worst_ratio) = over(&raw, tolerance);
        let first_triangles = triangles(&raw);
        let first_faces_over = faces_over;
        let mut chord = tolerance;
        let mut rounds = 0;
        let refining = KernelMeshParams {
            refine_faces: true,
            ..measured
        };
        if faces_over > 0 {
            let finer = self.kernel.tessellate(brep, &refining, progress)?;
            // Each face is kept as it was unless subdividing brought it nearer, so this round
            // never loses; only the budget can refuse it.
            if triangles(&finer) as u64 <= self.limits.triangle_budget {
                rounds += 1;
                (faces_over, worst_ratio) = over(&finer, tolerance);
                raw = finer;
            }
        }
        let local_rounds = rounds;
        while faces_over > 0 && rounds - local_rounds < ROUNDS {
            let next = (chord * MARGIN / worst_ratio).max(tolerance * MIN_CHORD_FRACTION);
            // Triangles grow about as the chord shrinks: a round that would pass the growth
            // bound or the engine's triangle budget is not run.
            let expected = first_triangles as f64 * tolerance / next;
            let bound = (first_triangles.max(1) * MAX_GROWTH) as f64;
            if next >= chord || expected > bound || expected > self.limits.triangle_budget as f64 {
                break;
            }
            let finer = self.kernel.tessellate(
                brep,
                &KernelMeshParams {
                    deflection: next,
                    ..refining
                },
                progress,
            )?;
            let made = triangles(&finer);
            if made > first_triangles.max(1) * MAX_GROWTH
                || made as u64 > self.limits.triangle_budget
            {
                break;
            }
            let (finer_over, finer_worst) = over(&finer, tolerance);
            // Far over the tolerance, an error that a finer chord does not shrink is not the
            // chord's (a face whose triangulation strays from its surface, as on an IGES
            // B-spline of as1_motor): the finer mesh would only cost triangles. Near the
            // tolerance the mesher's error moves in steps, and the rounds go on.
            if worst_ratio > FAR_OVER && finer_worst > CONVERGING * worst_ratio {
                break;
            }
            rounds += 1;
            chord = next;
            (faces_over, worst_ratio) = (finer_over, finer_worst);
            raw = finer;
        }
        let added = conform_edges(&mut raw, tolerance);
        if added > 0 {
            debug!(added, "nodes added where the copies of an edge disagreed");
        }
        Ok(Refined {
            raw,
            chord,
            rounds,
            faces_over,
            first_faces_over,
            first_triangles,
        })
    }
}
