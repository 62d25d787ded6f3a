//! `cadmeshd`: the cadmesh daemon. One shared cache behind a gRPC API (`cadmesh.v1`, with
//! server reflection and `grpc.health.v1`), OCCT work in supervised worker processes (this
//! binary started as `cadmeshd worker`).
//!
//! **Boundary**: only this crate knows tonic and the generated types; `convert.rs` translates,
//! `status.rs` maps errors, `service.rs` holds thin handlers over the engine.

mod config;
mod farm;
mod farm_files;
mod jobs;
mod known_files;
mod memory;
mod profiles;
mod service;
mod status;
mod upload_stream;
mod uploads;
mod watch;
mod web;
mod work;

use cadmesh_engine::engine::Limits;
use cadmesh_engine::schedule::Scheduler;
use cadmesh_engine::store::{default_data_dir, Store};
use cadmesh_engine::Engine;
use cadmesh_proto::v1::cadmesh_server::CadmeshServer;
use cadmesh_workers::{WorkerCommand, WorkerPool};
use clap::Parser;
use config::{Args, Command, Settings};
use std::sync::Arc;
use tonic::transport::{Identity, ServerTlsConfig};
use tonic::{Request, Status};
use tracing::{error, info};

#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() {
    let args = Args::parse();
    let filter = tracing_subscriber::EnvFilter::try_from_env("CADMESH_LOG")
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .init();
    if let Some(Command::Worker) = args.command {
        if let Err(e) = cadmesh_workers::serve(
            &cadmesh_occt::OcctKernel::with_shape_cache(cadmesh_workers::SHAPE_CACHE_BYTES),
            std::io::stdin(),
            std::io::stdout(),
        ) {
            error!("worker: {e}");
            std::process::exit(1);
        }
        return;
    }
    if let Err(e) = run(args) {
        eprintln!("cadmeshd: {e}");
        std::process::exit(1);
    }
}

/// Why the daemon could not start (or stopped serving); each names the setting or file.
#[derive(Debug, thiserror::Error)]
enum StartupError {
    #[error(transparent)]
    Config(#[from] config::ConfigError),
    #[error("cannot read {path}: {source}")]
    ReadTls {
        path: std::path::PathBuf,
        source: std::io::Error,
    },
    #[error(transparent)]
    Store(#[from] cadmesh_engine::store::StoreError),
    #[error("--allow-dir {dir}: {source}")]
    AllowDir {
        dir: std::path::PathBuf,
        source: std::io::Error,
    },
    #[error("cannot find my own binary for workers: {0}")]
    OwnBinary(std::io::Error),
    #[error("cannot start the async runtime: {0}")]
    Runtime(std::io::Error),
    #[error("cannot listen on {addr}: {source}")]
    Listen {
        addr: std::net::SocketAddr,
        source: std::io::Error,
    },
    #[error("server reflection: {0}")]
    Reflection(#[from] tonic_reflection::server::Error),
    #[error("TLS: {0}")]
    Tls(tonic::transport::Error),
    #[error("serving failed: {0}")]
    Serve(tonic::transport::Error),
    #[error("--nats: {0}")]
    Nats(farm::FarmError),
}

fn run(args: Args) -> Result<(), StartupError> {
    let settings = Settings::resolve(args)?;
    let tls = match &settings.tls {
        Some(tls) => {
            let read = |p: &std::path::Path| {
                std::fs::read(p).map_err(|source| StartupError::ReadTls {
                    path: p.to_owned(),
                    source,
                })
            };
            Some(
                ServerTlsConfig::new()
                    .identity(Identity::from_pem(read(&tls.cert)?, read(&tls.key)?)),
            )
        }
        None => None,
    };
    let data_dir = settings.data_dir.clone().unwrap_or_else(default_data_dir);
    let store = Store::open_with_limit(&data_dir, settings.cache_size_limit)?;
    let mut allowed = Vec::new();
    for d in &settings.allow_dirs {
        allowed.push(d.canonicalize().map_err(|source| StartupError::AllowDir {
            dir: d.clone(),
            source,
        })?);
    }
    let program = std::env::current_exe().map_err(StartupError::OwnBinary)?;
    let size = settings
        .workers
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(2, |n| n.get()));
    // Unset: a share of the machine's memory, so a hostile file cannot take the machine.
    let worker_memory = settings
        .worker_memory_limit
        .or_else(|| memory::default_worker_limit(size));
    let pool = WorkerPool::with_memory_limit(
        WorkerCommand {
            program,
            args: vec!["worker".to_owned()],
        },
        size,
        worker_memory,
    );
    let limits = Limits {
        part_time_budget: settings.part_time_budget,
        import_time_budget: Some(settings.import_time_budget),
        ..Limits::default()
    };
    // One slot per worker: a slot's unit of work uses at most one worker at a time, but for a
    // large file's import, which reads its parts on every worker (the pool queues what waits).
    let scheduler = Scheduler::new(size, settings.max_bulk_requests);
    let engine = Engine::with_scheduler(Arc::new(pool), store.clone(), limits, scheduler.clone());
    let engine = if settings.read_whole {
        engine.with_part_reader(None)
    } else {
        engine
    };
    watch_scheduler(scheduler);
    let runtime = tokio::runtime::Runtime::new().map_err(StartupError::Runtime)?;
    let farm = match &settings.nats {
        Some(url) => Some(
            runtime
                .block_on(farm::Farm::connect(url))
                .map_err(StartupError::Nats)?,
        ),
        None => None,
    };
    if let (Some(farm), true) = (&farm, settings.farm) {
        let (farm, engine, node) = (farm.clone(), engine.clone(), settings.node_name.clone());
        runtime.spawn(farm::node::run(farm, engine, node, size));
    }
    let service = service::Service::new(
        engine,
        service::Policy {
            allowed_dirs: allowed,
            upload: uploads::Limits {
                max_bytes: settings.max_upload_bytes,
                idle: settings.upload_idle_timeout,
            },
        },
        farm,
    );

    runtime.block_on(async move {
        let listener = tokio::net::TcpListener::bind(settings.listen)
            .await
            .map_err(|source| StartupError::Listen {
                addr: settings.listen,
                source,
            })?;
        let local = listener
            .local_addr()
            .map_err(|source| StartupError::Listen {
                addr: settings.listen,
                source,
            })?;
        let (health, health_service) = tonic_health::server::health_reporter();
        health
            .set_serving::<CadmeshServer<service::Service>>()
            .await;
        let reflection_v1 = tonic_reflection::server::Builder::configure()
            .register_encoded_file_descriptor_set(cadmesh_proto::FILE_DESCRIPTOR_SET)
            .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
            .build_v1()?;
        let reflection_v1alpha = tonic_reflection::server::Builder::configure()
            .register_encoded_file_descriptor_set(cadmesh_proto::FILE_DESCRIPTOR_SET)
            .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
            .build_v1alpha()?;
        let token = settings.token.clone();
        let auth = move |request: Request<()>| -> Result<Request<()>, Status> {
            let Some(token) = &token else {
                return Ok(request);
            };
            let given = request
                .metadata()
                .get("authorization")
                .and_then(|v| v.to_str().ok());
            match given.and_then(|v| v.strip_prefix("Bearer ")) {
                Some(t) if same_secret(t.as_bytes(), token.as_bytes()) => Ok(request),
                _ => Err(Status::unauthenticated("missing or wrong bearer token")),
            }
        };
        // The handlers are in place before anyone can learn the port: a SIGTERM right after
        // the line below must shut down gracefully, not kill the process (signal streams
        // register when made, not when first polled).
        use tokio::signal::unix::{signal, SignalKind};
        let mut term = signal(SignalKind::terminate()).ok();
        let mut interrupt = signal(SignalKind::interrupt()).ok();
        // Tests and scripts read this line to learn the port (with --listen 127.0.0.1:0).
        println!("cadmeshd listening on {local}");
        info!(
            %local,
            data_dir = %data_dir.display(),
            workers = size,
            worker_memory_mb = worker_memory.map(|b| b >> 20),
            tls = tls.is_some(),
            cache_limit = settings.cache_size_limit,
            "serving"
        );
        let shutdown = async move {
            let next = |s: &mut Option<tokio::signal::unix::Signal>| {
                let s = s.take();
                async move {
                    match s {
                        Some(mut s) => {
                            s.recv().await;
                        }
                        None => std::future::pending().await,
                    }
                }
            };
            tokio::select! {
                _ = next(&mut interrupt) => {},
                _ = next(&mut term) => {},
            }
            info!("shutting down: finishing in-flight requests");
        };
        // Limits per connection, so one client cannot starve the others: at most
        // MAX_STREAMS calls in flight (h2 refuses more; a well-behaved client queues them),
        // pings to find peers that went away without closing (a watch stream would otherwise
        // hold its slot for ever), and hyper's 30 s limit on an HTTP/1.1 request's headers.
        let mut server = tonic::transport::Server::builder()
            .max_concurrent_streams(MAX_STREAMS)
            .http2_keepalive_interval(Some(std::time::Duration::from_secs(30)))
            .http2_keepalive_timeout(Some(std::time::Duration::from_secs(10)))
            .tcp_keepalive(Some(std::time::Duration::from_secs(60)));
        if let Some(tls) = tls {
            server = server.tls_config(tls).map_err(StartupError::Tls)?;
        }
        sweep_uploads(service.uploads().clone());
        // gRPC, gRPC-web (HTTP/1.1 too, for browsers) and the editor's page on one address:
        // whatever no service routes is a file of the page.
        let api = tonic::service::interceptor::InterceptedService::new(
            CadmeshServer::new(service)
                .max_decoding_message_size(MAX_MESSAGE)
                .max_encoding_message_size(MAX_MESSAGE),
            auth,
        );
        let mut routes = tonic::service::Routes::builder();
        routes
            .add_service(health_service)
            .add_service(reflection_v1)
            .add_service(reflection_v1alpha)
            .add_service(api);
        // gRPC-web is translated on the services' routes only: the layer refuses any other
        // HTTP/1.1 request, and the page's GETs must reach the fallback.
        let routes = tonic::service::Routes::from(
            routes
                .routes()
                .into_axum_router()
                .layer(tonic_web::GrpcWebLayer::new())
                .fallback(web::serve),
        );
        let cors = (!settings.cors_origins.is_empty()).then(|| cors_layer(&settings.cors_origins));
        // TCP_NODELAY on every connection: without it a small answer (a unary reply, a mesh's
        // header) waits for the client's delayed ACK, 40 ms a call (measured: GetPart took
        // 44 ms median from Python's gRPC, 0.9 ms at best).
        let incoming =
            tonic::transport::server::TcpIncoming::from(listener).with_nodelay(Some(true));
        server
            .accept_http1(true)
            .trace_fn(|request| tracing::info_span!("request", path = %request.uri().path()))
            .layer(tower::util::option_layer(cors))
            .add_routes(routes)
            .serve_with_incoming_shutdown(incoming, shutdown)
            .await
            .map_err(StartupError::Serve)?;
        store.flush()?;
        info!("stopped; cache flushed");
        Ok::<(), StartupError>(())
    })
}

/// Calls in flight on one connection (the editor holds a watch and a few calls; a farm node
/// one per job).
const MAX_STREAMS: u32 = 256;

/// The largest message either way: a 4 MiB `PutChunk` with its envelope.
const MAX_MESSAGE: usize = 8 << 20;

/// Removes abandoned uploads every few minutes.
fn sweep_uploads(uploads: uploads::Uploads) {
    std::thread::spawn(move || loop {
        std::thread::sleep(uploads.sweep_interval());
        uploads.sweep();
    });
}

/// CORS for pages served from `origins` (another host serving the editor, a dev server): the
/// gRPC-web headers in, the status headers out. Off unless --cors-origin names origins.
fn cors_layer(origins: &[String]) -> tower_http::cors::CorsLayer {
    use tower_http::cors::{AllowOrigin, CorsLayer};
    let origins: Vec<axum::http::HeaderValue> =
        origins.iter().filter_map(|o| o.parse().ok()).collect();
    let headers = [
        "content-type",
        "x-grpc-web",
        "x-user-agent",
        "authorization",
        "x-cadmesh-client",
        "grpc-timeout",
        "connect-protocol-version",
    ];
    let exposed = [
        "grpc-status",
        "grpc-message",
        "grpc-status-details-bin",
        "retry-after-seconds",
    ];
    CorsLayer::new()
        .allow_origin(AllowOrigin::list(origins))
        .allow_methods([
            axum::http::Method::POST,
            axum::http::Method::GET,
            axum::http::Method::OPTIONS,
        ])
        .allow_headers(headers.map(axum::http::HeaderName::from_static))
        .expose_headers(exposed.map(axum::http::HeaderName::from_static))
}

/// Logs what the scheduler does every few seconds while work waits: queue depths, waiting
/// times, utilization (GetServerStatus gives the same at any time).
fn watch_scheduler(scheduler: Scheduler) {
    std::thread::spawn(move || loop {
        std::thread::sleep(std::time::Duration::from_secs(10));
        let s = scheduler.status();
        if s.queued_interactive + s.queued_bulk > 0 {
            info!(
                busy = s.busy,
                slots = s.slots,
                queued_interactive = s.queued_interactive,
                queued_bulk = s.queued_bulk,
                bulk_requests = s.bulk_requests,
                interactive_wait_p95 = s.interactive_wait_p95,
                bulk_wait_p95 = s.bulk_wait_p95,
                utilization = s.utilization,
                "scheduler"
            );
        }
    });
}

/// Compares secrets in time that does not depend on where they differ.
fn same_secret(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}
