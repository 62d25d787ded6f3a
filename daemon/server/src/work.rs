//! How a call's work runs: always on the blocking pool (the engine blocks on the cache and on
//! OCCT workers), always with a [`Progress`] that stops when the client goes away, and with
//! panics turned into a failed request rather than a dead daemon.
//!
//! - [`unary`]: tonic drops a unary handler's future when its client disconnects; dropping the
//!   future cancels the work's progress, so OCCT stops at its next check.
//! - [`streaming`]: the work's progress events go to the client as they happen, the work stops
//!   when the client drops the stream (watched through a weak sender, so the watch itself does
//!   not keep the stream open), and the answer follows through [`Out`].

use crate::status;
use cadmesh_engine::progress::{Progress, ProgressEvent};
use cadmesh_proto::v1 as pb;
use std::panic::AssertUnwindSafe;
use tokio::sync::mpsc;
use tokio_stream::wrappers::ReceiverStream;
use tonic::Status;

/// A server stream of `T`.
pub type Stream<T> = ReceiverStream<Result<T, Status>>;

/// Payload chunks: well under gRPC's default 4 MiB message limit.
const CHUNK: usize = 64 * 1024;
/// Progress events a slow client may fall behind by before further ones are dropped.
const PROGRESS_BACKLOG: usize = 64;

/// Cancels a progress when dropped: with the future of a unary call, when the client leaves.
struct CancelOnDrop(Progress);

impl Drop for CancelOnDrop {
    fn drop(&mut self) {
        // After the work finished this is a no-op; before, it stops the work.
        self.0.cancel();
    }
}

fn panicked(e: Box<dyn std::any::Any + Send>) -> Status {
    let what = e
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| e.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "a panic".into());
    status::broken(format!("the request failed inside the daemon: {what}"))
}

/// Runs `work` on the blocking pool with a progress that is cancelled if this future is
/// dropped (the client went away) before it finishes.
pub async fn unary<T: Send + 'static>(
    work: impl FnOnce(&Progress) -> Result<T, Status> + Send + 'static,
) -> Result<T, Status> {
    let progress = Progress::silent();
    let _cancel = CancelOnDrop(progress.clone());
    let span = tracing::Span::current();
    tokio::task::spawn_blocking(move || {
        let _span = span.entered();
        std::panic::catch_unwind(AssertUnwindSafe(|| work(&progress)))
            .unwrap_or_else(|e| Err(panicked(e)))
    })
    .await
    .map_err(|e| status::broken(format!("request failed: {e}")))?
}

/// Where a streaming call's work sends its answer.
pub struct Out<T> {
    tx: mpsc::Sender<Result<T, Status>>,
    wrap: fn(pb::Progress) -> T,
}

impl<T> Out<T> {
    /// Sends a message, waiting while the client is behind; false when it has gone.
    pub fn send(&self, message: T) -> bool {
        self.tx.blocking_send(Ok(message)).is_ok()
    }

    /// Reports `done` of `total` parts, the last of them `part_id`, without waiting (dropped
    /// if the client is behind).
    pub fn parts(&self, done: usize, total: usize, part_id: &str) {
        let _ = self.tx.try_send(Ok((self.wrap)(pb::Progress {
            phase: "parts".into(),
            fraction: done as f64 / total.max(1) as f64,
            done: done as u32,
            total: total as u32,
            part_id: part_id.to_owned(),
            scene_id: String::new(),
        })));
    }

    /// Sends `header`, then `bytes` in chunks made by `data`; stops when the client has gone.
    pub fn chunked(&self, header: T, bytes: &[u8], data: fn(Vec<u8>) -> T) {
        if !self.send(header) {
            return;
        }
        for chunk in bytes.chunks(CHUNK) {
            if !self.send(data(chunk.to_vec())) {
                return;
            }
        }
    }
}

/// Runs `work` on the blocking pool for a server-streaming call: its progress reports reach
/// the client (wrapped by `wrap`), it stops when the client drops the stream, and it sends its
/// answer through the [`Out`] it is given; an error it returns ends the stream with that status.
pub fn streaming<T: Send + 'static>(
    wrap: fn(pb::Progress) -> T,
    work: impl FnOnce(&Progress, &Out<T>) -> Result<(), Status> + Send + 'static,
) -> Stream<T> {
    let (tx, rx) = mpsc::channel(PROGRESS_BACKLOG);
    let span = tracing::Span::current();
    tokio::task::spawn_blocking(move || {
        let _span = span.entered();
        let out = Out { tx, wrap };
        let progress = watched(&out);
        let result = std::panic::catch_unwind(AssertUnwindSafe(|| work(&progress, &out)))
            .unwrap_or_else(|e| Err(panicked(e)));
        if let Err(status) = result {
            let _ = out.tx.blocking_send(Err(status));
        }
    });
    ReceiverStream::new(rx)
}

/// A progress that streams its events through `out` and cancels the work as soon as the
/// client has gone (the stream's receiver dropped). The watch holds only a weak sender: a
/// strong one would keep the response stream open after the work ends, and the client would
/// hang.
fn watched<T: Send + 'static>(out: &Out<T>) -> Progress {
    let watch = out.tx.downgrade();
    let tx = out.tx.clone();
    let wrap = out.wrap;
    Progress::silent()
        .cancelled_when(move || watch.upgrade().is_none_or(|tx| tx.is_closed()))
        .reporting(move |e: &ProgressEvent| {
            let mut p = pb::Progress {
                phase: e.phase.clone(),
                fraction: e.fraction,
                ..Default::default()
            };
            if let Some(a) = &e.available {
                p.scene_id = a.scene_id.clone();
                p.part_id = a.part_id.clone();
                p.done = a.read as u32;
                p.total = a.total as u32;
            }
            let _ = tx.try_send(Ok(wrap(p)));
        })
}
