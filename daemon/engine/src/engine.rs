//! [`Engine`]: the operations the CLI and the daemon share — import through the cache,
//! tessellate through the cache, export — over any [`Kernel`].

use crate::error::{Error, PartFailure, Result};
use crate::export::structure::{StructureOptions, StructureReport};
use crate::export::{self, ExportScene, Format};
use crate::import::{build_scene, ImportOptions};
use crate::kernel::{ImportedDocument, Kernel, KernelError};
use crate::lod::LodChain;
use crate::progress::{Progress, StopReason};
use crate::scene::Scene;
use crate::schedule::{Class, Scheduler, Ticket};
use crate::source::StepSource;
use crate::split::{self, Route};
use crate::stats::{self, MeshCounts, Stats};
use crate::store::Store;
use crate::tessellation::{self, TessellationParams};
use crate::uv::{UvChange, UvSettings};
use cadmesh_geometry::mesh::Mesh;
use cadmesh_geometry::uv;
use cadmesh_geometry::weld::weld_with_map;
use std::collections::HashMap;
use std::io::{Seek, Write};
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tracing::{info, info_span, warn};

mod budget;
mod check;
mod lod;
mod profile;
mod refine;
mod streaming;
pub use check::{MeshCheck, PartCheck};
pub use lod::{LevelMade, Lods};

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
    /// Smallest file (bytes) read part by part when the engine has a part reader; smaller
    /// ones cost more to split (a scan, a translation start per part) than they save.
    /// Default value: [`split::MIN_SPLIT_BYTES`] (4 MB).
    pub split_from_bytes: usize,
}

impl Default for Limits {
    fn default() -> Self {
        Limits {
            triangle_budget: 5_000_000,
            part_time_budget: Duration::from_secs(120),
            import_time_budget: None,
            split_from_bytes: split::MIN_SPLIT_BYTES,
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
    /// The UV step's time and work, summed over the parts meshed now.
    pub uv: cadmesh_geometry::uv::UnwrapProfile,
    /// With levels of detail: triangles per level, LOD0 first, each prototype once.
    pub lod_triangles: Vec<u64>,
    /// With levels of detail: how each level after LOD0 was made.
    pub lod_levels: Vec<LevelMade>,
    /// With hidden-geometry removal: what it found.
    pub hidden: Option<crate::hidden::HiddenReport>,
    /// With splitting, flattening or merging: what the output's structure became.
    pub structure: Option<StructureReport>,
    /// With a triangle budget: the error chosen and the count it gave.
    pub budget: Option<crate::budget::BudgetReport>,
    /// Wall time.
    pub elapsed: Duration,
}

/// What an export makes beyond each part's LOD0.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ExportOptions {
    /// Levels of detail after LOD0.
    pub lods: Option<LodChain>,
    /// Hidden-geometry removal.
    pub hidden: crate::hidden::HiddenOptions,
    /// Faces split by colour, the hierarchy flattened, parts merged.
    pub structure: StructureOptions,
    /// Triangles the scene should draw (each occurrence counted): every part's chord becomes
    /// the one relative error that gives about this many.
    pub target_triangles: Option<u64>,
}

/// What changes between the resolved scene and the file: hidden nodes tagged, the structure
/// reshaped.
#[derive(Debug, Clone, Copy, Default)]
pub struct Reshape<'a> {
    /// Per scene node, whether hidden-geometry removal tags it.
    pub hidden_tags: Option<&'a [bool]>,
    /// Split, flatten, merge.
    pub structure: StructureOptions,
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
    /// Who runs next when more units of kernel work wait than there are slots.
    scheduler: Scheduler,
    /// The kernel that reads a large file's parts, several at once ([`crate::split`]): the
    /// kernel itself when it reads concurrently (worker processes), else one given with
    /// [`Engine::with_part_reader`]; none, and every file is read whole.
    part_reader: Option<Arc<dyn Kernel>>,
}

impl Engine {
    /// An engine over `kernel` and `store`, running as many units of kernel work at once as
    /// the machine has cores.
    pub fn new(kernel: Arc<dyn Kernel>, store: Store, limits: Limits) -> Engine {
        let cores = std::thread::available_parallelism().map_or(2, |n| n.get());
        Engine::with_scheduler(kernel, store, limits, Scheduler::new(cores, usize::MAX))
    }

    /// An engine whose kernel work takes turns through `scheduler` (its slots should match the
    /// kernel's own parallelism, e.g. a worker pool's size).
    pub fn with_scheduler(
        kernel: Arc<dyn Kernel>,
        store: Store,
        limits: Limits,
        scheduler: Scheduler,
    ) -> Engine {
        Engine {
            part_reader: (kernel.concurrent_reads() > 1).then(|| kernel.clone()),
            kernel,
            store,
            limits,
            scene_writes: Arc::new(std::sync::Mutex::new(())),
            scheduler,
        }
    }

    /// This engine, with large files read part by part through `reader` (worker processes
    /// beside an in-process kernel; even one keeps each read's memory to one part's), or
    /// always whole when `None`.
    pub fn with_part_reader(mut self, reader: Option<Arc<dyn Kernel>>) -> Engine {
        self.part_reader = reader;
        self
    }

    /// The scheduler of kernel work.
    pub fn scheduler(&self) -> &Scheduler {
        &self.scheduler
    }

    /// Fails with [`Error::Superseded`] when the request `progress` works for was superseded
    /// by a newer one with the same key.
    fn check_current(&self, progress: &Progress) -> Result<()> {
        match progress.ticket() {
            Some(t) if self.scheduler.is_superseded(t) => Err(Error::Superseded),
            _ => Ok(()),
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
        mut source: StepSource,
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
        crate::structure_scan::check(&source.data).map_err(|problem| Error::Structure {
            file: source.name.clone(),
            problem,
        })?;
        let unset = unset_self_references(&mut source);
        let streaming =
            streaming::Streaming::new(&self.store, &id, &source.name, options, progress, started);
        let imported = self.import_new(&source, &id, unset, options, progress, &streaming);
        if imported.is_err() && streaming.first_available().is_some() {
            if let Err(e) = self.store.forget_import(&id) {
                warn!(error = %e, "cannot remove the parts of a failed import");
            }
        }
        imported
    }

    /// Reads a file not in the cache and stores its scene; `streaming` stores its parts as
    /// they are read, when it is read part by part, and knows when the import started.
    fn import_new(
        &self,
        source: &StepSource,
        id: &crate::scene::SceneId,
        unset: Vec<String>,
        options: &ImportOptions,
        progress: &Progress,
        streaming: &streaming::Streaming<'_>,
    ) -> Result<Imported> {
        let started = streaming.started();
        // An import is one unit of bulk work, whoever asks.
        let ticket = Ticket {
            class: Class::Bulk,
            ..progress.ticket().cloned().unwrap_or_default()
        };
        let budget = self
            .limits
            .import_time_budget
            .map(|cap| crate::import::read_budget(source.data.len(), cap));
        let import_progress = progress.child(None);
        // The file's share of the budget counts from when its read starts: time spent queued
        // behind other bulk work is not the file's slowness.
        let budget_started = std::sync::Once::new();
        let start_budget = || budget_started.call_once(|| import_progress.set_budget(budget));
        let (doc, route) = self
            .read(source, &ticket, &import_progress, &start_budget, &|done| {
                streaming.part_read(done)
            })
            .map_err(Error::from)?
            .map_err(|e| match stop_error(&import_progress, e) {
                KernelError::Cancelled => Error::Cancelled,
                KernelError::TimedOut => Error::ReadTooSlow {
                    file: source.name.clone(),
                    megabytes: source.data.len() as f64 / 1e6,
                    budget: budget.unwrap_or_default(),
                    cap: self.limits.import_time_budget.unwrap_or_default(),
                },
                e => Error::Import {
                    file: source.name.clone(),
                    source: e,
                },
            })?;
        let mut doc = doc;
        doc.warnings.splice(0..0, unset);
        if let Some(first) = streaming.first_available() {
            doc.phases.push((
                "first part available (wall)".to_owned(),
                first.as_secs_f64(),
            ));
            doc.phases.push((
                "parts stored as read".to_owned(),
                streaming.spent().as_secs_f64(),
            ));
        }
        // The kernel tries every external document; those whose names cannot be files are
        // documents of another kind (no part is missing for them).
        let (names, not_files): (Vec<String>, Vec<String>) =
            std::mem::take(&mut doc.missing_references)
                .into_iter()
                .partition(|n| crate::external_refs::looks_like_file(n));
        for name in not_files {
            doc.warnings.push(format!(
                "{} names an external document {name:?} that is not a file name; ignored",
                source.name
            ));
        }
        if !names.is_empty() {
            if !options.allow_missing_references {
                return Err(Error::MissingReferences {
                    file: source.name.clone(),
                    names,
                });
            }
            warn!(missing = ?names, "referenced files missing, imported without them");
            doc.warnings.push(format!(
                "{} refers to files that are not beside it, imported as empty nodes: {}",
                source.name,
                names.join(", ")
            ));
        }
        let phases = doc.phases.clone();
        let route = route.describe();
        let (mut scene, breps) = build_scene(
            id.clone(),
            &source.name,
            doc,
            options,
            TessellationParams::default(),
        )?;
        scene.source_bytes = source.raw_bytes;
        scene.reader = route;
        scene.imported_at = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_secs());
        self.store.put_scene(&scene, &breps)?;
        info!(
            parts = scene.prototypes.len(),
            nodes = scene.nodes.len(),
            elapsed_ms = started.elapsed().as_millis() as u64,
            phases = ?phases,
            reader = %scene.reader,
            "imported"
        );
        Ok(Imported {
            scene,
            cached: false,
            elapsed: started.elapsed(),
            phases,
        })
    }

    /// Translates a file: part by part when it is large, the engine has a part reader and the
    /// file splits ([`crate::split`]), else whole; with the route taken and why. The whole
    /// file is one unit of `ticket`'s work for the scheduler, a file by parts one unit per
    /// part, so that interactive work runs between them (`start_budget` is called as the first
    /// unit starts).
    fn read(
        &self,
        source: &StepSource,
        ticket: &Ticket,
        progress: &Progress,
        start_budget: &(dyn Fn() + Sync),
        on_read: &split::OnRead,
    ) -> std::result::Result<
        std::result::Result<(ImportedDocument, Route), KernelError>,
        crate::schedule::Refusal,
    > {
        let why = match &self.part_reader {
            None => "one reader, nothing to read parts on in parallel".to_owned(),
            Some(_) if !source.references.is_empty() => "it refers to other files".to_owned(),
            Some(_) if source.data.len() < self.limits.split_from_bytes => format!(
                "smaller than the {} bytes a file is split from",
                self.limits.split_from_bytes
            ),
            Some(reader) => {
                let workers = reader.concurrent_reads();
                let unit = |read: &dyn Fn() -> split::PartRead| -> split::PartRead {
                    let run = self.scheduler.run(ticket, progress, || {
                        start_budget();
                        read()
                    });
                    // Refused while waiting: the import was stopped (stop_error says why).
                    run.unwrap_or(Err(KernelError::Cancelled))
                };
                let by_parts = split::read_by_parts(
                    reader.as_ref(),
                    &source.data,
                    &source.name,
                    workers,
                    progress,
                    &unit,
                    on_read,
                );
                match by_parts {
                    Err(e) => return Ok(Err(e)),
                    Ok(Ok(read)) => return Ok(Ok(read)),
                    Ok(Err(why)) => why,
                }
            }
        };
        info!(reason = %why, "read whole");
        let doc = self.scheduler.run(ticket, progress, || {
            start_budget();
            self.kernel
                .read_step(&source.data, &source.name, &source.references, progress)
        })?;
        Ok(doc.map(|doc| (doc, Route::Whole(why))))
    }

    /// The scene with `id` from the cache; a scene still being imported is refused as such
    /// (what needs the whole scene, an export or an edit, waits for its import to end).
    pub fn scene(&self, id: &crate::scene::SceneId) -> Result<Scene> {
        match self.scene_so_far(id)? {
            (scene, None) => Ok(scene),
            (_, Some(state)) => Err(Error::StillImporting {
                scene: id.0.clone(),
                state,
            }),
        }
    }

    /// The scene with `id`, or while it is being imported part by part the parts read so far
    /// and how far the import is: for what only looks at parts (a listing, a part's mesh).
    pub fn scene_so_far(
        &self,
        id: &crate::scene::SceneId,
    ) -> Result<(Scene, Option<crate::store::ImportState>)> {
        if let Some(scene) = self.store.scene(id)? {
            return Ok((scene, None));
        }
        match self.store.importing_scene(id)? {
            Some((scene, state)) => Ok((scene, Some(state))),
            None => Err(Error::UnknownScene(id.0.clone())),
        }
    }

    /// Sets the tessellation parameters of the given prototypes (all when `parts` is None) and
    /// stores the scene, so later exports use them. See [`Engine::change_parts`].
    pub fn set_params(
        &self,
        scene: &mut Scene,
        parts: Option<&[usize]>,
        params: TessellationParams,
    ) -> Result<()> {
        params.validate()?;
        self.change_parts(scene, parts, |proto| {
            proto.params = params;
            Ok(())
        })
    }

    /// Changes the UV settings of the given prototypes (all when `parts` is None) with
    /// `change`, and stores the scene; options out of range change nothing. See
    /// [`Engine::change_parts`].
    pub fn set_uv(
        &self,
        scene: &mut Scene,
        parts: Option<&[usize]>,
        change: impl Fn(&mut UvSettings),
    ) -> Result<()> {
        self.change_parts(scene, parts, |proto| {
            change(&mut proto.uv);
            Ok(proto.uv.options.validate()?)
        })
    }

    /// A read-modify-write of the stored scene under a lock: `change` is applied to the given
    /// prototypes (all when `parts` is None) of the *stored* record — another client may have
    /// changed other parts since `scene` was read — and the result is stored and given back in
    /// `scene`. All or nothing: when `change` fails for any part, or a part index is out of
    /// range, nothing is written; a scene no longer stored (deleted meanwhile) is
    /// [`Error::UnknownScene`] and is not written back.
    fn change_parts(
        &self,
        scene: &mut Scene,
        parts: Option<&[usize]>,
        change: impl Fn(&mut crate::scene::Prototype) -> Result<()>,
    ) -> Result<()> {
        let _writing = self.scene_writes.lock().unwrap_or_else(|p| p.into_inner());
        let gone = || Error::UnknownScene(scene.id.0.clone());
        let mut latest = self.store.scene(&scene.id)?.ok_or_else(gone)?;
        let all: Vec<usize> = (0..latest.prototypes.len()).collect();
        for &p in parts.unwrap_or(&all) {
            let proto = latest
                .prototypes
                .get_mut(p)
                .ok_or_else(|| Error::UnknownPart {
                    scene: scene.id.0.clone(),
                    part: p.to_string(),
                })?;
            change(proto)?;
        }
        if !self.store.update_scene(&latest)? {
            return Err(gone());
        }
        *scene = latest;
        Ok(())
    }

    /// Gives the prototypes `selected` new tessellation parameters and UV settings (each
    /// `None` keeps theirs) and meshes them, from the cache where it can: what a client's
    /// "re-tessellate these parts" asks. See [`Engine::meshes_of`] for the outcome.
    pub fn tessellate(
        &self,
        scene: &mut Scene,
        selected: &[usize],
        params: Option<TessellationParams>,
        uv: Option<&UvChange>,
        progress: &Progress,
        on_part: &(dyn Fn(usize, usize, usize) + Sync),
    ) -> Result<(Vec<Option<Arc<Mesh>>>, TessellationReport)> {
        // A request superseded while it waited to start changes nothing.
        self.check_current(progress)?;
        if let Some(params) = params {
            self.set_params(scene, Some(selected), params)?;
        }
        if let Some(uv) = uv {
            let changes = selected
                .iter()
                .any(|&p| scene.prototypes.get(p).is_some_and(|x| uv.changes(&x.uv)));
            if changes {
                self.set_uv(scene, Some(selected), |s| uv.apply(s))?;
            }
        }
        self.meshes_of(scene, Some(selected), progress, on_part)
    }

    /// Prototype `part`'s mesh after a client's chart request: `options` applied to its UV
    /// settings, then `edit` (see [`Engine::edit_charts`]). With neither, asking for the
    /// charts turns the part's UVs on; with options only, they decide (they may turn UVs off).
    pub fn charts(
        &self,
        scene: &mut Scene,
        part: usize,
        options: Option<&UvChange>,
        edit: Option<&ChartEdit>,
        progress: &Progress,
    ) -> Result<Arc<Mesh>> {
        if let Some(options) = options {
            if scene
                .prototypes
                .get(part)
                .is_some_and(|p| options.changes(&p.uv))
            {
                self.set_uv(scene, Some(&[part]), |s| options.apply(s))?;
            }
        }
        match (edit, options) {
            (Some(edit), _) => self.edit_charts(scene, part, edit, progress),
            (None, Some(_)) => self.part_mesh_now(scene, part, progress),
            (None, None) => self.uv_mesh(scene, part, progress),
        }
    }

    /// Writes `scene` as `format` to `out`, meshing (or taking from the cache) every part at
    /// its own settings first; then, as `options` ask, hidden geometry found and removed (or
    /// tagged) and the levels of detail after LOD0 made. `on_part(done, total, part)` as parts
    /// are ready (level after level).
    pub fn export_scene(
        &self,
        scene: &Scene,
        format: Format,
        options: &ExportOptions,
        out: &mut (impl Write + Seek),
        progress: &Progress,
        on_part: &(dyn Fn(usize, usize, usize) + Sync),
    ) -> Result<TessellationReport> {
        options.validate().map_err(Error::InvalidOption)?;
        let budgeted = match options.target_triangles {
            Some(target) => Some(self.fit_budget(scene, target, None, progress)?),
            None => None,
        };
        let scene = budgeted.as_ref().map_or(scene, |(fitted, _)| fitted);
        let (mut meshes, mut report) = self.meshes(scene, progress, on_part)?;
        report.budget = budgeted.as_ref().map(|(_, r)| r.clone());
        let hidden = if options.hidden.is_on() {
            let _span =
                info_span!("hidden", scene = %scene.id, mode = ?options.hidden.mode).entered();
            progress.report("hidden", 0.0);
            let stop = || progress.should_stop();
            let threads = self.scheduler.slots();
            let found = crate::hidden::find(scene, &meshes, &options.hidden, threads, &stop)
                .ok_or(Error::Cancelled)?;
            let r = &found.report;
            info!(
                hidden = r.occurrences.len(),
                of = r.occurrences_before,
                faces = r.faces,
                rays = r.rays,
                elapsed_ms = r.elapsed.as_millis() as u64,
                "hidden geometry"
            );
            report.hidden = Some(found.report.clone());
            Some(found)
        } else {
            None
        };
        let removing = hidden.as_ref().filter(|h| !h.report.tag_only);
        let pruned = removing.map(|h| crate::hidden::prune(scene, &meshes, h));
        let scene = match pruned {
            Some((pruned, kept)) => {
                meshes = kept;
                std::borrow::Cow::Owned(pruned)
            }
            None => std::borrow::Cow::Borrowed(scene),
        };
        let mut levels = match options.lods.as_ref().filter(|c| c.is_chain()) {
            Some(chain) => {
                let levels = self.lods(&scene, &meshes, chain, progress, on_part)?;
                report.warnings.extend(levels.failures.iter().cloned());
                Some(levels)
            }
            None => None,
        };
        // Faces go after the levels are made: each level's UVs come from a whole LOD0.
        if let Some(h) = removing {
            crate::hidden::drop_faces(&mut meshes, h);
            for level in levels.iter_mut().flat_map(|l| l.levels.iter_mut()) {
                crate::hidden::drop_faces(level, h);
            }
        }
        if let Some(l) = &mut levels {
            l.recount(&meshes);
            report.lod_triangles = l.triangles.clone();
            report.lod_levels = l.made.clone();
        }
        let tags = hidden
            .as_ref()
            .filter(|h| h.report.tag_only)
            .map(|h| h.nodes.as_slice());
        let reshape = Reshape {
            hidden_tags: tags,
            structure: options.structure,
        };
        report.structure = self.export(&scene, &meshes, levels.as_ref(), &reshape, format, out)?;
        Ok(report)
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
        let proto = scene
            .prototypes
            .get(part)
            .ok_or_else(|| Error::UnknownPart {
                scene: scene.id.0.clone(),
                part: part.to_string(),
            })?;
        let _span = info_span!("mesh", scene = %scene.id, part = %proto.id).entered();
        let outcome = self.part_mesh(proto, progress);
        if progress.stop_reason() == Some(StopReason::Cancelled) {
            return Err(Error::Cancelled);
        }
        match outcome {
            PartOutcome::Mesh { mesh, .. } => Ok(mesh),
            PartOutcome::Empty => Err(Error::EmptyPart {
                id: proto.id.0.clone(),
                name: proto.name.clone(),
            }),
            PartOutcome::Failed(e) => Err(self.deleted_meanwhile(scene, e)),
        }
    }

    /// `e`, or [`Error::SceneDeleted`] when `e` is a part's B-rep missing from the cache because
    /// the scene itself went while the request held a copy of it (its B-reps are removed with
    /// it): another client's delete is NOT_FOUND, not a damaged cache.
    fn deleted_meanwhile(&self, scene: &Scene, e: Error) -> Error {
        let gone = || !self.store.has_scene(&scene.id).unwrap_or(true);
        if matches!(e, Error::MissingBrep(_)) && gone() {
            Error::SceneDeleted(scene.id.0.clone())
        } else {
            e
        }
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
        let part_id = scene
            .prototypes
            .get(part)
            .ok_or_else(|| Error::UnknownPart {
                scene: scene.id.0.clone(),
                part: part.to_string(),
            })?
            .id
            .0
            .clone();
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
            ChartEdit::Set(edits) => {
                self.set_uv(scene, Some(&[part]), |s| s.edits = edits.clone())?;
                mesh_of(scene)
            }
        }
    }

    /// The mesh of every prototype at its current parameters, from the cache or meshed now (in
    /// parallel). A part that fails is reported and left without a mesh; the call fails only
    /// when no part could be meshed, or when cancelled. `on_part(done, total, part)` is called as
    /// parts finish.
    pub fn meshes(
        &self,
        scene: &Scene,
        progress: &Progress,
        on_part: &(dyn Fn(usize, usize, usize) + Sync),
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
        on_part: &(dyn Fn(usize, usize, usize) + Sync),
    ) -> Result<(Vec<Option<Arc<Mesh>>>, TessellationReport)> {
        let started = Instant::now();
        let _span =
            info_span!("tessellate", scene = %scene.id, parts = scene.prototypes.len()).entered();
        let mut chosen = vec![selection.is_none(); scene.prototypes.len()];
        for &i in selection.unwrap_or(&[]) {
            if let Some(c) = chosen.get_mut(i) {
                *c = true;
            }
        }
        let todo: Vec<usize> = (0..scene.prototypes.len()).filter(|&i| chosen[i]).collect();
        // Prototypes with one B-rep, parameters and UV settings have one mesh: the first of
        // them makes it and the copies share it. Meshed side by side (they sort together),
        // each copy did all the work again, and one that finished meshing after another had
        // stored its chart plan replayed that plan: the output depended on timing.
        let mut first_of: HashMap<String, usize> = HashMap::new();
        let mut copies: Vec<Vec<usize>> = vec![Vec::new(); scene.prototypes.len()];
        let mut firsts = Vec::new();
        for &i in &todo {
            let p = &scene.prototypes[i];
            let key = Store::mesh_revision(&p.brep, &p.params, &p.uv);
            match first_of.get(&key) {
                Some(&first) => copies[first].push(i),
                None => {
                    first_of.insert(key, i);
                    firsts.push(i);
                }
            }
        }
        let done = AtomicUsize::new(0);
        let report =
            |part: usize| on_part(done.fetch_add(1, Ordering::Relaxed) + 1, todo.len(), part);
        // A first that failed: its copies are announced after their own attempts.
        let failed: Vec<std::sync::atomic::AtomicBool> = (0..scene.prototypes.len())
            .map(|_| Default::default())
            .collect();
        let announce = |_: usize, _: usize, i: usize| {
            report(i);
            if !failed[i].load(Ordering::Relaxed) {
                copies[i].iter().for_each(|&copy| report(copy));
            }
        };
        let mut results = self.for_parts(scene, &firsts, &announce, &|i| {
            let outcome = self.part_mesh(&scene.prototypes[i], progress);
            failed[i].store(matches!(outcome, PartOutcome::Failed(_)), Ordering::Relaxed);
            outcome
        });
        let mut again = Vec::new();
        for &first in &firsts {
            for &copy in &copies[first] {
                results[copy] = match &results[first] {
                    PartOutcome::Mesh { mesh, .. } => PartOutcome::Mesh {
                        mesh: mesh.clone(),
                        cached: true,
                        uv: None,
                    },
                    PartOutcome::Empty => PartOutcome::Empty,
                    // Its own attempt, and its own error.
                    PartOutcome::Failed(_) => {
                        again.push(copy);
                        continue;
                    }
                };
            }
        }
        if !again.is_empty() {
            let retried = self.for_parts(scene, &again, &|_, _, i| report(i), &|i| {
                self.part_mesh(&scene.prototypes[i], progress)
            });
            for (i, outcome) in retried.into_iter().enumerate() {
                if again.contains(&i) {
                    results[i] = outcome;
                }
            }
        }
        if progress.stop_reason() == Some(StopReason::Cancelled) {
            return Err(Error::Cancelled);
        }
        if results
            .iter()
            .any(|r| matches!(r, PartOutcome::Failed(Error::Superseded)))
        {
            return Err(Error::Superseded);
        }
        // The cache failing (a full disk) or the scene deleted meanwhile is no fault of the
        // part: the whole request fails with it, rather than report parts with no triangles.
        // (A scene still stored that lacks a B-rep is a damaged cache: reported with the part
        // like any other failure.)
        let mut results = results;
        if let Some(i) = results
            .iter()
            .position(|r| matches!(r, PartOutcome::Failed(Error::Store(_))))
        {
            if let PartOutcome::Failed(e) = results.swap_remove(i) {
                return Err(e);
            }
        }
        let lacks_brep = |r: &PartOutcome| matches!(r, PartOutcome::Failed(Error::MissingBrep(_)));
        if results.iter().any(lacks_brep) && !self.store.has_scene(&scene.id).unwrap_or(true) {
            return Err(Error::SceneDeleted(scene.id.0.clone()));
        }

        let mut report = TessellationReport::default();
        let mut first_kind = None;
        let mut meshes = Vec::with_capacity(results.len());
        for (proto, outcome) in scene.prototypes.iter().zip(results) {
            match outcome {
                PartOutcome::Mesh { mesh, cached, uv } => {
                    if let Some(uv) = uv {
                        report.uv.add(&uv);
                    }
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
                    if mesh.faces_over_tolerance > 0 {
                        report.warnings.push(format!(
                            "part '{}' ({}): {} of {} faces stay over the chord tolerance (a finer chord did not bring them within, or would cost too many triangles)",
                            proto.name, proto.id, mesh.faces_over_tolerance, mesh.face_count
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

    /// `mesh(i)` for each prototype `i` of `todo`, on a few threads; the others come back
    /// `Empty`. Parts are handed out largest first (by B-rep faces: a big part started last
    /// would finish alone), and each asks the scheduler for a slot when it needs the kernel
    /// (cached parts need none): the scheduler, not the order here, decides what runs while
    /// other requests wait too. `on_part(done, total, part)` as parts finish.
    fn for_parts(
        &self,
        scene: &Scene,
        todo: &[usize],
        on_part: &(dyn Fn(usize, usize, usize) + Sync),
        mesh: &(dyn Fn(usize) -> PartOutcome + Sync),
    ) -> Vec<PartOutcome> {
        self.in_parallel(scene, todo, on_part, mesh)
            .into_iter()
            .map(|o| o.unwrap_or(PartOutcome::Empty))
            .collect()
    }

    /// `work(i)` for each prototype `i` of `todo`, as [`Engine::for_parts`] hands them out;
    /// `None` for the others.
    fn in_parallel<T: Send>(
        &self,
        scene: &Scene,
        todo: &[usize],
        on_part: &(dyn Fn(usize, usize, usize) + Sync),
        work: &(dyn Fn(usize) -> T + Sync),
    ) -> Vec<Option<T>> {
        let mut todo = todo.to_vec();
        todo.sort_by_key(|&i| std::cmp::Reverse(scene.prototypes[i].shape.faces()));
        let (next, done) = (AtomicUsize::new(0), AtomicUsize::new(0));
        let outcomes: Vec<Mutex<Option<T>>> = (0..scene.prototypes.len())
            .map(|_| Mutex::new(None))
            .collect();
        let span = tracing::Span::current();
        std::thread::scope(|threads| {
            for _ in 0..self.scheduler.slots().min(todo.len()) {
                threads.spawn(|| {
                    let _span = span.clone().entered();
                    while let Some(&i) = todo.get(next.fetch_add(1, Ordering::Relaxed)) {
                        *lock(&outcomes[i]) = Some(work(i));
                        on_part(done.fetch_add(1, Ordering::Relaxed) + 1, todo.len(), i);
                    }
                });
            }
        });
        outcomes
            .into_iter()
            .map(|o| o.into_inner().unwrap_or_else(|p| p.into_inner()))
            .collect()
    }

    /// The cached mesh of a prototype at its current parameters, without meshing.
    pub fn cached_mesh(&self, proto: &crate::scene::Prototype) -> Result<Option<Mesh>> {
        Ok(self.store.mesh(&proto.brep, &proto.params, &proto.uv)?)
    }

    /// The size of a prototype's mesh at its current parameters, if it is cached; no mesh is
    /// decoded.
    pub fn mesh_counts(&self, proto: &crate::scene::Prototype) -> Result<Option<MeshCounts>> {
        Ok(self
            .store
            .mesh_counts(&proto.brep, &proto.params, &proto.uv)?)
    }

    /// Counts for the prototypes `selected` of `scene` at their current parameters, from the
    /// cache's count records (parts not meshed yet count as untessellated).
    pub fn stats(&self, scene: &Scene, selected: &[usize]) -> Result<Stats> {
        let mut counts = vec![None; scene.prototypes.len()];
        for &i in selected {
            if let Some(p) = scene.prototypes.get(i) {
                counts[i] = self.mesh_counts(p)?;
            }
        }
        Ok(stats::stats(scene, selected, &counts))
    }

    /// Prototype `proto`'s mesh at its settings: from the cache without waiting, else meshed
    /// now in a scheduler slot ([`Engine::mesh_unit`]).
    fn part_mesh(&self, proto: &crate::scene::Prototype, progress: &Progress) -> PartOutcome {
        if proto.shape.faces() == 0 {
            return PartOutcome::Empty;
        }
        match self.store.mesh(&proto.brep, &proto.params, &proto.uv) {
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
        if progress.should_stop() {
            return PartOutcome::Failed(Error::Cancelled);
        }
        let kernel_params =
            match tessellation::resolve(&proto.params, &proto.shape, self.limits.triangle_budget) {
                Ok(p) => p,
                Err(e @ tessellation::ParamsError::BadShape { .. }) => {
                    return self.part_failed(proto, PartFailure::BadGeometry, e.to_string())
                }
                Err(e) => return self.part_failed(proto, PartFailure::OverBudget, e.to_string()),
            };
        let ticket = progress.ticket().cloned().unwrap_or_default();
        match self.scheduler.run(&ticket, progress, || {
            self.mesh_unit(proto, &kernel_params, progress)
        }) {
            Ok(outcome) => outcome,
            Err(refusal) => PartOutcome::Failed(refusal.into()),
        }
    }

    fn part_failed(
        &self,
        proto: &crate::scene::Prototype,
        kind: PartFailure,
        reason: String,
    ) -> PartOutcome {
        PartOutcome::Failed(Error::Part {
            id: proto.id.0.clone(),
            name: proto.name.clone(),
            kind,
            reason,
        })
    }

    /// One unit of kernel work: mesh `proto` (the kernel's triangulation, welded, unwrapped)
    /// and cache it. Runs in a scheduler slot.
    fn mesh_unit(
        &self,
        proto: &crate::scene::Prototype,
        kernel_params: &crate::kernel::KernelMeshParams,
        progress: &Progress,
    ) -> PartOutcome {
        // Another request may have made this very mesh while this one waited.
        if let Ok(Some(mesh)) = self.store.mesh(&proto.brep, &proto.params, &proto.uv) {
            return PartOutcome::Mesh {
                mesh: Arc::new(mesh),
                cached: true,
                uv: None,
            };
        }
        let brep = match self.store.brep(&proto.brep) {
            Ok(Some(b)) => b,
            Ok(None) => return PartOutcome::Failed(Error::MissingBrep(proto.name.clone())),
            Err(e) => return PartOutcome::Failed(e.into()),
        };
        let part_progress = progress.child(Some(self.limits.part_time_budget));
        let refined = match self.mesh_to_tolerance(&brep, kernel_params, &part_progress) {
            Ok(refined) => refined,
            Err(e) => {
                return match stop_error(&part_progress, e) {
                    KernelError::TimedOut => self.part_failed(proto, PartFailure::OverTime, format!(
                        "meshing took longer than the {} s budget at chord tolerance {}; use a coarser tolerance",
                        self.limits.part_time_budget.as_secs_f64(),
                        kernel_params.deflection
                    )),
                    KernelError::Cancelled => PartOutcome::Failed(Error::Cancelled),
                    e @ KernelError::OutOfMemory { .. } => {
                        self.part_failed(proto, PartFailure::OutOfMemory, e.to_string())
                    }
                    e => self.part_failed(proto, PartFailure::Kernel, e.to_string()),
                }
            }
        };
        if refined.rounds > 0 {
            info!(
                part = %proto.id, name = %proto.name, rounds = refined.rounds,
                chord = refined.chord, tolerance = kernel_params.deflection,
                faces_over = refined.faces_over, "refined to the chord tolerance"
            );
        }
        let raw = refined.raw;
        let mut uv_profile = None;
        let (mut mesh, map) = weld_with_map(
            &raw,
            proto.params.angle_deg,
            kernel_params.deflection.max(1e-9),
        );
        mesh.faces_over_tolerance = refined.faces_over as u32;
        if proto.uv.enabled && !mesh.triangles.is_empty() {
            let _span = info_span!("uv", part = %proto.id).entered();
            let stop = || part_progress.should_stop();
            // A plan only saves time: a cache that cannot give one means a full unwrap.
            let plan = self.store.uv_plan(&proto.brep, &proto.uv).ok().flatten();
            let Some(unwrapped) = uv::unwrap(
                &raw,
                &mesh,
                &map,
                &proto.uv.options,
                &proto.uv.edits,
                plan.as_ref(),
                &stop,
            ) else {
                return match part_progress.stop_reason() {
                    Some(StopReason::TimedOut) => self.part_failed(
                        proto,
                        PartFailure::OverTime,
                        format!(
                            "making its UVs took longer than the {} s budget; try --no-uv for it",
                            self.limits.part_time_budget.as_secs_f64()
                        ),
                    ),
                    _ => PartOutcome::Failed(Error::Cancelled),
                };
            };
            for w in &unwrapped.warnings {
                info!(part = %proto.id, name = %proto.name, "{w}");
            }
            tracing::debug!(part = %proto.id, replayed = plan.is_some(), profile = ?unwrapped.profile, "unwrapped");
            if plan.is_none() {
                if let Err(e) = self
                    .store
                    .put_uv_plan(&proto.brep, &proto.uv, &unwrapped.plan)
                {
                    info!(part = %proto.id, "chart plan not kept: {e}");
                }
            }
            uv_profile = Some(unwrapped.profile);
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
            uv: uv_profile,
        }
    }

    /// Writes `scene` with `meshes` (from [`Engine::meshes`]) and their levels of detail
    /// `lods` (from [`Engine::lods`]) as `format` to `out`, tagged and restructured as
    /// `reshape` says; with a structure step, its report.
    pub fn export(
        &self,
        scene: &Scene,
        meshes: &[Option<Arc<Mesh>>],
        lods: Option<&Lods>,
        reshape: &Reshape,
        format: Format,
        out: &mut (impl Write + Seek),
    ) -> Result<Option<StructureReport>> {
        let _span = info_span!("export", scene = %scene.id, ?format).entered();
        let meters_per_unit = match format {
            Format::Glb => 1.0,
            Format::Fbx => 0.01,
        };
        let mut resolved = ExportScene::new(scene, meshes, lods, meters_per_unit);
        if let Some(tags) = reshape.hidden_tags {
            resolved.tag_hidden(tags);
        }
        let structure = reshape.structure.is_on().then(|| {
            let _span = info_span!("structure", options = ?reshape.structure).entered();
            let r = resolved.restructure(&reshape.structure);
            info!(
                draw_calls = ?r.draw_calls,
                nodes = ?r.nodes,
                triangles = ?r.triangles,
                "structure"
            );
            r
        });
        match format {
            Format::Glb => export::gltf::write_glb(&resolved, out)?,
            Format::Fbx => export::fbx::write_fbx(&resolved, out)?,
        }
        Ok(structure)
    }
}

/// A user's change to a part's charts.
#[derive(Debug, Clone, PartialEq)]
pub enum ChartEdit {
    /// Make the part's edits exactly these (to undo earlier changes).
    Set(cadmesh_geometry::uv::UvEdits),
    /// Make these charts one ("paint to merge").
    Merge(Vec<u32>),
    /// Give these charts back as one chart per B-rep face, never merged automatically.
    Split(Vec<u32>),
    /// Forget the part's merges and splits.
    Reset,
}

enum PartOutcome {
    Mesh {
        mesh: Arc<Mesh>,
        cached: bool,
        /// Where the UV step's time went, when it ran.
        uv: Option<cadmesh_geometry::uv::UnwrapProfile>,
    },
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

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

/// How many self-referencing entities the warnings name one by one.
const SELF_REFERENCES_NAMED: usize = 10;

/// Unsets every reference of a STEP file's entity to itself
/// ([`crate::structure_scan::self_references`]) in `source.data`, so that OCCT does not recurse
/// into it until its stack is gone; the warnings that say so, the first few by entity, then a
/// count. `source.hash` stays the file's own.
fn unset_self_references(source: &mut StepSource) -> Vec<String> {
    if source.format != crate::source::CadFormat::Step {
        return Vec::new();
    }
    let found = crate::structure_scan::self_references(&source.data);
    if found.is_empty() {
        return Vec::new();
    }
    warn!(
        entities = found.len(),
        first = found[0].id,
        "self-references unset"
    );
    source.data = crate::structure_scan::unset(&source.data, &found);
    let mut warnings: Vec<String> = found
        .iter()
        .take(SELF_REFERENCES_NAMED)
        .map(|r| format!("{}: {r}", source.name))
        .collect();
    if found.len() > SELF_REFERENCES_NAMED {
        warnings.push(format!(
            "{}: {} more entities refer to themselves, each such reference read as unset ($)",
            source.name,
            found.len() - SELF_REFERENCES_NAMED
        ));
    }
    warnings
}
