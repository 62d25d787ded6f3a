//! Levels of detail over the cache ([`crate::lod`] says what they are): each level of each
//! part meshed from its B-rep at the level's parameters, with LOD0's UVs, cached beside LOD0.

use super::{stop_error, Engine, PartOutcome};
use crate::error::{Error, PartFailure, Result};
use crate::kernel::KernelError;
use crate::lod::LodChain;
use crate::progress::{Progress, StopReason};
use crate::scene::{Prototype, Scene};
use crate::tessellation::{self, TessellationParams};
use cadmesh_geometry::mesh::Mesh;
use cadmesh_geometry::uv::transfer;
use cadmesh_geometry::weld::weld_with_map;
use std::sync::Arc;
use tracing::{info, info_span};

/// The levels after LOD0 of every part, and what making them found.
#[derive(Debug, Clone)]
pub struct Lods {
    /// The chain they were made for.
    pub chain: LodChain,
    /// `levels[k - 1][part]`: level k of each part (`None` where LOD0 has no mesh). A part
    /// whose level k could not be meshed keeps its level k − 1 there.
    pub levels: Vec<Vec<Option<Arc<Mesh>>>>,
    /// Triangles per level, LOD0 included, over the parts (each prototype once).
    pub triangles: Vec<u64>,
    /// Levels that could not be meshed, by part, with the reason.
    pub failures: Vec<String>,
}

impl Lods {
    /// [`Lods::triangles`] again, for `lod0` and the levels as they are now (after hidden
    /// faces left them).
    pub fn recount(&mut self, lod0: &[Option<Arc<Mesh>>]) {
        self.triangles = std::iter::once(lod0)
            .chain(self.levels.iter().map(Vec::as_slice))
            .map(triangles_in)
            .collect();
    }
}

/// Triangles over `meshes`, each once.
fn triangles_in(meshes: &[Option<Arc<Mesh>>]) -> u64 {
    meshes
        .iter()
        .flatten()
        .map(|m| m.triangle_count() as u64)
        .sum()
}

impl Engine {
    /// The levels of `chain` after LOD0 for every part of `scene` that has a LOD0 mesh in
    /// `lod0` (from [`Engine::meshes`]); from the cache or meshed now, in parallel.
    /// `on_part(done, total, part)` as parts finish, level after level.
    pub fn lods(
        &self,
        scene: &Scene,
        lod0: &[Option<Arc<Mesh>>],
        chain: &LodChain,
        progress: &Progress,
        on_part: &(dyn Fn(usize, usize, usize) + Sync),
    ) -> Result<Lods> {
        let _span = info_span!("lods", scene = %scene.id, levels = chain.levels()).entered();
        let todo: Vec<usize> = (0..scene.prototypes.len())
            .filter(|&i| lod0.get(i).is_some_and(Option::is_some))
            .collect();
        let mut lods = Lods {
            chain: chain.clone(),
            levels: Vec::new(),
            triangles: vec![triangles_in(lod0)],
            failures: Vec::new(),
        };
        for level in 1..chain.levels() {
            let previous: &[Option<Arc<Mesh>>] = lods.levels.last().map_or(lod0, |l| l);
            let outcomes = self.for_parts(scene, &todo, on_part, &|i| {
                let proto = &scene.prototypes[i];
                match &lod0[i] {
                    Some(fine) => self.lod_part_mesh(
                        proto,
                        fine,
                        &chain.params(&proto.params, level),
                        progress,
                    ),
                    None => PartOutcome::Empty,
                }
            });
            if progress.stop_reason() == Some(StopReason::Cancelled) {
                return Err(Error::Cancelled);
            }
            let mut meshes = Vec::with_capacity(outcomes.len());
            for (i, outcome) in outcomes.into_iter().enumerate() {
                meshes.push(match outcome {
                    PartOutcome::Mesh { mesh, .. } => Some(mesh),
                    PartOutcome::Empty => previous[i].clone(),
                    PartOutcome::Failed(Error::Cancelled) => return Err(Error::Cancelled),
                    PartOutcome::Failed(e) => {
                        lods.failures.push(format!(
                            "level {level} of {e}; the part keeps level {} there",
                            level - 1
                        ));
                        previous[i].clone()
                    }
                });
            }
            lods.triangles.push(triangles_in(&meshes));
            lods.levels.push(meshes);
        }
        info!(triangles = ?lods.triangles, failed = lods.failures.len(), "levels of detail");
        Ok(lods)
    }

    /// Level `level` (its parameters) of `proto`, whose LOD0 is `fine`: from the cache, else
    /// meshed from the B-rep in a scheduler slot, welded with LOD0's crease angle, given
    /// LOD0's UVs, and cached.
    fn lod_part_mesh(
        &self,
        proto: &Prototype,
        fine: &Mesh,
        level: &TessellationParams,
        progress: &Progress,
    ) -> PartOutcome {
        match self
            .store
            .lod_mesh(&proto.brep, &proto.params, level, &proto.uv)
        {
            Ok(Some(mesh)) => {
                return PartOutcome::Mesh {
                    mesh: Arc::new(mesh),
                    cached: true,
                    uv: None,
                }
            }
            Ok(None) => {}
            Err(e) => return PartOutcome::Failed(e.into()),
        }
        let kernel_params =
            match tessellation::resolve(level, &proto.shape, self.limits.triangle_budget) {
                Ok(p) => p,
                Err(e) => return self.part_failed(proto, PartFailure::OverBudget, e.to_string()),
            };
        let ticket = progress.ticket().cloned().unwrap_or_default();
        let made = self.scheduler.run(&ticket, progress, || {
            let brep = match self.store.brep(&proto.brep) {
                Ok(Some(b)) => b,
                Ok(None) => return PartOutcome::Failed(Error::MissingBrep(proto.name.clone())),
                Err(e) => return PartOutcome::Failed(e.into()),
            };
            let part_progress = progress.child(Some(self.limits.part_time_budget));
            let refined = match self.mesh_to_tolerance(&brep, &kernel_params, &part_progress) {
                Ok(r) => r,
                Err(e) => {
                    return match stop_error(&part_progress, e) {
                        KernelError::Cancelled => PartOutcome::Failed(Error::Cancelled),
                        e => self.part_failed(proto, PartFailure::Kernel, e.to_string()),
                    }
                }
            };
            let (mut mesh, _) = weld_with_map(
                &refined.raw,
                proto.params.angle_deg,
                kernel_params.deflection.max(1e-9),
            );
            mesh.faces_over_tolerance = refined.faces_over as u32;
            if let Some(with_uv) = transfer::transfer(fine, &mesh) {
                mesh = with_uv;
            }
            if let Err(e) =
                self.store
                    .put_lod_mesh(&proto.brep, &proto.params, level, &proto.uv, &mesh)
            {
                return PartOutcome::Failed(e.into());
            }
            PartOutcome::Mesh {
                mesh: Arc::new(mesh),
                cached: false,
                uv: None,
            }
        });
        match made {
            Ok(outcome) => outcome,
            Err(refusal) => PartOutcome::Failed(refusal.into()),
        }
    }
}
