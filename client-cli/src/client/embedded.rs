//! The engine in this process: the cache in `--data-dir`, OCCT in-process or in worker
//! processes (`--isolate`).

use super::{Client, Exported, OnPart, PartChange, Tessellated};
use crate::failure::{Failure, EXIT_OUTPUT};
use cadmesh_engine::engine::{ChartEdit, ExportOptions, Imported, MeshCheck};
use cadmesh_engine::export::{ExportError, Format};
use cadmesh_engine::import::ImportOptions;
use cadmesh_engine::profile::ExportProfile;
use cadmesh_engine::progress::Progress;
use cadmesh_engine::scene::{Scene, SceneId};
use cadmesh_engine::select::Selector;
use cadmesh_engine::stats::{self, MeshCounts, Stats};
use cadmesh_engine::store::SceneListing;
use cadmesh_engine::tessellation::TessellationParams;
use cadmesh_engine::uv::{PartCharts, UvChange};
use cadmesh_engine::{Engine, Error};
use cadmesh_geometry::mesh::Mesh;
use std::io::Write;
use std::path::Path;

/// A [`Client`] over an [`Engine`] in this process.
pub struct Embedded {
    engine: Engine,
}

impl Embedded {
    /// A client over `engine`.
    pub fn new(engine: Engine) -> Embedded {
        Embedded { engine }
    }

    /// The engine (to flush its cache when the command ends).
    pub fn engine(&self) -> &Engine {
        &self.engine
    }

    fn selected(scene: &Scene, selector: &Selector) -> Result<Vec<usize>, Failure> {
        Ok(selector.resolve(scene).map_err(Error::from)?)
    }

    /// `scene` as stored now: a command's copy may be older than what another process wrote.
    fn fresh(&self, scene: &Scene) -> Result<Scene, Failure> {
        Ok(self.engine.scene(&scene.id)?)
    }
}

impl Client for Embedded {
    fn job_queue(&mut self) -> Result<&mut dyn super::JobQueue, Failure> {
        Err(Failure::new(
            crate::failure::EXIT_USAGE,
            "jobs run on a farm: give --server URL (a cadmeshd started with --nats)",
        ))
    }

    fn fork(&self) -> Box<dyn Client + Send> {
        Box::new(Embedded::new(self.engine.clone()))
    }

    fn status(&mut self) -> Result<super::ServerStatus, Failure> {
        Err(Failure::new(
            crate::failure::EXIT_USAGE,
            "status reports on a running cadmeshd: give --server URL",
        ))
    }

    fn watch(
        &mut self,
        _id: &str,
        _on_watching: &mut dyn FnMut(),
        _on_change: &mut dyn FnMut(&super::SceneChange),
        _progress: &Progress,
    ) -> Result<(), Failure> {
        Err(Failure::new(
            crate::failure::EXIT_USAGE,
            "watch follows other clients' changes on a running cadmeshd: give --server URL",
        ))
    }

    fn import(
        &mut self,
        path: &Path,
        options: &ImportOptions,
        progress: &Progress,
    ) -> Result<Imported, Failure> {
        Ok(self.engine.import_file(path, options, progress)?)
    }

    fn scenes(&mut self) -> Result<Vec<SceneListing>, Failure> {
        Ok(self.engine.store().scenes()?)
    }

    fn scene(&mut self, id: &str) -> Result<Scene, Failure> {
        Ok(self.engine.scene(&SceneId(id.to_owned()))?)
    }

    fn save_profile(&mut self, scene: &str, profile: &ExportProfile) -> Result<(), Failure> {
        Ok(self
            .engine
            .save_profile(&SceneId(scene.to_owned()), profile)?)
    }

    fn profiles(&mut self, scene: &str) -> Result<Vec<ExportProfile>, Failure> {
        Ok(self.engine.profiles(&SceneId(scene.to_owned()))?)
    }

    fn delete_profile(&mut self, scene: &str, name: &str) -> Result<(), Failure> {
        Ok(self
            .engine
            .delete_profile(&SceneId(scene.to_owned()), name)?)
    }

    fn tessellate(
        &mut self,
        scene: &Scene,
        selector: &Selector,
        change: &PartChange,
        progress: &Progress,
        on_part: OnPart,
    ) -> Result<Tessellated, Failure> {
        let mut scene = self.fresh(scene)?;
        let selected = Self::selected(&scene, selector)?;
        let on_part = |done, total, _| on_part(done, total);
        let (meshes, report) = match change.part_triangles {
            Some(triangles) => self.engine.tessellate_to_triangles(
                &mut scene,
                &selected,
                &cadmesh_engine::budget::PartCount {
                    triangles,
                    base: change.params,
                },
                change.uv.as_ref(),
                progress,
                &on_part,
            ),
            None => self.engine.tessellate(
                &mut scene,
                &selected,
                change.params,
                change.uv.as_ref(),
                progress,
                &on_part,
            ),
        }?;
        let counts: Vec<Option<MeshCounts>> = meshes
            .iter()
            .map(|m| m.as_deref().map(MeshCounts::of))
            .collect();
        Ok(Tessellated {
            stats: stats::stats(&scene, &selected, &counts),
            failures: report.failures,
            warnings: report.warnings,
            meshed: report.meshed,
            cached: report.cached,
            seconds: report.elapsed.as_secs_f64(),
            uv: report.uv,
            budget: report.budget,
        })
    }

    fn check(
        &mut self,
        scene: &Scene,
        selector: &Selector,
        params: Option<&TessellationParams>,
        progress: &Progress,
    ) -> Result<MeshCheck, Failure> {
        let scene = self.fresh(scene)?;
        let selected = Self::selected(&scene, selector)?;
        Ok(self.engine.check(&scene, &selected, params, progress)?)
    }

    fn fit_budget(
        &mut self,
        scene: &Scene,
        target: u64,
        base: Option<&TessellationParams>,
        progress: &Progress,
    ) -> Result<cadmesh_engine::budget::BudgetReport, Failure> {
        let scene = self.fresh(scene)?;
        Ok(self.engine.fit_budget(&scene, target, base, progress)?.1)
    }

    fn stats(&mut self, scene: &Scene, selector: &Selector) -> Result<Stats, Failure> {
        let scene = self.fresh(scene)?;
        let selected = Self::selected(&scene, selector)?;
        Ok(self.engine.stats(&scene, &selected)?)
    }

    fn export(
        &mut self,
        scene: &Scene,
        format: Format,
        options: &ExportOptions,
        out: &mut std::fs::File,
        progress: &Progress,
    ) -> Result<Exported, Failure> {
        let scene = self.fresh(scene)?;
        let mut buffered = std::io::BufWriter::new(out);
        let written = self
            .engine
            .export_scene(
                &scene,
                format,
                options,
                &mut buffered,
                progress,
                &|_, _, _| {},
            )
            .and_then(|report| {
                buffered
                    .flush()
                    .map_err(|e| Error::Export(ExportError::Io(e)))?;
                Ok(Exported {
                    lod_triangles: report.lod_triangles,
                    lod_levels: report.lod_levels,
                    hidden: report.hidden,
                    structure: report.structure,
                    budget: report.budget,
                })
            });
        match written {
            // Writing here is writing the command's output file.
            Err(Error::Export(ExportError::Io(e))) => Err(Failure::new(
                EXIT_OUTPUT,
                format!("cannot write the output: {e}"),
            )),
            other => Ok(other?),
        }
    }

    fn mesh(&mut self, scene: &Scene, part: usize, progress: &Progress) -> Result<Mesh, Failure> {
        let scene = self.fresh(scene)?;
        let mesh = self.engine.part_mesh_now(&scene, part, progress)?;
        Ok(Mesh::clone(&mesh))
    }

    fn charts(
        &mut self,
        scene: &Scene,
        part: usize,
        options: Option<&UvChange>,
        edit: Option<&ChartEdit>,
        progress: &Progress,
    ) -> Result<PartCharts, Failure> {
        let mut scene = self.fresh(scene)?;
        let mesh = self
            .engine
            .charts(&mut scene, part, options, edit, progress)?;
        Ok(PartCharts::of(part, &mesh, &scene.prototypes[part].uv))
    }
}
