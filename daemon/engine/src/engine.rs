//! [`Engine`]: the operations the CLI and the daemon share — import through the cache,
//! tessellate through the cache, export — over any [`Kernel`].

use crate::error::{Error, PartFailure, Result};
use crate::export::{self, ExportScene, Format};
use crate::import::{build_scene, ImportOptions};
use crate::kernel::{Kernel, KernelError};
use crate::progress::{Progress, StopReason};
use crate::scene::Scene;
use crate::source::StepSource;
use crate::store::Store;
use crate::tessellation::{self, TessellationParams};
use crate::uv::UvSettings;
use cadmesh_geometry::mesh::Mesh;
use cadmesh_geometry::uv;
use cadmesh_geometry::weld::weld_with_map;
use rayon::prelude::*;
use std::io::{Seek, Write};
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use tracing::{info, info_span};

/// Limits that keep one request from running away.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    /// Most triangles a part may be expected to get before meshing is refused.
    /// Default value: 5,000,000.
    pub triangle_budget: u64,
    /// Longest the kernel may mesh one part. Default value: 120 s.
    pub part_time_budget: Duration,
    /// Longest a STEP import may take; `None` for no limit. Default value: `None`.
    pub import_time_budget: Option<Duration>,
}

impl Default for Limits {
    fn default() -> Self {
        Limits {
            triangle_budget: 5_000_000,
            part_time_budget: Duration::from_secs(120),
            import_time_budget: None,
        }
    }
}

/// Result of an import.
#[derive(Debug, Clone)]
pub struct Imported {
    /// The scene.
    pub scene: Scene,
    /// True when it came from the cache and the STEP reader did not run.
    pub cached: bool,
    /// Time spent.
    pub elapsed: Duration,
    /// The kernel's phases and their wall time in seconds (empty when cached).
    pub phases: Vec<(String, f64)>,
}

/// What tessellating a scene did, per part.
#[derive(Debug, Clone, Default)]
pub struct TessellationReport {
    /// Per prototype: its mesh's triangle count (0 when it failed or is empty).
    pub triangles: Vec<usize>,
    /// Parts whose mesh came from the cache.
    pub cached: usize,
    /// Parts meshed now.
    pub meshed: usize,
    /// Parts that failed, with the message naming each.
    pub failures: Vec<String>,
    /// Notes worth showing (failed faces, open shells).
    pub warnings: Vec<String>,
    /// Wall time.
    pub elapsed: Duration,
}

/// The engine: a kernel plus the cache.
#[derive(Clone)]
pub struct Engine {
    kernel: Arc<dyn Kernel>,
    store: Store,
    limits: Limits,
    /// Serializes read-modify-write of scene records: two clients tuning different parts of one
    /// scene at once must both keep their changes.
    scene_writes: Arc<std::sync::Mutex<()>>,
}

impl Engine {
    /// An engine over `kernel` and `store`.
    pub fn new(kernel: Arc<dyn Kernel>, store: Store, limits: Limits) -> Engine {
        Engine {
            kernel,
            store,
            limits,
            scene_writes: Arc::new(std::sync::Mutex::new(())),
        }
    }

    /// The cache.
    pub fn store(&self) -> &Store {
        &self.store
    }

    /// The kernel's version.
    pub fn kernel_version(&self) -> String {
        self.kernel.version()
    }

    /// Imports a file: from the cache when its content was imported before with the same
    /// options, else through the kernel (and then cached).
    pub fn import_file(
        &self,
        path: &Path,
        options: &ImportOptions,
        progress: &Progress,
    ) -> Result<Imported> {
        let source = StepSource::read(path)?;
        self.import_source(source, options, progress)
    }

    /// Imports checked bytes.
    pub fn import_source(
        &self,
        source: StepSource,
        options: &ImportOptions,
        progress: &Progress,
    ) -> Result<Imported> {
        let started = Instant::now();
        let id = options.scene_id(&source.hash);
        let _span = info_span!("import", file = %source.name, scene = %id).entered();
        if let Some(scene) = self.store.scene(&id)? {
            info!(parts = scene.prototypes.len(), "scene found in the cache");
            return Ok(Imported {
                scene,
                cached: true,
                elapsed: started.elapsed(),
                phases: Vec::new(),
            });
        }
        let import_progress = progress.child(self.limits.import_time_budget);
        let doc = self
            .kernel
            .read_step(&source.data, &source.name, &import_progress)
            .map_err(|e| match stop_error(&import_progress, e) {
                KernelError::Cancelled => Error::Cancelled,
                e => Error::Import {
                    file: source.name.clone(),
                    source: e,
                },
            })?;
        let phases = doc.phases.clone();
        let (scene, breps) = build_scene(
            id,
            &source.name,
            doc,
            options,
            TessellationParams::default(),
        )?;
        self.store.put_scene(&scene, &breps)?;
        info!(
            parts = scene.prototypes.len(),
            nodes = scene.nodes.len(),
            elapsed_ms = started.elapsed().as_millis() as u64,
            phases = ?phases,
            "imported"
        );
        Ok(Imported {
            scene,
            cached: false,
            elapsed: started.elapsed(),
            phases,
        })
    }

    /// The scene with `id` from the cache.
    pub fn scene(&self, id: &crate::scene::SceneId) -> Result<Scene> {
        self.store
            .scene(id)?
            .ok_or_else(|| Error::UnknownScene(id.0.clone()))
    }

    /// Sets the tessellation parameters of the given prototypes (all when `parts` is None) and
    /// stores the scene, so later exports use them. `scene` is refreshed from the store first,
    /// so concurrent changes to other parts are kept.
    pub fn set_params(
        &self,
        scene: &mut Scene,
        parts: Option<&[usize]>,
        params: TessellationParams,
    ) -> Result<()> {
        params.validate()?;
        let _writing = self.scene_writes.lock().unwrap_or_else(|p| p.into_inner());
        // Start from the stored record: another client may have changed other parts since
        // `scene` was read.
        if let Some(latest) = self.store.scene(&scene.id)? {
            *scene = latest;
        }
        match parts {
            Some(parts) => {
                for &p in parts {
                    if let Some(proto) = scene.prototypes.get_mut(p) {
                        proto.params = params;
                    }
                }
            }
            None => scene.prototypes.iter_mut().for_each(|p| p.params = params),
        }
        self.store.update_scene(scene)?;
        Ok(())
    }

    /// Changes the UV settings of the given prototypes (all when `parts` is None) with
    /// `change`, and stores the scene; like [`Engine::set_params`], a locked read-modify-write
    /// of the stored record.
    pub fn set_uv(
        &self,
        scene: &mut Scene,
        parts: Option<&[usize]>,
        change: impl Fn(&mut UvSettings),
    ) -> Result<()> {
        let _writing = self.scene_writes.lock().unwrap_or_else(|p| p.into_inner());
        if let Some(latest) = self.store.scene(&scene.id)? {
            *scene = latest;
        }
        let all: Vec<usize> = (0..scene.prototypes.len()).collect();
        for &p in parts.unwrap_or(&all) {
            if let Some(proto) = scene.prototypes.get_mut(p) {
                change(&mut proto.uv);
                proto
                    .uv
                    .options
                    .validate()
                    .map_err(|e| Error::UvOptions(e.to_string()))?;
            }
        }
        self.store.update_scene(scene)?;
        Ok(())
    }

    /// Prototype `part`'s mesh with UVs: asking for its charts turns its UVs on (whatever an
    /// earlier `--no-uv` chose), then it is meshed and unwrapped unless cached.
    pub fn uv_mesh(
        &self,
        scene: &mut Scene,
        part: usize,
        progress: &Progress,
    ) -> Result<Arc<Mesh>> {
        if !scene.prototypes.get(part).is_some_and(|p| p.uv.enabled) {
            self.set_uv(scene, Some(&[part]), |s| s.enabled = true)?;
        }
        self.part_mesh_now(scene, part, progress)
    }

    /// Prototype `part`'s mesh at its current settings, from the cache or meshed now.
    pub fn part_mesh_now(
        &self,
        scene: &Scene,
        part: usize,
        progress: &Progress,
    ) -> Result<Arc<Mesh>> {
        let (mut meshes, _) = self.meshes_of(scene, Some(&[part]), progress, &|_, _| {})?;
        meshes
            .get_mut(part)
            .and_then(Option::take)
            .ok_or_else(|| Error::UnknownPart {
                scene: scene.id.0.clone(),
                part: part.to_string(),
            })
    }

    /// Applies a user's chart edit to prototype `part` and returns its new mesh. Chart ids are
    /// those of the part's current mesh. A merge that cannot flatten as one chart is undone
    /// (earlier edits stay) and reported as [`Error::UnmergeableCharts`].
    pub fn edit_charts(
        &self,
        scene: &mut Scene,
        part: usize,
        edit: &ChartEdit,
        progress: &Progress,
    ) -> Result<Arc<Mesh>> {
        let mesh_of = |scene: &mut Scene| self.uv_mesh(scene, part, progress);
        let part_id = scene.prototypes[part].id.0.clone();
        let current = mesh_of(scene)?;
        let charts = uv::metrics::charts(&current);
        let faces_of = |ids: &[u32]| -> Result<Vec<u32>> {
            let mut faces = Vec::new();
            for &id in ids {
                let chart = charts
                    .iter()
                    .find(|c| c.id == id)
                    .ok_or(Error::UnknownChart {
                        part: part_id.clone(),
                        chart: id,
                        count: charts.len(),
                    })?;
                faces.extend(&chart.faces);
            }
            Ok(faces)
        };
        let before = scene.prototypes[part].uv.edits.clone();
        match edit {
            ChartEdit::Merge(ids) => {
                let faces = faces_of(ids)?;
                self.set_uv(scene, Some(&[part]), |s| s.edits.merge(&faces))?;
                let mesh = mesh_of(scene)?;
                let apart = uv::metrics::charts(&mesh)
                    .iter()
                    .filter(|c| c.faces.iter().any(|f| faces.contains(f)))
                    .count();
                if apart > 1 {
                    self.set_uv(scene, Some(&[part]), |s| s.edits = before.clone())?;
                    return Err(Error::UnmergeableCharts {
                        part: part_id,
                        charts: ids.clone(),
                    });
                }
                Ok(mesh)
            }
            ChartEdit::Split(ids) => {
                let faces = faces_of(ids)?;
                self.set_uv(scene, Some(&[part]), |s| s.edits.split(&faces))?;
                mesh_of(scene)
            }
            ChartEdit::Reset => {
                self.set_uv(scene, Some(&[part]), |s| s.edits = Default::default())?;
                mesh_of(scene)
            }
        }
    }

    /// The mesh of every prototype at its current parameters, from the cache or meshed now (in
    /// parallel). A part that fails is reported and left without a mesh; the call fails only
    /// when no part could be meshed, or when cancelled. `on_part(done, total)` is called as
    /// parts finish.
    pub fn meshes(
        &self,
        scene: &Scene,
        progress: &Progress,
        on_part: &(dyn Fn(usize, usize) + Sync),
    ) -> Result<(Vec<Option<Arc<Mesh>>>, TessellationReport)> {
        self.meshes_of(scene, None, progress, on_part)
    }

    /// [`Engine::meshes`] for the prototypes in `selection` only (all when `None`); the others
    /// come back as `None`.
    pub fn meshes_of(
        &self,
        scene: &Scene,
        selection: Option<&[usize]>,
        progress: &Progress,
        on_part: &(dyn Fn(usize, usize) + Sync),
    ) -> Result<(Vec<Option<Arc<Mesh>>>, TessellationReport)> {
        let started = Instant::now();
        let _span =
            info_span!("tessellate", scene = %scene.id, parts = scene.prototypes.len()).entered();
        let done = AtomicUsize::new(0);
        let mut chosen = vec![selection.is_none(); scene.prototypes.len()];
        for &i in selection.unwrap_or(&[]) {
            if let Some(c) = chosen.get_mut(i) {
                *c = true;
            }
        }
        let total = chosen.iter().filter(|&&c| c).count();
        let results: Vec<PartOutcome> = scene
            .prototypes
            .par_iter()
            .zip(chosen.par_iter())
            .map(|(proto, &chosen)| {
                if !chosen {
                    return PartOutcome::Empty;
                }
                let outcome = self.part_mesh(proto, progress);
                on_part(done.fetch_add(1, Ordering::Relaxed) + 1, total);
                outcome
            })
            .collect();
        if progress.stop_reason() == Some(StopReason::Cancelled) {
            return Err(Error::Cancelled);
        }

        let mut report = TessellationReport::default();
        let mut first_kind = None;
        let mut meshes = Vec::with_capacity(results.len());
        for (proto, outcome) in scene.prototypes.iter().zip(results) {
            match outcome {
                PartOutcome::Mesh { mesh, cached } => {
                    if cached {
                        report.cached += 1;
                    } else {
                        report.meshed += 1;
                    }
                    if mesh.failed_faces > 0 {
                        report.warnings.push(format!(
                            "part '{}' ({}): {} of {} faces could not be triangulated",
                            proto.name, proto.id, mesh.failed_faces, mesh.face_count
                        ));
                    }
                    report.triangles.push(mesh.triangle_count());
                    meshes.push(Some(mesh));
                }
                PartOutcome::Empty => {
                    report.triangles.push(0);
                    meshes.push(None);
                }
                PartOutcome::Failed(e) => {
                    if let Error::Part { kind, .. } = &e {
                        first_kind.get_or_insert(*kind);
                    }
                    // The report carries the failure to the caller, who decides how loudly to say it.
                    info!(part = %proto.id, name = %proto.name, error = %e, "part not tessellated");
                    report.failures.push(e.to_string());
                    report.triangles.push(0);
                    meshes.push(None);
                }
            }
        }
        if meshes.iter().all(Option::is_none) {
            if let Some(first) = report.failures.first() {
                return Err(Error::NothingMeshed {
                    file: scene.source_name.clone(),
                    kind: first_kind.unwrap_or(PartFailure::Kernel),
                    first: first.clone(),
                });
            }
        }
        report.elapsed = started.elapsed();
        info!(
            meshed = report.meshed,
            cached = report.cached,
            failed = report.failures.len(),
            elapsed_ms = report.elapsed.as_millis() as u64,
            "tessellated"
        );
        Ok((meshes, report))
    }

    /// The cached mesh of a prototype at its current parameters, without meshing.
    pub fn cached_mesh(&self, proto: &crate::scene::Prototype) -> Result<Option<Mesh>> {
        Ok(self.store.mesh(&proto.brep, &proto.params, &proto.uv)?)
    }

    fn part_mesh(&self, proto: &crate::scene::Prototype, progress: &Progress) -> PartOutcome {
        let part_err = |kind: PartFailure, reason: String| {
            PartOutcome::Failed(Error::Part {
                id: proto.id.0.clone(),
                name: proto.name.clone(),
                kind,
                reason,
            })
        };
        if proto.shape.faces() == 0 {
            return PartOutcome::Empty;
        }
        match self.store.mesh(&proto.brep, &proto.params, &proto.uv) {
            Ok(Some(mesh)) => {
                return PartOutcome::Mesh {
                    mesh: Arc::new(mesh),
                    cached: true,
                }
            }
            Ok(None) => {}
            Err(e) => return PartOutcome::Failed(e.into()),
        }
        let kernel_params =
            match tessellation::resolve(&proto.params, &proto.shape, self.limits.triangle_budget) {
                Ok(p) => p,
                Err(e) => return part_err(PartFailure::OverBudget, e.to_string()),
            };
        let brep = match self.store.brep(&proto.brep) {
            Ok(Some(b)) => b,
            Ok(None) => return PartOutcome::Failed(Error::MissingBrep(proto.name.clone())),
            Err(e) => return PartOutcome::Failed(e.into()),
        };
        let part_progress = progress.child(Some(self.limits.part_time_budget));
        let raw = match self.kernel.tessellate(&brep, &kernel_params, &part_progress) {
            Ok(raw) => raw,
            Err(e) => {
                return match stop_error(&part_progress, e) {
                    KernelError::TimedOut => part_err(PartFailure::OverTime, format!(
                        "meshing took longer than the {} s budget at chord tolerance {}; use a coarser tolerance",
                        self.limits.part_time_budget.as_secs_f64(),
                        kernel_params.deflection
                    )),
                    e @ KernelError::OutOfMemory { .. } => {
                        part_err(PartFailure::OutOfMemory, e.to_string())
                    }
                    e => part_err(PartFailure::Kernel, e.to_string()),
                }
            }
        };
        let (mut mesh, map) = weld_with_map(
            &raw,
            proto.params.angle_deg,
            kernel_params.deflection.max(1e-9),
        );
        if proto.uv.enabled && !mesh.triangles.is_empty() {
            let _span = info_span!("uv", part = %proto.id).entered();
            let unwrapped = uv::unwrap(&raw, &mesh, &map, &proto.uv.options, &proto.uv.edits);
            for w in &unwrapped.warnings {
                info!(part = %proto.id, name = %proto.name, "{w}");
            }
            mesh = unwrapped.mesh;
        }
        if let Err(e) = self
            .store
            .put_mesh(&proto.brep, &proto.params, &proto.uv, &mesh)
        {
            return PartOutcome::Failed(e.into());
        }
        PartOutcome::Mesh {
            mesh: Arc::new(mesh),
            cached: false,
        }
    }

    /// Writes `scene` with `meshes` (from [`Engine::meshes`]) as `format` to `out`.
    pub fn export(
        &self,
        scene: &Scene,
        meshes: &[Option<Arc<Mesh>>],
        format: Format,
        out: &mut (impl Write + Seek),
    ) -> Result<()> {
        let _span = info_span!("export", scene = %scene.id, ?format).entered();
        match format {
            Format::Glb => {
                let resolved = ExportScene::new(scene, meshes, 1.0);
                export::gltf::write_glb(&resolved, out)?;
            }
            Format::Fbx => {
                let resolved = ExportScene::new(scene, meshes, 0.01);
                export::fbx::write_fbx(&resolved, out)?;
            }
        }
        Ok(())
    }
}

/// A user's change to a part's charts.
#[derive(Debug, Clone, PartialEq)]
pub enum ChartEdit {
    /// Make these charts one ("paint to merge").
    Merge(Vec<u32>),
    /// Give these charts back as one chart per B-rep face, never merged automatically.
    Split(Vec<u32>),
    /// Forget the part's merges and splits.
    Reset,
}

enum PartOutcome {
    Mesh { mesh: Arc<Mesh>, cached: bool },
    Empty,
    Failed(Error),
}

/// A kernel error, corrected by what the progress knows: a kernel that stopped because the
/// budget ran out says "cancelled"; the progress knows it was the budget.
fn stop_error(progress: &Progress, e: KernelError) -> KernelError {
    match progress.stop_reason() {
        Some(StopReason::TimedOut) => KernelError::TimedOut,
        Some(StopReason::Cancelled) => KernelError::Cancelled,
        None => e,
    }
}
