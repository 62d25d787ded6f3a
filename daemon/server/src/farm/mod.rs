//! The farm: conversion jobs queued on NATS JetStream (not a queue of our own).
//!
//! - Stream `CADMESH_JOBS` (subject `cadmesh.jobs`, work-queue retention, file storage): one
//!   message per job, its id. A durable pull consumer `cadmesh-farm` shared by every node
//!   hands each message to one node at a time; a message not acknowledged within
//!   [`ACK_WAIT`] (a node killed, a machine gone) goes to another node. A running job sends
//!   `AckProgress` so it is not redelivered while alive.
//! - Key-value bucket `cadmesh-jobs` (file storage): each job's record (`pb::Job`, protobuf),
//!   the one source of truth for its state. Changes are compare-and-set on the entry's
//!   revision, so a node and a `CancelJob` never overwrite each other.
//!
//! Delivery is at least once; the effect is once: a node acknowledges only after the outputs
//! are renamed into place (and their directory synced), outputs are named from the content
//! hash and settings, and a redelivered job whose record is finished is acknowledged and
//! skipped.

pub mod convert;
pub mod node;

use async_nats::jetstream::{self, consumer, kv, object_store, stream};
use cadmesh_proto::v1 as pb;
use futures_util::StreamExt;
use prost::Message;
use std::time::Duration;

/// The stream of job ids.
pub const STREAM: &str = "CADMESH_JOBS";
/// Its subject.
pub const SUBJECT: &str = "cadmesh.jobs";
/// The bucket of job records.
pub const BUCKET: &str = "cadmesh-jobs";
/// The object store where nodes share imported scenes (the scene record and its B-reps).
pub const SCENES: &str = "cadmesh-scenes";
/// The object store of files: inputs uploaded with `PutFarmFile` (`inputs/<sha256>/<name>`)
/// and outputs of jobs that write to the store (`outputs/<name>`).
pub const FILES: &str = "cadmesh-files";
/// The consumer every node pulls from.
pub const CONSUMER: &str = "cadmesh-farm";
/// Deliveries of one job before it is given up as failed (a file that crashes or hangs the
/// kernel every time must not circulate forever).
pub const MAX_ATTEMPTS: u32 = 3;
/// How long a delivered job may go without an acknowledgement or a progress beat.
pub const ACK_WAIT: Duration = Duration::from_secs(10);

/// A failure talking to NATS, naming what was being done.
#[derive(Debug, thiserror::Error)]
#[error("NATS: {what}: {detail}")]
pub struct FarmError {
    what: String,
    detail: String,
}

fn nats_error(what: impl Into<String>) -> impl FnOnce(String) -> FarmError {
    let what = what.into();
    move |detail| FarmError { what, detail }
}

/// Handles on the queue and the records.
#[derive(Clone)]
pub struct Farm {
    js: jetstream::Context,
    records: kv::Store,
    scenes: object_store::ObjectStore,
    files: object_store::ObjectStore,
}

/// Object store `bucket`, created (file storage) when it does not exist yet.
async fn object_store_named(
    js: &jetstream::Context,
    bucket: &str,
) -> Result<object_store::ObjectStore, FarmError> {
    if let Ok(store) = js.get_object_store(bucket).await {
        return Ok(store);
    }
    js.create_object_store(object_store::Config {
        bucket: bucket.to_owned(),
        storage: stream::StorageType::File,
        ..Default::default()
    })
    .await
    .map_err(|e| nats_error(format!("creating object store {bucket}"))(e.to_string()))
}

impl Farm {
    /// Connects to `url` and makes sure the stream, the bucket and the consumer exist.
    pub async fn connect(url: &str) -> Result<Farm, FarmError> {
        let client = async_nats::ConnectOptions::new()
            .name("cadmeshd")
            .connection_timeout(Duration::from_secs(5))
            .connect(url)
            .await
            .map_err(|e| nats_error(format!("connecting to {url}"))(e.to_string()))?;
        let js = jetstream::new(client);
        js.get_or_create_stream(stream::Config {
            name: STREAM.to_owned(),
            subjects: vec![SUBJECT.to_owned()],
            retention: stream::RetentionPolicy::WorkQueue,
            storage: stream::StorageType::File,
            ..Default::default()
        })
        .await
        .map_err(|e| nats_error(format!("creating stream {STREAM}"))(e.to_string()))?;
        // The bucket's stream, made the way a key-value bucket is: async-nats'
        // `create_key_value` first asks for the account's info, whose 2.9 answer it cannot
        // parse, so the stream is created here with the bucket conventions.
        js.get_or_create_stream(stream::Config {
            name: format!("KV_{BUCKET}"),
            subjects: vec![format!("$KV.{BUCKET}.>")],
            max_messages_per_subject: 1,
            storage: stream::StorageType::File,
            allow_rollup: true,
            deny_delete: true,
            allow_direct: true,
            discard: stream::DiscardPolicy::New,
            num_replicas: 1,
            ..Default::default()
        })
        .await
        .map_err(|e| nats_error(format!("creating bucket {BUCKET}"))(e.to_string()))?;
        let records = js
            .get_key_value(BUCKET)
            .await
            .map_err(|e| nats_error(format!("opening bucket {BUCKET}"))(e.to_string()))?;
        let scenes = object_store_named(&js, SCENES).await?;
        let files = object_store_named(&js, FILES).await?;
        let farm = Farm {
            js,
            records,
            scenes,
            files,
        };
        farm.consumer().await?;
        Ok(farm)
    }

    /// The shared pull consumer.
    pub async fn consumer(&self) -> Result<consumer::PullConsumer, FarmError> {
        let stream = self
            .js
            .get_stream(STREAM)
            .await
            .map_err(|e| nats_error(format!("opening stream {STREAM}"))(e.to_string()))?;
        stream
            .get_or_create_consumer(
                CONSUMER,
                consumer::pull::Config {
                    durable_name: Some(CONSUMER.to_owned()),
                    ack_policy: consumer::AckPolicy::Explicit,
                    ack_wait: ACK_WAIT,
                    // One more than the attempts: the extra delivery is where a job whose
                    // node died on its last attempt is marked failed.
                    max_deliver: i64::from(MAX_ATTEMPTS) + 1,
                    ..Default::default()
                },
            )
            .await
            .map_err(|e| nats_error(format!("opening consumer {CONSUMER}"))(e.to_string()))
    }

    /// Records `job` and queues it; returns once JetStream has stored both.
    pub async fn submit(&self, job: &pb::Job) -> Result<(), FarmError> {
        self.records
            .create(&job.job_id, job.encode_to_vec().into())
            .await
            .map_err(|e| nats_error(format!("recording job {}", job.job_id))(e.to_string()))?;
        self.js
            .publish(SUBJECT, job.job_id.clone().into())
            .await
            .map_err(|e| nats_error(format!("queueing job {}", job.job_id))(e.to_string()))?
            .await
            .map_err(|e| nats_error(format!("queueing job {}", job.job_id))(e.to_string()))?;
        Ok(())
    }

    /// Job `id`'s record and its revision.
    pub async fn get(&self, id: &str) -> Result<Option<(pb::Job, u64)>, FarmError> {
        let entry = self
            .records
            .entry(id)
            .await
            .map_err(|e| nats_error(format!("reading job {id}"))(e.to_string()))?;
        Ok(entry.and_then(|e| {
            let job = pb::Job::decode(e.value.as_ref()).ok()?;
            Some((job, e.revision))
        }))
    }

    /// Applies `change` to job `id`'s record, retrying when someone else changed it first;
    /// `change` returns false to leave the record as it is. The record as it ends up.
    pub async fn update(
        &self,
        id: &str,
        change: impl Fn(&mut pb::Job) -> bool,
    ) -> Result<Option<pb::Job>, FarmError> {
        loop {
            let Some((mut job, revision)) = self.get(id).await? else {
                return Ok(None);
            };
            if !change(&mut job) {
                return Ok(Some(job));
            }
            match self
                .records
                .update(id, job.encode_to_vec().into(), revision)
                .await
            {
                Ok(_) => return Ok(Some(job)),
                // Someone wrote in between: read again and re-apply.
                Err(e) if e.kind() == kv::UpdateErrorKind::WrongLastRevision => continue,
                Err(e) => return Err(nats_error(format!("updating job {id}"))(e.to_string())),
            }
        }
    }

    /// Every job's record.
    pub async fn list(&self) -> Result<Vec<pb::Job>, FarmError> {
        let mut keys = self
            .records
            .keys()
            .await
            .map_err(|e| nats_error("listing jobs")(e.to_string()))?;
        let mut jobs = Vec::new();
        while let Some(key) = keys.next().await {
            let key = key.map_err(|e| nats_error("listing jobs")(e.to_string()))?;
            if let Some((job, _)) = self.get(&key).await? {
                jobs.push(job);
            }
        }
        jobs.sort_by(|a, b| (a.submitted_at, &a.job_id).cmp(&(b.submitted_at, &b.job_id)));
        Ok(jobs)
    }

    /// Every record as it is now, then each change, as long as the returned stream is held.
    pub async fn watch(
        &self,
    ) -> Result<impl futures_util::Stream<Item = pb::Job> + Send + 'static, FarmError> {
        let watch = self
            .records
            .watch_with_history(">")
            .await
            .map_err(|e| nats_error("watching jobs")(e.to_string()))?;
        Ok(watch.filter_map(|entry| async move {
            let entry = entry.ok()?;
            pb::Job::decode(entry.value.as_ref()).ok()
        }))
    }
}

impl Farm {
    /// Publishes an imported scene (its bundle, see `convert.rs`) under its content address.
    pub async fn share_scene(&self, id: &str, bundle: Vec<u8>) -> Result<(), FarmError> {
        self.scenes
            .put(format!("scene-{id}").as_str(), &mut bundle.as_slice())
            .await
            .map_err(|e| nats_error(format!("sharing scene {id}"))(e.to_string()))?;
        Ok(())
    }

    /// The bundle another node shared for scene `id`, if any.
    pub async fn shared_scene(&self, id: &str) -> Option<Vec<u8>> {
        use tokio::io::AsyncReadExt;
        let mut object = self.scenes.get(format!("scene-{id}")).await.ok()?;
        let mut bytes = Vec::new();
        object.read_to_end(&mut bytes).await.ok()?;
        Some(bytes)
    }
}

impl Farm {
    /// Stores the file at `path` as `name` in the files store; returns once JetStream has
    /// stored every chunk and the object's description (readers see the whole object or none).
    pub async fn put_file(&self, name: &str, path: &std::path::Path) -> Result<u64, FarmError> {
        let what = || format!("storing {name}");
        let mut file = tokio::fs::File::open(path)
            .await
            .map_err(|e| nats_error(what())(format!("{}: {e}", path.display())))?;
        let info = self
            .files
            .put(name, &mut file)
            .await
            .map_err(|e| nats_error(what())(e.to_string()))?;
        Ok(info.size as u64)
    }

    /// The size of stored file `name`, or None when there is none.
    pub async fn file_size(&self, name: &str) -> Result<Option<u64>, FarmError> {
        match self.files.info(name).await {
            Ok(info) if !info.deleted => Ok(Some(info.size as u64)),
            Ok(_) => Ok(None),
            Err(e) if e.kind() == object_store::InfoErrorKind::NotFound => Ok(None),
            Err(e) => Err(nats_error(format!("looking up {name}"))(e.to_string())),
        }
    }

    /// Stored file `name` to read (its digest is checked at the end), or None.
    pub async fn open_file(&self, name: &str) -> Result<Option<object_store::Object>, FarmError> {
        match self.files.get(name).await {
            Ok(object) => Ok(Some(object)),
            Err(e) if e.kind() == object_store::GetErrorKind::NotFound => Ok(None),
            Err(e) => Err(nats_error(format!("reading {name}"))(e.to_string())),
        }
    }

    /// Copies stored file `name` to `path` (written under a temporary name and renamed).
    pub async fn fetch_file(&self, name: &str, path: &std::path::Path) -> Result<(), FarmError> {
        let what = || format!("fetching {name}");
        let mut object = self
            .open_file(name)
            .await?
            .ok_or_else(|| nats_error(what())("no such file in the farm's store".to_owned()))?;
        let partial = path.with_extension("partial");
        let mut file = tokio::fs::File::create(&partial)
            .await
            .map_err(|e| nats_error(what())(format!("{}: {e}", partial.display())))?;
        let copied = tokio::io::copy(&mut object, &mut file).await;
        let synced = match copied {
            Ok(_) => file.sync_all().await,
            Err(e) => Err(e),
        };
        if let Err(e) = synced.and(tokio::fs::rename(&partial, path).await) {
            let _ = tokio::fs::remove_file(&partial).await;
            return Err(nats_error(what())(e.to_string()));
        }
        Ok(())
    }
}

/// Seconds since the Unix epoch.
pub fn now() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs())
}

/// Whether a job in `state` is finished (nothing will change it again).
pub fn finished(state: i32) -> bool {
    matches!(
        pb::JobState::try_from(state),
        Ok(pb::JobState::Done | pb::JobState::Failed | pb::JobState::Cancelled)
    )
}
