//! Mesh quality, measured rather than trusted: each part is meshed afresh at its parameters,
//! as meshing does (refined to the chord tolerance, `refine.rs`), by the kernel, which also
//! measures every face's triangles against the exact surface — the chord error sampled inside
//! the triangles and along their edges, not only at the nodes where BRepMesh checks its
//! deflection, and the deviation of the triangles' normals. The report also says what the
//! mesher alone gave (before refining). Nothing is cached: a check is a measurement of what
//! meshing gives now.

use super::{lock, Engine};
use crate::error::{Error, PartFailure, Result};
use crate::progress::{Progress, StopReason};
use crate::scene::{Prototype, Scene};
use crate::tessellation::{self, TessellationParams};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

/// A chord error this close above the tolerance still counts as within it (the measurement's
/// own rounding, relative).
const SLACK: f64 = 1e-6;

/// One part's measured mesh quality.
#[derive(Debug, Clone, PartialEq)]
pub struct PartCheck {
    /// The part's id.
    pub id: String,
    /// Its name.
    pub name: String,
    /// B-rep faces.
    pub faces: u32,
    /// Faces whose measured chord error is within the tolerance (with triangles, or collapsed).
    pub faces_within: u32,
    /// Faces left without triangles (holes): the mesher gave none and neither did the
    /// kernel's fallback.
    pub failed_faces: u32,
    /// Faces the mesher gave no triangles that the kernel's fallback triangulated.
    pub filled_faces: u32,
    /// Faces without triangles that need none: slivers whose boundary nodes meet each other,
    /// so the mesh has no opening there, measured within the tolerance of that boundary.
    pub collapsed_faces: u32,
    /// Faces whose mesher's triangles folded over the surface that the kernel's fallback
    /// triangulated again, with fewer folds.
    pub unfolded_faces: u32,
    /// The largest measured distance from the mesh to the surface, model units.
    pub max_chord_error: f64,
    /// The chord tolerance asked for, model units.
    pub chord_tolerance: f64,
    /// The largest angle between a triangle's normal and the surface's, degrees.
    pub max_normal_deviation_deg: f64,
    /// The angular tolerance asked for, degrees.
    pub angle_tolerance_deg: f64,
    /// The face (kernel order) with the largest chord error.
    pub worst_face: Option<u32>,
    /// Triangles of the measured mesh (before welding).
    pub triangles: u64,
    /// The mesher alone, before refining: faces within the tolerance...
    pub faces_within_unrefined: u32,
    /// ...and triangles.
    pub triangles_unrefined: u64,
    /// Meshing runs after the first, to bring faces within the tolerance.
    pub refinements: u32,
}

/// Measured quality of some parts of a scene.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct MeshCheck {
    /// One per part checked, by name.
    pub parts: Vec<PartCheck>,
}

impl MeshCheck {
    /// Faces within tolerance over all faces, 1 when there are none.
    pub fn faces_within_fraction(&self) -> f64 {
        let faces: u64 = self.parts.iter().map(|p| u64::from(p.faces)).sum();
        let within: u64 = self.parts.iter().map(|p| u64::from(p.faces_within)).sum();
        if faces == 0 {
            1.0
        } else {
            within as f64 / faces as f64
        }
    }
}

impl Engine {
    /// Meshes the prototypes `selected` of `scene` (at `params`, or each at its own) and
    /// measures them; parts on as many threads as the scheduler has slots, largest first.
    pub fn check(
        &self,
        scene: &Scene,
        selected: &[usize],
        params: Option<&TessellationParams>,
        progress: &Progress,
    ) -> Result<MeshCheck> {
        let mut todo: Vec<usize> = selected
            .iter()
            .copied()
            .filter(|&i| i < scene.prototypes.len())
            .collect();
        todo.sort_by_key(|&i| std::cmp::Reverse(scene.prototypes[i].shape.faces()));
        todo.dedup();
        let next = AtomicUsize::new(0);
        let done = AtomicUsize::new(0);
        let results: Vec<Mutex<Option<Result<PartCheck>>>> =
            todo.iter().map(|_| Mutex::new(None)).collect();
        std::thread::scope(|threads| {
            for _ in 0..self.scheduler.slots().min(todo.len()) {
                threads.spawn(|| {
                    while let Some(k) =
                        Some(next.fetch_add(1, Ordering::Relaxed)).filter(|&k| k < todo.len())
                    {
                        let proto = &scene.prototypes[todo[k]];
                        let checked =
                            self.check_part(proto, params.unwrap_or(&proto.params), progress);
                        *lock(&results[k]) = Some(checked);
                        let n = done.fetch_add(1, Ordering::Relaxed) + 1;
                        progress.report("check", n as f64 / todo.len() as f64);
                    }
                });
            }
        });
        if progress.stop_reason() == Some(StopReason::Cancelled) {
            return Err(Error::Cancelled);
        }
        let mut parts = Vec::with_capacity(todo.len());
        for r in results {
            let r = r.into_inner().unwrap_or_else(|p| p.into_inner());
            parts.push(
                r.unwrap_or(Err(Error::Cancelled))
                    .map_err(|e| self.deleted_meanwhile(scene, e))?,
            );
        }
        parts.sort_by(|a, b| a.name.cmp(&b.name).then(a.id.cmp(&b.id)));
        Ok(MeshCheck { parts })
    }

    fn check_part(
        &self,
        proto: &Prototype,
        params: &TessellationParams,
        progress: &Progress,
    ) -> Result<PartCheck> {
        let failed = |kind, reason: String| Error::Part {
            id: proto.id.0.clone(),
            name: proto.name.clone(),
            kind,
            reason,
        };
        let kernel_params =
            tessellation::resolve(params, &proto.shape, self.limits.triangle_budget).map_err(
                |e| match e {
                    tessellation::ParamsError::BadShape { .. } => {
                        failed(PartFailure::BadGeometry, e.to_string())
                    }
                    e => failed(PartFailure::OverBudget, e.to_string()),
                },
            )?;
        let brep = self
            .store
            .brep(&proto.brep)?
            .ok_or_else(|| Error::MissingBrep(proto.name.clone()))?;
        let ticket = progress.ticket().cloned().unwrap_or_default();
        let refined = self
            .scheduler
            .run(&ticket, progress, || {
                let part_progress = progress.child(Some(self.limits.part_time_budget));
                self.mesh_to_tolerance(&brep, &kernel_params, &part_progress)
            })?
            .map_err(|e| match e {
                crate::kernel::KernelError::Cancelled => Error::Cancelled,
                e => failed(PartFailure::Kernel, e.to_string()),
            })?;
        let raw = &refined.raw;
        if raw.checks.len() != raw.faces.len() {
            return Err(failed(
                PartFailure::Kernel,
                "the kernel did not measure the faces it meshed".to_owned(),
            ));
        }
        let tolerance = kernel_params.deflection;
        let mut check = PartCheck {
            id: proto.id.0.clone(),
            name: proto.name.clone(),
            faces: raw.faces.len() as u32,
            faces_within: 0,
            failed_faces: 0,
            filled_faces: raw.filled_faces,
            collapsed_faces: raw.collapsed_faces,
            unfolded_faces: raw.unfolded_faces,
            max_chord_error: 0.0,
            chord_tolerance: tolerance,
            max_normal_deviation_deg: 0.0,
            angle_tolerance_deg: params.angle_deg,
            worst_face: None,
            triangles: raw.faces.iter().map(|f| f.triangles.len() as u64).sum(),
            faces_within_unrefined: 0,
            triangles_unrefined: refined.first_triangles as u64,
            refinements: refined.rounds as u32,
        };
        for (face, c) in raw.checks.iter().enumerate() {
            let Some(c) = c else {
                check.failed_faces += 1;
                continue;
            };
            if c.chord_error <= tolerance * (1.0 + SLACK) {
                check.faces_within += 1;
            }
            if check.worst_face.is_none() || c.chord_error > check.max_chord_error {
                check.max_chord_error = c.chord_error;
                check.worst_face = Some(face as u32);
            }
            check.max_normal_deviation_deg =
                check.max_normal_deviation_deg.max(c.normal_deviation_deg);
        }
        let measured = raw.faces.len() - check.failed_faces as usize;
        check.faces_within_unrefined = measured.saturating_sub(refined.first_faces_over) as u32;
        Ok(check)
    }
}
