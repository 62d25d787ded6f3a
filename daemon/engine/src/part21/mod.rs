//! Reading a STEP Part 21 file's structure in Rust, before and apart from OCCT: an index of its
//! entity records ([`index`]) and its parts, each with the records that read it alone
//! ([`products`]), so that the parts of a large file can be translated one by one, in parallel.

pub mod index;
pub mod products;

pub use index::{Index, ScanError};
pub use products::{document, parts, Part, Unsplittable};
