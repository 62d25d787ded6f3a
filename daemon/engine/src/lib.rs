//! The engine of cadmesh: everything between a STEP file's bytes and a game-engine mesh file,
//! except the geometry kernel itself.
//!
//! A conversion flows through these modules:
//! - [`source`] reads the file (gzip or plain), checks it is STEP and hashes its content;
//! - a [`kernel::Kernel`] (the OCCT bridge, in-process or behind a worker pool) turns the bytes
//!   into an [`kernel::ImportedDocument`], and one prototype's B-rep into a
//!   [`kernel::RawPartMesh`];
//! - [`import`] builds the [`scene::Scene`] (ids, decoded [`names`], materials) from the document;
//! - [`cadmesh_geometry`] welds a raw per-face triangulation into one mesh per part and makes
//!   its UVs ([`uv`] holds what each part asks of it);
//! - [`store::Store`] keeps scenes, B-reps and meshes in sled so nothing is read twice;
//! - [`export`] writes FBX 7.4 binary and glTF 2.0 binary from a scene and its meshes;
//! - [`select`] picks parts (by id, type, material) and [`stats`] counts them;
//! - [`Engine`] ties them together for the CLI and the daemon.
//!
//! **Boundary**: this crate knows nothing of C++, cxx, protobuf or tonic. It never calls OCCT;
//! it calls a [`kernel::Kernel`]. The geometry lives in `cadmesh-geometry` (no I/O at all); the
//! writers in [`export`] take slices and write to any `impl Write`.
#![deny(missing_docs)]

pub mod budget;
pub mod engine;
pub mod error;
pub mod export;
pub mod external_refs;
pub mod hidden;
pub mod import;
pub mod kernel;
pub mod lod;
pub mod names;
pub mod part21;
pub mod profile;
pub mod progress;
pub mod scene;
pub mod schedule;
pub mod select;
pub mod source;
pub mod split;
pub mod stats;
pub mod store;
pub mod structure_scan;
pub mod tessellation;
pub mod uv;

pub use engine::{Engine, TessellationReport};
pub use error::{Error, Result};
