//! The cadmesh gRPC API, package `cadmesh.v1` (see `cadmesh/v1/cadmesh.proto`, where every
//! message and call is documented): generated messages, the tonic client and server, and the
//! encoded descriptor set for server reflection.
//!
//! **Boundary**: generated code only. Conversions to the engine's types live in the server.
#![allow(missing_docs)]

/// `cadmesh.v1`.
pub mod v1 {
    tonic::include_proto!("cadmesh.v1");
}

/// The encoded `FileDescriptorSet` of `cadmesh.v1`, for tonic-reflection.
pub const FILE_DESCRIPTOR_SET: &[u8] = tonic::include_file_descriptor_set!("cadmesh_descriptor");
