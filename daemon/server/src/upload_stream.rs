//! Client-streamed uploads (`ImportUpload`, `PutFarmFile`): an `UploadHeader`, then its bytes.
//! One reader for both, so the limits and the messages are the same.

use crate::status;
use crate::uploads::Limits;
use cadmesh_proto::v1 as pb;
use std::time::Duration;
use tonic::{Status, Streaming};

/// Reads a streamed upload: its header first, then its data chunk by chunk, each checked
/// against the size the header announced.
pub struct UploadStream {
    chunks: Streaming<pb::UploadChunk>,
    /// The upload's header.
    pub header: pb::UploadHeader,
    received: u64,
    stall: Duration,
}

impl UploadStream {
    /// Reads the header, refusing an upload over the limit before any data is read.
    pub async fn open(
        mut chunks: Streaming<pb::UploadChunk>,
        limits: Limits,
    ) -> Result<UploadStream, Status> {
        let stall = limits.stream_stall();
        let max_bytes = limits.max_bytes;
        let header = match next_message(&mut chunks, stall, 0).await? {
            Some(pb::UploadChunk {
                body: Some(pb::upload_chunk::Body::Header(h)),
            }) => h,
            _ => {
                return Err(status::invalid(
                    "the first upload message must be the header",
                ))
            }
        };
        if header.size > max_bytes {
            return Err(status::too_large(format!(
                "upload of {} bytes exceeds this server's limit of {max_bytes} bytes",
                header.size
            )));
        }
        Ok(UploadStream {
            chunks,
            header,
            received: 0,
            stall,
        })
    }

    /// The next chunk of data; None at the end, once all the announced bytes came.
    pub async fn next(&mut self) -> Result<Option<Vec<u8>>, Status> {
        let size = self.header.size;
        match next_message(&mut self.chunks, self.stall, self.received).await? {
            Some(pb::UploadChunk {
                body: Some(pb::upload_chunk::Body::Data(d)),
            }) => {
                self.received += d.len() as u64;
                if self.received > size {
                    return Err(status::invalid(format!(
                        "upload is longer than the {size} bytes its header announced"
                    )));
                }
                Ok(Some(d))
            }
            Some(_) => Err(status::invalid("only data may follow the upload header")),
            None if self.received != size => Err(status::invalid(format!(
                "upload ended after {} of {size} bytes",
                self.received
            ))),
            None => Ok(None),
        }
    }
}

/// The stream's next message, or DEADLINE_EXCEEDED when none comes within `stall` (the call
/// and the bytes it holds are let go).
async fn next_message(
    chunks: &mut Streaming<pb::UploadChunk>,
    stall: Duration,
    received: u64,
) -> Result<Option<pb::UploadChunk>, Status> {
    match tokio::time::timeout(stall, chunks.message()).await {
        Ok(message) => message,
        Err(_) => Err(Status::deadline_exceeded(format!(
            "upload: nothing came for {} s after {received} bytes; the upload is abandoned",
            stall.as_secs_f64()
        ))),
    }
}
