//! Reading a STEP Part 21 file's structure in Rust, before and apart from OCCT: an index of its
//! entity records ([`index`]), its parts, each with the records that read it alone
//! ([`products`]), and its assembly tree ([`assembly`]), so that the parts of a large file can
//! be translated one by one, in parallel, and put together again.

pub mod assembly;
pub mod index;
pub mod metadata;
pub mod products;
pub mod values;

pub use assembly::{tree, TreeError, TreeNode};
pub use index::{Index, ScanError};
pub use products::{document, parts, Part, Unsplittable};
