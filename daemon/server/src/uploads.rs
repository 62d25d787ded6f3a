//! Resumable uploads in unary calls (`BeginUpload`, `PutChunk`, `FinishUpload`), for clients
//! without client streaming (browsers over gRPC-web) and for large files. The bytes go to
//! `<data dir>/uploads/<id>.part` as they arrive, hashed as they come, so a file of hundreds of
//! MB never waits in memory; an interrupted upload resumes at the offset the server has (also
//! after a restart: the part file and its `.meta` are on disk); one unused for an hour is
//! removed.

use crate::status;
use sha2::{Digest, Sha256};
use std::collections::HashMap;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::{Duration, SystemTime};
use tonic::Status;

/// The longest a streamed upload may wait for its next chunk: its client holds the call open,
/// so a stall this long is a client gone quiet, not one coming back later.
pub const STREAM_STALL_LIMIT: Duration = Duration::from_secs(120);

/// What any upload may cost the server.
#[derive(Debug, Clone, Copy)]
pub struct Limits {
    /// Largest upload accepted, bytes.
    pub max_bytes: u64,
    /// A resumable upload unused this long is discarded; a streamed one waits at most this (and
    /// at most [`STREAM_STALL_LIMIT`]) for its next chunk.
    pub idle: Duration,
}

impl Limits {
    /// How long a streamed upload may wait for its next chunk.
    pub fn stream_stall(&self) -> Duration {
        self.idle.min(STREAM_STALL_LIMIT)
    }
}
/// The largest chunk one `PutChunk` may carry.
pub const MAX_CHUNK: usize = 4 << 20;

/// One upload in progress.
struct Upload {
    name: String,
    size: u64,
    codepage: String,
    received: u64,
    hasher: Sha256,
    touched: SystemTime,
}

/// What an upload looks like from outside.
#[derive(Debug, Clone, PartialEq)]
pub struct State {
    /// Its id.
    pub id: String,
    /// Bytes held.
    pub received: u64,
    /// Bytes announced.
    pub size: u64,
}

/// A finished upload, ready to import.
pub struct Finished {
    /// The file's name.
    pub name: String,
    /// Its code page label.
    pub codepage: String,
    /// Its bytes.
    pub data: Vec<u8>,
}

impl std::fmt::Debug for Finished {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Finished")
            .field("name", &self.name)
            .field("codepage", &self.codepage)
            .field("bytes", &self.data.len())
            .finish()
    }
}

/// The uploads of one daemon.
#[derive(Clone)]
pub struct Uploads {
    dir: PathBuf,
    limits: Limits,
    open: Arc<Mutex<HashMap<String, Arc<Mutex<Upload>>>>>,
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

fn io(what: &str, path: &Path, e: std::io::Error) -> Status {
    let message = format!("{what} {}: {e}", path.display());
    if e.kind() == std::io::ErrorKind::StorageFull {
        // The upload keeps what it had: it resumes once space is freed.
        status::too_large(format!("{message} (the server's disk is full)"))
    } else {
        status::broken(message)
    }
}

impl Uploads {
    /// Uploads kept under `data_dir/uploads`, within `limits`.
    pub fn new(data_dir: &Path, limits: Limits) -> Uploads {
        Uploads {
            dir: data_dir.join("uploads"),
            limits,
            open: Arc::new(Mutex::new(HashMap::new())),
        }
    }

    fn part(&self, id: &str) -> PathBuf {
        self.dir.join(format!("{id}.part"))
    }

    fn meta(&self, id: &str) -> PathBuf {
        self.dir.join(format!("{id}.meta"))
    }

    /// Starts an upload, or resumes `resume_id` when the server still has it (in memory, or on
    /// disk from before a restart) for a file of the same name and size.
    pub fn begin(
        &self,
        name: &str,
        size: u64,
        codepage: &str,
        resume_id: &str,
    ) -> Result<State, Status> {
        if size > self.limits.max_bytes {
            return Err(status::too_large(format!(
                "{name}: {size} bytes exceed this server's upload limit of {} bytes (cadmeshd --max-upload-bytes)",
                self.limits.max_bytes
            )));
        }
        if size == 0 {
            return Err(status::invalid("size: an upload needs at least one byte"));
        }
        self.sweep();
        if valid_id(resume_id) {
            if let Some(state) = self.resume(resume_id, name, size)? {
                return Ok(state);
            }
        }
        std::fs::create_dir_all(&self.dir).map_err(|e| io("cannot create", &self.dir, e))?;
        let id = new_id();
        std::fs::File::create(self.part(&id))
            .map_err(|e| io("cannot create", &self.part(&id), e))?;
        let meta = format!("{size}\n{codepage}\n{name}");
        std::fs::write(self.meta(&id), meta).map_err(|e| io("cannot write", &self.meta(&id), e))?;
        let upload = Upload {
            name: name.to_owned(),
            size,
            codepage: codepage.to_owned(),
            received: 0,
            hasher: Sha256::new(),
            touched: SystemTime::now(),
        };
        lock(&self.open).insert(id.clone(), Arc::new(Mutex::new(upload)));
        Ok(State {
            id,
            received: 0,
            size,
        })
    }

    /// An upload the server still has, for a file of this name and size.
    fn resume(&self, id: &str, name: &str, size: u64) -> Result<Option<State>, Status> {
        if let Some(upload) = lock(&self.open).get(id).cloned() {
            let mut u = lock(&upload);
            if u.name != name || u.size != size {
                return Ok(None);
            }
            u.touched = SystemTime::now();
            return Ok(Some(State {
                id: id.to_owned(),
                received: u.received,
                size,
            }));
        }
        // From before a restart: the meta says what it was; the part file is re-hashed.
        let Ok(meta) = std::fs::read_to_string(self.meta(id)) else {
            return Ok(None);
        };
        let mut lines = meta.splitn(3, '\n');
        let (Some(meta_size), Some(codepage), Some(meta_name)) =
            (lines.next(), lines.next(), lines.next())
        else {
            return Ok(None);
        };
        if meta_name != name || meta_size.parse::<u64>().ok() != Some(size) {
            return Ok(None);
        }
        let path = self.part(id);
        let mut file = std::fs::File::open(&path).map_err(|e| io("cannot open", &path, e))?;
        let mut hasher = Sha256::new();
        let mut buf = vec![0u8; 1 << 20];
        let mut received = 0u64;
        loop {
            let n = file
                .read(&mut buf)
                .map_err(|e| io("cannot read", &path, e))?;
            if n == 0 {
                break;
            }
            hasher.update(&buf[..n]);
            received += n as u64;
        }
        if received > size {
            return Ok(None);
        }
        let upload = Upload {
            name: name.to_owned(),
            size,
            codepage: codepage.to_owned(),
            received,
            hasher,
            touched: SystemTime::now(),
        };
        lock(&self.open).insert(id.to_owned(), Arc::new(Mutex::new(upload)));
        Ok(Some(State {
            id: id.to_owned(),
            received,
            size,
        }))
    }

    fn get(&self, id: &str) -> Result<Arc<Mutex<Upload>>, Status> {
        lock(&self.open).get(id).cloned().ok_or_else(|| {
            status::not_found(format!("no upload {id} (expired or finished): begin again"))
        })
    }

    /// Appends `data` at `offset`, which must be what the server holds.
    pub fn put(&self, id: &str, offset: u64, data: &[u8]) -> Result<State, Status> {
        if data.len() > MAX_CHUNK {
            return Err(status::invalid(format!(
                "data: a chunk of {} bytes is over the {MAX_CHUNK}-byte limit",
                data.len()
            )));
        }
        let upload = self.get(id)?;
        let mut u = lock(&upload);
        if offset != u.received {
            return Err(status::failed(format!(
                "offset {offset}: the server holds {} bytes of {} (upload {id}); send from there",
                u.received, u.name
            )));
        }
        if u.received + data.len() as u64 > u.size {
            return Err(status::invalid(format!(
                "data: {} would be longer than the {} bytes announced",
                u.name, u.size
            )));
        }
        let path = self.part(id);
        let mut file = std::fs::OpenOptions::new()
            .append(true)
            .open(&path)
            .map_err(|e| io("cannot open", &path, e))?;
        file.write_all(data)
            .map_err(|e| io("cannot write", &path, e))?;
        u.hasher.update(data);
        u.received += data.len() as u64;
        u.touched = SystemTime::now();
        Ok(State {
            id: id.to_owned(),
            received: u.received,
            size: u.size,
        })
    }

    /// Takes a complete upload whose SHA-256 is `sha256` (hex): its bytes, and the upload is
    /// gone. A mismatch discards it.
    pub fn finish(&self, id: &str, sha256: &str) -> Result<Finished, Status> {
        let upload = self.get(id)?;
        let u = lock(&upload);
        if u.received != u.size {
            return Err(status::failed(format!(
                "{} (upload {id}) has {} of {} bytes: send the rest first",
                u.name, u.received, u.size
            )));
        }
        let digest = hex(&u.hasher.clone().finalize());
        let path = self.part(id);
        if !digest.eq_ignore_ascii_case(sha256.trim()) {
            let name = u.name.clone();
            drop(u);
            self.remove(id);
            return Err(status::data_loss(format!(
                "{name} (upload {id}): the bytes received hash to {digest}, not {sha256}; upload again"
            )));
        }
        let data = std::fs::read(&path).map_err(|e| io("cannot read", &path, e))?;
        let finished = Finished {
            name: u.name.clone(),
            codepage: u.codepage.clone(),
            data,
        };
        drop(u);
        self.remove(id);
        Ok(finished)
    }

    fn remove(&self, id: &str) {
        lock(&self.open).remove(id);
        let _ = std::fs::remove_file(self.part(id));
        let _ = std::fs::remove_file(self.meta(id));
    }

    /// How often [`Uploads::sweep`] should run: often enough that an upload is gone soon after
    /// its idle limit, at most every five minutes.
    pub fn sweep_interval(&self) -> Duration {
        (self.limits.idle / 2).clamp(Duration::from_secs(1), Duration::from_secs(300))
    }

    /// Removes uploads unused for their idle limit, in memory and on disk.
    pub fn sweep(&self) {
        let now = SystemTime::now();
        let limit = self.limits.idle;
        let idle = |t: SystemTime| now.duration_since(t).unwrap_or_default() > limit;
        let stale: Vec<String> = lock(&self.open)
            .iter()
            .filter(|(_, u)| idle(lock(u).touched))
            .map(|(id, _)| id.clone())
            .collect();
        for id in stale {
            self.remove(&id);
        }
        let Ok(entries) = std::fs::read_dir(&self.dir) else {
            return;
        };
        for entry in entries.flatten() {
            let modified = entry.metadata().and_then(|m| m.modified()).unwrap_or(now);
            let name = entry.file_name().to_string_lossy().into_owned();
            let id = name.split('.').next().unwrap_or_default().to_owned();
            if idle(modified) && !lock(&self.open).contains_key(&id) {
                let _ = std::fs::remove_file(entry.path());
            }
        }
    }
}

/// A fresh upload id: 32 hex digits from the clock and a counter, hashed.
fn new_id() -> String {
    use std::sync::atomic::{AtomicU64, Ordering};
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let now = SystemTime::now()
        .duration_since(SystemTime::UNIX_EPOCH)
        .unwrap_or_default()
        .as_nanos();
    let seed = format!(
        "{now}-{}-{}",
        std::process::id(),
        COUNTER.fetch_add(1, Ordering::Relaxed)
    );
    hex(&Sha256::digest(seed.as_bytes()))[..32].to_owned()
}

/// Ids are 32 lowercase hex digits: nothing else may name a file in the uploads directory.
fn valid_id(id: &str) -> bool {
    id.len() == 32
        && id
            .bytes()
            .all(|b| b.is_ascii_digit() || (b'a'..=b'f').contains(&b))
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// Checks an id from a request before it names a file.
pub fn checked_id(id: &str) -> Result<&str, Status> {
    if valid_id(id) {
        Ok(id)
    } else {
        Err(status::invalid("upload_id: not an upload id"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const TEST_LIMITS: Limits = Limits {
        max_bytes: 1 << 20,
        idle: Duration::from_secs(3600),
    };

    #[test]
    fn an_upload_resumes_checks_offsets_and_hash() {
        let dir = tempfile::tempdir().unwrap();
        let uploads = Uploads::new(dir.path(), TEST_LIMITS);
        let data: Vec<u8> = (0..1000u32).map(|i| (i % 251) as u8).collect();
        let s = uploads.begin("a.step", 1000, "", "").unwrap();
        uploads.put(&s.id, 0, &data[..400]).unwrap();
        assert_eq!(
            uploads.put(&s.id, 0, &data[..10]).unwrap_err().code(),
            tonic::Code::FailedPrecondition,
            "a chunk at the wrong offset"
        );
        // A client that lost its place resumes where the server is, also after a restart.
        let restarted = Uploads::new(dir.path(), TEST_LIMITS);
        let r = restarted.begin("a.step", 1000, "", &s.id).unwrap();
        assert_eq!((r.id.as_str(), r.received), (s.id.as_str(), 400));
        restarted.put(&s.id, 400, &data[400..]).unwrap();
        let bad = restarted.finish(&s.id, "00").unwrap_err();
        assert_eq!(bad.code(), tonic::Code::DataLoss);
        assert!(!restarted.part(&s.id).exists(), "a bad upload is discarded");

        let s = uploads.begin("a.step", 1000, "", "").unwrap();
        uploads.put(&s.id, 0, &data).unwrap();
        let done = uploads.finish(&s.id, &hex(&Sha256::digest(&data))).unwrap();
        assert_eq!(done.data, data);
        assert_eq!(
            uploads.put(&s.id, 1000, b"x").unwrap_err().code(),
            tonic::Code::NotFound
        );
        assert_eq!(
            uploads
                .begin("big.step", 2 << 20, "", "")
                .unwrap_err()
                .code(),
            tonic::Code::ResourceExhausted
        );
        assert!(checked_id("../../etc/passwd").is_err());
    }

    proptest::proptest! {
        /// Any sequence of chunks, some at the wrong offset, some too long, some after a
        /// restart: the upload holds exactly the bytes put at the offset it had, finishes only
        /// complete and with the right hash, and gives back those bytes.
        #[test]
        fn chunks_in_any_order_reassemble_the_file_or_are_refused(
            size in 1usize..2000,
            steps in proptest::collection::vec((0usize..2100, 0usize..700, proptest::prelude::any::<u8>(), 0u8..8), 1..40),
        ) {
            let dir = tempfile::tempdir().unwrap();
            let mut uploads = Uploads::new(dir.path(), TEST_LIMITS);
            let id = uploads.begin("f.step", size as u64, "", "").unwrap().id;
            // What the server should hold.
            let mut held: Vec<u8> = Vec::new();
            for (offset, len, byte, action) in steps {
                match action {
                    // A restart: the upload resumes from disk at what it held.
                    0 => {
                        uploads = Uploads::new(dir.path(), TEST_LIMITS);
                        let r = uploads.begin("f.step", size as u64, "", &id).unwrap();
                        proptest::prop_assert_eq!((r.id.as_str(), r.received), (id.as_str(), held.len() as u64));
                    }
                    // A chunk at the server's offset, or anywhere: kept only if it is at the
                    // offset and fits in the announced size.
                    _ => {
                        let offset = if action < 5 { held.len() } else { offset };
                        let chunk = vec![byte; len];
                        let fits = offset == held.len() && held.len() + len <= size;
                        match uploads.put(&id, offset as u64, &chunk) {
                            Ok(s) => {
                                proptest::prop_assert!(fits, "accepted a misplaced chunk: {s:?}");
                                held.extend(&chunk);
                                proptest::prop_assert_eq!(s.received, held.len() as u64);
                            }
                            Err(e) => proptest::prop_assert!(!fits, "refused a good chunk: {e:?}"),
                        }
                    }
                }
            }
            if held.len() < size {
                proptest::prop_assert!(uploads.finish(&id, "00").is_err(), "finished while short");
                let rest = vec![1u8; size - held.len()];
                uploads.put(&id, held.len() as u64, &rest).unwrap();
                held.extend(rest);
            }
            let wrong = uploads.finish(&id, &hex(&Sha256::digest(b"other")));
            proptest::prop_assert!(wrong.is_err());
            // A wrong hash discards the upload: send it again, whole.
            let id = uploads.begin("f.step", size as u64, "", "").unwrap().id;
            uploads.put(&id, 0, &held).unwrap();
            let done = uploads.finish(&id, &hex(&Sha256::digest(&held))).unwrap();
            proptest::prop_assert_eq!(done.data, held);
        }
    }
}
