//! The pool's side: spawn workers on demand (up to a size), hand each request to an idle one,
//! relay its progress, and replace it when it dies, overruns or is cancelled.
//!
//! A STEP read runs in a worker started for it and retired after it. A damaged file can leave
//! OCCT's heap corrupted without crashing: the mutation campaign found a file that crashes a
//! fresh worker at once but sent one that had read other files into a loop until its budget.
//! Reads are few and slow (a worker starts in milliseconds), so none is ever served by a
//! process that did anything before, and none leaves one behind for the next request.
//!
//! The parts of one file read part by part are the exception ([`Kernel::part_reader`]): a
//! worker reads one after another of them, as one process reads them all when the file is
//! read whole, so what they share is the file's own fate. A plant of 71 parts then starts 2
//! processes rather than 71 (their start and first-touch page faults were 0.8 s of CPU). The
//! worker waits between parts *parked*: its place is still taken, but any other request
//! that finds the pool full stops it and takes the place, so an import holds no worker while
//! it waits for the engine's scheduler, and interactive work is never queued behind it.

use crate::convert;
use crate::protocol::{self, request, response, Request, Response};
use cadmesh_engine::kernel::{
    ImportedDocument, Kernel, KernelError, KernelMeshParams, PartReader, RawPartMesh, Reference,
};
use cadmesh_engine::progress::{Progress, StopReason};
use std::io::{self, BufReader};
use std::os::unix::process::ExitStatusExt;
use std::path::PathBuf;
use std::process::{Child, ChildStdin, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};
use tracing::{info, warn};

/// How to start a worker process.
#[derive(Debug, Clone)]
pub struct WorkerCommand {
    /// The program (the `cadmesh` binary).
    pub program: PathBuf,
    /// Its arguments (e.g. `["worker"]`).
    pub args: Vec<String>,
}

/// How long a worker that overran its budget gets to stop by itself before it is killed.
const GRACE: Duration = Duration::from_secs(2);
/// How long a waiting request goes without looking at its worker's memory and its progress
/// (cancelled, out of time), at most.
const CHECK_EVERY: Duration = Duration::from_millis(50);

/// A pool of worker processes implementing [`Kernel`]. Cheap to clone; thread-safe.
#[derive(Clone)]
pub struct WorkerPool {
    inner: Arc<Inner>,
}

struct Inner {
    command: WorkerCommand,
    size: usize,
    /// Resident-memory limit of each worker, bytes.
    memory_limit: Option<u64>,
    state: Mutex<State>,
    changed: Condvar,
    next_id: AtomicU64,
    /// Workers started so far.
    started: AtomicU64,
}

#[derive(Default)]
struct State {
    idle: Vec<Worker>,
    /// Workers between two parts of one file, each with its part reader's token.
    parked: Vec<(u64, Worker)>,
    running: usize,
    busy_pids: Vec<u32>,
}

impl State {
    /// Stops a parked worker, freeing its place; false when none is parked.
    fn stop_a_parked_worker(&mut self) -> bool {
        let Some((_, mut w)) = self.parked.pop() else {
            return false;
        };
        let _ = w.child.kill();
        let _ = w.child.wait();
        self.running -= 1;
        info!(pid = w.pid(), "parked worker stopped for another request");
        true
    }
}

struct Worker {
    child: Child,
    stdin: ChildStdin,
    frames: Receiver<io::Result<Option<Response>>>,
}

impl Worker {
    fn pid(&self) -> u32 {
        self.child.id()
    }
}

fn describe_exit(status: Option<ExitStatus>) -> String {
    match status {
        Some(s) => match (s.code(), s.signal()) {
            (Some(code), _) => format!("exited with code {code}"),
            (None, Some(9)) => {
                "was killed (signal 9; out of memory or killed from outside)".to_owned()
            }
            (None, Some(sig)) => format!("crashed (signal {sig})"),
            _ => "stopped".to_owned(),
        },
        None => "stopped".to_owned(),
    }
}

impl WorkerPool {
    /// A pool of at most `size` workers started with `command` (none started yet).
    pub fn new(command: WorkerCommand, size: usize) -> WorkerPool {
        WorkerPool::with_memory_limit(command, size, None)
    }

    /// A pool whose workers are stopped when their resident memory passes `limit` bytes; the
    /// request fails with [`KernelError::OutOfMemory`]. Resident memory is watched every 50 ms
    /// rather than capped with `setrlimit`: an address-space cap makes thread creation fail,
    /// and OCCT's thread pool then waits forever for threads that never started.
    pub fn with_memory_limit(
        command: WorkerCommand,
        size: usize,
        limit: Option<u64>,
    ) -> WorkerPool {
        WorkerPool {
            inner: Arc::new(Inner {
                command,
                size: size.max(1),
                memory_limit: limit,
                state: Mutex::new(State::default()),
                changed: Condvar::new(),
                next_id: AtomicU64::new(1),
                started: AtomicU64::new(0),
            }),
        }
    }

    /// Process ids of the workers now serving a request (for supervision and tests).
    pub fn busy_pids(&self) -> Vec<u32> {
        self.lock().busy_pids.clone()
    }

    /// How many worker processes the pool has started so far (for logs and tests).
    pub fn workers_started(&self) -> u64 {
        self.inner.started.load(Ordering::Relaxed)
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, State> {
        self.inner.state.lock().unwrap_or_else(|p| p.into_inner())
    }

    fn spawn(&self) -> Result<Worker, KernelError> {
        let c = &self.inner.command;
        let mut child = Command::new(&c.program)
            .args(&c.args)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .map_err(|e| {
                KernelError::Failed(format!(
                    "cannot start a worker ({}): {e}",
                    c.program.display()
                ))
            })?;
        let (Some(stdin), Some(stdout)) = (child.stdin.take(), child.stdout.take()) else {
            let _ = child.kill();
            return Err(KernelError::Failed("worker started without pipes".into()));
        };
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            let mut reader = BufReader::new(stdout);
            loop {
                let frame = protocol::read_frame::<Response>(&mut reader);
                let done = !matches!(frame, Ok(Some(_)));
                if tx.send(frame).is_err() || done {
                    break;
                }
            }
        });
        self.inner.started.fetch_add(1, Ordering::Relaxed);
        info!(pid = child.id(), "worker started");
        Ok(Worker {
            child,
            stdin,
            frames: rx,
        })
    }

    fn acquire(&self) -> Result<Worker, KernelError> {
        let mut state = self.lock();
        loop {
            if let Some(w) = state.idle.pop() {
                state.busy_pids.push(w.pid());
                return Ok(w);
            }
            if state.running < self.inner.size || state.stop_a_parked_worker() {
                state.running += 1;
                drop(state);
                return self.spawn_in_place();
            }
            state = self
                .inner
                .changed
                .wait(state)
                .unwrap_or_else(|p| p.into_inner());
        }
    }

    /// A worker that has served nothing: started now, in a free place or in the place of an
    /// idle one (which is stopped).
    fn acquire_fresh(&self) -> Result<Worker, KernelError> {
        let mut state = self.lock();
        loop {
            if state.running < self.inner.size {
                break;
            }
            if let Some(mut old) = state.idle.pop() {
                let _ = old.child.kill();
                let _ = old.child.wait();
                state.running -= 1;
                break;
            }
            if state.stop_a_parked_worker() {
                break;
            }
            state = self
                .inner
                .changed
                .wait(state)
                .unwrap_or_else(|p| p.into_inner());
        }
        state.running += 1;
        drop(state);
        self.spawn_in_place()
    }

    /// Starts a worker in a place already counted in `running`, busy; the place is given back
    /// if it cannot start.
    fn spawn_in_place(&self) -> Result<Worker, KernelError> {
        match self.spawn() {
            Ok(w) => {
                self.lock().busy_pids.push(w.pid());
                Ok(w)
            }
            Err(e) => {
                self.lock().running -= 1;
                self.inner.changed.notify_one();
                Err(e)
            }
        }
    }

    /// Stops a worker that did its one job, freeing its place.
    fn retire(&self, mut w: Worker) {
        let pid = w.pid();
        let _ = w.child.kill();
        let _ = w.child.wait();
        let mut state = self.lock();
        state.busy_pids.retain(|&p| p != pid);
        state.running -= 1;
        drop(state);
        self.inner.changed.notify_one();
        info!(pid, "worker retired after its read");
    }

    /// Keeps a worker that read a part for its part reader's next one (see the module's
    /// doc); a request waiting for a place may take it from there.
    fn park(&self, token: u64, w: Worker) {
        let mut state = self.lock();
        let pid = w.pid();
        state.busy_pids.retain(|&p| p != pid);
        state.parked.push((token, w));
        drop(state);
        self.inner.changed.notify_one();
    }

    /// The worker parked for `token`, busy again, if no other request took its place.
    fn unpark(&self, token: u64) -> Option<Worker> {
        let mut state = self.lock();
        let at = state.parked.iter().position(|(t, _)| *t == token)?;
        let (_, w) = state.parked.swap_remove(at);
        state.busy_pids.push(w.pid());
        Some(w)
    }

    fn release(&self, w: Worker) {
        let mut state = self.lock();
        let pid = w.pid();
        state.busy_pids.retain(|&p| p != pid);
        state.idle.push(w);
        drop(state);
        self.inner.changed.notify_one();
    }

    /// Kills and reaps a worker; returns how it ended.
    fn discard(&self, mut w: Worker) -> String {
        let pid = w.pid();
        let status = match w.child.try_wait() {
            Ok(Some(s)) => Some(s),
            _ => {
                let _ = w.child.kill();
                w.child.wait().ok()
            }
        };
        let mut state = self.lock();
        state.busy_pids.retain(|&p| p != pid);
        state.running -= 1;
        drop(state);
        self.inner.changed.notify_one();
        let how = describe_exit(status);
        warn!(pid, how = %how, "worker replaced");
        how
    }

    /// Sends one request and waits for its final answer, relaying progress. With `alone`, the
    /// request gets a worker of its own, retired after it.
    fn call(
        &self,
        what: &str,
        body: request::Body,
        alone: bool,
        progress: &Progress,
    ) -> Result<response::Body, KernelError> {
        let request = self.request(body, progress);
        let acquire = || {
            if alone {
                self.acquire_fresh()
            } else {
                self.acquire()
            }
        };
        let (worker, answer) = self.exchange(acquire()?, &acquire, what, &request, progress);
        if let Some(worker) = worker {
            if alone {
                self.retire(worker)
            } else {
                self.release(worker)
            }
        }
        answer
    }

    /// A request with a fresh id and the time `progress` has left.
    fn request(&self, body: request::Body, progress: &Progress) -> Request {
        let budget_ms = progress
            .remaining()
            .map_or(0, |d| d.as_millis().max(1) as u64);
        Request {
            id: self.inner.next_id.fetch_add(1, Ordering::Relaxed),
            budget_ms,
            body: Some(body),
        }
    }

    /// Sends `request` to `worker` and waits for its final answer, relaying progress; gives
    /// the worker back with the answer unless it had to be stopped (it died, overran, grew
    /// too large, or the caller cancelled). A worker that died while idle is replaced by one
    /// from `acquire` for a second try.
    fn exchange(
        &self,
        mut worker: Worker,
        acquire: &dyn Fn() -> Result<Worker, KernelError>,
        what: &str,
        request: &Request,
        progress: &Progress,
    ) -> (Option<Worker>, Result<response::Body, KernelError>) {
        let id = request.id;
        if protocol::write_frame(&mut worker.stdin, request).is_err() {
            self.discard(worker);
            worker = match acquire() {
                Ok(w) => w,
                Err(e) => return (None, Err(e)),
            };
            if let Err(e) = protocol::write_frame(&mut worker.stdin, request) {
                let how = self.discard(worker);
                return (
                    None,
                    Err(KernelError::Crashed(format!(
                        "the worker {how} before {what} could start: {e}"
                    ))),
                );
            }
        }
        let mut overran: Option<Instant> = None;
        let mut memory_checked = Instant::now();
        loop {
            match worker.frames.recv_timeout(CHECK_EVERY) {
                Ok(Ok(Some(response))) if response.id == id => match response.body {
                    Some(response::Body::Progress(p)) => progress.report(&p.phase, p.fraction),
                    Some(body) => return (Some(worker), Ok(body)),
                    None => {
                        return (
                            Some(worker),
                            Err(KernelError::Failed(
                                "the worker sent an empty answer".into(),
                            )),
                        )
                    }
                },
                Ok(Ok(Some(_))) => {} // a stale answer to a request abandoned earlier
                Ok(Ok(None)) | Ok(Err(_)) | Err(RecvTimeoutError::Disconnected) => {
                    let how = self.discard(worker);
                    return (
                        None,
                        Err(KernelError::Crashed(format!(
                            "the worker process {how} while {what}"
                        ))),
                    );
                }
                Err(RecvTimeoutError::Timeout) => {}
            }
            // On every turn, whatever arrived: a worker that streams progress is watched as
            // closely as a silent one. Memory is read from /proc at most every CHECK_EVERY.
            if let Some(limit) = self.inner.memory_limit {
                if memory_checked.elapsed() >= CHECK_EVERY {
                    memory_checked = Instant::now();
                    let used = resident_bytes(worker.pid()).unwrap_or(0);
                    if used > limit {
                        self.discard(worker);
                        let error = KernelError::OutOfMemory {
                            limit_mb: limit >> 20,
                            used_mb: used >> 20,
                        };
                        return (None, Err(error));
                    }
                }
            }
            match progress.stop_reason() {
                Some(StopReason::Cancelled) => {
                    self.discard(worker);
                    return (None, Err(KernelError::Cancelled));
                }
                Some(StopReason::TimedOut) => {
                    // The worker stops itself at the same budget; kill it if it cannot.
                    let since = *overran.get_or_insert_with(Instant::now);
                    if since.elapsed() > GRACE {
                        self.discard(worker);
                        return (None, Err(KernelError::TimedOut));
                    }
                }
                None => {}
            }
        }
    }
}

/// A process's resident memory, from `/proc/PID/status` (Linux).
fn resident_bytes(pid: u32) -> Option<u64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let line = status.lines().find(|l| l.starts_with("VmRSS:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

fn unexpected(what: &str) -> KernelError {
    KernelError::Failed(format!("the worker answered {what} with something else"))
}

impl Kernel for WorkerPool {
    fn read_step(
        &self,
        data: &[u8],
        file_name: &str,
        references: &[Reference],
        progress: &Progress,
    ) -> Result<ImportedDocument, KernelError> {
        let body = read_step_body(data, file_name, references);
        document_from_answer(self.call(&format!("reading {file_name}"), body, true, progress)?)
    }

    fn tessellate(
        &self,
        brep: &[u8],
        params: &KernelMeshParams,
        progress: &Progress,
    ) -> Result<RawPartMesh, KernelError> {
        let body = request::Body::Tessellate(protocol::Tessellate {
            brep: brep.to_vec(),
            deflection: params.deflection,
            angle: params.angle,
            min_size: params.min_size,
            parallel: params.parallel,
            measure: params.measure,
            max_edge: params.max_edge,
            planar_minimal: params.planar_minimal,
            refine_faces: params.refine_faces,
        });
        match self.call("tessellating", body, false, progress)? {
            response::Body::PartMesh(m) => convert::mesh_from_wire(m),
            response::Body::Error(e) => Err(convert::error_from_wire(e)),
            _ => Err(unexpected("a tessellation")),
        }
    }

    fn version(&self) -> String {
        format!("worker processes ({} at most)", self.inner.size)
    }

    fn concurrent_reads(&self) -> usize {
        self.inner.size
    }

    fn part_reader(&self) -> Box<dyn PartReader + '_> {
        static NEXT_TOKEN: AtomicU64 = AtomicU64::new(1);
        Box::new(PartWorker {
            pool: self,
            token: NEXT_TOKEN.fetch_add(1, Ordering::Relaxed),
        })
    }
}

fn read_step_body(data: &[u8], file_name: &str, references: &[Reference]) -> request::Body {
    request::Body::ReadStep(protocol::ReadStep {
        data: data.to_vec(),
        file_name: file_name.to_owned(),
        references: references
            .iter()
            .map(|r| protocol::Reference {
                name: r.name.clone(),
                data: r.data.clone(),
            })
            .collect(),
    })
}

fn document_from_answer(answer: response::Body) -> Result<ImportedDocument, KernelError> {
    match answer {
        response::Body::Document(d) => convert::document_from_wire(d),
        response::Body::Error(e) => Err(convert::error_from_wire(e)),
        _ => Err(unexpected("a STEP read")),
    }
}

/// The pool's [`PartReader`]: the parts of one file read one after another by one worker,
/// started fresh for the first and parked between them (see the module's doc). A worker that
/// answers anything but a document is retired, so a part that failed is never followed by
/// another in the same process.
struct PartWorker<'a> {
    pool: &'a WorkerPool,
    token: u64,
}

impl PartReader for PartWorker<'_> {
    fn read(
        &mut self,
        data: &[u8],
        file_name: &str,
        progress: &Progress,
    ) -> Result<ImportedDocument, KernelError> {
        let pool = self.pool;
        let request = pool.request(read_step_body(data, file_name, &[]), progress);
        let worker = match pool.unpark(self.token) {
            Some(w) => w,
            None => pool.acquire_fresh()?,
        };
        let acquire = || pool.acquire_fresh();
        let what = format!("reading {file_name}");
        let (worker, answer) = pool.exchange(worker, &acquire, &what, &request, progress);
        let read = answer.and_then(document_from_answer);
        if let Some(worker) = worker {
            if read.is_ok() {
                pool.park(self.token, worker);
            } else {
                pool.retire(worker);
            }
        }
        read
    }
}

impl Drop for PartWorker<'_> {
    fn drop(&mut self) {
        if let Some(worker) = self.pool.unpark(self.token) {
            self.pool.retire(worker);
        }
    }
}

impl Drop for Inner {
    fn drop(&mut self) {
        let state = self.state.get_mut().unwrap_or_else(|p| p.into_inner());
        for w in state
            .idle
            .iter_mut()
            .chain(state.parked.iter_mut().map(|(_, w)| w))
        {
            let _ = w.child.kill();
            let _ = w.child.wait();
        }
    }
}
