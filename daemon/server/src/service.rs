//! The `cadmesh.v1.Cadmesh` service. Handlers stay thin: check the request, run the engine
//! call on a blocking thread, translate the answer. The work itself is the engine's, shared
//! with the CLI.

use crate::status::status;
use cadmesh_engine::engine::Imported;
use cadmesh_engine::export::Format;
use cadmesh_engine::import::ImportOptions;
use cadmesh_engine::names::Codepage;
use cadmesh_engine::progress::{Progress, ProgressEvent};
use cadmesh_engine::scene::{Scene, SceneId};
use cadmesh_engine::select::Selector;
use cadmesh_engine::source::StepSource;
use cadmesh_engine::{Engine, Error};
use cadmesh_proto::convert;
use cadmesh_proto::v1 as pb;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use tokio::sync::mpsc;
use tokio_stream::wrappers::ReceiverStream;
use tonic::{Request, Response, Status, Streaming};
use tracing::{info, info_span};

/// Payload chunks: well under gRPC's default 4 MiB message limit.
const CHUNK: usize = 64 * 1024;

/// What the service may do.
#[derive(Debug, Clone)]
pub struct Policy {
    /// Directories (canonical) whose files `ImportPath` may read.
    pub allowed_dirs: Vec<PathBuf>,
    /// Largest upload accepted, bytes.
    pub max_upload: u64,
}

/// The service: the engine plus what coordinates its clients.
#[derive(Clone)]
pub struct Service {
    engine: Engine,
    policy: Arc<Policy>,
    /// One gate per scene being imported, so that concurrent imports of one file run once.
    importing: Arc<Mutex<HashMap<String, Arc<Mutex<()>>>>>,
}

type Stream<T> = ReceiverStream<Result<T, Status>>;

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

/// A progress that streams its events through `tx` and cancels the work as soon as the client
/// has gone (the stream's receiver dropped). The watch holds only a weak sender: a strong one
/// would keep the response stream open after the work ends, and the client would hang.
fn streamed<T: Send + 'static>(
    tx: &mpsc::Sender<Result<T, Status>>,
    wrap: impl Fn(&ProgressEvent) -> T + Send + Sync + 'static,
) -> Progress {
    let watch = tx.downgrade();
    let tx = tx.clone();
    Progress::silent()
        .cancelled_when(move || watch.upgrade().is_none_or(|tx| tx.is_closed()))
        .reporting(move |e| {
            let _ = tx.try_send(Ok(wrap(e)));
        })
}

fn progress_pb(e: &ProgressEvent) -> pb::Progress {
    pb::Progress {
        phase: e.phase.clone(),
        fraction: e.fraction,
        done: 0,
        total: 0,
    }
}

fn codepage(label: &str) -> Result<ImportOptions, Status> {
    if label.is_empty() {
        return Ok(ImportOptions::default());
    }
    let codepage = Codepage::from_label(label).ok_or_else(|| {
        Status::invalid_argument(format!("codepage: unknown code page '{label}'"))
    })?;
    Ok(ImportOptions {
        codepage: Some(codepage),
    })
}

/// Runs `work` on a blocking thread; its panics become INTERNAL, not a dead daemon.
async fn blocking<T: Send + 'static>(
    work: impl FnOnce() -> Result<T, Status> + Send + 'static,
) -> Result<T, Status> {
    tokio::task::spawn_blocking(work)
        .await
        .map_err(|e| Status::internal(format!("request failed: {e}")))?
}

impl Service {
    /// A service over `engine` with `policy`.
    pub fn new(engine: Engine, policy: Policy) -> Service {
        Service {
            engine,
            policy: Arc::new(policy),
            importing: Arc::new(Mutex::new(HashMap::new())),
        }
    }

    fn allowed(&self, path: &str) -> Result<PathBuf, Status> {
        if path.is_empty() {
            return Err(Status::invalid_argument("path: empty"));
        }
        let canonical = Path::new(path)
            .canonicalize()
            .map_err(|e| Status::not_found(format!("path: cannot open {path}: {e}")))?;
        if self
            .policy
            .allowed_dirs
            .iter()
            .any(|d| canonical.starts_with(d))
        {
            Ok(canonical)
        } else {
            Err(Status::permission_denied(format!(
                "path: {path} is outside the directories this server allows (start cadmeshd with --allow-dir, or upload the file)"
            )))
        }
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

    /// Runs `load` (reading, gunzipping and hashing are blocking work too) and the import on a
    /// blocking thread, streaming progress and then the result.
    fn import_stream(
        &self,
        load: impl FnOnce() -> Result<StepSource, Error> + Send + 'static,
        options: ImportOptions,
    ) -> Stream<pb::ImportEvent> {
        let (tx, rx) = mpsc::channel(64);
        let this = self.clone();
        tokio::task::spawn_blocking(move || {
            let progress = streamed(&tx, |e| pb::ImportEvent {
                body: Some(pb::import_event::Body::Progress(progress_pb(e))),
            });
            let result = load().and_then(|s| {
                let _span = info_span!("import", file = %s.name).entered();
                this.import(s, options, &progress)
            });
            let message = result.map_err(status).map(|imported| {
                let triangles = this.triangle_counts(&imported.scene);
                pb::ImportEvent {
                    body: Some(pb::import_event::Body::Result(pb::ImportResult {
                        scene: Some(convert::scene_to_pb(&imported.scene, &triangles)),
                        cached: imported.cached,
                        seconds: imported.elapsed.as_secs_f64(),
                    })),
                }
            });
            let _ = tx.blocking_send(message);
        });
        ReceiverStream::new(rx)
    }

    fn scene(&self, id: &str) -> Result<Scene, Status> {
        if id.is_empty() {
            return Err(Status::invalid_argument("scene_id: empty"));
        }
        self.engine.scene(&SceneId(id.to_owned())).map_err(status)
    }

    /// Each prototype's triangle count at its current parameters, 0 when not tessellated.
    fn triangle_counts(&self, scene: &Scene) -> Vec<u64> {
        scene
            .prototypes
            .iter()
            .map(|p| match self.engine.cached_mesh(p) {
                Ok(Some(m)) => m.triangles.len() as u64,
                _ => 0,
            })
            .collect()
    }

    fn resolve(scene: &Scene, selector: &Selector) -> Result<Vec<usize>, Status> {
        selector
            .resolve(scene)
            .map_err(|e| Status::not_found(e.to_string()))
    }
}

/// A header message, then `bytes` in chunks; stops when the client goes away.
fn chunked<C: Send + 'static>(header: C, bytes: Vec<u8>, data: fn(Vec<u8>) -> C) -> Stream<C> {
    let (tx, rx) = mpsc::channel(8);
    tokio::spawn(async move {
        if tx.send(Ok(header)).await.is_err() {
            return;
        }
        for chunk in bytes.chunks(CHUNK) {
            if tx.send(Ok(data(chunk.to_vec()))).await.is_err() {
                return;
            }
        }
    });
    ReceiverStream::new(rx)
}

#[tonic::async_trait]
impl pb::cadmesh_server::Cadmesh for Service {
    type ImportPathStream = Stream<pb::ImportEvent>;
    type ImportUploadStream = Stream<pb::ImportEvent>;
    type TessellateStream = Stream<pb::TessellateEvent>;
    type FetchMeshStream = Stream<pb::MeshChunk>;
    type ExportStream = Stream<pb::FileChunk>;

    async fn import_path(
        &self,
        request: Request<pb::ImportPathRequest>,
    ) -> Result<Response<Self::ImportPathStream>, Status> {
        let r = request.into_inner();
        let path = self.allowed(&r.path)?;
        let options = codepage(&r.codepage)?;
        info!(path = %path.display(), "import by path");
        let load = move || StepSource::read(&path).map_err(Error::from);
        Ok(Response::new(self.import_stream(load, options)))
    }

    async fn import_upload(
        &self,
        request: Request<Streaming<pb::UploadChunk>>,
    ) -> Result<Response<Self::ImportUploadStream>, Status> {
        let mut chunks = request.into_inner();
        let header = match chunks.message().await? {
            Some(pb::UploadChunk {
                body: Some(pb::upload_chunk::Body::Header(h)),
            }) => h,
            _ => {
                return Err(Status::invalid_argument(
                    "the first upload message must be the header",
                ))
            }
        };
        if header.size > self.policy.max_upload {
            return Err(Status::resource_exhausted(format!(
                "upload of {} bytes exceeds this server's limit of {} bytes",
                header.size, self.policy.max_upload
            )));
        }
        let options = codepage(&header.codepage)?;
        let mut data = Vec::with_capacity(header.size as usize);
        while let Some(chunk) = chunks.message().await? {
            match chunk.body {
                Some(pb::upload_chunk::Body::Data(d)) => {
                    if (data.len() + d.len()) as u64 > header.size {
                        return Err(Status::invalid_argument(format!(
                            "upload is longer than the {} bytes its header announced",
                            header.size
                        )));
                    }
                    data.extend_from_slice(&d);
                }
                _ => {
                    return Err(Status::invalid_argument(
                        "only data may follow the upload header",
                    ))
                }
            }
        }
        if data.len() as u64 != header.size {
            return Err(Status::invalid_argument(format!(
                "upload ended after {} of {} bytes",
                data.len(),
                header.size
            )));
        }
        let name = if header.file_name.is_empty() {
            "upload.step".to_owned()
        } else {
            header.file_name
        };
        let load = move || StepSource::from_bytes(&name, data).map_err(Error::from);
        Ok(Response::new(self.import_stream(load, options)))
    }

    async fn get_scene(
        &self,
        request: Request<pb::SceneRef>,
    ) -> Result<Response<pb::Scene>, Status> {
        let this = self.clone();
        let id = request.into_inner().scene_id;
        blocking(move || {
            let scene = this.scene(&id)?;
            Ok(Response::new(convert::scene_to_pb(
                &scene,
                &this.triangle_counts(&scene),
            )))
        })
        .await
    }

    async fn get_part(&self, request: Request<pb::PartRef>) -> Result<Response<pb::Part>, Status> {
        let this = self.clone();
        let r = request.into_inner();
        blocking(move || {
            let scene = this.scene(&r.scene_id)?;
            let i = Service::resolve(&scene, &Selector::Parts(vec![r.part_id.clone()]))?[0];
            let triangles = match this.engine.cached_mesh(&scene.prototypes[i]) {
                Ok(Some(m)) => m.triangles.len() as u64,
                _ => 0,
            };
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
        blocking(move || {
            let scenes = this.engine.store().scenes().map_err(|e| status(e.into()))?;
            Ok(Response::new(pb::ListScenesResponse {
                scenes: scenes
                    .into_iter()
                    .map(|s| pb::SceneListing {
                        scene_id: s.id.0,
                        source_name: s.source_name,
                        parts: s.parts as u32,
                        nodes: s.nodes as u32,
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
        let id = request.into_inner().scene_id;
        blocking(move || {
            let deleted = this
                .engine
                .store()
                .delete_scene(&SceneId(id.clone()))
                .map_err(|e| status(e.into()))?;
            if !deleted {
                return Err(Status::not_found(format!(
                    "no scene with id {id} in the cache"
                )));
            }
            Ok(Response::new(pb::DeleteSceneResponse { deleted }))
        })
        .await
    }

    async fn get_stats(
        &self,
        request: Request<pb::StatsRequest>,
    ) -> Result<Response<pb::Stats>, Status> {
        let this = self.clone();
        let r = request.into_inner();
        blocking(move || {
            let scene = this.scene(&r.scene_id)?;
            let selector = match &r.selector {
                Some(_) => convert::selector_from_pb(r.selector.as_ref(), "selector")?,
                None => Selector::All,
            };
            let selected = Service::resolve(&scene, &selector)?;
            // Decode only the selected parts' meshes: a mesh record can be megabytes.
            let mut meshes = vec![None; scene.prototypes.len()];
            for &i in &selected {
                meshes[i] = this.engine.cached_mesh(&scene.prototypes[i]).ok().flatten();
            }
            let refs: Vec<_> = meshes.iter().map(Option::as_ref).collect();
            let stats = cadmesh_engine::stats::stats(&scene, &selected, &refs);
            Ok(Response::new(convert::stats_to_pb(&scene, &stats)))
        })
        .await
    }

    async fn tessellate(
        &self,
        request: Request<pb::TessellateRequest>,
    ) -> Result<Response<Self::TessellateStream>, Status> {
        let r = request.into_inner();
        // No params: mesh each selected part at the parameters it already has.
        let params = match &r.params {
            Some(p) => Some(convert::params_from_pb(Some(p))?),
            None => None,
        };
        let selector = convert::selector_from_pb(r.selector.as_ref(), "selector")?;
        let mut scene = {
            let this = self.clone();
            let id = r.scene_id.clone();
            blocking(move || this.scene(&id)).await?
        };
        let selected = Service::resolve(&scene, &selector)?;
        let (tx, rx) = mpsc::channel(64);
        let this = self.clone();
        tokio::task::spawn_blocking(move || {
            let _span =
                info_span!("tessellate", scene = %scene.id, parts = selected.len()).entered();
            let progress = streamed(&tx, |e| pb::TessellateEvent {
                body: Some(pb::tessellate_event::Body::Progress(progress_pb(e))),
            });
            let parts_tx = tx.clone();
            let on_part = move |done: usize, total: usize| {
                let _ = parts_tx.try_send(Ok(pb::TessellateEvent {
                    body: Some(pb::tessellate_event::Body::Progress(pb::Progress {
                        phase: "parts".into(),
                        fraction: done as f64 / total.max(1) as f64,
                        done: done as u32,
                        total: total as u32,
                    })),
                }));
            };
            let result = match params {
                Some(params) => this.engine.set_params(&mut scene, Some(&selected), params),
                None => Ok(()),
            }
            .and_then(|()| {
                this.engine
                    .meshes_of(&scene, Some(&selected), &progress, &on_part)
            });
            let message = result.map_err(status).map(|(meshes, report)| {
                let refs: Vec<_> = meshes.iter().map(|m| m.as_deref()).collect();
                let stats = cadmesh_engine::stats::stats(&scene, &selected, &refs);
                pb::TessellateEvent {
                    body: Some(pb::tessellate_event::Body::Result(pb::TessellateResult {
                        parts: stats
                            .per_part
                            .iter()
                            .map(|p| convert::part_stats_to_pb(&scene, p))
                            .collect(),
                        failures: report.failures,
                        seconds: report.elapsed.as_secs_f64(),
                    })),
                }
            });
            let _ = tx.blocking_send(message);
        });
        Ok(Response::new(ReceiverStream::new(rx)))
    }

    async fn get_charts(
        &self,
        request: Request<pb::PartRef>,
    ) -> Result<Response<pb::Charts>, Status> {
        let this = self.clone();
        let r = request.into_inner();
        blocking(move || {
            let mut scene = this.scene(&r.scene_id)?;
            let i = Service::resolve(&scene, &Selector::Parts(vec![r.part_id.clone()]))?[0];
            let _span = info_span!("charts", scene = %scene.id, part = %r.part_id).entered();
            let mesh = this
                .engine
                .uv_mesh(&mut scene, i, &Progress::silent())
                .map_err(status)?;
            Ok(Response::new(convert::charts_to_pb(
                &r.part_id,
                &mesh,
                &scene.prototypes[i].uv,
            )))
        })
        .await
    }

    async fn edit_charts(
        &self,
        request: Request<pb::EditChartsRequest>,
    ) -> Result<Response<pb::Charts>, Status> {
        use cadmesh_engine::engine::ChartEdit;
        let this = self.clone();
        let r = request.into_inner();
        blocking(move || {
            let mut scene = this.scene(&r.scene_id)?;
            let i = Service::resolve(&scene, &Selector::Parts(vec![r.part_id.clone()]))?[0];
            let _span = info_span!("edit_charts", scene = %scene.id, part = %r.part_id).entered();
            if let Some(options) = &r.options {
                this.engine
                    .set_uv(&mut scene, Some(&[i]), |s| {
                        convert::apply_uv_options(options, s)
                    })
                    .map_err(status)?;
            }
            use pb::edit_charts_request::Edit;
            let edit = match &r.edit {
                Some(Edit::Merge(ids)) if ids.ids.len() >= 2 => {
                    Some(ChartEdit::Merge(ids.ids.clone()))
                }
                Some(Edit::Merge(_)) => {
                    return Err(Status::invalid_argument(
                        "merge.ids: give at least two charts",
                    ))
                }
                Some(Edit::Split(ids)) if !ids.ids.is_empty() => {
                    Some(ChartEdit::Split(ids.ids.clone()))
                }
                Some(Edit::Split(_)) => return Err(Status::invalid_argument("split.ids: empty")),
                Some(Edit::Reset(true)) => Some(ChartEdit::Reset),
                Some(Edit::Reset(false)) | None => None,
            };
            let mesh = match edit {
                Some(edit) => this
                    .engine
                    .edit_charts(&mut scene, i, &edit, &Progress::silent())
                    .map_err(status)?,
                // Options only: they may just have turned the part's UVs off.
                None => this
                    .engine
                    .part_mesh_now(&scene, i, &Progress::silent())
                    .map_err(status)?,
            };
            Ok(Response::new(convert::charts_to_pb(
                &r.part_id,
                &mesh,
                &scene.prototypes[i].uv,
            )))
        })
        .await
    }

    async fn fetch_mesh(
        &self,
        request: Request<pb::PartRef>,
    ) -> Result<Response<Self::FetchMeshStream>, Status> {
        let this = self.clone();
        let r = request.into_inner();
        let (header, bytes) = blocking(move || {
            let scene = this.scene(&r.scene_id)?;
            let selected = Service::resolve(&scene, &Selector::Parts(vec![r.part_id.clone()]))?;
            let (meshes, report) = this
                .engine
                .meshes_of(&scene, Some(&selected), &Progress::silent(), &|_, _| {})
                .map_err(status)?;
            let mesh = meshes[selected[0]].clone().ok_or_else(|| {
                Status::internal(
                    report
                        .failures
                        .first()
                        .cloned()
                        .unwrap_or_else(|| "the part has no faces".into()),
                )
            })?;
            let mut bytes =
                Vec::with_capacity(mesh.vertex_points.len() * 24 + mesh.triangles.len() * 16);
            for &p in &mesh.vertex_points {
                mesh.points[p as usize]
                    .iter()
                    .for_each(|v| bytes.extend(v.to_le_bytes()));
            }
            for n in &mesh.normals {
                n.iter().for_each(|v| bytes.extend(v.to_le_bytes()));
            }
            for t in &mesh.triangles {
                t.iter().for_each(|v| bytes.extend(v.to_le_bytes()));
            }
            for f in &mesh.triangle_faces {
                bytes.extend(f.to_le_bytes());
            }
            let header = pb::MeshHeader {
                vertices: mesh.vertex_points.len() as u32,
                triangles: mesh.triangles.len() as u32,
                data_bytes: bytes.len() as u64,
            };
            Ok((header, bytes))
        })
        .await?;
        let first = pb::MeshChunk {
            body: Some(pb::mesh_chunk::Body::Header(header)),
        };
        Ok(Response::new(chunked(first, bytes, |d| pb::MeshChunk {
            body: Some(pb::mesh_chunk::Body::Data(d)),
        })))
    }

    async fn export(
        &self,
        request: Request<pb::ExportRequest>,
    ) -> Result<Response<Self::ExportStream>, Status> {
        let r = request.into_inner();
        let (format, ext) = match pb::Format::try_from(r.format) {
            Ok(pb::Format::Fbx) => (Format::Fbx, "fbx"),
            Ok(pb::Format::Glb) => (Format::Glb, "glb"),
            _ => {
                return Err(Status::invalid_argument(
                    "format: choose FORMAT_FBX or FORMAT_GLB",
                ))
            }
        };
        let this = self.clone();
        let (header, bytes) = blocking(move || {
            let scene = this.scene(&r.scene_id)?;
            let _span = info_span!("export", scene = %scene.id, format = ext).entered();
            let (meshes, _) = this
                .engine
                .meshes(&scene, &Progress::silent(), &|_, _| {})
                .map_err(status)?;
            let mut out = std::io::Cursor::new(Vec::new());
            this.engine
                .export(&scene, &meshes, format, &mut out)
                .map_err(status)?;
            let bytes = out.into_inner();
            let stem = Path::new(&scene.source_name)
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_else(|| scene.id.0.clone());
            let stem = stem
                .strip_suffix(".step")
                .or_else(|| stem.strip_suffix(".stp"))
                .unwrap_or(&stem)
                .to_owned();
            let header = pb::FileHeader {
                file_name: format!("{stem}.{ext}"),
                size: bytes.len() as u64,
            };
            Ok((header, bytes))
        })
        .await?;
        let first = pb::FileChunk {
            body: Some(pb::file_chunk::Body::Header(header)),
        };
        Ok(Response::new(chunked(first, bytes, |d| pb::FileChunk {
            body: Some(pb::file_chunk::Body::Data(d)),
        })))
    }
}
