//! `PutFarmFile` and `FetchFarmFile`: files kept in the farm's object store, so that nodes need
//! no shared filesystem. An upload is spooled to `<data dir>/farm/` while it is hashed, and
//! stored only once its SHA-256 matches the one announced: a broken or lying upload stores
//! nothing. A fetch streams the object (its digest is checked by the reader at the end).

use crate::farm::Farm;
use crate::status;
use crate::upload_stream::UploadStream;
use cadmesh_proto::v1 as pb;
use sha2::{Digest, Sha256};
use std::path::{Path, PathBuf};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tonic::{Status, Streaming};

/// Chunks of a fetched file.
const CHUNK: usize = 256 * 1024;

/// Where uploads are spooled and nodes keep the inputs and outputs of running jobs.
pub fn scratch_dir(data_dir: &Path) -> PathBuf {
    data_dir.join("farm")
}

/// The store's name of an uploaded input.
pub fn input_name(sha256: &str, file_name: &str) -> String {
    format!("inputs/{sha256}/{file_name}")
}

/// The store's name of a job's output.
pub fn output_name(file_name: &str) -> String {
    format!("outputs/{file_name}")
}

/// The file name inside a store name (`inputs/<sha>/<name>` or `outputs/<name>`), when the
/// name is one of those.
pub fn file_name_of(name: &str) -> Option<&str> {
    let rest = match name.split_once('/') {
        Some(("inputs", rest)) => {
            let (sha, file) = rest.split_once('/')?;
            (sha.len() == 64 && sha.bytes().all(|b| b.is_ascii_hexdigit())).then_some(file)?
        }
        Some(("outputs", file)) => file,
        _ => return None,
    };
    plain_file_name(rest).then_some(rest)
}

/// A name with no directory in it and nothing a path would read specially.
fn plain_file_name(name: &str) -> bool {
    !name.is_empty()
        && name.len() <= 255
        && !name.contains(['/', '\\', '\0'])
        && name != "."
        && name != ".."
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// Stores the upload on `chunks` (an `UploadHeader` with `file_name`, `size` and `sha256`,
/// then the bytes) as an input.
pub async fn put(
    farm: &Farm,
    chunks: Streaming<pb::UploadChunk>,
    scratch: &Path,
    limits: crate::uploads::Limits,
) -> Result<pb::FarmFile, Status> {
    let mut upload = UploadStream::open(chunks, limits).await?;
    let header = upload.header.clone();
    if !plain_file_name(&header.file_name) {
        return Err(status::invalid(format!(
            "file_name: {:?} is not a plain file name",
            header.file_name
        )));
    }
    let sha256 = header.sha256.to_ascii_lowercase();
    if sha256.len() != 64 || !sha256.bytes().all(|b| b.is_ascii_hexdigit()) {
        return Err(status::invalid(
            "sha256: give the content's SHA-256 as 64 hex digits",
        ));
    }
    let name = input_name(&sha256, &header.file_name);
    tokio::fs::create_dir_all(scratch)
        .await
        .map_err(|e| status::broken(format!("{}: {e}", scratch.display())))?;
    // Unique per upload: two clients may send the same content at once.
    static UPLOADS: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let n = UPLOADS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let spool = scratch.join(format!("upload-{}-{n}.part", &sha256[..16]));
    let result = spool_and_store(farm, &mut upload, &sha256, &name, &spool).await;
    let _ = tokio::fs::remove_file(&spool).await;
    result?;
    tracing::info!(file = %name, bytes = header.size, "farm file stored");
    Ok(pb::FarmFile {
        name,
        size: header.size,
        sha256,
    })
}

async fn spool_and_store(
    farm: &Farm,
    upload: &mut UploadStream,
    sha256: &str,
    name: &str,
    spool: &Path,
) -> Result<(), Status> {
    let io = |e: std::io::Error| status::broken(format!("{}: {e}", spool.display()));
    let mut file = tokio::fs::File::create(spool).await.map_err(io)?;
    let mut hasher = Sha256::new();
    while let Some(data) = upload.next().await? {
        hasher.update(&data);
        file.write_all(&data).await.map_err(io)?;
    }
    let got = hex(&hasher.finalize());
    if got != sha256 {
        return Err(status::data_loss(format!(
            "sha256: {} hashes to {got}, not {sha256} as announced (changed while uploading?)",
            upload.header.file_name
        )));
    }
    file.flush().await.map_err(io)?;
    drop(file);
    farm.put_file(name, spool)
        .await
        .map_err(|e| status::unavailable(e.to_string()))?;
    Ok(())
}

/// The size of stored file `name`, NOT_FOUND when the store has none.
pub async fn size(farm: &Farm, name: &str, field: &str) -> Result<u64, Status> {
    if file_name_of(name).is_none() {
        return Err(status::invalid(format!(
            "{field}: {name:?} is not a farm file name (inputs/<sha256>/<name> or outputs/<name>)"
        )));
    }
    farm.file_size(name)
        .await
        .map_err(|e| status::unavailable(e.to_string()))?
        .ok_or_else(|| {
            status::not_found(format!(
                "{field}: the farm's store has no {name} (store it with PutFarmFile first)"
            ))
        })
}

/// Streams stored file `name`: a header, then its bytes.
pub async fn fetch(
    farm: &Farm,
    name: &str,
) -> Result<tokio_stream::wrappers::ReceiverStream<Result<pb::FileChunk, Status>>, Status> {
    let size = size(farm, name, "name").await?;
    let file_name = file_name_of(name).unwrap_or(name).to_owned();
    let mut object = farm
        .open_file(name)
        .await
        .map_err(|e| status::unavailable(e.to_string()))?
        .ok_or_else(|| status::not_found(format!("name: the farm's store has no {name}")))?;
    let (tx, rx) = tokio::sync::mpsc::channel(4);
    let name = name.to_owned();
    tokio::spawn(async move {
        let header = pb::FileChunk {
            body: Some(pb::file_chunk::Body::Header(pb::FileHeader {
                file_name,
                size,
                ..Default::default()
            })),
        };
        if tx.send(Ok(header)).await.is_err() {
            return;
        }
        loop {
            let mut buffer = vec![0u8; CHUNK];
            let sent = match object.read(&mut buffer).await {
                Ok(0) => return,
                Ok(n) => {
                    buffer.truncate(n);
                    tx.send(Ok(pb::FileChunk {
                        body: Some(pb::file_chunk::Body::Data(buffer)),
                    }))
                    .await
                }
                Err(e) => {
                    let message = format!("reading {name} from the farm's store: {e}");
                    let _ = tx.send(Err(status::unavailable(message))).await;
                    return;
                }
            };
            if sent.is_err() {
                return; // The client went.
            }
        }
    });
    Ok(tokio_stream::wrappers::ReceiverStream::new(rx))
}
