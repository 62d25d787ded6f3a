//! A triangle budget over the cache ([`crate::budget`] says how the error is chosen): each count
//! meshes every part's B-rep at the trial error in the kernel — no welding, no UVs, nothing
//! stored — and the scene comes back with every part's chord set to the error found.

use super::{stop_error, Engine};
use crate::budget::{self, BudgetReport, PartCount};
use crate::error::{Error, Result};
use crate::kernel::KernelError;
use crate::progress::Progress;
use crate::scene::{Prototype, Scene};
use crate::tessellation::{self, Chord, TessellationParams};
use std::time::Instant;
use tracing::{info, info_span};

impl Engine {
    /// `scene` with every part's chord set to the relative error at which the scene draws
    /// about `target` triangles (each occurrence counted), and what the search found. With
    /// `base`, every part is counted (and comes back) with those parameters, its chord
    /// replaced; without, with its own.
    pub fn fit_budget(
        &self,
        scene: &Scene,
        target: u64,
        base: Option<&TessellationParams>,
        progress: &Progress,
    ) -> Result<(Scene, BudgetReport)> {
        budget::validate(target).map_err(Error::InvalidOption)?;
        let started = Instant::now();
        let based;
        let scene = match base {
            Some(base) => {
                let mut s = scene.clone();
                for p in &mut s.prototypes {
                    p.params = *base;
                }
                based = s;
                &based
            }
            None => scene,
        };
        let _span = info_span!("budget", scene = %scene.id, target).entered();
        let occurrences = scene.instance_counts();
        let todo: Vec<usize> = (0..scene.prototypes.len())
            .filter(|&i| occurrences[i] > 0)
            .collect();
        // Start from the parts' own errors (the defaults: one for all).
        let mut own: Vec<f64> = todo
            .iter()
            .map(|&i| relative_chord(&scene.prototypes[i]))
            .collect();
        own.sort_by(f64::total_cmp);
        let start = own.get(own.len() / 2).copied().unwrap_or(0.002);
        let mut evaluations = 0;
        let count = |relative: f64| -> Result<u64> {
            progress.report(
                "budget",
                evaluations as f64 / budget::MAX_EVALUATIONS as f64,
            );
            evaluations += 1;
            let counts = self.in_parallel(scene, &todo, &|_, _, _| {}, &|i| {
                self.count_part(&scene.prototypes[i], relative, progress)
            });
            if progress.should_stop() {
                return Err(Error::Cancelled);
            }
            let drawn: u64 = counts
                .iter()
                .zip(&occurrences)
                .map(|(c, &o)| c.unwrap_or(0) * u64::from(o))
                .sum();
            info!(relative, drawn, "budget count");
            Ok(drawn)
        };
        let (best, samples) = budget::search(target, start, count)?;
        let reached = (best.triangles as f64 / target as f64 - 1.0).abs() <= budget::TOLERANCE;
        let mut fitted = scene.clone();
        let mut parts = Vec::with_capacity(todo.len());
        for &i in &todo {
            let proto = &mut fitted.prototypes[i];
            proto.params = budget::params_at(&proto.params, proto.shape.diagonal(), best.relative);
            let chord = best.relative * proto.shape.diagonal();
            parts.push((proto.id.0.clone(), proto.name.clone(), chord));
        }
        let report = BudgetReport {
            target,
            triangles: best.triangles,
            relative_chord: best.relative,
            per_part: false,
            evaluations: samples.len(),
            reached,
            parts,
            elapsed: started.elapsed(),
        };
        info!(
            relative = best.relative,
            triangles = best.triangles,
            evaluations = samples.len(),
            reached,
            "budget fitted"
        );
        Ok((fitted, report))
    }

    /// Each part of `selected` given the relative chord at which its own mesh has about
    /// `count.triangles` triangles — each part searched on its own, in parallel, as a budget
    /// is — kept with the part (as `--relative` would be) and meshed. `count.base` gives the
    /// other parameters. Parts no chord brings within 5 % keep the closest and are named in
    /// the report's warnings.
    pub fn tessellate_to_triangles(
        &self,
        scene: &mut Scene,
        selected: &[usize],
        count: &PartCount,
        uv: Option<&crate::uv::UvChange>,
        progress: &Progress,
        on_part: &(dyn Fn(usize, usize, usize) + Sync),
    ) -> Result<(
        Vec<Option<std::sync::Arc<cadmesh_geometry::mesh::Mesh>>>,
        super::TessellationReport,
    )> {
        let (target, base) = (count.triangles, count.base.as_ref());
        budget::validate(target).map_err(|e| Error::InvalidOption(format!("part {e}")))?;
        if let Some(base) = base {
            base.validate()?;
        }
        let started = Instant::now();
        let _span = info_span!("part budgets", scene = %scene.id, target).entered();
        let based: Vec<Prototype> = scene
            .prototypes
            .iter()
            .map(|p| Prototype {
                params: base.copied().unwrap_or(p.params),
                ..p.clone()
            })
            .collect();
        let fitted = self.in_parallel(scene, selected, &|_, _, _| {}, &|i| {
            let proto = &based[i];
            budget::search(target, relative_chord(proto), |r| {
                if progress.should_stop() {
                    return Err(Error::Cancelled);
                }
                Ok(self.count_part(proto, r, progress))
            })
        });
        if progress.should_stop() {
            return Err(Error::Cancelled);
        }
        let mut chosen = std::collections::HashMap::new();
        let mut report = BudgetReport {
            target,
            triangles: 0,
            relative_chord: 0.0,
            per_part: true,
            evaluations: 0,
            reached: true,
            parts: Vec::new(),
            elapsed: Default::default(),
        };
        let mut warnings = Vec::new();
        let mut relatives = Vec::new();
        for (i, found) in fitted.into_iter().enumerate() {
            let Some(found) = found else { continue };
            let (best, samples) = found?;
            let proto = &based[i];
            let reached = (best.triangles as f64 / target as f64 - 1.0).abs() <= budget::TOLERANCE;
            if !reached {
                report.reached = false;
                warnings.push(format!(
                    "part '{}' ({}): {target} triangles asked, the closest any chord gives is {}",
                    proto.name, proto.id, best.triangles
                ));
            }
            let params = budget::params_at(&proto.params, proto.shape.diagonal(), best.relative);
            chosen.insert(proto.id.0.clone(), params);
            report.triangles += best.triangles;
            report.evaluations += samples.len();
            relatives.push(best.relative);
            report.parts.push((
                proto.id.0.clone(),
                proto.name.clone(),
                best.relative * proto.shape.diagonal(),
            ));
        }
        relatives.sort_by(f64::total_cmp);
        report.relative_chord = relatives.get(relatives.len() / 2).copied().unwrap_or(0.0);
        report.elapsed = started.elapsed();
        info!(
            parts = chosen.len(),
            triangles = report.triangles,
            evaluations = report.evaluations,
            reached = report.reached,
            "part budgets fitted"
        );
        self.change_parts(scene, Some(selected), |proto| {
            if let Some(p) = chosen.get(&proto.id.0) {
                proto.params = *p;
            }
            Ok(())
        })?;
        let (meshes, mut tessellated) =
            self.tessellate(scene, selected, None, uv, progress, on_part)?;
        tessellated.warnings.extend(warnings);
        tessellated.budget = Some(report);
        Ok((meshes, tessellated))
    }

    /// Triangles the kernel makes for `proto` at `relative` chord (refined to it, as a real
    /// meshing would be). A part the kernel cannot mesh counts 0 (its meshing will say why);
    /// one whose estimate is over the engine's per-part limit counts as the limit, which
    /// sends the search coarser.
    fn count_part(&self, proto: &Prototype, relative: f64, progress: &Progress) -> u64 {
        let params = budget::params_at(&proto.params, proto.shape.diagonal(), relative);
        let kernel_params =
            match tessellation::resolve(&params, &proto.shape, self.limits.triangle_budget) {
                Ok(p) => p,
                Err(tessellation::ParamsError::BadShape { .. }) => return 0,
                Err(_) => return self.limits.triangle_budget,
            };
        let Ok(Some(brep)) = self.store.brep(&proto.brep) else {
            return 0;
        };
        let ticket = progress.ticket().cloned().unwrap_or_default();
        let part_progress = progress.child(Some(self.limits.part_time_budget));
        let counted = self.scheduler.run(&ticket, progress, || {
            self.mesh_to_tolerance(&brep, &kernel_params, &part_progress)
                .map_err(|e| stop_error(&part_progress, e))
        });
        match counted {
            Ok(Ok(refined)) => refined
                .raw
                .faces
                .iter()
                .map(|f| f.triangles.len() as u64)
                .sum(),
            Ok(Err(KernelError::TimedOut)) => self.limits.triangle_budget,
            _ => 0,
        }
    }
}

/// The part's chord as a fraction of its diagonal.
fn relative_chord(proto: &Prototype) -> f64 {
    match proto.params.chord {
        Chord::Relative(r) => r,
        Chord::Absolute(a) => {
            let d = proto.shape.diagonal();
            if d > 0.0 {
                a / d
            } else {
                0.002
            }
        }
    }
}
