//! A small LRU of decoded B-reps, so that re-tessellating a part that was just meshed skips
//! BinTools decoding (the workers keep one each; the embedded CLI, which meshes each part once,
//! does not).

use crate::bridge::ffi::{self, XShape};
use cxx::UniquePtr;
use std::collections::VecDeque;
use std::sync::Mutex;

/// Decoded shapes keyed by the hash of their encoding, bounded by the total encoded size (the
/// decoded size is proportional to it). A shape is *taken* out for a request and put back
/// after, so concurrent requests never share one: meshing writes into the shape.
pub(crate) struct ShapeCache {
    max_bytes: usize,
    // Most recently used last; a handful of entries, so a linear scan is the fast path.
    entries: Mutex<VecDeque<Entry>>,
}

struct Entry {
    key: blake3::Hash,
    bytes: usize,
    shape: UniquePtr<XShape>,
}

impl ShapeCache {
    pub(crate) fn new(max_bytes: usize) -> ShapeCache {
        ShapeCache {
            max_bytes,
            entries: Mutex::new(VecDeque::new()),
        }
    }

    /// The decoded shape of `brep`: taken from the cache, or decoded now.
    pub(crate) fn take_or_decode(&self, brep: &[u8]) -> Result<Cached, cxx::Exception> {
        let key = blake3::hash(brep);
        let hit = {
            let mut entries = self.lock();
            entries
                .iter()
                .position(|e| e.key == key)
                .and_then(|i| entries.remove(i))
        };
        let shape = match hit {
            Some(entry) => entry.shape,
            None => ffi::decode_brep(brep)?,
        };
        Ok(Cached {
            key,
            bytes: brep.len(),
            shape,
        })
    }

    /// Puts a shape back as the most recently used, evicting the least recently used ones
    /// beyond the size bound. A shape larger than the whole bound is dropped.
    pub(crate) fn put_back(&self, cached: Cached) {
        if cached.bytes > self.max_bytes {
            return;
        }
        let mut entries = self.lock();
        entries.push_back(Entry {
            key: cached.key,
            bytes: cached.bytes,
            shape: cached.shape,
        });
        let mut total: usize = entries.iter().map(|e| e.bytes).sum();
        while total > self.max_bytes {
            match entries.pop_front() {
                Some(old) => total -= old.bytes,
                None => break,
            }
        }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, VecDeque<Entry>> {
        self.entries.lock().unwrap_or_else(|p| p.into_inner())
    }

    #[cfg(test)]
    fn len(&self) -> usize {
        self.lock().len()
    }
}

/// A decoded shape out of the cache for the length of one request.
pub(crate) struct Cached {
    key: blake3::Hash,
    bytes: usize,
    pub(crate) shape: UniquePtr<XShape>,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::OcctKernel;
    use cadmesh_engine::kernel::Kernel;
    use cadmesh_engine::progress::Progress;

    fn brep(fixture: &str) -> Vec<u8> {
        let path = format!("{}/../../fixtures/{fixture}", env!("CARGO_MANIFEST_DIR"));
        let data = std::fs::read(&path).unwrap();
        let doc = OcctKernel::default()
            .read_step(&data, fixture, &[], &Progress::silent())
            .unwrap();
        doc.prototypes[0].brep.clone()
    }

    #[test]
    fn shapes_come_back_and_the_oldest_go_first() {
        let a = brep("plate_with_holes.step");
        let b = brep("filleted_block.step");
        let cache = ShapeCache::new(a.len() + b.len());
        let shape = cache.take_or_decode(&a).unwrap();
        cache.put_back(shape);
        let shape = cache.take_or_decode(&b).unwrap();
        cache.put_back(shape);
        assert_eq!(cache.len(), 2);
        // Taken out while in use: a second request for `a` decodes its own copy.
        let first = cache.take_or_decode(&a).unwrap();
        assert_eq!(cache.len(), 1);
        let second = cache.take_or_decode(&a).unwrap();
        cache.put_back(first);
        cache.put_back(second);
        // Two copies of `a` exceed the bound together with `b`: `b`, the oldest, went.
        let mut keys: Vec<_> = cache.lock().iter().map(|e| e.key).collect();
        keys.dedup();
        assert_eq!(keys, vec![blake3::hash(&a)]);
    }

    #[test]
    fn a_cached_shape_meshes_as_a_fresh_one() {
        use cadmesh_engine::kernel::KernelMeshParams;
        let brep = brep("filleted_block.step");
        let params = |deflection| KernelMeshParams {
            deflection,
            angle: 0.35,
            min_size: 0.0,
            max_edge: 0.0,
            planar_minimal: false,
            parallel: false,
            measure: false,
            refine_faces: false,
        };
        let triangles = |kernel: &OcctKernel, deflection| -> usize {
            let mesh = kernel
                .tessellate(&brep, &params(deflection), &Progress::silent())
                .unwrap();
            mesh.faces.iter().map(|f| f.triangles.len()).sum()
        };
        let fresh = OcctKernel::default();
        let (fine, coarse) = (triangles(&fresh, 0.01), triangles(&fresh, 0.5));
        assert!(fine > coarse, "{fine} vs {coarse}");
        // Finer first: a kept triangulation would make the coarse request come out fine.
        let cached = OcctKernel::with_shape_cache(1 << 20);
        assert_eq!(triangles(&cached, 0.01), fine);
        assert_eq!(triangles(&cached, 0.5), coarse);
        assert_eq!(triangles(&cached, 0.01), fine);
    }
}
