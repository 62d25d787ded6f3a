//! The `cadmesh.v1.Cadmesh` service. Handlers stay thin: check and translate the request
//! (`cadmesh_proto::convert`), run one engine call through [`work`](crate::work) (the blocking
//! pool, progress, cancellation), translate the answer. Statuses come from
//! [`status`](crate::status) only. The work itself is the engine's, shared with the CLI.

use crate::farm_files;
use crate::jobs;
use crate::profiles;
use crate::status::{self, status};
use crate::upload_stream::UploadStream;
use crate::uploads::{checked_id, Uploads};
use crate::watch::Watchers;
use crate::work::{self, Out, Stream};
use cadmesh_engine::budget::PartCount;
use cadmesh_engine::engine::{ChartEdit, Imported};
use cadmesh_engine::export::Format;
use cadmesh_engine::import::ImportOptions;
use cadmesh_engine::names::Codepage;
use cadmesh_engine::progress::Progress;
use cadmesh_engine::scene::{Scene, SceneId};
use cadmesh_engine::schedule::{Admission, Class, Ticket};
use cadmesh_engine::select::Selector;
use cadmesh_engine::source::StepSource;
use cadmesh_engine::stats::MeshCounts;
use cadmesh_engine::store::ImportState;
use cadmesh_engine::uv::PartCharts;
use cadmesh_engine::{Engine, Error};
use cadmesh_proto::convert;
use cadmesh_proto::v1 as pb;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use tonic::{Request, Response, Status, Streaming};
use tracing::info;

/// What the service may do.
#[derive(Debug, Clone)]
pub struct Policy {
    /// Directories (canonical) whose files `ImportPath` may read.
    pub allowed_dirs: Vec<PathBuf>,
    /// What an upload may cost.
    pub upload: crate::uploads::Limits,
}

/// The service: the engine plus what coordinates its clients.
#[derive(Clone)]
pub struct Service {
    engine: Engine,
    policy: Arc<Policy>,
    /// One gate per scene being imported, so that concurrent imports of one file run once.
    importing: Arc<Mutex<HashMap<String, Arc<Mutex<()>>>>>,
    /// The scenes files were imported as by path, to answer an unchanged file from the cache.
    known_files: Arc<crate::known_files::KnownFiles>,
    uploads: Uploads,
    watchers: Watchers,
    /// The job queue, with --nats.
    farm: Option<crate::farm::Farm>,
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

fn import_options(label: &str, allow_missing_refs: bool) -> Result<ImportOptions, Status> {
    let codepage = if label.is_empty() {
        None
    } else {
        Some(
            Codepage::from_label(label)
                .ok_or_else(|| status::invalid(format!("codepage: unknown code page '{label}'")))?,
        )
    };
    Ok(ImportOptions {
        codepage,
        allow_missing_references: allow_missing_refs,
    })
}

fn import_progress(p: pb::Progress) -> pb::ImportEvent {
    pb::ImportEvent {
        body: Some(pb::import_event::Body::Progress(p)),
    }
}

fn tessellate_progress(p: pb::Progress) -> pb::TessellateEvent {
    pb::TessellateEvent {
        body: Some(pb::tessellate_event::Body::Progress(p)),
    }
}

fn check_progress(p: pb::Progress) -> pb::CheckMeshEvent {
    pb::CheckMeshEvent {
        body: Some(pb::check_mesh_event::Body::Progress(p)),
    }
}

fn budget_progress(p: pb::Progress) -> pb::FitBudgetEvent {
    pb::FitBudgetEvent {
        body: Some(pb::fit_budget_event::Body::Progress(p)),
    }
}

fn mesh_progress(p: pb::Progress) -> pb::MeshChunk {
    pb::MeshChunk {
        body: Some(pb::mesh_chunk::Body::Progress(p)),
    }
}

fn file_progress(p: pb::Progress) -> pb::FileChunk {
    pb::FileChunk {
        body: Some(pb::file_chunk::Body::Progress(p)),
    }
}

fn chart_edit(edit: &Option<pb::edit_charts_request::Edit>) -> Result<Option<ChartEdit>, Status> {
    use pb::edit_charts_request::Edit;
    Ok(match edit {
        Some(Edit::Merge(ids)) if ids.ids.len() >= 2 => Some(ChartEdit::Merge(ids.ids.clone())),
        Some(Edit::Merge(_)) => return Err(status::invalid("merge.ids: give at least two charts")),
        Some(Edit::Split(ids)) if !ids.ids.is_empty() => Some(ChartEdit::Split(ids.ids.clone())),
        Some(Edit::Split(_)) => return Err(status::invalid("split.ids: empty")),
        Some(Edit::Reset(true)) => Some(ChartEdit::Reset),
        Some(Edit::Set(e)) => Some(ChartEdit::Set(convert::uv_edits_from_pb(e))),
        Some(Edit::Reset(false)) | None => None,
    })
}

/// Tessellations of at most this many parts are interactive: a person picked them.
const INTERACTIVE_PARTS: usize = 4;
/// Longest client name taken from `x-cadmesh-client`.
const CLIENT_NAME_MAX: usize = 128;

/// Who sent `request`, for fair turns: its `x-cadmesh-client` metadata (a browser tab, an
/// editor plug-in) when given, else its connection's address.
fn client_of<T>(request: &Request<T>) -> Arc<str> {
    let named = request
        .metadata()
        .get("x-cadmesh-client")
        .and_then(|v| v.to_str().ok())
        .map(|v| v.chars().take(CLIENT_NAME_MAX).collect::<String>())
        .filter(|v| !v.is_empty());
    match (named, request.remote_addr()) {
        (Some(name), _) => name.into(),
        (None, Some(addr)) => addr.to_string().into(),
        (None, None) => "local".into(),
    }
}

/// A selector in one canonical text, for supersede keys.
fn selector_key(selector: &Selector) -> String {
    match selector {
        Selector::Parts(ids) => {
            let mut ids = ids.clone();
            ids.sort();
            format!("parts:{}", ids.join(","))
        }
        Selector::SameTypeAs(id) => format!("type:{id}"),
        Selector::SameMaterialAs(id) => format!("material:{id}"),
        Selector::All => "all".into(),
    }
}

/// An exported file's name: the source's stem and the format's extension.
fn export_name(scene: &Scene, ext: &str) -> String {
    let stem = Path::new(&scene.source_name)
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| scene.id.0.clone());
    let stem = stem
        .strip_suffix(".step")
        .or_else(|| stem.strip_suffix(".stp"))
        .unwrap_or(&stem);
    format!("{stem}.{ext}")
}

impl Service {
    /// A service over `engine` with `policy`.
    pub fn new(engine: Engine, policy: Policy, farm: Option<crate::farm::Farm>) -> Service {
        let uploads = Uploads::new(engine.store().dir(), policy.upload);
        Service {
            engine,
            policy: Arc::new(policy),
            importing: Arc::new(Mutex::new(HashMap::new())),
            known_files: Arc::default(),
            uploads,
            watchers: Watchers::default(),
            farm,
        }
    }

    /// The resumable uploads (for their periodic sweep).
    pub fn uploads(&self) -> &Uploads {
        &self.uploads
    }

    /// Tells the scene's watchers that `parts` of it changed, as `client` asked.
    fn publish_parts(&self, scene: &Scene, parts: &[usize], client: &str) {
        let counts = scene.instance_counts();
        let parts = parts
            .iter()
            .map(|&i| {
                let triangles = self
                    .engine
                    .mesh_counts(&scene.prototypes[i])
                    .ok()
                    .flatten()
                    .map_or(0, |c| c.triangles);
                convert::part_to_pb(scene, i, counts[i], triangles)
            })
            .collect();
        self.watchers.publish(
            &scene.id.0,
            pb::SceneEvent {
                by_client: client.to_owned(),
                body: Some(pb::scene_event::Body::PartsChanged(pb::PartsChanged {
                    parts,
                })),
            },
        );
    }

    fn allowed(&self, path: &str) -> Result<PathBuf, Status> {
        if path.is_empty() {
            return Err(status::invalid("path: empty"));
        }
        let inside = |p: &Path| self.policy.allowed_dirs.iter().any(|d| p.starts_with(d));
        let outside = || {
            status::denied(format!(
                "path: {path} is outside the directories this server allows (start cadmeshd with --allow-dir, or upload the file)"
            ))
        };
        match Path::new(path).canonicalize() {
            Ok(canonical) if inside(&canonical) => {
                if linked_elsewhere(&canonical) {
                    return Err(status::denied(format!(
                        "path: {path} is a file with {HARD_LINKED}"
                    )));
                }
                Ok(canonical)
            }
            Ok(_) => Err(outside()),
            // Whether a path outside exists is none of the client's business: only a missing
            // path inside is NOT_FOUND.
            Err(e) if inside(&lexically_normal(Path::new(path))) => {
                Err(status::not_found(format!("path: cannot open {path}: {e}")))
            }
            Err(_) => Err(outside()),
        }
    }

    /// The CAD files (STEP, IGES, BREP, gzip, zip) and directories of `path` (inside an allowed directory), or the
    /// allowed directories themselves for an empty path.
    fn browse(&self, path: &str) -> Result<pb::BrowseFilesResponse, Status> {
        let entry = |path: &Path, name: String| -> Option<pb::FileEntry> {
            let meta = std::fs::metadata(path).ok()?;
            let modified = meta
                .modified()
                .ok()
                .and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok())
                .map_or(0, |d| d.as_secs());
            Some(pb::FileEntry {
                name,
                path: path.display().to_string(),
                is_dir: meta.is_dir(),
                size: if meta.is_dir() { 0 } else { meta.len() },
                modified,
            })
        };
        if path.is_empty() {
            let entries = self
                .policy
                .allowed_dirs
                .iter()
                .filter_map(|d| entry(d, d.display().to_string()))
                .collect();
            return Ok(pb::BrowseFilesResponse {
                path: String::new(),
                entries,
            });
        }
        let dir = self.allowed(path)?;
        let listing = std::fs::read_dir(&dir)
            .map_err(|e| status::not_found(format!("path: cannot list {path}: {e}")))?;
        let mut entries: Vec<pb::FileEntry> = listing
            .flatten()
            .filter_map(|e| {
                // Symbolic links are followed, and kept only if they stay inside.
                let real = e.path().canonicalize().ok()?;
                if !self.policy.allowed_dirs.iter().any(|d| real.starts_with(d))
                    || linked_elsewhere(&real)
                {
                    return None;
                }
                // A name that is not UTF-8 cannot be asked for again through the API.
                let name = e.file_name().into_string().ok()?;
                let lower = name.to_ascii_lowercase();
                // What an import reads: STEP, IGES, BREP (gzip too), and a multi-file
                // assembly zipped whole.
                let cad = [
                    ".step", ".stp", ".igs", ".iges", ".brep", ".step.gz", ".stp.gz", ".igs.gz",
                    ".iges.gz", ".brep.gz", ".zip",
                ]
                .iter()
                .any(|ext| lower.ends_with(ext));
                let shown = entry(&real, name)?;
                (shown.is_dir || cad).then_some(shown)
            })
            .collect();
        entries.sort_by(|a, b| b.is_dir.cmp(&a.is_dir).then_with(|| a.name.cmp(&b.name)));
        Ok(pb::BrowseFilesResponse {
            path: dir.display().to_string(),
            entries,
        })
    }

    /// Imports through the per-scene gate: a second import of the same content waits for the
    /// first and then finds it in the cache.
    fn import(
        &self,
        source: StepSource,
        options: ImportOptions,
        progress: &Progress,
    ) -> Result<Imported, Error> {
        let id = options.scene_id(&source.hash);
        let gate = lock(&self.importing)
            .entry(id.0.clone())
            .or_default()
            .clone();
        let result = {
            let _turn = lock(&gate);
            self.engine.import_source(source, &options, progress)
        };
        let mut importing = lock(&self.importing);
        if Arc::strong_count(&gate) <= 2 {
            importing.remove(&id.0);
        }
        result
    }

    /// Admits a bulk request, or refuses it when the server's queue is full.
    fn admit_bulk(&self) -> Result<Admission, Status> {
        self.engine
            .scheduler()
            .admit(Class::Bulk)
            .map_err(|r| status(r.into()))
    }

    /// Reads the file with `load` (reading, gunzipping and hashing are blocking work too) and
    /// imports it, streaming progress and then the result.
    fn import_stream(
        &self,
        load: impl FnOnce() -> Result<StepSource, Error> + Send + 'static,
        options: ImportOptions,
        client: Arc<str>,
        file: Option<crate::known_files::FileKey>,
    ) -> Result<Stream<pb::ImportEvent>, Status> {
        let this = self.clone();
        // A file imported before and unchanged since needs no bulk slot while its scene is
        // stored; should the scene have gone meanwhile, the import takes one then.
        let remembered = file.as_ref().and_then(|key| self.known_files.scene_of(key));
        let admitted = match remembered {
            Some(_) => None,
            None => Some(self.admit_bulk()?),
        };
        Ok(work::streaming(import_progress, move |progress, out| {
            let stored = remembered.and_then(|id| this.engine.scene(&SceneId(id)).ok());
            let (scene, triangles, cached, seconds) = match stored {
                Some(scene) => {
                    let triangles = this.triangle_counts(&scene)?;
                    (scene, triangles, true, 0.0)
                }
                None => {
                    let admitted = match admitted {
                        Some(a) => a,
                        None => this.admit_bulk()?,
                    };
                    let progress = &progress.with_ticket(Ticket {
                        class: Class::Bulk,
                        client,
                        supersede: None,
                    });
                    let source = load().map_err(status)?;
                    let _span = tracing::info_span!("import", file = %source.name).entered();
                    // A multi-file assembly changes when a file beside it does, which the main
                    // file's own size and time do not tell: it is read again each time.
                    let single_file =
                        !cadmesh_engine::external_refs::mentions_documents(&source.data);
                    let imported = this.import(source, options, progress).map_err(status)?;
                    if let Some(key) = file.filter(|_| single_file) {
                        this.known_files.remember(key, imported.scene.id.0.clone());
                    }
                    let triangles = this.triangle_counts(&imported.scene)?;
                    // The work is done before the answer goes out: a client that sends its
                    // next bulk request the moment it has this one's answer is not refused as
                    // busy by it.
                    drop(admitted);
                    let seconds = imported.elapsed.as_secs_f64();
                    (imported.scene, triangles, imported.cached, seconds)
                }
            };
            out.send(pb::ImportEvent {
                body: Some(pb::import_event::Body::Result(pb::ImportResult {
                    scene: Some(convert::scene_to_pb(&scene, &triangles)),
                    cached,
                    seconds,
                })),
            });
            Ok(())
        }))
    }

    fn scene(&self, id: &str) -> Result<Scene, Status> {
        if id.is_empty() {
            return Err(status::invalid("scene_id: empty"));
        }
        self.engine.scene(&SceneId(id.to_owned())).map_err(status)
    }

    /// The scene with `id`, or the parts of it read so far while it is being imported, with
    /// how far the import is ([`Engine::scene_so_far`]).
    fn scene_so_far(&self, id: &str) -> Result<(Scene, Option<ImportState>), Status> {
        if id.is_empty() {
            return Err(status::invalid("scene_id: empty"));
        }
        self.engine
            .scene_so_far(&SceneId(id.to_owned()))
            .map_err(status)
    }

    /// The scene and the index of part `part_id` in it.
    fn part(&self, scene_id: &str, part_id: &str) -> Result<(Scene, usize), Status> {
        let scene = self.scene(scene_id)?;
        let i = part_index(&scene, part_id)?;
        Ok((scene, i))
    }

    /// [`Self::part`], also for a part of a scene still being imported.
    fn part_so_far(&self, scene_id: &str, part_id: &str) -> Result<(Scene, usize), Status> {
        let (scene, _) = self.scene_so_far(scene_id)?;
        let i = part_index(&scene, part_id)?;
        Ok((scene, i))
    }

    /// Each prototype's triangle count at its current parameters (0 when not tessellated),
    /// from the cache's count records.
    fn triangle_counts(&self, scene: &Scene) -> Result<Vec<u64>, Status> {
        scene
            .prototypes
            .iter()
            .map(|p| {
                self.engine
                    .mesh_counts(p)
                    .map(|c| c.map_or(0, |c| c.triangles))
                    .map_err(status)
            })
            .collect()
    }
}

#[tonic::async_trait]
impl pb::cadmesh_server::Cadmesh for Service {
    type ImportPathStream = Stream<pb::ImportEvent>;
    type ImportUploadStream = Stream<pb::ImportEvent>;
    type TessellateStream = Stream<pb::TessellateEvent>;
    type FetchMeshStream = Stream<pb::MeshChunk>;
    type ExportStream = Stream<pb::FileChunk>;
    type FinishUploadStream = Stream<pb::ImportEvent>;
    type WatchJobsStream = std::pin::Pin<
        Box<dyn tokio_stream::Stream<Item = Result<pb::Job, Status>> + Send + 'static>,
    >;

    async fn submit_job(
        &self,
        request: Request<pb::SubmitJobRequest>,
    ) -> Result<Response<pb::SubmitJobResponse>, Status> {
        let farm = jobs::need(&self.farm)?.clone();
        let r = request.into_inner();
        let this = self.clone();
        let planned = work::unary(move |_| {
            let r = profiles::resolve_job(&this.engine, r)?;
            jobs::plan(&r, |p| this.allowed(p))
        })
        .await?;
        Ok(Response::new(jobs::submit(&farm, planned).await?))
    }

    async fn get_job(&self, request: Request<pb::JobRef>) -> Result<Response<pb::Job>, Status> {
        let farm = jobs::need(&self.farm)?;
        Ok(Response::new(
            jobs::get(farm, &request.into_inner().job_id).await?,
        ))
    }

    async fn list_jobs(
        &self,
        request: Request<pb::ListJobsRequest>,
    ) -> Result<Response<pb::ListJobsResponse>, Status> {
        let farm = jobs::need(&self.farm)?;
        Ok(Response::new(
            jobs::list(farm, &request.into_inner().states).await?,
        ))
    }

    async fn watch_jobs(
        &self,
        request: Request<pb::ListJobsRequest>,
    ) -> Result<Response<Self::WatchJobsStream>, Status> {
        let farm = jobs::need(&self.farm)?;
        let states = request.into_inner().states;
        let changes = farm
            .watch()
            .await
            .map_err(|e| status::unavailable(e.to_string()))?;
        let stream = tokio_stream::StreamExt::filter_map(changes, move |job| {
            jobs::wanted(&states, &job).then_some(Ok(job))
        });
        Ok(Response::new(Box::pin(stream)))
    }

    async fn cancel_job(&self, request: Request<pb::JobRef>) -> Result<Response<pb::Job>, Status> {
        let farm = jobs::need(&self.farm)?;
        Ok(Response::new(
            jobs::cancel(farm, &request.into_inner().job_id).await?,
        ))
    }

    async fn put_farm_file(
        &self,
        request: Request<Streaming<pb::UploadChunk>>,
    ) -> Result<Response<pb::FarmFile>, Status> {
        let farm = jobs::need(&self.farm)?;
        let scratch = farm_files::scratch_dir(self.engine.store().dir());
        let stored =
            farm_files::put(farm, request.into_inner(), &scratch, self.policy.upload).await?;
        Ok(Response::new(stored))
    }

    type FetchFarmFileStream =
        tokio_stream::wrappers::ReceiverStream<Result<pb::FileChunk, Status>>;

    async fn fetch_farm_file(
        &self,
        request: Request<pb::FarmFile>,
    ) -> Result<Response<Self::FetchFarmFileStream>, Status> {
        let farm = jobs::need(&self.farm)?;
        Ok(Response::new(
            farm_files::fetch(farm, &request.into_inner().name).await?,
        ))
    }

    type WatchSceneStream = std::pin::Pin<
        Box<dyn tokio_stream::Stream<Item = Result<pb::SceneEvent, Status>> + Send + 'static>,
    >;

    async fn begin_upload(
        &self,
        request: Request<pb::BeginUploadRequest>,
    ) -> Result<Response<pb::UploadState>, Status> {
        let r = request.into_inner();
        import_options(&r.codepage, false)?;
        let uploads = self.uploads.clone();
        work::unary(move |_| {
            let s = uploads.begin(&r.file_name, r.size, &r.codepage, &r.resume_id)?;
            Ok(Response::new(pb::UploadState {
                upload_id: s.id,
                received: s.received,
                size: s.size,
            }))
        })
        .await
    }

    async fn put_chunk(
        &self,
        request: Request<pb::PutChunkRequest>,
    ) -> Result<Response<pb::UploadState>, Status> {
        let r = request.into_inner();
        checked_id(&r.upload_id)?;
        let uploads = self.uploads.clone();
        work::unary(move |_| {
            let s = uploads.put(&r.upload_id, r.offset, &r.data)?;
            Ok(Response::new(pb::UploadState {
                upload_id: s.id,
                received: s.received,
                size: s.size,
            }))
        })
        .await
    }

    async fn finish_upload(
        &self,
        request: Request<pb::FinishUploadRequest>,
    ) -> Result<Response<Self::FinishUploadStream>, Status> {
        let client = client_of(&request);
        let r = request.into_inner();
        checked_id(&r.upload_id)?;
        let uploads = self.uploads.clone();
        let allow_missing_refs = r.allow_missing_refs;
        let finished = work::unary(move |_| uploads.finish(&r.upload_id, &r.sha256)).await?;
        let options = import_options(&finished.codepage, allow_missing_refs)?;
        let name = if finished.name.is_empty() {
            "upload.step".to_owned()
        } else {
            finished.name
        };
        let data = finished.data;
        let load = move || StepSource::from_bytes(&name, data).map_err(Error::from);
        Ok(Response::new(
            self.import_stream(load, options, client, None)?,
        ))
    }

    async fn browse_files(
        &self,
        request: Request<pb::BrowseFilesRequest>,
    ) -> Result<Response<pb::BrowseFilesResponse>, Status> {
        let r = request.into_inner();
        let this = self.clone();
        work::unary(move |_| this.browse(&r.path).map(Response::new)).await
    }

    async fn watch_scene(
        &self,
        request: Request<pb::SceneRef>,
    ) -> Result<Response<Self::WatchSceneStream>, Status> {
        let id = request.into_inner().scene_id;
        let this = self.clone();
        let scene_id = id.clone();
        work::unary(move |_| this.scene_so_far(&scene_id).map(|_| ())).await?;
        let mut events = self.watchers.subscribe(&id);
        let (tx, rx) = tokio::sync::mpsc::channel(crate::watch::BACKLOG);
        tokio::spawn(async move {
            use tokio::sync::broadcast::error::RecvError;
            loop {
                let event = match events.recv().await {
                    Ok(e) => e,
                    // A watcher that fell behind misses events, not the stream.
                    Err(RecvError::Lagged(_)) => continue,
                    Err(RecvError::Closed) => return,
                };
                let last = matches!(event.body, Some(pb::scene_event::Body::Deleted(_)));
                if tx.send(Ok(event)).await.is_err() || last {
                    return;
                }
            }
        });
        let stream = tokio_stream::wrappers::ReceiverStream::new(rx);
        Ok(Response::new(Box::pin(stream)))
    }

    async fn import_path(
        &self,
        request: Request<pb::ImportPathRequest>,
    ) -> Result<Response<Self::ImportPathStream>, Status> {
        let client = client_of(&request);
        let r = request.into_inner();
        let path = self.allowed(&r.path)?;
        let options = import_options(&r.codepage, r.allow_missing_refs)?;
        info!(path = %path.display(), "import by path");
        let file = crate::known_files::FileKey::of(&path, &r.codepage);
        // The files a multi-file assembly refers to lie in its own directory (so inside an
        // allowed one); a hard link among them is refused as the main file would be.
        let load = move || {
            StepSource::read_checked(&path, &|p| {
                if linked_elsewhere(p) {
                    Err(format!("it is a file with {HARD_LINKED}"))
                } else {
                    Ok(())
                }
            })
            .map_err(Error::from)
        };
        Ok(Response::new(
            self.import_stream(load, options, client, file)?,
        ))
    }

    async fn import_upload(
        &self,
        request: Request<Streaming<pb::UploadChunk>>,
    ) -> Result<Response<Self::ImportUploadStream>, Status> {
        let client = client_of(&request);
        let mut upload = UploadStream::open(request.into_inner(), self.policy.upload).await?;
        let options = import_options(&upload.header.codepage, upload.header.allow_missing_refs)?;
        // Grown as the bytes come, not reserved as announced: a header alone costs nothing.
        let mut data = Vec::with_capacity(upload.header.size.min(64 << 20) as usize);
        while let Some(d) = upload.next().await? {
            data.extend_from_slice(&d);
        }
        let header = upload.header;
        let name = if header.file_name.is_empty() {
            "upload.step".to_owned()
        } else {
            header.file_name
        };
        let load = move || StepSource::from_bytes(&name, data).map_err(Error::from);
        Ok(Response::new(
            self.import_stream(load, options, client, None)?,
        ))
    }

    async fn get_scene(
        &self,
        request: Request<pb::SceneRef>,
    ) -> Result<Response<pb::Scene>, Status> {
        let this = self.clone();
        let id = request.into_inner().scene_id;
        work::unary(move |_| {
            let (scene, importing) = this.scene_so_far(&id)?;
            let triangles = this.triangle_counts(&scene)?;
            let mut answer = convert::scene_to_pb(&scene, &triangles);
            answer.importing = importing.map(convert::import_state_to_pb);
            Ok(Response::new(answer))
        })
        .await
    }

    async fn get_part(&self, request: Request<pb::PartRef>) -> Result<Response<pb::Part>, Status> {
        let this = self.clone();
        let r = request.into_inner();
        work::unary(move |_| {
            let (scene, i) = this.part_so_far(&r.scene_id, &r.part_id)?;
            let triangles = this
                .engine
                .mesh_counts(&scene.prototypes[i])
                .map_err(status)?
                .map_or(0, |c| c.triangles);
            let instances = scene.instance_counts()[i];
            Ok(Response::new(convert::part_to_pb(
                &scene, i, instances, triangles,
            )))
        })
        .await
    }

    async fn list_scenes(
        &self,
        _: Request<pb::ListScenesRequest>,
    ) -> Result<Response<pb::ListScenesResponse>, Status> {
        let this = self.clone();
        work::unary(move |_| {
            let scenes = this.engine.store().scenes().map_err(|e| status(e.into()))?;
            Ok(Response::new(pb::ListScenesResponse {
                scenes: scenes
                    .into_iter()
                    .map(|s| pb::SceneListing {
                        scene_id: s.id.0,
                        source_name: s.source_name,
                        parts: s.parts as u32,
                        nodes: s.nodes as u32,
                        source_bytes: s.source_bytes,
                        imported_at: s.imported_at,
                        importing: s.importing.map(convert::import_state_to_pb),
                    })
                    .collect(),
            }))
        })
        .await
    }

    async fn delete_scene(
        &self,
        request: Request<pb::SceneRef>,
    ) -> Result<Response<pb::DeleteSceneResponse>, Status> {
        let this = self.clone();
        let client = client_of(&request);
        let id = request.into_inner().scene_id;
        work::unary(move |_| {
            let deleted = this
                .engine
                .store()
                .delete_scene(&SceneId(id.clone()))
                .map_err(|e| status(e.into()))?;
            if !deleted {
                return Err(status(Error::UnknownScene(id)));
            }
            this.watchers.publish(
                &id,
                pb::SceneEvent {
                    by_client: client.to_string(),
                    body: Some(pb::scene_event::Body::Deleted(true)),
                },
            );
            Ok(Response::new(pb::DeleteSceneResponse { deleted }))
        })
        .await
    }

    async fn save_export_profile(
        &self,
        request: Request<pb::SaveExportProfileRequest>,
    ) -> Result<Response<pb::ExportProfile>, Status> {
        let engine = self.engine.clone();
        let r = request.into_inner();
        work::unary(move |_| {
            let profile =
                convert::profile_from_pb(r.profile.as_ref()).map_err(status::bad_field)?;
            engine
                .save_profile(&SceneId(r.scene_id), &profile)
                .map_err(status)?;
            Ok(Response::new(convert::profile_to_pb(&profile)))
        })
        .await
    }

    async fn list_export_profiles(
        &self,
        request: Request<pb::SceneRef>,
    ) -> Result<Response<pb::ListExportProfilesResponse>, Status> {
        let engine = self.engine.clone();
        let id = request.into_inner().scene_id;
        work::unary(move |_| {
            let profiles = engine.profiles(&SceneId(id)).map_err(status)?;
            Ok(Response::new(pb::ListExportProfilesResponse {
                profiles: profiles.iter().map(convert::profile_to_pb).collect(),
            }))
        })
        .await
    }

    async fn delete_export_profile(
        &self,
        request: Request<pb::ExportProfileRef>,
    ) -> Result<Response<pb::DeleteExportProfileResponse>, Status> {
        let engine = self.engine.clone();
        let r = request.into_inner();
        work::unary(move |_| {
            engine
                .delete_profile(&SceneId(r.scene_id), &r.name)
                .map_err(status)?;
            Ok(Response::new(pb::DeleteExportProfileResponse {}))
        })
        .await
    }

    async fn get_stats(
        &self,
        request: Request<pb::StatsRequest>,
    ) -> Result<Response<pb::Stats>, Status> {
        let this = self.clone();
        let r = request.into_inner();
        let selector = match &r.selector {
            Some(s) => convert::selector_from_pb(Some(s), "selector").map_err(status::bad_field)?,
            None => Selector::All,
        };
        work::unary(move |_| {
            let scene = this.scene(&r.scene_id)?;
            let selected = selector.resolve(&scene).map_err(|e| status(e.into()))?;
            let stats = this.engine.stats(&scene, &selected).map_err(status)?;
            Ok(Response::new(convert::stats_to_pb(&scene, &stats)))
        })
        .await
    }

    type CheckMeshStream = Stream<pb::CheckMeshEvent>;

    async fn check_mesh(
        &self,
        request: Request<pb::CheckMeshRequest>,
    ) -> Result<Response<Self::CheckMeshStream>, Status> {
        let ticket = Ticket::new(Class::Bulk, &client_of(&request));
        let r = request.into_inner();
        let params = r
            .params
            .as_ref()
            .map(|p| convert::params_from_pb(Some(p)))
            .transpose()
            .map_err(status::bad_field)?;
        if let Some(p) = &params {
            p.validate()
                .map_err(|e| status::invalid(format!("params: {e}")))?;
        }
        let selector = match &r.selector {
            Some(s) => convert::selector_from_pb(Some(s), "selector").map_err(status::bad_field)?,
            None => Selector::All,
        };
        let this = self.clone();
        let admitted = self.admit_bulk()?;
        Ok(Response::new(work::streaming(
            check_progress,
            move |progress, out: &Out<pb::CheckMeshEvent>| {
                let progress = &progress.with_ticket(ticket);
                let scene = this.scene(&r.scene_id)?;
                let selected = selector.resolve(&scene).map_err(|e| status(e.into()))?;
                let _span = tracing::info_span!("check", scene = %scene.id, parts = selected.len())
                    .entered();
                let checked = this
                    .engine
                    .check(&scene, &selected, params.as_ref(), progress)
                    .map_err(status)?;
                drop(admitted); // before the answer, as in `import_stream`
                out.send(pb::CheckMeshEvent {
                    body: Some(pb::check_mesh_event::Body::Result(convert::check_to_pb(
                        &checked,
                    ))),
                });
                Ok(())
            },
        )))
    }

    type FitBudgetStream = Stream<pb::FitBudgetEvent>;

    async fn fit_budget(
        &self,
        request: Request<pb::FitBudgetRequest>,
    ) -> Result<Response<Self::FitBudgetStream>, Status> {
        let ticket = Ticket::new(Class::Bulk, &client_of(&request));
        let r = request.into_inner();
        cadmesh_engine::budget::validate(r.target_triangles)
            .map_err(|e| status::invalid(format!("target_triangles: {e}")))?;
        let base = r
            .params
            .as_ref()
            .map(|p| convert::params_from_pb(Some(p)))
            .transpose()
            .map_err(status::bad_field)?;
        if let Some(p) = &base {
            p.validate()
                .map_err(|e| status::invalid(format!("params: {e}")))?;
        }
        let this = self.clone();
        let admitted = self.admit_bulk()?;
        Ok(Response::new(work::streaming(
            budget_progress,
            move |progress, out: &Out<pb::FitBudgetEvent>| {
                let progress = &progress.with_ticket(ticket);
                let scene = this.scene(&r.scene_id)?;
                let (_, report) = this
                    .engine
                    .fit_budget(&scene, r.target_triangles, base.as_ref(), progress)
                    .map_err(status)?;
                drop(admitted); // before the answer, as in `import_stream`
                out.send(pb::FitBudgetEvent {
                    body: Some(pb::fit_budget_event::Body::Result(
                        convert::budget_report_to_pb(&report),
                    )),
                });
                Ok(())
            },
        )))
    }

    async fn tessellate(
        &self,
        request: Request<pb::TessellateRequest>,
    ) -> Result<Response<Self::TessellateStream>, Status> {
        let client = client_of(&request);
        let r = request.into_inner();
        // No params: mesh each selected part at the parameters it already has.
        let params = r
            .params
            .as_ref()
            .map(|p| convert::params_from_pb(Some(p)))
            .transpose()
            .map_err(status::bad_field)?;
        let uv = r.uv.as_ref().map(convert::uv_change_from_pb);
        let selector = convert::selector_from_pb(r.selector.as_ref(), "selector")
            .map_err(status::bad_field)?;
        let part_triangles = (r.part_triangles > 0).then_some(r.part_triangles);
        if part_triangles.is_some() && r.params.as_ref().is_some_and(|p| p.chord.is_some()) {
            return Err(status::invalid(
                "params.chord: part_triangles chooses each part's chord; leave it unset",
            ));
        }
        // A change of parameters makes the same client's earlier change of the same parts moot
        // (a slider being dragged): claimed now, in arrival order.
        let supersede = (params.is_some() || uv.is_some() || part_triangles.is_some()).then(|| {
            self.engine.scheduler().claim(&format!(
                "{client}\u{1f}{}\u{1f}{}",
                r.scene_id,
                selector_key(&selector)
            ))
        });
        let this = self.clone();
        let changes = params.is_some() || uv.is_some() || part_triangles.is_some();
        Ok(Response::new(work::streaming(
            tessellate_progress,
            move |progress, out: &Out<pb::TessellateEvent>| {
                let mut scene = this.scene(&r.scene_id)?;
                let selected = selector.resolve(&scene).map_err(|e| status(e.into()))?;
                // Part ids by index, for progress (the engine holds the scene while it meshes).
                let ids: Vec<String> = scene.prototypes.iter().map(|p| p.id.0.clone()).collect();
                let class = if selected.len() <= INTERACTIVE_PARTS {
                    Class::Interactive
                } else {
                    Class::Bulk
                };
                let admitted = match class {
                    Class::Bulk => Some(this.admit_bulk()?),
                    Class::Interactive => None,
                };
                let progress = &progress.with_ticket(Ticket {
                    class,
                    client: client.clone(),
                    supersede,
                });
                let _span =
                    tracing::info_span!("tessellate", scene = %scene.id, parts = selected.len())
                        .entered();
                let on_part = |done, total, part: usize| out.parts(done, total, &ids[part]);
                let (meshes, report) = match part_triangles {
                    Some(triangles) => this.engine.tessellate_to_triangles(
                        &mut scene,
                        &selected,
                        &PartCount {
                            triangles,
                            base: params,
                        },
                        uv.as_ref(),
                        progress,
                        &on_part,
                    ),
                    None => this.engine.tessellate(
                        &mut scene,
                        &selected,
                        params,
                        uv.as_ref(),
                        progress,
                        &on_part,
                    ),
                }
                .map_err(status)?;
                let counts: Vec<Option<MeshCounts>> = meshes
                    .iter()
                    .map(|m| m.as_deref().map(MeshCounts::of))
                    .collect();
                let stats = cadmesh_engine::stats::stats(&scene, &selected, &counts);
                if changes {
                    this.publish_parts(&scene, &selected, &client);
                }
                drop(admitted); // before the answer, as in `import_stream`
                out.send(pb::TessellateEvent {
                    body: Some(pb::tessellate_event::Body::Result(pb::TessellateResult {
                        parts: stats
                            .per_part
                            .iter()
                            .map(|p| convert::part_stats_to_pb(&scene, p))
                            .collect(),
                        failures: report.failures,
                        seconds: report.elapsed.as_secs_f64(),
                        warnings: report.warnings,
                        meshed: report.meshed as u32,
                        cached: report.cached as u32,
                        budget: report.budget.as_ref().map(convert::budget_report_to_pb),
                    })),
                });
                Ok(())
            },
        )))
    }

    async fn get_charts(
        &self,
        request: Request<pb::PartRef>,
    ) -> Result<Response<pb::Charts>, Status> {
        let this = self.clone();
        let ticket = Ticket::new(Class::Interactive, &client_of(&request));
        let r = request.into_inner();
        work::unary(move |progress| {
            let progress = &progress.with_ticket(ticket);
            let (mut scene, i) = this.part(&r.scene_id, &r.part_id)?;
            let _span =
                tracing::info_span!("charts", scene = %scene.id, part = %r.part_id).entered();
            let mesh = this
                .engine
                .charts(&mut scene, i, None, None, progress)
                .map_err(status)?;
            let charts = PartCharts::of(i, &mesh, &scene.prototypes[i].uv);
            Ok(Response::new(convert::charts_to_pb(&r.part_id, &charts)))
        })
        .await
    }

    async fn edit_charts(
        &self,
        request: Request<pb::EditChartsRequest>,
    ) -> Result<Response<pb::Charts>, Status> {
        let this = self.clone();
        let client = client_of(&request);
        let ticket = Ticket::new(Class::Interactive, &client);
        let r = request.into_inner();
        let edit = chart_edit(&r.edit)?;
        let options = r.options.as_ref().map(convert::uv_change_from_pb);
        work::unary(move |progress| {
            let progress = &progress.with_ticket(ticket);
            let (mut scene, i) = this.part(&r.scene_id, &r.part_id)?;
            let _span =
                tracing::info_span!("edit_charts", scene = %scene.id, part = %r.part_id).entered();
            let mesh = this
                .engine
                .charts(&mut scene, i, options.as_ref(), edit.as_ref(), progress)
                .map_err(status)?;
            this.publish_parts(&scene, &[i], &client);
            let charts = PartCharts::of(i, &mesh, &scene.prototypes[i].uv);
            Ok(Response::new(convert::charts_to_pb(&r.part_id, &charts)))
        })
        .await
    }

    async fn fetch_mesh(
        &self,
        request: Request<pb::PartRef>,
    ) -> Result<Response<Self::FetchMeshStream>, Status> {
        let this = self.clone();
        let ticket = Ticket::new(Class::Interactive, &client_of(&request));
        let r = request.into_inner();
        Ok(Response::new(work::streaming(
            mesh_progress,
            move |progress, out: &Out<pb::MeshChunk>| {
                let progress = &progress.with_ticket(ticket);
                let (scene, i) = this.part_so_far(&r.scene_id, &r.part_id)?;
                let mesh = this
                    .engine
                    .part_mesh_now(&scene, i, progress)
                    .map_err(status)?;
                let (header, bytes) = convert::mesh_to_payload(&mesh);
                let first = pb::MeshChunk {
                    body: Some(pb::mesh_chunk::Body::Header(header)),
                };
                out.chunked(first, &bytes, |d| pb::MeshChunk {
                    body: Some(pb::mesh_chunk::Body::Data(d)),
                });
                Ok(())
            },
        )))
    }

    async fn export(
        &self,
        request: Request<pb::ExportRequest>,
    ) -> Result<Response<Self::ExportStream>, Status> {
        let ticket = Ticket::new(Class::Bulk, &client_of(&request));
        let r = request.into_inner();
        let (format, ext) = match pb::Format::try_from(r.format) {
            Ok(pb::Format::Fbx) => (Format::Fbx, "fbx"),
            Ok(pb::Format::Glb) => (Format::Glb, "glb"),
            _ => return Err(status::invalid("format: choose FORMAT_FBX or FORMAT_GLB")),
        };
        let own = profiles::of_export(&r);
        let named = if r.profile.is_empty() {
            own
        } else {
            let engine = self.engine.clone();
            let (scene, name) = (r.scene_id.clone(), r.profile.clone());
            work::unary(move |_| profiles::resolve(&engine, &scene, &name, &own)).await?
        };
        let options =
            convert::export_options_message_from_pb(Some(&named)).map_err(status::bad_field)?;
        let this = self.clone();
        let admitted = self.admit_bulk()?;
        Ok(Response::new(work::streaming(
            file_progress,
            move |progress, out: &Out<pb::FileChunk>| {
                let progress = &progress.with_ticket(ticket);
                let scene = this.scene(&r.scene_id)?;
                let _span =
                    tracing::info_span!("export", scene = %scene.id, format = ext).entered();
                let mut file = std::io::Cursor::new(Vec::new());
                let report = this
                    .engine
                    .export_scene(
                        &scene,
                        format,
                        &options,
                        &mut file,
                        progress,
                        &|done, total, part| out.parts(done, total, &scene.prototypes[part].id.0),
                    )
                    .map_err(status)?;
                let bytes = file.into_inner();
                drop(admitted); // before the bytes go out, as in `import_stream`
                let header = pb::FileChunk {
                    body: Some(pb::file_chunk::Body::Header(pb::FileHeader {
                        file_name: export_name(&scene, ext),
                        size: bytes.len() as u64,
                        hidden: report.hidden.as_ref().map(convert::hidden_report_to_pb),
                        structure: report
                            .structure
                            .as_ref()
                            .map(convert::structure_report_to_pb),
                        budget: report.budget.as_ref().map(convert::budget_report_to_pb),
                        lod_levels: convert::lod_levels_to_pb(
                            &report.lod_triangles,
                            &report.lod_levels,
                        ),
                        lod_triangles: report.lod_triangles,
                    })),
                };
                out.chunked(header, &bytes, |d| pb::FileChunk {
                    body: Some(pb::file_chunk::Body::Data(d)),
                });
                Ok(())
            },
        )))
    }

    async fn get_server_status(
        &self,
        _: Request<pb::ServerStatusRequest>,
    ) -> Result<Response<pb::ServerStatus>, Status> {
        let this = self.clone();
        work::unary(move |_| {
            let s = this.engine.scheduler().status();
            let scenes = this
                .engine
                .store()
                .scenes()
                .map_err(|e| status(e.into()))?
                .len();
            Ok(Response::new(pb::ServerStatus {
                version: env!("CARGO_PKG_VERSION").to_owned(),
                slots: s.slots as u32,
                busy: s.busy as u32,
                queued_interactive: s.queued_interactive as u32,
                queued_bulk: s.queued_bulk as u32,
                bulk_requests: s.bulk_requests as u32,
                max_bulk_requests: s.max_bulk_requests as u32,
                interactive_wait_p50: s.interactive_wait_p50,
                interactive_wait_p95: s.interactive_wait_p95,
                bulk_wait_p50: s.bulk_wait_p50,
                bulk_wait_p95: s.bulk_wait_p95,
                units_run: s.units_run,
                superseded: s.superseded,
                refused_busy: s.refused_busy,
                utilization: s.utilization,
                cache_bytes: this.engine.store().disk_bytes(),
                scenes: scenes as u32,
            }))
        })
        .await
    }
}

/// Why a file with several hard links is refused (a main file or a part file it refers to).
const HARD_LINKED: &str = "more than one hard link, which may be a file outside the allowed directories; copy it in instead";

/// Whether `path` is a regular file with more than one hard link: the other names may lie
/// outside the allowed directories, and a hard link, unlike a symbolic one, does not say where
/// (so an allowed directory cannot be used to reach a file through a link someone made in it).
fn linked_elsewhere(path: &Path) -> bool {
    use std::os::unix::fs::MetadataExt;
    std::fs::metadata(path).is_ok_and(|m| m.is_file() && m.nlink() > 1)
}

/// `path` with `.` and `..` resolved by name alone (it may not exist, so no symlinks are
/// followed); relative paths stay relative, and so never fall inside an allowed directory.
fn lexically_normal(path: &Path) -> PathBuf {
    let mut out = PathBuf::new();
    for c in path.components() {
        match c {
            std::path::Component::ParentDir => {
                out.pop();
            }
            std::path::Component::CurDir => {}
            other => out.push(other.as_os_str()),
        }
    }
    out
}

/// The index of part `part_id` in `scene`.
fn part_index(scene: &Scene, part_id: &str) -> Result<usize, Status> {
    Ok(Selector::Parts(vec![part_id.to_owned()])
        .resolve(scene)
        .map_err(|e| status(e.into()))?[0])
}
