//! A farm node: pulls jobs while it has free workers, runs each on its own engine and cache,
//! beats `AckProgress` while it runs, watches for a cancel, and acknowledges only once the
//! outputs are in place.

use super::{convert, finished, now, Farm, ACK_WAIT, MAX_ATTEMPTS};
use async_nats::jetstream::{self, AckKind};
use cadmesh_engine::engine::Engine;
use cadmesh_engine::progress::{Progress, ProgressEvent};
use cadmesh_engine::schedule::{Class, Ticket};
use cadmesh_proto::v1 as pb;
use futures_util::StreamExt;
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tokio::sync::Semaphore;
use tracing::Instrument;

/// How often a running job checks for a cancel and publishes its progress.
const BEAT: Duration = Duration::from_millis(500);

/// Takes jobs forever: at most `slots` at once.
pub async fn run(farm: Farm, engine: Engine, node: String, slots: usize) {
    let slots = Arc::new(Semaphore::new(slots.max(1)));
    tracing::info!(node = %node, "farm node: taking jobs");
    loop {
        let Ok(permit) = slots.clone().acquire_owned().await else {
            return;
        };
        let message = match next_message(&farm).await {
            Ok(Some(m)) => m,
            Ok(None) => continue,
            Err(e) => {
                // NATS restarting or unreachable: the client reconnects; try again shortly.
                tracing::warn!("farm node: {e}");
                tokio::time::sleep(Duration::from_secs(1)).await;
                continue;
            }
        };
        let (farm, engine, node) = (farm.clone(), engine.clone(), node.clone());
        tokio::spawn(async move {
            let _permit = permit;
            handle(&farm, &engine, &node, message).await;
        });
    }
}

async fn next_message(farm: &Farm) -> Result<Option<jetstream::Message>, String> {
    let consumer = farm.consumer().await.map_err(|e| e.to_string())?;
    let mut batch = consumer
        .fetch()
        .max_messages(1)
        .expires(Duration::from_secs(5))
        .messages()
        .await
        .map_err(|e| e.to_string())?;
    match batch.next().await {
        Some(Ok(m)) => Ok(Some(m)),
        Some(Err(e)) => Err(e.to_string()),
        None => Ok(None),
    }
}

/// The farm's object stores as the blocking conversion sees them.
struct Stores {
    farm: Farm,
    runtime: tokio::runtime::Handle,
}

impl convert::FarmStores for Stores {
    fn fetch_scene(&self, id: &str) -> Option<Vec<u8>> {
        self.runtime.block_on(self.farm.shared_scene(id))
    }

    fn publish_scene(&self, id: &str, bundle: Vec<u8>) {
        if let Err(e) = self.runtime.block_on(self.farm.share_scene(id, bundle)) {
            tracing::warn!("{e}");
        }
    }

    fn fetch_file(&self, name: &str, to: &std::path::Path) -> Result<(), String> {
        self.runtime
            .block_on(self.farm.fetch_file(name, to))
            .map_err(|e| e.to_string())
    }

    fn store_file(&self, name: &str, from: &std::path::Path) -> Result<(), String> {
        self.runtime
            .block_on(self.farm.put_file(name, from))
            .map(|_| ())
            .map_err(|e| e.to_string())
    }
}

/// Acknowledges `message`, logging (not failing) when NATS is gone: the job's record is what
/// counts, and a redelivery of a finished job is skipped.
async fn ack(message: &jetstream::Message, kind: AckKind) {
    let sent = match kind {
        AckKind::Ack => message.double_ack().await,
        other => message.ack_with(other).await,
    };
    if let Err(e) = sent {
        tracing::warn!("farm node: acknowledging a job: {e}");
    }
}

/// Applies `change` to job `id`'s record, retrying while NATS is unreachable (a restart): a
/// finished job's record must not be lost to a blip, or the job would run again.
async fn settle(farm: &Farm, id: &str, change: impl Fn(&mut pb::Job) -> bool) {
    for attempt in 0..120 {
        match farm.update(id, &change).await {
            Ok(_) => return,
            Err(e) => {
                if attempt % 10 == 0 {
                    tracing::warn!("recording job {id}: {e}; trying again");
                }
                tokio::time::sleep(Duration::from_millis(500)).await;
            }
        }
    }
    tracing::error!("could not record the end of job {id}: its next delivery runs it again");
}

async fn handle(farm: &Farm, engine: &Engine, node: &str, message: jetstream::Message) {
    let id = String::from_utf8_lossy(&message.payload).into_owned();
    let delivered = message.info().map_or(1, |i| i.delivered.max(1) as u32);
    let span = tracing::info_span!("job", job = %id, node = %node, attempt = delivered);
    async move {
        let record = match farm.get(&id).await {
            Ok(Some((job, _))) => job,
            Ok(None) => {
                tracing::warn!("no record for queued job {id}: dropped");
                return ack(&message, AckKind::Term).await;
            }
            Err(e) => {
                tracing::warn!("{e}");
                return ack(&message, AckKind::Nak(Some(Duration::from_secs(1)))).await;
            }
        };
        if finished(record.state) {
            // A redelivery after the outputs were written (a late or lost ack): done already.
            return ack(&message, AckKind::Ack).await;
        }
        if record.cancel_requested {
            let _ = farm
                .update(&id, |j| {
                    j.state = pb::JobState::Cancelled as i32;
                    j.finished_at = now();
                    true
                })
                .await;
            return ack(&message, AckKind::Ack).await;
        }
        if delivered > MAX_ATTEMPTS {
            let reason = if record.error.is_empty() {
                format!("its node ({}) stopped answering", record.node)
            } else {
                record.error.clone()
            };
            let _ = farm
                .update(&id, |j| {
                    j.state = pb::JobState::Failed as i32;
                    j.error = format!("gave up after {MAX_ATTEMPTS} attempts: {reason}");
                    j.finished_at = now();
                    true
                })
                .await;
            return ack(&message, AckKind::Term).await;
        }
        let started = farm
            .update(&id, |j| {
                if finished(j.state) {
                    return false;
                }
                j.state = pb::JobState::Running as i32;
                j.node = node.to_owned();
                j.attempts = delivered;
                j.phase = "starting".to_owned();
                j.fraction = 0.0;
                true
            })
            .await;
        let job = match started {
            Ok(Some(j)) if j.state == pb::JobState::Running as i32 => j,
            Ok(_) => return ack(&message, AckKind::Ack).await,
            Err(e) => {
                tracing::warn!("{e}");
                return ack(&message, AckKind::Nak(Some(Duration::from_secs(1)))).await;
            }
        };
        tracing::info!(input = %job.input, "running");

        // Progress from the engine lands here; the beat publishes it.
        let shown = Arc::new(Mutex::new((String::from("import"), 0.0f64)));
        let sink = shown.clone();
        let progress = Progress::new(move |e: &ProgressEvent| {
            if let Ok(mut s) = sink.lock() {
                *s = (e.phase.clone(), e.fraction);
            }
        })
        .with_ticket(Ticket::new(Class::Bulk, "farm"));
        let work = {
            let (engine, job, node, progress) = (
                engine.clone(),
                job.clone(),
                node.to_owned(),
                progress.clone(),
            );
            let stores = Stores {
                farm: farm.clone(),
                runtime: tokio::runtime::Handle::current(),
            };
            let scratch = crate::farm_files::scratch_dir(engine.store().dir());
            tokio::task::spawn_blocking(move || {
                convert::run(&engine, &job, &node, &progress, &stores, &scratch)
            })
        };
        tokio::pin!(work);
        let mut beat = tokio::time::interval(BEAT);
        let mut last_progress_ack = tokio::time::Instant::now();
        let result = loop {
            tokio::select! {
                r = &mut work => break r,
                _ = beat.tick() => {
                    if last_progress_ack.elapsed() >= ACK_WAIT / 3 {
                        ack(&message, AckKind::Progress).await;
                        last_progress_ack = tokio::time::Instant::now();
                    }
                    let (phase, fraction) = shown.lock().map(|s| s.clone()).unwrap_or_default();
                    let now_record = farm.update(&id, |j| {
                        if finished(j.state) {
                            return false;
                        }
                        j.phase = phase.clone();
                        j.fraction = fraction;
                        true
                    }).await;
                    if let Ok(Some(j)) = now_record {
                        if j.cancel_requested {
                            progress.cancel();
                        }
                    }
                }
            }
        };
        let outcome = match result {
            Ok(r) => r,
            Err(e) => Err(convert::Failed {
                message: format!("{}: the conversion panicked: {e}", job.input),
                retry: true,
                cancelled: false,
            }),
        };
        match outcome {
            Ok(done) => {
                settle(farm, &id, |j| {
                    j.state = pb::JobState::Done as i32;
                    j.outputs = done.outputs.clone();
                    j.parts = done.parts;
                    j.triangles = done.triangles;
                    j.seconds = done.seconds;
                    j.import_cached = done.import_cached;
                    j.scene_from_farm = done.pulled;
                    j.phase = "done".to_owned();
                    j.fraction = 1.0;
                    j.error.clear();
                    j.finished_at = now();
                    true
                })
                .await;
                tracing::info!(seconds = done.seconds, "done");
                ack(&message, AckKind::Ack).await;
            }
            Err(f) if f.cancelled => {
                settle(farm, &id, |j| {
                    if finished(j.state) {
                        return false;
                    }
                    j.state = pb::JobState::Cancelled as i32;
                    j.error = "cancelled while running".to_owned();
                    j.finished_at = now();
                    true
                })
                .await;
                ack(&message, AckKind::Ack).await;
            }
            Err(f) if f.retry && delivered < MAX_ATTEMPTS => {
                tracing::warn!("attempt {delivered} failed, will retry: {}", f.message);
                settle(farm, &id, |j| {
                    if finished(j.state) {
                        return false;
                    }
                    j.state = pb::JobState::Queued as i32;
                    j.error = f.message.clone();
                    true
                })
                .await;
                ack(&message, AckKind::Nak(Some(Duration::from_secs(1)))).await;
            }
            Err(f) => {
                tracing::warn!("failed: {}", f.message);
                settle(farm, &id, |j| {
                    if finished(j.state) {
                        return false;
                    }
                    j.state = pb::JobState::Failed as i32;
                    j.error = if f.retry {
                        format!("gave up after {delivered} attempts: {}", f.message)
                    } else {
                        f.message.clone()
                    };
                    j.finished_at = now();
                    true
                })
                .await;
                ack(&message, AckKind::Term).await;
            }
        }
    }
    .instrument(span)
    .await
}
