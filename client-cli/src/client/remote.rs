//! A `cadmeshd` over gRPC (plain or TLS, with an optional bearer token). Every answer is
//! translated into engine types here, once.

use super::{Client, Exported, OnPart, PartChange, Tessellated};
use crate::failure::{
    status_failure, Failure, EXIT_INTERRUPTED, EXIT_OUTPUT, EXIT_SERVER, EXIT_USAGE,
};
use cadmesh_engine::engine::{ChartEdit, ExportOptions, Imported, MeshCheck};
use cadmesh_engine::export::Format;
use cadmesh_engine::external_refs;
use cadmesh_engine::import::ImportOptions;
use cadmesh_engine::profile::ExportProfile;
use cadmesh_engine::progress::Progress;
use cadmesh_engine::scene::Scene;
use cadmesh_engine::select::Selector;
use cadmesh_engine::source::StepSource;
use cadmesh_engine::stats::Stats;
use cadmesh_engine::store::SceneListing;
use cadmesh_engine::tessellation::TessellationParams;
use cadmesh_engine::uv::{PartCharts, UvChange};
use cadmesh_geometry::mesh::Mesh;
use cadmesh_proto::convert;
use cadmesh_proto::v1 as pb;
use cadmesh_proto::v1::cadmesh_client::CadmeshClient;
use std::future::Future;
use std::io::Write;
use std::path::Path;
use std::time::{Duration, Instant};
use tonic::transport::{Certificate, Channel, ClientTlsConfig, Endpoint};
use tonic::Streaming;

/// Upload chunks: well under gRPC's default 4 MiB message limit.
const CHUNK: usize = 64 * 1024;
/// How often a call checks whether the command was interrupted.
const STOP_CHECK: Duration = Duration::from_millis(50);
/// How long a command keeps retrying a call that a busy daemon refused, at most.
const BUSY_PATIENCE: Duration = Duration::from_secs(600);

/// A [`Client`] talking to a cadmeshd.
pub struct Remote {
    /// Shared by forks (`block_on` may run on several threads at once).
    rt: std::sync::Arc<tokio::runtime::Runtime>,
    client: CadmeshClient<Channel>,
    token: Option<String>,
    url: String,
}

impl Remote {
    /// Connects to `url`; `https://` URLs use TLS, trusting `ca_cert` (PEM) when given and the
    /// public web roots otherwise.
    pub fn connect(
        url: &str,
        token: Option<String>,
        ca_cert: Option<&Path>,
    ) -> Result<Remote, Failure> {
        let unreachable = |e: &dyn std::fmt::Display| {
            Failure::new(EXIT_SERVER, format!("cannot reach cadmeshd at {url}: {e}"))
        };
        let mut endpoint = Endpoint::from_shared(url.to_owned())
            .map_err(|e| Failure::new(EXIT_USAGE, format!("--server {url}: not a URL ({e})")))?;
        if url.starts_with("https://") {
            let mut tls = ClientTlsConfig::new();
            tls = match ca_cert {
                Some(path) => {
                    let pem = std::fs::read(path).map_err(|e| {
                        Failure::new(EXIT_USAGE, format!("--ca-cert {}: {e}", path.display()))
                    })?;
                    tls.ca_certificate(Certificate::from_pem(pem))
                }
                None => tls.with_webpki_roots(),
            };
            endpoint = endpoint.tls_config(tls).map_err(|e| unreachable(&e))?;
        } else if ca_cert.is_some() {
            return Err(Failure::new(
                EXIT_USAGE,
                format!("--ca-cert is for TLS: use an https:// URL, not {url}"),
            ));
        }
        let rt = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(2)
            .enable_all()
            .build()
            .map_err(|e| {
                Failure::new(EXIT_SERVER, format!("cannot start the client runtime: {e}"))
            })?;
        let channel = rt
            .block_on(endpoint.connect())
            .map_err(|e| unreachable(&DisplayChain(&e)))?;
        Ok(Remote {
            rt: std::sync::Arc::new(rt),
            client: CadmeshClient::new(channel),
            token,
            url: url.to_owned(),
        })
    }

    fn request<T>(&self, message: T) -> tonic::Request<T> {
        let mut request = tonic::Request::new(message);
        if let Some(token) = &self.token {
            if let Ok(value) = format!("Bearer {token}").parse() {
                request.metadata_mut().insert("authorization", value);
            }
        }
        request
    }

    /// [`Remote::run`] for calls a busy daemon may refuse: each refusal that says when to try
    /// again is waited out (a note says so) and the call made anew, for up to
    /// [`BUSY_PATIENCE`].
    fn run_patiently<T, F: Future<Output = Result<T, Failure>>>(
        &self,
        progress: &Progress,
        mut call: impl FnMut() -> F,
    ) -> Result<T, Failure> {
        let started = Instant::now();
        loop {
            match self.run(progress, call()) {
                Err(f) if f.retry_after.is_some() && started.elapsed() < BUSY_PATIENCE => {
                    let wait = f.retry_after.unwrap_or(STOP_CHECK);
                    eprintln!("note: {}; trying again in {} s", f.message, wait.as_secs());
                    let until = Instant::now() + wait;
                    while Instant::now() < until {
                        if progress.should_stop() {
                            return Err(Failure::new(EXIT_INTERRUPTED, "interrupted"));
                        }
                        std::thread::sleep(STOP_CHECK);
                    }
                }
                other => return other,
            }
        }
    }

    /// Runs `call` until it ends or `progress` says stop; stopping drops the call, which
    /// cancels it on the daemon (it sees its client go).
    fn run<T>(
        &self,
        progress: &Progress,
        call: impl Future<Output = Result<T, Failure>>,
    ) -> Result<T, Failure> {
        self.rt.block_on(async {
            let stopped = async {
                while !progress.should_stop() {
                    tokio::time::sleep(STOP_CHECK).await;
                }
            };
            tokio::select! {
                result = call => result,
                () = stopped => Err(Failure::new(
                    EXIT_INTERRUPTED,
                    format!("interrupted; {} cancels the work", self.url),
                )),
            }
        })
    }

    /// Uploads `path` and waits for the import.
    fn upload(
        &self,
        path: &Path,
        options: &ImportOptions,
        progress: &Progress,
    ) -> Result<pb::ImportResult, Failure> {
        let unreadable = |e: String| {
            Failure::new(
                crate::failure::EXIT_INPUT,
                format!("cannot read {}: {e}", path.display()),
            )
        };
        let (name, data) = match multi_file_archive(path)? {
            Some(archive) => archive,
            None => (
                path.file_name()
                    .map(|n| n.to_string_lossy().into_owned())
                    .unwrap_or_default(),
                std::fs::read(path).map_err(|e| unreadable(e.to_string()))?,
            ),
        };
        let header = pb::UploadChunk {
            body: Some(pb::upload_chunk::Body::Header(pb::UploadHeader {
                file_name: name,
                size: data.len() as u64,
                codepage: options.codepage.map_or("", |c| c.name()).to_owned(),
                sha256: String::new(),
                allow_missing_refs: options.allow_missing_references,
            })),
        };
        let chunks: Vec<pb::UploadChunk> = std::iter::once(header)
            .chain(data.chunks(CHUNK).map(|c| pb::UploadChunk {
                body: Some(pb::upload_chunk::Body::Data(c.to_vec())),
            }))
            .collect();
        self.run_patiently(progress, || {
            let request = self.request(tokio_stream::iter(chunks.clone()));
            let mut client = self.client.clone();
            async move {
                let events = client
                    .import_upload(request)
                    .await
                    .map_err(status_failure)?
                    .into_inner();
                until_result(events, progress, &|_, _| {}).await
            }
        })
    }

    fn scene_parts(scene: &Scene, part: usize) -> pb::PartRef {
        pb::PartRef {
            scene_id: scene.id.0.clone(),
            part_id: scene.prototypes[part].id.0.clone(),
        }
    }
}

impl Client for Remote {
    fn job_queue(&mut self) -> Result<&mut dyn super::JobQueue, Failure> {
        Ok(self)
    }

    fn fork(&self) -> Box<dyn Client + Send> {
        Box::new(Remote {
            rt: self.rt.clone(),
            client: self.client.clone(),
            token: self.token.clone(),
            url: self.url.clone(),
        })
    }

    fn watch(
        &mut self,
        id: &str,
        on_watching: &mut dyn FnMut(),
        on_change: &mut dyn FnMut(&super::SceneChange),
        progress: &Progress,
    ) -> Result<(), Failure> {
        let request = self.request(pb::SceneRef {
            scene_id: id.to_owned(),
        });
        let mut client = self.client.clone();
        self.run(progress, async move {
            let mut events = client
                .watch_scene(request)
                .await
                .map_err(status_failure)?
                .into_inner();
            on_watching();
            while let Some(e) = events.message().await.map_err(status_failure)? {
                let kind = match e.body {
                    Some(pb::scene_event::Body::PartsChanged(c)) => super::SceneChangeKind::Parts(
                        c.parts
                            .into_iter()
                            .map(|p| super::ChangedPart {
                                id: p.part_id,
                                name: p.name,
                                revision: p.revision,
                                triangles: p.triangles,
                            })
                            .collect(),
                    ),
                    Some(pb::scene_event::Body::Deleted(_)) => super::SceneChangeKind::Deleted,
                    // A newer daemon's event this client does not know.
                    None => continue,
                };
                on_change(&super::SceneChange {
                    by_client: e.by_client,
                    kind,
                });
            }
            Ok(())
        })
    }

    fn status(&mut self) -> Result<super::ServerStatus, Failure> {
        let request = self.request(pb::ServerStatusRequest {});
        let mut client = self.client.clone();
        let s = self
            .run(&Progress::silent(), async move {
                client
                    .get_server_status(request)
                    .await
                    .map_err(status_failure)
            })?
            .into_inner();
        Ok(super::ServerStatus {
            version: s.version,
            scheduler: cadmesh_engine::schedule::SchedulerStatus {
                slots: s.slots as usize,
                busy: s.busy as usize,
                queued_interactive: s.queued_interactive as usize,
                queued_bulk: s.queued_bulk as usize,
                bulk_requests: s.bulk_requests as usize,
                max_bulk_requests: s.max_bulk_requests as usize,
                interactive_wait_p50: s.interactive_wait_p50,
                interactive_wait_p95: s.interactive_wait_p95,
                bulk_wait_p50: s.bulk_wait_p50,
                bulk_wait_p95: s.bulk_wait_p95,
                units_run: s.units_run,
                superseded: s.superseded,
                refused_busy: s.refused_busy,
                utilization: s.utilization,
            },
            cache_bytes: s.cache_bytes,
            scenes: s.scenes,
        })
    }

    fn import(
        &mut self,
        path: &Path,
        options: &ImportOptions,
        progress: &Progress,
    ) -> Result<Imported, Failure> {
        let started = Instant::now();
        let result = self.upload(path, options, progress)?;
        let scene = result.scene.as_ref().ok_or_else(|| {
            Failure::new(
                EXIT_SERVER,
                format!("{} answered an import without a scene", self.url),
            )
        })?;
        Ok(Imported {
            scene: convert::scene_from_pb(scene),
            cached: result.cached,
            elapsed: started.elapsed(),
            // The daemon's workers keep the kernel's phases in its log.
            phases: Vec::new(),
        })
    }

    fn scenes(&mut self) -> Result<Vec<SceneListing>, Failure> {
        let request = self.request(pb::ListScenesRequest {});
        let mut client = self.client.clone();
        let listed = self.run(&Progress::silent(), async move {
            client.list_scenes(request).await.map_err(status_failure)
        })?;
        Ok(listed
            .into_inner()
            .scenes
            .into_iter()
            .map(|s| SceneListing {
                id: cadmesh_engine::scene::SceneId(s.scene_id),
                source_name: s.source_name,
                importing: s.importing.map(convert::import_state_from_pb),
                parts: s.parts as usize,
                nodes: s.nodes as usize,
                source_bytes: s.source_bytes,
                imported_at: s.imported_at,
            })
            .collect())
    }

    fn save_profile(&mut self, scene: &str, profile: &ExportProfile) -> Result<(), Failure> {
        let request = self.request(pb::SaveExportProfileRequest {
            scene_id: scene.to_owned(),
            profile: Some(convert::profile_to_pb(profile)),
        });
        let mut client = self.client.clone();
        self.run(&Progress::silent(), async move {
            client
                .save_export_profile(request)
                .await
                .map_err(status_failure)
        })?;
        Ok(())
    }

    fn profiles(&mut self, scene: &str) -> Result<Vec<ExportProfile>, Failure> {
        let request = self.request(pb::SceneRef {
            scene_id: scene.to_owned(),
        });
        let mut client = self.client.clone();
        let listed = self.run(&Progress::silent(), async move {
            client
                .list_export_profiles(request)
                .await
                .map_err(status_failure)
        })?;
        listed
            .into_inner()
            .profiles
            .iter()
            .map(|p| {
                convert::profile_from_pb(Some(p)).map_err(|e| {
                    Failure::new(EXIT_SERVER, format!("the daemon sent a bad profile: {e}"))
                })
            })
            .collect()
    }

    fn delete_profile(&mut self, scene: &str, name: &str) -> Result<(), Failure> {
        let request = self.request(pb::ExportProfileRef {
            scene_id: scene.to_owned(),
            name: name.to_owned(),
        });
        let mut client = self.client.clone();
        self.run(&Progress::silent(), async move {
            client
                .delete_export_profile(request)
                .await
                .map_err(status_failure)
        })?;
        Ok(())
    }

    fn scene(&mut self, id: &str) -> Result<Scene, Failure> {
        let request = self.request(pb::SceneRef {
            scene_id: id.to_owned(),
        });
        let mut client = self.client.clone();
        let scene = self.run(&Progress::silent(), async move {
            client.get_scene(request).await.map_err(status_failure)
        })?;
        Ok(convert::scene_from_pb(&scene.into_inner()))
    }

    fn tessellate(
        &mut self,
        scene: &Scene,
        selector: &Selector,
        change: &PartChange,
        progress: &Progress,
        on_part: OnPart,
    ) -> Result<Tessellated, Failure> {
        let message = pb::TessellateRequest {
            scene_id: scene.id.0.clone(),
            selector: Some(convert::selector_to_pb(selector)),
            // With a count per part the daemon chooses each chord: only the rest is sent.
            params: change.params.as_ref().map(|p| pb::TessellationParams {
                chord: if change.part_triangles.is_some() {
                    None
                } else {
                    convert::params_to_pb(p).chord
                },
                ..convert::params_to_pb(p)
            }),
            uv: change.uv.as_ref().map(convert::uv_change_to_pb),
            part_triangles: change.part_triangles.unwrap_or(0),
        };
        let r = self.run_patiently(progress, || {
            let request = self.request(message.clone());
            let mut client = self.client.clone();
            async move {
                let events = client
                    .tessellate(request)
                    .await
                    .map_err(status_failure)?
                    .into_inner();
                until_result(events, progress, on_part).await
            }
        })?;
        Ok(Tessellated {
            stats: convert::stats_from_pb(scene, &r.parts),
            failures: r.failures,
            warnings: r.warnings,
            meshed: r.meshed as usize,
            cached: r.cached as usize,
            seconds: r.seconds,
            uv: Default::default(),
            budget: r.budget.as_ref().map(convert::budget_report_from_pb),
        })
    }

    fn check(
        &mut self,
        scene: &Scene,
        selector: &Selector,
        params: Option<&TessellationParams>,
        progress: &Progress,
    ) -> Result<MeshCheck, Failure> {
        let message = pb::CheckMeshRequest {
            scene_id: scene.id.0.clone(),
            selector: Some(convert::selector_to_pb(selector)),
            params: params.map(convert::params_to_pb),
        };
        let r = self.run_patiently(progress, || {
            let request = self.request(message.clone());
            let mut client = self.client.clone();
            async move {
                let events = client
                    .check_mesh(request)
                    .await
                    .map_err(status_failure)?
                    .into_inner();
                until_result(events, progress, &|_, _| {}).await
            }
        })?;
        Ok(convert::check_from_pb(r))
    }

    fn fit_budget(
        &mut self,
        scene: &Scene,
        target: u64,
        base: Option<&TessellationParams>,
        progress: &Progress,
    ) -> Result<cadmesh_engine::budget::BudgetReport, Failure> {
        let message = pb::FitBudgetRequest {
            scene_id: scene.id.0.clone(),
            target_triangles: target,
            params: base.map(convert::params_to_pb),
        };
        let r = self.run_patiently(progress, || {
            let request = self.request(message.clone());
            let mut client = self.client.clone();
            async move {
                let events = client
                    .fit_budget(request)
                    .await
                    .map_err(status_failure)?
                    .into_inner();
                until_result(events, progress, &|_, _| {}).await
            }
        })?;
        Ok(convert::budget_report_from_pb(&r))
    }

    fn stats(&mut self, scene: &Scene, selector: &Selector) -> Result<Stats, Failure> {
        let request = self.request(pb::StatsRequest {
            scene_id: scene.id.0.clone(),
            selector: Some(convert::selector_to_pb(selector)),
        });
        let mut client = self.client.clone();
        let s = self
            .run(&Progress::silent(), async move {
                client.get_stats(request).await.map_err(status_failure)
            })?
            .into_inner();
        let mut stats = convert::stats_from_pb(scene, &s.per_part);
        stats.untessellated = s.untessellated;
        Ok(stats)
    }

    fn export(
        &mut self,
        scene: &Scene,
        format: Format,
        options: &ExportOptions,
        out: &mut std::fs::File,
        progress: &Progress,
    ) -> Result<Exported, Failure> {
        let (lods, lod_factors, lod_triangles) = convert::lod_chain_to_pb(options.lods.as_ref());
        let message = pb::ExportRequest {
            scene_id: scene.id.0.clone(),
            format: match format {
                Format::Fbx => pb::Format::Fbx,
                Format::Glb => pb::Format::Glb,
            } as i32,
            lods,
            lod_factors,
            lod_triangles,
            hidden: convert::hidden_to_pb(&options.hidden),
            structure: convert::structure_to_pb(&options.structure),
            target_triangles: options.target_triangles.unwrap_or(0),
            profile: String::new(),
        };
        let (header, bytes) = self.run_patiently(progress, || {
            let request = self.request(message.clone());
            let mut client = self.client.clone();
            async move {
                let chunks = client
                    .export(request)
                    .await
                    .map_err(status_failure)?
                    .into_inner();
                download(chunks, progress).await
            }
        })?;
        if header.size != bytes.len() as u64 {
            return Err(Failure::new(EXIT_SERVER, "the export stream ended early"));
        }
        out.write_all(&bytes)
            .map_err(|e| Failure::new(EXIT_OUTPUT, format!("cannot write the output: {e}")))?;
        Ok(Exported {
            hidden: header
                .hidden
                .as_ref()
                .map(|h| convert::hidden_report_from_pb(h, options.hidden.mode)),
            lod_levels: convert::lod_levels_from_pb(&header.lod_levels),
            lod_triangles: header.lod_triangles,
            structure: header
                .structure
                .as_ref()
                .map(convert::structure_report_from_pb),
            budget: header.budget.as_ref().map(convert::budget_report_from_pb),
        })
    }

    fn mesh(&mut self, scene: &Scene, part: usize, progress: &Progress) -> Result<Mesh, Failure> {
        let request = self.request(Self::scene_parts(scene, part));
        let mut client = self.client.clone();
        let (header, bytes) = self.run(progress, async move {
            let chunks = client
                .fetch_mesh(request)
                .await
                .map_err(status_failure)?
                .into_inner();
            download(chunks, progress).await
        })?;
        convert::mesh_from_payload(&header, &bytes)
            .map_err(|e| Failure::new(EXIT_SERVER, format!("{}: {e}", self.url)))
    }

    fn charts(
        &mut self,
        scene: &Scene,
        part: usize,
        options: Option<&UvChange>,
        edit: Option<&ChartEdit>,
        progress: &Progress,
    ) -> Result<PartCharts, Failure> {
        use pb::edit_charts_request::Edit;
        let at = Self::scene_parts(scene, part);
        let mut client = self.client.clone();
        let charts = if options.is_none() && edit.is_none() {
            let request = self.request(at);
            self.run(progress, async move {
                client.get_charts(request).await.map_err(status_failure)
            })?
        } else {
            let request = self.request(pb::EditChartsRequest {
                scene_id: at.scene_id,
                part_id: at.part_id,
                edit: edit.map(|e| match e {
                    ChartEdit::Merge(ids) => Edit::Merge(pb::ChartIds { ids: ids.clone() }),
                    ChartEdit::Split(ids) => Edit::Split(pb::ChartIds { ids: ids.clone() }),
                    ChartEdit::Reset => Edit::Reset(true),
                    ChartEdit::Set(edits) => Edit::Set(convert::uv_edits_to_pb(edits)),
                }),
                options: options.map(convert::uv_change_to_pb),
            });
            self.run(progress, async move {
                client.edit_charts(request).await.map_err(status_failure)
            })?
        };
        Ok(convert::charts_from_pb(part, &charts.into_inner()))
    }
}

/// One message of a streamed answer: progress, or the result.
enum Step<R> {
    Progress(pb::Progress),
    Result(R),
    Nothing,
}

/// Answers that stream progress events and end with one result.
trait Streamed {
    type Result;
    fn step(self) -> Step<Self::Result>;
}

impl Streamed for pb::ImportEvent {
    type Result = pb::ImportResult;
    fn step(self) -> Step<pb::ImportResult> {
        use pb::import_event::Body;
        match self.body {
            Some(Body::Progress(p)) => Step::Progress(p),
            Some(Body::Result(r)) => Step::Result(r),
            None => Step::Nothing,
        }
    }
}

impl Streamed for pb::CheckMeshEvent {
    type Result = pb::MeshCheck;
    fn step(self) -> Step<pb::MeshCheck> {
        use pb::check_mesh_event::Body;
        match self.body {
            Some(Body::Progress(p)) => Step::Progress(p),
            Some(Body::Result(r)) => Step::Result(r),
            None => Step::Nothing,
        }
    }
}

impl Streamed for pb::FitBudgetEvent {
    type Result = pb::BudgetReport;
    fn step(self) -> Step<pb::BudgetReport> {
        use pb::fit_budget_event::Body;
        match self.body {
            Some(Body::Progress(p)) => Step::Progress(p),
            Some(Body::Result(r)) => Step::Result(r),
            None => Step::Nothing,
        }
    }
}

impl Streamed for pb::TessellateEvent {
    type Result = pb::TessellateResult;
    fn step(self) -> Step<pb::TessellateResult> {
        use pb::tessellate_event::Body;
        match self.body {
            Some(Body::Progress(p)) => Step::Progress(p),
            Some(Body::Result(r)) => Step::Result(r),
            None => Step::Nothing,
        }
    }
}

/// Reports a daemon's progress event: part counts to `on_part`, phases to `progress`.
fn relay(p: &pb::Progress, progress: &Progress, on_part: OnPart) {
    if p.total > 0 {
        on_part(p.done as usize, p.total as usize);
    } else {
        progress.report(&p.phase, p.fraction);
    }
}

/// Reads `events` to their result, relaying progress.
async fn until_result<E: Streamed>(
    mut events: Streaming<E>,
    progress: &Progress,
    on_part: OnPart<'_>,
) -> Result<E::Result, Failure> {
    while let Some(e) = events.message().await.map_err(status_failure)? {
        match e.step() {
            Step::Progress(p) => relay(&p, progress, on_part),
            Step::Result(r) => return Ok(r),
            Step::Nothing => {}
        }
    }
    Err(Failure::new(
        EXIT_SERVER,
        "the daemon ended the call without a result",
    ))
}

/// One message of a download: progress, the header, or bytes.
enum Piece<H> {
    Progress(pb::Progress),
    Header(H),
    Data(Vec<u8>),
    Nothing,
}

/// Answers that stream progress, then a header and the bytes in chunks.
trait Download {
    type Header;
    fn piece(self) -> Piece<Self::Header>;
}

impl Download for pb::FileChunk {
    type Header = pb::FileHeader;
    fn piece(self) -> Piece<pb::FileHeader> {
        use pb::file_chunk::Body;
        match self.body {
            Some(Body::Progress(p)) => Piece::Progress(p),
            Some(Body::Header(h)) => Piece::Header(h),
            Some(Body::Data(d)) => Piece::Data(d),
            None => Piece::Nothing,
        }
    }
}

impl Download for pb::MeshChunk {
    type Header = pb::MeshHeader;
    fn piece(self) -> Piece<pb::MeshHeader> {
        use pb::mesh_chunk::Body;
        match self.body {
            Some(Body::Progress(p)) => Piece::Progress(p),
            Some(Body::Header(h)) => Piece::Header(h),
            Some(Body::Data(d)) => Piece::Data(d),
            None => Piece::Nothing,
        }
    }
}

/// Reads a download to its end: the header and every byte after it.
async fn download<D: Download>(
    mut chunks: Streaming<D>,
    progress: &Progress,
) -> Result<(D::Header, Vec<u8>), Failure> {
    let mut header = None;
    let mut bytes = Vec::new();
    while let Some(c) = chunks.message().await.map_err(status_failure)? {
        match c.piece() {
            Piece::Progress(p) => relay(&p, progress, &|_, _| {}),
            Piece::Header(h) => header = Some(h),
            Piece::Data(d) => bytes.extend(d),
            Piece::Nothing => {}
        }
    }
    let header =
        header.ok_or_else(|| Failure::new(EXIT_SERVER, "the download ended before its header"))?;
    Ok((header, bytes))
}

/// An error with its sources ("transport error: tls handshake: invalid certificate"): tonic's
/// top-level message alone says only "transport error".
pub(crate) struct DisplayChain<'a>(pub &'a dyn std::error::Error);

impl std::fmt::Display for DisplayChain<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}", self.0)?;
        let mut source = self.0.source();
        while let Some(e) = source {
            write!(f, ": {e}")?;
            source = e.source();
        }
        Ok(())
    }
}

fn jobs_from_pb(jobs: Vec<pb::Job>) -> Vec<super::Job> {
    jobs.into_iter().map(job_from_pb).collect()
}

fn job_from_pb(j: pb::Job) -> super::Job {
    let state = match pb::JobState::try_from(j.state) {
        Ok(pb::JobState::Queued) => "queued",
        Ok(pb::JobState::Running) => "running",
        Ok(pb::JobState::Done) => "done",
        Ok(pb::JobState::Failed) => "failed",
        Ok(pb::JobState::Cancelled) => "cancelled",
        _ => "unknown",
    };
    super::Job {
        id: j.job_id,
        input: j.input,
        out_dir: j.out_dir,
        formats: j
            .formats
            .iter()
            .map(|&f| match pb::Format::try_from(f) {
                Ok(pb::Format::Fbx) => "fbx".to_owned(),
                Ok(pb::Format::Glb) => "glb".to_owned(),
                _ => format!("format {f}"),
            })
            .collect(),
        state: state.to_owned(),
        node: j.node,
        attempts: j.attempts,
        phase: j.phase,
        fraction: j.fraction,
        outputs: j.outputs,
        parts: j.parts,
        triangles: j.triangles,
        seconds: j.seconds,
        import_cached: j.import_cached,
        error: j.error,
        submitted_at: j.submitted_at,
        finished_at: j.finished_at,
        out_to_farm: j.out_to_farm,
        profile: j.profile,
    }
}

fn states_to_pb(states: &[String]) -> Result<Vec<i32>, Failure> {
    states
        .iter()
        .map(|s| match s.as_str() {
            "queued" => Ok(pb::JobState::Queued as i32),
            "running" => Ok(pb::JobState::Running as i32),
            "done" => Ok(pb::JobState::Done as i32),
            "failed" => Ok(pb::JobState::Failed as i32),
            "cancelled" => Ok(pb::JobState::Cancelled as i32),
            other => Err(Failure::new(
                EXIT_USAGE,
                format!("--state {other}: use queued, running, done, failed or cancelled"),
            )),
        })
        .collect()
}

impl super::JobQueue for Remote {
    fn submit(&mut self, r: &super::JobRequest) -> Result<Vec<super::Job>, Failure> {
        let absolute = |p: &Path| {
            std::path::absolute(p)
                .unwrap_or_else(|_| p.to_path_buf())
                .display()
                .to_string()
        };
        let (lods, lod_factors, lod_triangles) = convert::lod_chain_to_pb(r.export.lods.as_ref());
        let request = self.request(pb::SubmitJobRequest {
            inputs: r.inputs.iter().map(|p| absolute(p)).collect(),
            uploaded: r.uploaded.clone(),
            out_dir: r.out_dir.as_deref().map(absolute).unwrap_or_default(),
            out_to_farm: r.out_dir.is_none(),
            formats: r
                .formats
                .iter()
                .map(|f| match f {
                    Format::Fbx => pb::Format::Fbx as i32,
                    Format::Glb => pb::Format::Glb as i32,
                })
                .collect(),
            params: r.params.as_ref().map(convert::params_to_pb),
            uv: Some(convert::uv_change_to_pb(&r.uv)),
            lods,
            lod_factors,
            lod_triangles,
            hidden: convert::hidden_to_pb(&r.export.hidden),
            structure: convert::structure_to_pb(&r.export.structure),
            target_triangles: r.export.target_triangles.unwrap_or(0),
            part_triangles: r.part_triangles.unwrap_or(0),
            profile: r
                .profile
                .as_ref()
                .map(|(scene_id, name)| pb::ExportProfileRef {
                    scene_id: scene_id.clone(),
                    name: name.clone(),
                }),
        });
        let mut client = self.client.clone();
        let jobs = self.run(&Progress::silent(), async move {
            client.submit_job(request).await.map_err(status_failure)
        })?;
        Ok(jobs_from_pb(jobs.into_inner().jobs))
    }

    fn jobs(&mut self, states: &[String]) -> Result<Vec<super::Job>, Failure> {
        let request = self.request(pb::ListJobsRequest {
            states: states_to_pb(states)?,
        });
        let mut client = self.client.clone();
        let jobs = self.run(&Progress::silent(), async move {
            client.list_jobs(request).await.map_err(status_failure)
        })?;
        Ok(jobs_from_pb(jobs.into_inner().jobs))
    }

    fn job(&mut self, id: &str) -> Result<super::Job, Failure> {
        let request = self.request(pb::JobRef {
            job_id: id.to_owned(),
        });
        let mut client = self.client.clone();
        let job = self.run(&Progress::silent(), async move {
            client.get_job(request).await.map_err(status_failure)
        })?;
        Ok(job_from_pb(job.into_inner()))
    }

    fn cancel(&mut self, id: &str) -> Result<super::Job, Failure> {
        let request = self.request(pb::JobRef {
            job_id: id.to_owned(),
        });
        let mut client = self.client.clone();
        let job = self.run(&Progress::silent(), async move {
            client.cancel_job(request).await.map_err(status_failure)
        })?;
        Ok(job_from_pb(job.into_inner()))
    }

    fn put_file(&mut self, path: &Path, progress: &Progress) -> Result<String, Failure> {
        let unreadable = |e: std::io::Error| {
            Failure::new(
                crate::failure::EXIT_INPUT,
                format!("cannot read {}: {e}", path.display()),
            )
        };
        // A multi-file assembly is stored as one zip of its files (a node unpacks it).
        let archive = multi_file_archive(path)?;
        // Hashed first: the daemon stores the file only if its bytes hash to this.
        let (size, sha256) = match &archive {
            Some((_, zip)) => sha256_of(&mut zip.as_slice()),
            None => std::fs::File::open(path).and_then(|mut f| sha256_of(&mut f)),
        }
        .map_err(unreadable)?;
        let file_name = match &archive {
            Some((name, _)) => name.clone(),
            None => path
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default(),
        };
        let header = pb::UploadChunk {
            body: Some(pb::upload_chunk::Body::Header(pb::UploadHeader {
                file_name,
                size,
                codepage: String::new(),
                sha256,
                allow_missing_refs: false,
            })),
        };
        let mut file: Box<dyn std::io::Read + Send> = match archive {
            Some((_, zip)) => Box::new(std::io::Cursor::new(zip)),
            None => Box::new(std::fs::File::open(path).map_err(unreadable)?),
        };
        let chunks = std::iter::once(header).chain(std::iter::from_fn(move || {
            let mut buffer = vec![0u8; CHUNK];
            // A read error ends the stream early; the daemon then says how many bytes came.
            let n = std::io::Read::read(&mut file, &mut buffer).ok()?;
            (n > 0).then(|| {
                buffer.truncate(n);
                pb::UploadChunk {
                    body: Some(pb::upload_chunk::Body::Data(buffer)),
                }
            })
        }));
        let request = self.request(tokio_stream::iter(chunks));
        let mut client = self.client.clone();
        let stored = self.run(progress, async move {
            client.put_farm_file(request).await.map_err(status_failure)
        })?;
        Ok(stored.into_inner().name)
    }

    fn fetch_file(&mut self, name: &str, to: &Path, progress: &Progress) -> Result<u64, Failure> {
        let request = self.request(pb::FarmFile {
            name: name.to_owned(),
            ..Default::default()
        });
        let mut client = self.client.clone();
        let partial = to.with_extension("partial");
        let unwritable = |p: &Path, e: std::io::Error| {
            Failure::new(
                crate::failure::EXIT_OUTPUT,
                format!("cannot write {}: {e}", p.display()),
            )
        };
        let mut file = std::fs::File::create(&partial).map_err(|e| unwritable(&partial, e))?;
        let written = self.run(progress, async {
            let mut chunks = client
                .fetch_farm_file(request)
                .await
                .map_err(status_failure)?
                .into_inner();
            let mut written = 0u64;
            while let Some(chunk) = chunks.message().await.map_err(status_failure)? {
                if let Some(pb::file_chunk::Body::Data(d)) = chunk.body {
                    std::io::Write::write_all(&mut file, &d)
                        .map_err(|e| unwritable(&partial, e))?;
                    written += d.len() as u64;
                }
            }
            Ok(written)
        });
        let finished = written.and_then(|n| {
            file.sync_all().map_err(|e| unwritable(&partial, e))?;
            std::fs::rename(&partial, to).map_err(|e| unwritable(to, e))?;
            Ok(n)
        });
        if finished.is_err() {
            let _ = std::fs::remove_file(&partial);
        }
        finished
    }

    fn watch_jobs(
        &mut self,
        states: &[String],
        on_job: &mut dyn FnMut(&super::Job),
        progress: &Progress,
    ) -> Result<(), Failure> {
        let request = self.request(pb::ListJobsRequest {
            states: states_to_pb(states)?,
        });
        let mut client = self.client.clone();
        self.run(progress, async move {
            let mut jobs = client
                .watch_jobs(request)
                .await
                .map_err(status_failure)?
                .into_inner();
            while let Some(j) = jobs.message().await.map_err(status_failure)? {
                on_job(&job_from_pb(j));
            }
            Ok(())
        })
    }
}

/// When `path` is the main file of a multi-file STEP assembly: the name and bytes of one zip
/// holding it and the files beside it that it refers to, which the daemon unpacks (and hashes
/// as it would the files by path). A daemon cannot read the client's directory, so an upload
/// of the main file alone would miss its parts.
fn multi_file_archive(path: &Path) -> Result<Option<(String, Vec<u8>)>, Failure> {
    let input = |e: String| Failure::new(crate::failure::EXIT_INPUT, e);
    let multi_file = external_refs::file_mentions_documents(path)
        .map_err(|e| input(format!("cannot read {}: {e}", path.display())))?;
    if !multi_file {
        return Ok(None);
    }
    let whole = StepSource::read(path).map_err(|e| input(e.to_string()))?;
    if whole.references.is_empty() {
        return Ok(None);
    }
    let zip = whole.archive().map_err(|e| {
        input(format!(
            "cannot zip {} with its part files: {e}",
            path.display()
        ))
    })?;
    Ok(Some((format!("{}.zip", whole.name), zip)))
}

/// The size and SHA-256 (hex) of what `reader` yields.
fn sha256_of(reader: &mut dyn std::io::Read) -> std::io::Result<(u64, String)> {
    use sha2::{Digest, Sha256};
    let mut hasher = Sha256::new();
    let size = std::io::copy(reader, &mut hasher)?;
    let hash = hasher
        .finalize()
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect();
    Ok((size, hash))
}
