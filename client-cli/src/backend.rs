//! The scene commands' work, embedded (the engine in this process) or remote (a cadmeshd), with
//! one result shape so that both print the same.

use crate::failure::{Failure, EXIT_CONVERT, EXIT_INPUT, EXIT_USAGE};
use cadmesh_engine::import::ImportOptions;
use cadmesh_engine::progress::Progress;
use cadmesh_engine::scene::{Scene, SceneId};
use cadmesh_engine::select::Selector;
use cadmesh_engine::tessellation::TessellationParams;
use cadmesh_engine::Engine;
use cadmesh_proto::convert;
use cadmesh_proto::v1 as pb;
use cadmesh_proto::v1::cadmesh_client::CadmeshClient;
use serde_json::{json, Value};
use std::path::Path;
use tonic::transport::{Certificate, Channel, ClientTlsConfig, Endpoint};

/// Daemon unreachable or refusing us.
pub const EXIT_SERVER: i32 = 7;

/// One part's line in a report.
pub struct PartLine {
    pub id: String,
    pub name: String,
    pub instances: u32,
    pub triangles: u64,
    pub vertices: u64,
}

impl PartLine {
    fn json(&self) -> Value {
        json!({"id": self.id, "name": self.name, "instances": self.instances, "triangles": self.triangles, "vertices": self.vertices})
    }
}

/// What `import` reports.
pub struct Imported {
    pub scene_id: String,
    pub cached: bool,
    pub parts: Vec<PartLine>,
}

impl Imported {
    pub fn json(&self) -> Value {
        json!({"scene_id": self.scene_id, "cached": self.cached, "parts": self.parts.iter().map(PartLine::json).collect::<Vec<_>>()})
    }
}

/// What `stats` reports.
pub struct StatsReport {
    pub parts: u32,
    pub instances: u32,
    pub triangles: u64,
    pub vertices: u64,
    pub untessellated: u32,
    pub per_part: Vec<PartLine>,
}

impl StatsReport {
    pub fn json(&self) -> Value {
        json!({
            "parts": self.parts, "instances": self.instances, "triangles": self.triangles,
            "vertices": self.vertices, "untessellated": self.untessellated,
            "per_part": self.per_part.iter().map(PartLine::json).collect::<Vec<_>>(),
        })
    }
}

/// What `retessellate` reports.
pub struct Retessellated {
    pub parts: Vec<PartLine>,
    pub failures: Vec<String>,
    pub seconds: f64,
}

impl Retessellated {
    pub fn json(&self) -> Value {
        json!({"parts": self.parts.iter().map(PartLine::json).collect::<Vec<_>>(), "failures": self.failures, "seconds": self.seconds})
    }
}

/// Where the work happens.
pub enum Backend {
    Embedded(Engine),
    Remote(Box<Remote>),
}

fn lines(scene: &Scene, stats: &cadmesh_engine::stats::Stats) -> Vec<PartLine> {
    stats
        .per_part
        .iter()
        .map(|p| PartLine {
            id: scene.prototypes[p.prototype].id.0.clone(),
            name: scene.prototypes[p.prototype].name.clone(),
            instances: p.instances,
            triangles: p.triangles,
            vertices: p.vertices,
        })
        .collect()
}

fn pb_lines(parts: &[pb::PartStats]) -> Vec<PartLine> {
    parts
        .iter()
        .map(|p| PartLine {
            id: p.part_id.clone(),
            name: p.name.clone(),
            instances: p.instances,
            triangles: p.triangles,
            vertices: p.vertices,
        })
        .collect()
}

impl Backend {
    fn embedded_stats(
        engine: &Engine,
        scene: &Scene,
        selected: &[usize],
    ) -> Result<cadmesh_engine::stats::Stats, Failure> {
        let meshes: Vec<_> = scene
            .prototypes
            .iter()
            .map(|p| engine.cached_mesh(p))
            .collect::<Result<_, _>>()?;
        let refs: Vec<_> = meshes.iter().map(Option::as_ref).collect();
        Ok(cadmesh_engine::stats::stats(scene, selected, &refs))
    }

    /// Imports a file and meshes every part at its current parameters.
    pub fn import(
        &mut self,
        path: &Path,
        options: &ImportOptions,
        codepage: &str,
        progress: &Progress,
    ) -> Result<Imported, Failure> {
        match self {
            Backend::Embedded(engine) => {
                let imported = engine.import_file(path, options, progress)?;
                engine.meshes(&imported.scene, progress, &|_, _| {})?;
                let all: Vec<usize> = (0..imported.scene.prototypes.len()).collect();
                let stats = Backend::embedded_stats(engine, &imported.scene, &all)?;
                Ok(Imported {
                    scene_id: imported.scene.id.0.clone(),
                    cached: imported.cached,
                    parts: lines(&imported.scene, &stats),
                })
            }
            Backend::Remote(remote) => {
                let result = remote.upload(path, codepage)?;
                let scene = result.scene.unwrap_or_default();
                let meshed = remote.tessellate(&scene.scene_id, &Selector::All, None)?;
                Ok(Imported {
                    scene_id: scene.scene_id,
                    cached: result.cached,
                    parts: pb_lines(&meshed.parts),
                })
            }
        }
    }

    /// Every scene in the cache: (id, file, parts, nodes).
    pub fn scenes(&mut self) -> Result<Vec<(String, String, u32, u32)>, Failure> {
        match self {
            Backend::Embedded(engine) => Ok(engine
                .store()
                .scenes()?
                .into_iter()
                .map(|s| (s.id.0, s.source_name, s.parts as u32, s.nodes as u32))
                .collect()),
            Backend::Remote(remote) => {
                let r = remote.rt.block_on(
                    remote
                        .client
                        .list_scenes(remote.request(pb::ListScenesRequest {})),
                );
                let scenes = r.map_err(status_failure)?.into_inner().scenes;
                Ok(scenes
                    .into_iter()
                    .map(|s| (s.scene_id, s.source_name, s.parts, s.nodes))
                    .collect())
            }
        }
    }

    /// Counts for a whole scene.
    pub fn stats(&mut self, scene_id: &str) -> Result<StatsReport, Failure> {
        match self {
            Backend::Embedded(engine) => {
                let scene = engine.scene(&SceneId(scene_id.to_owned()))?;
                let all: Vec<usize> = (0..scene.prototypes.len()).collect();
                let s = Backend::embedded_stats(engine, &scene, &all)?;
                Ok(StatsReport {
                    parts: s.parts,
                    instances: s.instances,
                    triangles: s.triangles,
                    vertices: s.vertices,
                    untessellated: s.untessellated,
                    per_part: lines(&scene, &s),
                })
            }
            Backend::Remote(remote) => {
                let request = remote.request(pb::StatsRequest {
                    scene_id: scene_id.to_owned(),
                    selector: None,
                });
                let s = remote
                    .rt
                    .block_on(remote.client.get_stats(request))
                    .map_err(status_failure)?
                    .into_inner();
                Ok(StatsReport {
                    parts: s.parts,
                    instances: s.instances,
                    triangles: s.triangles,
                    vertices: s.vertices,
                    untessellated: s.untessellated,
                    per_part: pb_lines(&s.per_part),
                })
            }
        }
    }

    /// Gives the selected parts `params` (or keeps theirs) and meshes them.
    pub fn retessellate(
        &mut self,
        scene_id: &str,
        selector: &Selector,
        params: Option<TessellationParams>,
        progress: &Progress,
    ) -> Result<Retessellated, Failure> {
        match self {
            Backend::Embedded(engine) => {
                let mut scene = engine.scene(&SceneId(scene_id.to_owned()))?;
                let selected = selector
                    .resolve(&scene)
                    .map_err(|e| Failure::new(EXIT_INPUT, e.to_string()))?;
                if let Some(params) = params {
                    engine.set_params(&mut scene, Some(&selected), params)?;
                }
                let (meshes, report) =
                    engine.meshes_of(&scene, Some(&selected), progress, &|_, _| {})?;
                let refs: Vec<_> = meshes.iter().map(|m| m.as_deref()).collect();
                let stats = cadmesh_engine::stats::stats(&scene, &selected, &refs);
                Ok(Retessellated {
                    parts: lines(&scene, &stats),
                    failures: report.failures,
                    seconds: report.elapsed.as_secs_f64(),
                })
            }
            Backend::Remote(remote) => {
                let r = remote.tessellate(scene_id, selector, params.as_ref())?;
                Ok(Retessellated {
                    parts: pb_lines(&r.parts),
                    failures: r.failures,
                    seconds: r.seconds,
                })
            }
        }
    }
}

/// A connection to cadmeshd.
pub struct Remote {
    rt: tokio::runtime::Runtime,
    client: CadmeshClient<Channel>,
    token: Option<String>,
    url: String,
}

/// A gRPC status as a CLI failure: the daemon's message, the exit code of its kind.
pub fn status_failure(s: tonic::Status) -> Failure {
    use tonic::Code;
    // Transport failures arrive as statuses too, and only they carry a source error (a status
    // the daemon sent has none): they are the connection's fault, not the file's.
    if std::error::Error::source(&s).is_some() {
        return Failure::new(
            EXIT_SERVER,
            format!(
                "the connection to cadmeshd failed: {} (an http:// URL for a daemon that serves TLS? use https://)",
                s.message()
            ),
        );
    }
    let code = match s.code() {
        Code::InvalidArgument => EXIT_USAGE,
        Code::NotFound | Code::FailedPrecondition | Code::PermissionDenied => EXIT_INPUT,
        Code::Unavailable | Code::Unauthenticated => EXIT_SERVER,
        Code::Cancelled => crate::failure::EXIT_INTERRUPTED,
        _ => EXIT_CONVERT,
    };
    Failure::new(code, format!("{} ({:?})", s.message(), s.code()))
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
        let client = CadmeshClient::new(channel);
        Ok(Remote {
            rt,
            client,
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

    /// Uploads a file in 64 KiB chunks and waits for the import.
    pub fn upload(&mut self, path: &Path, codepage: &str) -> Result<pb::ImportResult, Failure> {
        let data = std::fs::read(path).map_err(|e| {
            Failure::new(EXIT_INPUT, format!("cannot read {}: {e}", path.display()))
        })?;
        let name = path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let mut chunks = vec![pb::UploadChunk {
            body: Some(pb::upload_chunk::Body::Header(pb::UploadHeader {
                file_name: name,
                size: data.len() as u64,
                codepage: codepage.to_owned(),
            })),
        }];
        chunks.extend(data.chunks(64 * 1024).map(|c| pb::UploadChunk {
            body: Some(pb::upload_chunk::Body::Data(c.to_vec())),
        }));
        let request = self.request(tokio_stream::iter(chunks));
        let url = self.url.clone();
        self.rt.block_on(async {
            let mut events = self
                .client
                .import_upload(request)
                .await
                .map_err(status_failure)?
                .into_inner();
            while let Some(e) = events.message().await.map_err(status_failure)? {
                if let Some(pb::import_event::Body::Result(r)) = e.body {
                    return Ok(r);
                }
            }
            Err(Failure::new(
                EXIT_SERVER,
                format!("{url} ended the import without a result"),
            ))
        })
    }

    /// Tessellates the selected parts, with new params or their own.
    pub fn tessellate(
        &mut self,
        scene_id: &str,
        selector: &Selector,
        params: Option<&TessellationParams>,
    ) -> Result<pb::TessellateResult, Failure> {
        let request = self.request(pb::TessellateRequest {
            scene_id: scene_id.to_owned(),
            selector: Some(convert::selector_to_pb(selector)),
            params: params.map(convert::params_to_pb),
        });
        self.rt.block_on(async {
            let mut events = self
                .client
                .tessellate(request)
                .await
                .map_err(status_failure)?
                .into_inner();
            while let Some(e) = events.message().await.map_err(status_failure)? {
                if let Some(pb::tessellate_event::Body::Result(r)) = e.body {
                    return Ok(r);
                }
            }
            Err(Failure::new(
                EXIT_SERVER,
                "the daemon ended the tessellation without a result",
            ))
        })
    }

    /// Changes one part's UVs on the daemon (options and/or a chart edit).
    pub fn edit_charts(&mut self, request: pb::EditChartsRequest) -> Result<pb::Charts, Failure> {
        let request = self.request(request);
        self.rt.block_on(async {
            Ok(self
                .client
                .edit_charts(request)
                .await
                .map_err(status_failure)?
                .into_inner())
        })
    }

    /// The scene exported by the daemon.
    pub fn export(&mut self, scene_id: &str, format: pb::Format) -> Result<Vec<u8>, Failure> {
        let request = self.request(pb::ExportRequest {
            scene_id: scene_id.to_owned(),
            format: format as i32,
        });
        self.rt.block_on(async {
            let mut chunks = self
                .client
                .export(request)
                .await
                .map_err(status_failure)?
                .into_inner();
            let mut bytes = Vec::new();
            let mut expected = None;
            while let Some(c) = chunks.message().await.map_err(status_failure)? {
                match c.body {
                    Some(pb::file_chunk::Body::Header(h)) => expected = Some(h.size as usize),
                    Some(pb::file_chunk::Body::Data(d)) => bytes.extend(d),
                    None => {}
                }
            }
            match expected {
                Some(n) if n == bytes.len() => Ok(bytes),
                _ => Err(Failure::new(EXIT_SERVER, "the export stream ended early")),
            }
        })
    }
}

/// An error with its sources ("transport error: tls handshake: invalid certificate"): tonic's
/// top-level message alone says only "transport error".
struct DisplayChain<'a>(&'a dyn std::error::Error);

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
