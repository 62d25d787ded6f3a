//! The cadmesh gRPC API, package `cadmesh.v1` (see `cadmesh/v1/cadmesh.proto`, where every
//! message and call is documented): generated messages, the tonic client and server, and the
//! encoded descriptor set for server reflection.
//!
//! **Boundary**: generated code, plus (feature `engine`) the one translation between these
//! messages and the engine's types, shared by the daemon and the CLI so both sides of the wire
//! agree by construction.
#![allow(missing_docs)]

#[cfg(feature = "engine")]
pub mod convert;

/// `cadmesh.v1`.
pub mod v1 {
    tonic::include_proto!("cadmesh.v1");
}

/// The encoded `FileDescriptorSet` of `cadmesh.v1`, for tonic-reflection.
pub const FILE_DESCRIPTOR_SET: &[u8] = tonic::include_file_descriptor_set!("cadmesh_descriptor");
