//! Keeping the cache within a size limit.
//!
//! What is cheapest to lose goes first: B-reps and meshes no scene refers to any more (left by
//! deleted scenes), then meshes, least recently used first (they are re-made from the B-rep in
//! milliseconds to seconds), and only then whole scenes, least recently used first, never the
//! one being written. Sizes are the stored keys and values; sled gives the disk space back as it
//! compacts its segments, so the directory follows with some lag.

use super::{Store, StoreError};
use std::collections::HashSet;

/// Eviction stops at this fraction of the limit, so that a cache at its limit is not trimmed on
/// every write.
const LOW_WATER: f64 = 0.9;

/// Which kind of record a last-use entry is for.
#[derive(Debug, Clone, Copy)]
pub(super) enum Kind {
    Scene = b's' as isize,
    Mesh = b'm' as isize,
}

pub(super) fn used_key(kind: Kind, key: &[u8]) -> Vec<u8> {
    let mut k = Vec::with_capacity(key.len() + 1);
    k.push(kind as u8);
    k.extend_from_slice(key);
    k
}

/// What one trimming pass removed.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct Trimmed {
    /// Records left by deleted scenes.
    pub orphans: usize,
    /// Meshes evicted.
    pub meshes: usize,
    /// Scenes evicted.
    pub scenes: usize,
    /// Bytes freed.
    pub bytes: u64,
}

impl Store {
    /// Trims the cache to below its limit if it is above; `keep` is never evicted.
    pub(super) fn enforce_limit(&self, keep: Option<&[u8]>) -> Result<Trimmed, StoreError> {
        let Some(limit) = self.limit.max_bytes else {
            return Ok(Trimmed::default());
        };
        if self.size() <= limit {
            return Ok(Trimmed::default());
        }
        // One trimmer at a time; writers that arrive meanwhile just go on.
        let Ok(_guard) = self.limit.trimming.try_lock() else {
            return Ok(Trimmed::default());
        };
        let target = (limit as f64 * LOW_WATER) as u64;
        let mut trimmed = Trimmed::default();

        trimmed.orphans += self.remove_orphans(&mut trimmed.bytes)?;
        if self.size() > target {
            let mut meshes = self.by_last_use(&self.meshes, Kind::Mesh)?;
            while self.size() > target {
                let Some((_, key)) = meshes.pop() else { break };
                trimmed.bytes += self.remove(&self.meshes, Some(Kind::Mesh), &key)?;
                trimmed.meshes += 1;
            }
        }
        if self.size() > target {
            let mut scenes = self.by_last_use(&self.scenes, Kind::Scene)?;
            scenes.retain(|(_, id)| Some(id.as_slice()) != keep);
            while self.size() > target {
                let Some((_, id)) = scenes.pop() else { break };
                trimmed.bytes += self.remove(&self.scenes, Some(Kind::Scene), &id)?;
                trimmed.scenes += 1;
                trimmed.orphans += self.remove_orphans(&mut trimmed.bytes)?;
            }
        }
        tracing::info!(
            orphans = trimmed.orphans,
            meshes = trimmed.meshes,
            scenes = trimmed.scenes,
            freed = trimmed.bytes,
            size = self.size(),
            limit,
            "cache trimmed to its size limit"
        );
        Ok(trimmed)
    }

    /// Removes B-reps no scene (and no import under way) refers to, and their meshes.
    pub(super) fn remove_orphans(&self, freed: &mut u64) -> Result<usize, StoreError> {
        let mut live = HashSet::new();
        for item in self.scenes.iter() {
            let (_, bytes) = item?;
            let scene = super::records::decode_scene(&bytes)?;
            live.extend(scene.prototypes.iter().map(|p| p.brep.0));
        }
        live.extend(self.importing_breps()?);
        let mut removed = 0;
        // Profiles of scenes no longer stored (keys are scene id ‖ 0 ‖ name).
        let mut scene_ids = HashSet::new();
        for item in self.scenes.iter() {
            let (id, _) = item?;
            scene_ids.insert(id.to_vec());
        }
        for item in self.profiles.iter() {
            let (key, _) = item?;
            let scene = key.split(|&b| b == 0).next().unwrap_or(&[]);
            if !scene_ids.contains(scene) {
                self.profiles.remove(&key)?;
            }
        }
        for item in self.breps.iter() {
            let (key, _) = item?;
            if !live.contains(key.as_ref()) {
                *freed += self.remove(&self.breps, None, &key)?;
                removed += 1;
            }
        }
        for item in self.uv_plans.iter() {
            let (key, _) = item?;
            // Plan keys are B-rep key ‖ UV settings.
            let brep = key.get(..32).and_then(|k| <[u8; 32]>::try_from(k).ok());
            if brep.is_none_or(|b| !live.contains(&b)) {
                self.uv_plans.remove(&key)?;
            }
        }
        for item in self.meshes.iter() {
            let (key, _) = item?;
            // Mesh keys are revision ‖ B-rep key ‖ parameters.
            let brep = key.get(1..33).and_then(|k| <[u8; 32]>::try_from(k).ok());
            if brep.is_none_or(|b| !live.contains(&b)) {
                *freed += self.remove(&self.meshes, Some(Kind::Mesh), &key)?;
                removed += 1;
            }
        }
        Ok(removed)
    }

    /// The tree's keys, most recently used first (so `pop` gives the least recently used).
    /// Records never touched since the last-use table existed count as oldest.
    fn by_last_use(
        &self,
        tree: &sled::Tree,
        kind: Kind,
    ) -> Result<Vec<(u64, Vec<u8>)>, StoreError> {
        let mut keys = Vec::new();
        for item in tree.iter().keys() {
            let key = item?.to_vec();
            let used = self
                .used
                .get(used_key(kind, &key))?
                .and_then(|v| <[u8; 8]>::try_from(v.as_ref()).ok())
                .map_or(0, u64::from_be_bytes);
            keys.push((used, key));
        }
        keys.sort_unstable_by(|a, b| b.cmp(a));
        Ok(keys)
    }

    /// Removes one record and its last-use entry (B-reps have none); returns the bytes freed.
    fn remove(&self, tree: &sled::Tree, kind: Option<Kind>, key: &[u8]) -> Result<u64, StoreError> {
        let freed = match tree.remove(key)? {
            Some(v) => (key.len() + v.len()) as u64,
            None => 0,
        };
        if let Some(kind) = kind {
            self.used.remove(used_key(kind, key))?;
        }
        if matches!(kind, Some(Kind::Mesh)) {
            self.mesh_counts.remove(key)?;
        }
        self.shrink(freed);
        Ok(freed)
    }
}
