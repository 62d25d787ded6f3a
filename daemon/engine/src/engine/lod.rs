//! Levels of detail over the cache ([`crate::lod`] says what they are): each level of each
//! part meshed from its B-rep at the level's parameters, with LOD0's UVs, cached beside LOD0;
//! a level the B-rep cannot make lighter simplified by edge collapse
//! ([`cadmesh_geometry::simplify`]), within the level's chord.

use super::{stop_error, Engine, PartOutcome};
use crate::budget::BudgetReport;
use crate::error::{Error, PartFailure, Result};
use crate::kernel::KernelError;
use crate::lod::{self, Level, LodChain};
use crate::progress::{Progress, StopReason};
use crate::scene::{Prototype, Scene};
use crate::tessellation::{self, TessellationParams};
use cadmesh_geometry::mesh::Mesh;
use cadmesh_geometry::simplify::simplify;
use cadmesh_geometry::uv::transfer;
use cadmesh_geometry::weld::weld_with_map;
use std::sync::Arc;
use tracing::{info, info_span};

/// The levels after LOD0 of every part, and what making them found.
#[derive(Debug, Clone)]
pub struct Lods {
    /// The chain they were made for, its [`Level::Triangles`] levels fitted
    /// ([`Level::Relative`]).
    pub chain: LodChain,
    /// `levels[k - 1][part]`: level k of each part (`None` where LOD0 has no mesh). A part
    /// whose level k could not be meshed keeps its level k − 1 there.
    pub levels: Vec<Vec<Option<Arc<Mesh>>>>,
    /// `errors[k - 1][part]`: how far level k of each part may be from its B-rep, as a share
    /// of the part's diagonal (its chord, or the simplification's estimate when larger): what
    /// its screen coverage follows from.
    pub errors: Vec<Vec<f64>>,
    /// Triangles per level, LOD0 included, over the parts (each prototype once).
    pub triangles: Vec<u64>,
    /// Per level after LOD0, how it was made.
    pub made: Vec<LevelMade>,
    /// Levels that could not be meshed, by part, with the reason.
    pub failures: Vec<String>,
}

/// How one level after LOD0 was made.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LevelMade {
    /// For a level given as a triangle count: the search for its relative chord.
    pub budget: Option<BudgetReport>,
    /// Parts (each prototype once) whose level was simplified by edge collapse: the B-rep
    /// at the level's chord kept more than [`lod::HEAVY`] of the level before, or a triangle
    /// count the B-rep could not reach.
    pub simplified: u32,
    /// Triangles the level draws, each occurrence counted (before any merge).
    pub drawn: u64,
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

    /// Part `part`'s screen coverage per level (see [`crate::lod`]).
    pub fn screen_coverage(&self, part: usize) -> Vec<f64> {
        let errors: Vec<f64> = self.errors.iter().map(|level| level[part]).collect();
        lod::screen_coverage(&errors)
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

/// Triangles `meshes` draw, each part times its `occurrences`.
fn drawn(meshes: &[Option<Arc<Mesh>>], occurrences: &[u32]) -> u64 {
    meshes
        .iter()
        .zip(occurrences)
        .filter_map(|(m, &o)| Some(m.as_ref()?.triangle_count() as u64 * u64::from(o)))
        .sum()
}

/// One part's level: its mesh, its relative error, whether it was simplified.
struct PartLevel {
    outcome: PartOutcome,
    error: f64,
    simplified: bool,
}

impl Engine {
    /// The levels of `chain` after LOD0 for every part of `scene` that has a LOD0 mesh in
    /// `lod0` (from [`Engine::meshes`]); from the cache or meshed now, in parallel; a level
    /// given as a triangle count is fitted first. `on_part(done, total, part)` as parts
    /// finish, level after level.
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
        let occurrences = scene.instance_counts();
        let mut lods = Lods {
            chain: chain.clone(),
            levels: Vec::new(),
            errors: Vec::new(),
            triangles: vec![triangles_in(lod0)],
            made: Vec::new(),
            failures: Vec::new(),
        };
        for level in 1..chain.levels() {
            let mut made = LevelMade::default();
            let spec = chain.after_lod0()[level - 1];
            if let Level::Triangles(target) = spec {
                let before: &[Option<Arc<Mesh>>] = lods.levels.last().map_or(lod0, |l| l);
                let drawn = drawn(before, &occurrences);
                if target >= drawn {
                    lods.failures.push(format!(
                        "LOD{level} asks for {target} triangles drawn, but LOD{} draws {drawn}: \
                         a level is never finer than the one before, so parts keep LOD{} there",
                        level - 1,
                        level - 1
                    ));
                }
                let (_, budget) = self.fit_budget(scene, target, None, progress)?;
                lods.chain = lods.chain.with_relative(level, budget.relative_chord);
                made.budget = Some(budget);
            }
            let previous: &[Option<Arc<Mesh>>] = lods.levels.last().map_or(lod0, |l| l);
            // How much coarser than the level before this one is, for a part it cannot
            // make lighter from the B-rep (factor levels only: a count is its own aim).
            let step = match (spec, level) {
                (Level::Factor(f), 1) => Some(f),
                (Level::Factor(f), _) => match chain.after_lod0()[level - 2] {
                    Level::Factor(before) => Some(f / before),
                    _ => None,
                },
                _ => None,
            };
            let resolved = &lods.chain;
            let previous_errors = lods.errors.last();
            let parts = self.in_parallel(scene, &todo, on_part, &|i| {
                let proto = &scene.prototypes[i];
                let diagonal = proto.shape.diagonal();
                let params = resolved.params(&proto.params, diagonal, level);
                let error = lod::relative_chord(&params, diagonal);
                let outcome = match &lod0[i] {
                    Some(fine) => self.lod_part_mesh(proto, fine, &params, progress),
                    None => PartOutcome::Empty,
                };
                let PartOutcome::Mesh { mesh, cached, uv } = outcome else {
                    return PartLevel {
                        outcome,
                        error,
                        simplified: false,
                    };
                };
                let Some(before) = &previous[i] else {
                    return PartLevel {
                        outcome: PartOutcome::Mesh { mesh, cached, uv },
                        error,
                        simplified: false,
                    };
                };
                let mut level_mesh = PartLevel {
                    outcome: PartOutcome::Mesh {
                        mesh: mesh.clone(),
                        cached,
                        uv,
                    },
                    error,
                    simplified: false,
                };
                let heavy = before.triangle_count() >= lod::SIMPLIFY_FROM
                    && mesh.triangle_count() as f64 > lod::HEAVY * before.triangle_count() as f64;
                if let (true, Some(step)) = (heavy, step) {
                    let target = (before.triangle_count() as f64 / step).ceil() as usize;
                    if let Some(s) = simplify(&mesh, target, error * diagonal) {
                        level_mesh.outcome = PartOutcome::Mesh {
                            mesh: Arc::new(s.mesh),
                            cached,
                            uv: None,
                        };
                        level_mesh.simplified = true;
                    }
                }
                // Never heavier than the level before (a mesher can give more triangles at a
                // coarser chord): that level then shows again, and it is within this one's
                // error too.
                let heavier = match &level_mesh.outcome {
                    PartOutcome::Mesh { mesh, .. } => {
                        mesh.triangle_count() > before.triangle_count()
                    }
                    _ => false,
                };
                if heavier {
                    let before_error = previous_errors
                        .map_or(lod::relative_chord(&proto.params, diagonal), |e| e[i]);
                    level_mesh = PartLevel {
                        outcome: PartOutcome::Mesh {
                            mesh: before.clone(),
                            cached: true,
                            uv: None,
                        },
                        error: before_error.min(error),
                        simplified: false,
                    };
                }
                level_mesh
            });
            if progress.stop_reason() == Some(StopReason::Cancelled) {
                return Err(Error::Cancelled);
            }
            let mut meshes = Vec::with_capacity(parts.len());
            let mut errors = Vec::with_capacity(parts.len());
            for (i, part) in parts.into_iter().enumerate() {
                let Some(part) = part else {
                    meshes.push(previous[i].clone());
                    errors.push(0.0);
                    continue;
                };
                made.simplified += u32::from(part.simplified);
                errors.push(part.error);
                meshes.push(match part.outcome {
                    PartOutcome::Mesh { mesh, .. } => Some(mesh),
                    PartOutcome::Empty => previous[i].clone(),
                    PartOutcome::Failed(Error::Cancelled) => return Err(Error::Cancelled),
                    PartOutcome::Failed(e) => {
                        let e = self.deleted_meanwhile(scene, e);
                        if matches!(e, Error::SceneDeleted(_)) {
                            return Err(e);
                        }
                        lods.failures.push(format!(
                            "level {level} of {e}; the part keeps level {} there",
                            level - 1
                        ));
                        previous[i].clone()
                    }
                });
            }
            if let Level::Triangles(target) = spec {
                made.simplified +=
                    self.simplify_to(scene, &todo, &occurrences, target, &mut meshes, &mut errors);
            }
            made.drawn = drawn(&meshes, &occurrences);
            lods.triangles.push(triangles_in(&meshes));
            lods.levels.push(meshes);
            lods.errors.push(errors);
            lods.made.push(made);
        }
        info!(
            triangles = ?lods.triangles,
            simplified = ?lods.made.iter().map(|m| m.simplified).collect::<Vec<_>>(),
            failed = lods.failures.len(),
            "levels of detail"
        );
        Ok(lods)
    }

    /// A level the B-rep could not bring down to `target` triangles drawn (each occurrence
    /// counted) even at the coarsest chord: every part simplified by the same share, each
    /// within [`lod::MAX_SIMPLIFIED_ERROR`] of its diagonal; `errors` follow. How many parts
    /// were simplified.
    fn simplify_to(
        &self,
        scene: &Scene,
        todo: &[usize],
        occurrences: &[u32],
        target: u64,
        meshes: &mut [Option<Arc<Mesh>>],
        errors: &mut [f64],
    ) -> u32 {
        let drawn = drawn(meshes, occurrences);
        if drawn as f64 <= target as f64 * (1.0 + crate::budget::TOLERANCE) {
            return 0;
        }
        let share = target as f64 / drawn as f64;
        let current: &[Option<Arc<Mesh>>] = meshes;
        let simplified = self.in_parallel(scene, todo, &|_, _, _| {}, &|i| {
            let mesh = current[i].as_ref()?;
            let diagonal = scene.prototypes[i].shape.diagonal();
            let aim = ((mesh.triangle_count() as f64 * share).ceil() as usize).max(1);
            simplify(mesh, aim, lod::MAX_SIMPLIFIED_ERROR * diagonal)
                .map(|s| (s.mesh, s.error / diagonal.max(f64::MIN_POSITIVE)))
        });
        let mut count = 0;
        for (i, s) in simplified.into_iter().enumerate() {
            if let Some(Some((mesh, error))) = s {
                meshes[i] = Some(Arc::new(mesh));
                errors[i] = errors[i].max(error);
                count += 1;
            }
        }
        count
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
