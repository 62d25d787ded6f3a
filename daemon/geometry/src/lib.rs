//! The geometry of cadmesh: what happens to a part's triangles between the kernel's mesher and
//! the exporters, as plain functions over slices.
//!
//! - [`raw`]: a kernel's per-face triangulation of one part (the input);
//! - [`conform`]: the copies of each edge given the same nodes, so the weld leaves no T-junction;
//! - [`weld`]: per-face triangulations → one crack-free [`mesh::Mesh`] with crease-aware normals;
//! - [`uv`]: texture coordinates from the B-rep's faces — charts, conformal flattening, packing —
//!   and [`uv::metrics`], their quality measured as the literature and xatlas measure it;
//! - [`mesh`]: the part mesh type and its topology checks;
//! - [`combine`]: placed copies of meshes combined into one (merging parts);
//! - [`simplify`]: fewer triangles by edge collapse, within a distance bound (levels of detail
//!   the B-rep cannot make coarser);
//! - [`visibility`]: which occurrences and faces of an assembly rays from outside meet.
//!
//! ```
//! use cadmesh_geometry::mesh::Mesh;
//! let tetrahedron = Mesh::unit_tetrahedron();
//! let check = tetrahedron.check();
//! assert_eq!(check.boundary_edges, 0);
//! assert!((check.signed_volume - 1.0 / 6.0).abs() < 1e-9);
//! ```
//!
//! **Boundary**: no I/O, no store, no RPC, no FFI, no thread pool: every function takes its
//! inputs as values or slices and returns values; callers choose where and how in parallel it
//! runs. The crate graph enforces it (`tests/tests/crate_graph.rs`): this crate depends only on
//! small math crates (`glam`'s vectors, `petgraph`'s union-find, `bvh`'s bounding volume
//! hierarchy over `nalgebra` points, `meshopt`'s edge collapse) and `thiserror`.
//! **Units**: lengths in model units (whatever the kernel produced; the scene knows the metres
//! per unit), right-handed, triangles counter-clockwise seen from outside.
#![deny(missing_docs)]

pub mod combine;
pub mod conform;
pub mod mesh;
pub mod raw;
pub mod simplify;
pub mod uv;
pub mod visibility;
pub mod weld;
