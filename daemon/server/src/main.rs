//! `cadmeshd`: the cadmesh daemon. One shared cache behind a gRPC API (`cadmesh.v1`, with
//! server reflection and `grpc.health.v1`), OCCT work in supervised worker processes (this
//! binary started as `cadmeshd worker`).
//!
//! **Boundary**: only this crate knows tonic and the generated types; `convert.rs` translates,
//! `status.rs` maps errors, `service.rs` holds thin handlers over the engine.

mod convert;
mod service;
mod status;

use cadmesh_engine::engine::Limits;
use cadmesh_engine::store::{default_data_dir, Store};
use cadmesh_engine::Engine;
use cadmesh_proto::v1::cadmesh_server::CadmeshServer;
use cadmesh_workers::{WorkerCommand, WorkerPool};
use clap::{Parser, Subcommand};
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;
use tonic::{Request, Status};
use tracing::{error, info};

#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

/// The cadmesh daemon: a shared cache of CAD scenes behind a gRPC API.
#[derive(Debug, Parser)]
#[command(name = "cadmeshd", version, about)]
struct Args {
    #[command(subcommand)]
    command: Option<Command>,
    /// Address to listen on. Anything but loopback requires --token.
    #[arg(long, env = "CADMESH_LISTEN", default_value = "127.0.0.1:50551")]
    listen: SocketAddr,
    /// The cache directory. Default: $XDG_DATA_HOME/cadmesh.
    #[arg(long, env = "CADMESH_DATA_DIR")]
    data_dir: Option<PathBuf>,
    /// Directories whose files ImportPath may read (repeat, or ':'-separated in the environment).
    #[arg(long = "allow-dir", env = "CADMESH_ALLOW_DIRS", value_delimiter = ':')]
    allow_dirs: Vec<PathBuf>,
    /// Worker processes for OCCT work. Default: one per core.
    #[arg(long, env = "CADMESH_WORKERS")]
    workers: Option<usize>,
    /// Address-space limit of each worker, bytes.
    #[arg(long, env = "CADMESH_WORKER_MEMORY")]
    worker_memory_limit: Option<u64>,
    /// Bearer token every call must carry ("authorization: Bearer TOKEN").
    #[arg(long, env = "CADMESH_TOKEN")]
    token: Option<String>,
    /// Largest upload accepted, bytes.
    #[arg(long, env = "CADMESH_MAX_UPLOAD", default_value_t = 2 << 30)]
    max_upload_bytes: u64,
    /// Longest one part may take to mesh, seconds.
    #[arg(long, env = "CADMESH_PART_BUDGET", default_value_t = 120.0)]
    part_time_budget: f64,
    /// Longest one STEP import may take, seconds.
    #[arg(long, env = "CADMESH_IMPORT_BUDGET", default_value_t = 600.0)]
    import_time_budget: f64,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Serve OCCT requests on stdin/stdout (started by the daemon itself).
    #[command(hide = true)]
    Worker {
        /// Address-space limit, bytes.
        #[arg(long)]
        memory_limit: Option<u64>,
    },
}

fn main() {
    let args = Args::parse();
    let filter = tracing_subscriber::EnvFilter::try_from_env("CADMESH_LOG")
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .init();
    if let Some(Command::Worker { memory_limit }) = args.command {
        if let Err(e) = cadmesh_workers::serve(
            &cadmesh_occt::OcctKernel::with_shape_cache(cadmesh_workers::SHAPE_CACHE_BYTES),
            std::io::stdin(),
            std::io::stdout(),
            memory_limit,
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

fn budget(secs: f64, flag: &str) -> Result<Duration, String> {
    if secs > 0.0 && secs.is_finite() {
        Ok(Duration::from_secs_f64(secs))
    } else {
        Err(format!(
            "--{flag} must be a positive number of seconds, got {secs}"
        ))
    }
}

fn run(args: Args) -> Result<(), String> {
    if !args.listen.ip().is_loopback() && args.token.is_none() {
        return Err(format!(
            "refusing to listen on {} without --token: only loopback addresses are served without authentication",
            args.listen
        ));
    }
    let data_dir = args.data_dir.clone().unwrap_or_else(default_data_dir);
    let store = Store::open(&data_dir).map_err(|e| e.to_string())?;
    let mut allowed = Vec::new();
    for d in &args.allow_dirs {
        allowed.push(
            d.canonicalize()
                .map_err(|e| format!("--allow-dir {}: {e}", d.display()))?,
        );
    }
    let program = std::env::current_exe()
        .map_err(|e| format!("cannot find my own binary for workers: {e}"))?;
    let mut worker_args = vec!["worker".to_owned()];
    if let Some(limit) = args.worker_memory_limit {
        worker_args.extend(["--memory-limit".to_owned(), limit.to_string()]);
    }
    let size = args
        .workers
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(2, |n| n.get()));
    let pool = WorkerPool::new(
        WorkerCommand {
            program,
            args: worker_args,
        },
        size,
    );
    let limits = Limits {
        part_time_budget: budget(args.part_time_budget, "part-time-budget")?,
        import_time_budget: Some(budget(args.import_time_budget, "import-time-budget")?),
        ..Limits::default()
    };
    let engine = Engine::new(Arc::new(pool), store.clone(), limits);
    let service = service::Service::new(
        engine,
        service::Policy {
            allowed_dirs: allowed,
            max_upload: args.max_upload_bytes,
        },
    );

    let runtime = tokio::runtime::Runtime::new().map_err(|e| e.to_string())?;
    runtime.block_on(async move {
        let listener = tokio::net::TcpListener::bind(args.listen)
            .await
            .map_err(|e| format!("cannot listen on {}: {e}", args.listen))?;
        let local = listener.local_addr().map_err(|e| e.to_string())?;
        let (health, health_service) = tonic_health::server::health_reporter();
        health.set_serving::<CadmeshServer<service::Service>>().await;
        let reflection_v1 = tonic_reflection::server::Builder::configure()
            .register_encoded_file_descriptor_set(cadmesh_proto::FILE_DESCRIPTOR_SET)
            .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
            .build_v1()
            .map_err(|e| e.to_string())?;
        let reflection_v1alpha = tonic_reflection::server::Builder::configure()
            .register_encoded_file_descriptor_set(cadmesh_proto::FILE_DESCRIPTOR_SET)
            .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
            .build_v1alpha()
            .map_err(|e| e.to_string())?;
        let token = args.token.clone();
        let auth = move |request: Request<()>| -> Result<Request<()>, Status> {
            let Some(token) = &token else { return Ok(request) };
            let given = request.metadata().get("authorization").and_then(|v| v.to_str().ok());
            match given.and_then(|v| v.strip_prefix("Bearer ")) {
                Some(t) if t == token => Ok(request),
                _ => Err(Status::unauthenticated("missing or wrong bearer token")),
            }
        };
        // Tests and scripts read this line to learn the port (with --listen 127.0.0.1:0).
        println!("cadmeshd listening on {local}");
        info!(%local, data_dir = %data_dir.display(), workers = size, "serving");
        let shutdown = async {
            let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()).ok();
            tokio::select! {
                _ = tokio::signal::ctrl_c() => {},
                _ = async { match term.as_mut() { Some(t) => { t.recv().await; } None => std::future::pending().await } } => {},
            }
            info!("shutting down: finishing in-flight requests");
        };
        tonic::transport::Server::builder()
            .add_service(health_service)
            .add_service(reflection_v1)
            .add_service(reflection_v1alpha)
            .add_service(CadmeshServer::with_interceptor(service, auth))
            .serve_with_incoming_shutdown(tokio_stream::wrappers::TcpListenerStream::new(listener), shutdown)
            .await
            .map_err(|e| e.to_string())?;
        store.flush().map_err(|e| e.to_string())?;
        info!("stopped; cache flushed");
        Ok::<(), String>(())
    })
}
