//! The messages between the pool and a worker, and their framing: each frame is a u32
//! little-endian length followed by that many bytes of one protobuf message. The pool sends
//! [`Request`]s; the worker answers each with any number of progress [`Response`]s and then one
//! final one (a result or an error) carrying the same id.

use std::io::{self, Read, Write};

/// Largest frame accepted: a corrupt length must not make us allocate gigabytes.
pub const MAX_FRAME: usize = 2 << 30;

/// Writes one frame.
pub fn write_frame(out: &mut impl Write, message: &impl prost::Message) -> io::Result<()> {
    let bytes = message.encode_to_vec();
    out.write_all(&(bytes.len() as u32).to_le_bytes())?;
    out.write_all(&bytes)?;
    out.flush()
}

/// Reads one frame; `Ok(None)` at a clean end of stream.
pub fn read_frame<M: prost::Message + Default>(input: &mut impl Read) -> io::Result<Option<M>> {
    let mut len = [0u8; 4];
    match input.read_exact(&mut len) {
        Ok(()) => {}
        Err(e) if e.kind() == io::ErrorKind::UnexpectedEof => return Ok(None),
        Err(e) => return Err(e),
    }
    let len = u32::from_le_bytes(len) as usize;
    if len > MAX_FRAME {
        return Err(io::Error::new(
            io::ErrorKind::InvalidData,
            format!("frame of {len} bytes"),
        ));
    }
    // Read as the bytes come, not reserved as claimed: a corrupt length over a short stream
    // costs what the stream holds.
    let mut bytes = Vec::with_capacity(len.min(1 << 20));
    input.take(len as u64).read_to_end(&mut bytes)?;
    if bytes.len() < len {
        return Err(io::Error::new(
            io::ErrorKind::UnexpectedEof,
            format!("frame of {len} bytes cut after {}", bytes.len()),
        ));
    }
    M::decode(bytes.as_slice())
        .map(Some)
        .map_err(|e| io::Error::new(io::ErrorKind::InvalidData, e))
}

/// A request to a worker.
#[derive(Clone, PartialEq, prost::Message)]
pub struct Request {
    /// Echoed in every response to it.
    #[prost(uint64, tag = "1")]
    pub id: u64,
    /// Time budget in milliseconds, 0 for none: the worker stops its own work at it.
    #[prost(uint64, tag = "2")]
    pub budget_ms: u64,
    /// What to do.
    #[prost(oneof = "request::Body", tags = "3, 4")]
    pub body: Option<request::Body>,
}

/// Request bodies.
pub mod request {
    /// What a worker is asked to do.
    #[derive(Clone, PartialEq, prost::Oneof)]
    pub enum Body {
        /// Read STEP bytes.
        #[prost(message, tag = "3")]
        ReadStep(super::ReadStep),
        /// Tessellate one B-rep.
        #[prost(message, tag = "4")]
        Tessellate(super::Tessellate),
    }
}

/// Read STEP bytes (already decompressed).
#[derive(Clone, PartialEq, prost::Message)]
pub struct ReadStep {
    /// The file's bytes.
    #[prost(bytes = "vec", tag = "1")]
    pub data: Vec<u8>,
    /// Its name, for messages.
    #[prost(string, tag = "2")]
    pub file_name: String,
    /// The files a multi-file assembly refers to.
    #[prost(message, repeated, tag = "3")]
    pub references: Vec<Reference>,
}

/// A file a multi-file assembly refers to, under the name it gives it.
#[derive(Clone, PartialEq, prost::Message)]
pub struct Reference {
    #[prost(string, tag = "1")]
    #[allow(missing_docs)]
    pub name: String,
    #[prost(bytes = "vec", tag = "2")]
    #[allow(missing_docs)]
    pub data: Vec<u8>,
}

/// Tessellate one B-rep.
#[derive(Clone, PartialEq, prost::Message)]
pub struct Tessellate {
    /// The kernel's B-rep bytes.
    #[prost(bytes = "vec", tag = "1")]
    pub brep: Vec<u8>,
    /// Chord deflection, model units.
    #[prost(double, tag = "2")]
    pub deflection: f64,
    /// Angular deflection, radians.
    #[prost(double, tag = "3")]
    pub angle: f64,
    /// Smallest element edge, model units.
    #[prost(double, tag = "4")]
    pub min_size: f64,
    /// Mesh faces on several threads.
    #[prost(bool, tag = "5")]
    pub parallel: bool,
    /// Measure every face against its surface.
    #[prost(bool, tag = "6")]
    pub measure: bool,
    /// Largest triangle edge, model units; 0 for none.
    #[prost(double, tag = "7")]
    pub max_edge: f64,
    /// Planar faces from their boundary nodes alone.
    #[prost(bool, tag = "8")]
    pub planar_minimal: bool,
    /// Faces over the chord tolerance made finer alone.
    #[prost(bool, tag = "9")]
    pub refine_faces: bool,
}

/// A worker's answer.
#[derive(Clone, PartialEq, prost::Message)]
pub struct Response {
    /// The request's id.
    #[prost(uint64, tag = "1")]
    pub id: u64,
    /// Progress, result or error.
    #[prost(oneof = "response::Body", tags = "2, 3, 4, 5")]
    pub body: Option<response::Body>,
}

/// Response bodies.
pub mod response {
    /// What a worker says.
    #[derive(Clone, PartialEq, prost::Oneof)]
    pub enum Body {
        /// Not final: how far the work is.
        #[prost(message, tag = "2")]
        Progress(super::ProgressReport),
        /// Final: the document read.
        #[prost(message, tag = "3")]
        Document(super::Document),
        /// Final: the triangulation.
        #[prost(message, tag = "4")]
        PartMesh(super::PartMesh),
        /// Final: the kernel's error.
        #[prost(message, tag = "5")]
        Error(super::ErrorReport),
    }
}

/// A progress report.
#[derive(Clone, PartialEq, prost::Message)]
pub struct ProgressReport {
    /// The phase.
    #[prost(string, tag = "1")]
    pub phase: String,
    /// Fraction done.
    #[prost(double, tag = "2")]
    pub fraction: f64,
}

/// A kernel error.
#[derive(Clone, PartialEq, prost::Message)]
pub struct ErrorReport {
    /// 0 failed, 1 cancelled, 2 timed out.
    #[prost(uint32, tag = "1")]
    pub kind: u32,
    /// The kernel's message.
    #[prost(string, tag = "2")]
    pub message: String,
}

/// [`cadmesh_engine::kernel::ImportedDocument`] on the wire.
#[derive(Clone, PartialEq, prost::Message)]
pub struct Document {
    #[prost(message, repeated, tag = "1")]
    #[allow(missing_docs)]
    pub nodes: Vec<Node>,
    #[prost(message, repeated, tag = "2")]
    #[allow(missing_docs)]
    pub prototypes: Vec<Prototype>,
    /// RGBA, four per colour.
    #[prost(float, repeated, tag = "3")]
    pub colors: Vec<f32>,
    #[prost(double, tag = "4")]
    #[allow(missing_docs)]
    pub unit_to_meter: f64,
    #[prost(string, tag = "5")]
    #[allow(missing_docs)]
    pub file_unit: String,
    #[prost(string, repeated, tag = "6")]
    #[allow(missing_docs)]
    pub warnings: Vec<String>,
    #[prost(string, repeated, tag = "7")]
    #[allow(missing_docs)]
    pub phase_names: Vec<String>,
    #[prost(double, repeated, tag = "8")]
    #[allow(missing_docs)]
    pub phase_seconds: Vec<f64>,
    #[prost(string, repeated, tag = "9")]
    #[allow(missing_docs)]
    pub missing_references: Vec<String>,
}

/// One node; optional indices are stored plus one (0 = none).
#[derive(Clone, PartialEq, prost::Message)]
#[allow(missing_docs)]
pub struct Node {
    #[prost(uint32, tag = "1")]
    pub parent: u32,
    #[prost(uint32, repeated, tag = "2")]
    pub name: Vec<u32>,
    #[prost(uint32, repeated, tag = "3")]
    pub instance_name: Vec<u32>,
    #[prost(double, repeated, tag = "4")]
    pub transform: Vec<f64>,
    #[prost(uint32, tag = "5")]
    pub prototype: u32,
    #[prost(uint32, tag = "6")]
    pub color: u32,
    #[prost(string, tag = "7")]
    pub entry: String,
    #[prost(message, repeated, tag = "8")]
    pub metadata: Vec<MetadataEntry>,
}

/// One prototype; optional indices are stored plus one (0 = none).
#[derive(Clone, PartialEq, prost::Message)]
#[allow(missing_docs)]
pub struct Prototype {
    #[prost(uint32, repeated, tag = "1")]
    pub name: Vec<u32>,
    #[prost(string, tag = "2")]
    pub entry: String,
    #[prost(bytes = "vec", tag = "3")]
    pub brep: Vec<u8>,
    #[prost(uint32, tag = "4")]
    pub color: u32,
    #[prost(uint32, repeated, tag = "5")]
    pub face_colors: Vec<u32>,
    #[prost(uint32, repeated, tag = "6")]
    pub surface_types: Vec<u32>,
    #[prost(uint32, tag = "7")]
    pub solids: u32,
    #[prost(uint32, tag = "8")]
    pub shells: u32,
    #[prost(uint32, tag = "9")]
    pub edges: u32,
    /// area, curved area, volume, three moments, six bounds.
    #[prost(double, repeated, tag = "10")]
    pub measures: Vec<f64>,
    #[prost(message, repeated, tag = "11")]
    pub metadata: Vec<MetadataEntry>,
}

/// One (key, value) of a part's metadata, code units as in names.
#[derive(Clone, PartialEq, prost::Message)]
#[allow(missing_docs)]
pub struct MetadataEntry {
    #[prost(uint32, repeated, tag = "1")]
    pub key: Vec<u32>,
    #[prost(uint32, repeated, tag = "2")]
    pub value: Vec<u32>,
}

/// [`cadmesh_engine::kernel::RawPartMesh`] on the wire.
#[derive(Clone, PartialEq, prost::Message)]
#[allow(missing_docs)]
pub struct PartMesh {
    #[prost(message, repeated, tag = "1")]
    pub faces: Vec<Face>,
    #[prost(message, repeated, tag = "2")]
    pub edges: Vec<EdgeNodes>,
    #[prost(uint32, tag = "3")]
    pub failed_faces: u32,
    /// Per face when measured, -1 for a face without triangles.
    #[prost(double, repeated, tag = "4")]
    pub chord_errors: Vec<f64>,
    #[prost(double, repeated, tag = "5")]
    pub normal_deviations: Vec<f64>,
    #[prost(uint32, tag = "6")]
    pub filled_faces: u32,
    #[prost(uint32, tag = "7")]
    pub collapsed_faces: u32,
    #[prost(uint32, tag = "8")]
    pub unfolded_faces: u32,
}

/// One face's triangulation, arrays flattened.
#[derive(Clone, PartialEq, prost::Message)]
#[allow(missing_docs)]
pub struct Face {
    #[prost(uint32, tag = "1")]
    pub surface_type: u32,
    #[prost(bool, tag = "2")]
    pub reversed: bool,
    #[prost(double, repeated, tag = "3")]
    pub positions: Vec<f64>,
    #[prost(float, repeated, tag = "4")]
    pub normals: Vec<f32>,
    #[prost(double, repeated, tag = "5")]
    pub uvs: Vec<f64>,
    #[prost(uint32, repeated, tag = "6")]
    pub triangles: Vec<u32>,
}

/// One edge's nodes in one face.
#[derive(Clone, PartialEq, prost::Message)]
#[allow(missing_docs)]
pub struct EdgeNodes {
    #[prost(uint32, tag = "1")]
    pub face: u32,
    #[prost(uint32, tag = "2")]
    pub edge: u32,
    #[prost(bool, tag = "3")]
    pub degenerated: bool,
    #[prost(uint32, repeated, tag = "4")]
    pub nodes: Vec<u32>,
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        /// Whatever a dying or hostile worker writes, the pool reads frames or an error, never
        /// a panic, and never reserves more than the stream holds.
        #[test]
        fn any_bytes_read_as_frames_or_an_error(bytes in proptest::collection::vec(any::<u8>(), 0..512)) {
            let mut input = bytes.as_slice();
            for _ in 0..bytes.len() + 1 {
                match read_frame::<Response>(&mut input) {
                    Ok(Some(_)) => continue,
                    Ok(None) | Err(_) => break,
                }
            }
        }

        /// A frame claiming up to 4 GiB over a few bytes fails as cut, without allocating it.
        #[test]
        fn a_huge_length_over_a_short_stream_is_cut(len in 1024u32.., tail in proptest::collection::vec(any::<u8>(), 0..64)) {
            let mut bytes = len.to_le_bytes().to_vec();
            bytes.extend(&tail);
            let e = read_frame::<Request>(&mut bytes.as_slice()).unwrap_err();
            let expected = if len as usize > MAX_FRAME {
                io::ErrorKind::InvalidData
            } else {
                io::ErrorKind::UnexpectedEof
            };
            prop_assert_eq!(e.kind(), expected);
        }

        /// What the pool writes, the worker reads back unchanged, frame after frame.
        #[test]
        fn requests_round_trip(id in any::<u64>(), budget_ms in any::<u64>(), data in proptest::collection::vec(any::<u8>(), 0..256), name in ".{0,40}") {
            let request = Request {
                id,
                budget_ms,
                body: Some(request::Body::ReadStep(ReadStep { data, file_name: name, references: Vec::new() })),
            };
            let mut wire = Vec::new();
            write_frame(&mut wire, &request).unwrap();
            write_frame(&mut wire, &request).unwrap();
            let mut input = wire.as_slice();
            prop_assert_eq!(read_frame::<Request>(&mut input).unwrap(), Some(request.clone()));
            prop_assert_eq!(read_frame::<Request>(&mut input).unwrap(), Some(request));
            prop_assert_eq!(read_frame::<Request>(&mut input).unwrap(), None);
        }
    }
}
