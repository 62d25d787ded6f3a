//! `cadmesh`: the command line. Parses arguments, builds the embedded engine, dispatches to a
//! command and maps failures to exit codes; the work itself is in `cadmesh-engine`.

mod args;
mod batch;
mod check;
mod client;
mod convert;
mod failure;
mod inspect;
mod jobcmds;
mod profilecmds;
mod scenecmds;
mod ui;
mod uvcmd;

use args::{Cli, Command, ReadMode};
use cadmesh_engine::engine::Limits;
use cadmesh_engine::kernel::Kernel;
use cadmesh_engine::progress::Progress;
use cadmesh_engine::store::{default_data_dir, Store};
use cadmesh_engine::Engine;
use cadmesh_workers::{WorkerCommand, WorkerPool};
use clap::Parser;
use failure::Failure;
use std::sync::Arc;

// mimalloc with `override` replaces malloc for the whole process, OCCT's C++ included: the STEP
// reader and mesher allocate millions of small objects, and glibc's allocator was ~15 % of a
// large import's profile.
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() {
    let cli = Cli::parse();
    init_logging();
    let root = Progress::silent();
    let on_interrupt = root.clone();
    // Ctrl-C stops the work at the kernel's next check; the cache stays consistent.
    let _ = ctrlc::set_handler(move || on_interrupt.cancel());
    match run(&cli, &root) {
        Ok(()) => {}
        Err(f) => {
            eprintln!("error: {}", f.message);
            std::process::exit(f.code);
        }
    }
}

fn run(cli: &Cli, root: &Progress) -> Result<(), Failure> {
    let ui = ui::Ui::new(cli.quiet);
    let limits = match &cli.command {
        Command::Convert(a) => a.mesh.limits()?,
        Command::Inspect(a) => a.mesh.limits()?,
        Command::Check(a) => a.mesh.limits()?,
        Command::Retessellate(a) => a.mesh.limits()?,
        Command::Uv(a) => a.mesh.limits()?,
        Command::Submit(a) => a.mesh.limits()?,
        Command::Worker(a) => return worker(a),
        _ => cadmesh_engine::engine::Limits::default(),
    };
    if let Some(url) = &cli.server {
        let mut remote = client::Remote::connect(url, cli.token.clone(), cli.ca_cert.as_deref())?;
        return dispatch(&mut remote, &cli.command, &ui, root);
    }
    let data_dir = cli.data_dir.clone().unwrap_or_else(default_data_dir);
    let store = Store::open(&data_dir)?;
    // Several inputs at once import in worker processes: OCCT's STEP reader keeps global
    // state and must not run twice at once in one process.
    let batch = matches!(&cli.command, Command::Convert(a) if a.inputs.len() > 1);
    // Worker processes, started only when something asks them: the whole job's kernel with
    // --isolate or a batch; otherwise the reader of a large file's parts, several at once,
    // beside the in-process kernel that meshes.
    let workers = || -> Result<Arc<dyn Kernel>, Failure> {
        let program = std::env::current_exe().map_err(|e| {
            Failure::new(
                failure::EXIT_CONVERT,
                format!("cannot find the cadmesh binary for workers: {e}"),
            )
        })?;
        let size = cli.workers.map_or_else(
            || std::thread::available_parallelism().map_or(2, |n| n.get()),
            |n| n as usize,
        );
        let command = WorkerCommand {
            program,
            args: vec!["worker".to_owned()],
        };
        Ok(Arc::new(WorkerPool::new(command, size)))
    };
    let isolated = cli.isolate || batch;
    let kernel: Arc<dyn Kernel> = if isolated {
        workers()?
    } else {
        Arc::new(cadmesh_occt::OcctKernel::default())
    };
    let part_reader = match cli.read {
        ReadMode::Whole => None,
        _ if isolated => Some(kernel.clone()),
        _ => Some(workers()?),
    };
    let limits = match cli.read {
        ReadMode::Parts => Limits {
            split_from_bytes: 0,
            ..limits
        },
        _ => limits,
    };
    let engine = Engine::new(kernel, store, limits).with_part_reader(part_reader);
    let mut embedded = client::Embedded::new(engine);
    let result = dispatch(&mut embedded, &cli.command, &ui, root);
    embedded.engine().store().flush()?;
    result
}

/// Runs `command` over `c`, embedded or remote alike.
fn dispatch(
    c: &mut dyn client::Client,
    command: &Command,
    ui: &ui::Ui,
    root: &Progress,
) -> Result<(), Failure> {
    match command {
        Command::Convert(a) => convert::run(c, a, ui, root),
        Command::Inspect(a) => inspect::run(c, a, ui, root),
        Command::Check(a) => check::run(c, a, ui, root),
        Command::Uv(a) => uvcmd::run(c, a, ui, root),
        Command::Import(a) => scenecmds::import(c, a, ui, root),
        Command::Scenes(a) => scenecmds::scenes(c, a),
        Command::Status(a) => scenecmds::status(c, a),
        Command::Watch(a) => scenecmds::watch(c, a, root),
        Command::Submit(a) => jobcmds::submit(c, a, root),
        Command::Jobs(a) => jobcmds::jobs(c, a, root),
        Command::Job(a) => jobcmds::job(c, a),
        Command::Cancel(a) => jobcmds::cancel(c, a),
        Command::Fetch(a) => jobcmds::fetch(c, a, root),
        Command::Profile(a) => profilecmds::run(c, a, ui),
        Command::Stats(a) => scenecmds::stats(c, a),
        Command::Retessellate(a) => scenecmds::retessellate(c, a, ui, root),
        Command::Worker(_) => unreachable!("the worker is dispatched before a client exists"),
    }
}

/// The worker loop: OCCT requests on stdin, answers on stdout, until stdin closes.
fn worker(_: &args::WorkerArgs) -> Result<(), Failure> {
    cadmesh_workers::serve(
        &cadmesh_occt::OcctKernel::with_shape_cache(cadmesh_workers::SHAPE_CACHE_BYTES),
        std::io::stdin(),
        std::io::stdout(),
    )
    .map_err(|e| Failure::new(failure::EXIT_CONVERT, format!("worker: {e}")))
}

fn init_logging() {
    let filter = tracing_subscriber::EnvFilter::try_from_env("CADMESH_LOG")
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn"));
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_target(false)
        .init();
}
