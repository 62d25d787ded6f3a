//! Importing records: the parts of a file read so far, while it is read part by part, so that
//! clients see them (and mesh them) before the whole file is in. They live in a tree of their
//! own, never in `scenes`: a scene there is whole, and every reader of it (exports, edits,
//! eviction) may rely on that. The scene's own record replaces the importing one when the
//! import ends ([`Store::put_scene`]); a failed import removes it; a daemon that stopped in
//! the middle of an import finds it at the next start and forgets it.

use super::codec::{Dec, Enc};
use super::records;
use super::{lock, SceneListing, Store, StoreError};
use crate::scene::{BrepKey, Scene, SceneId};

const IMPORTING_MAGIC: &[u8; 4] = b"CMIP";
const IMPORTING_V1: u16 = 1;

/// How far an import that reads a file part by part has come.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ImportState {
    /// Parts read so far (those the record's scene holds, and those that failed).
    pub parts_read: usize,
    /// Parts in the file.
    pub parts_total: usize,
}

fn encode(scene: &Scene, state: ImportState) -> Vec<u8> {
    let mut e = Enc::record(IMPORTING_MAGIC, IMPORTING_V1);
    e.len(state.parts_read);
    e.len(state.parts_total);
    e.bytes(&records::encode_scene(scene));
    e.buf
}

fn decode(buf: &[u8]) -> Result<(Scene, ImportState), super::codec::Corrupt> {
    let (mut d, version) = Dec::record(buf, IMPORTING_MAGIC, "importing")?;
    if version != IMPORTING_V1 {
        return Err(d.corrupt(format!("unknown version {version}")));
    }
    let state = ImportState {
        parts_read: d.len(0)?,
        parts_total: d.len(0)?,
    };
    let scene = records::decode_scene(d.bytes()?)?;
    d.finish()?;
    Ok((scene, state))
}

impl Store {
    /// Stores the parts of `scene` read so far, with the B-reps read since the last call
    /// (B-reps first, under the lock that orphan removal takes, so that none is removed before
    /// the record that refers to it). Does nothing once the scene itself is stored.
    pub fn put_importing(
        &self,
        scene: &Scene,
        state: ImportState,
        breps: &[(BrepKey, Vec<u8>)],
    ) -> Result<(), StoreError> {
        let _writing = lock(&self.limit.trimming);
        let key = scene.id.0.as_bytes();
        if self.scenes.contains_key(key)? {
            return Ok(());
        }
        let record = encode(scene, state);
        self.room(record.len() + breps.iter().map(|(_, b)| b.len()).sum::<usize>())?;
        self.put_breps(breps)?;
        self.importing.insert(key, record)?;
        Ok(())
    }

    /// The parts of the scene `id` read so far, while it is being imported part by part.
    pub fn importing_scene(
        &self,
        id: &SceneId,
    ) -> Result<Option<(Scene, ImportState)>, StoreError> {
        match self.importing.get(id.0.as_bytes())? {
            Some(bytes) => Ok(Some(decode(&bytes)?)),
            None => Ok(None),
        }
    }

    /// Removes the importing record of `id` (its import failed or was stopped), and the
    /// B-reps that only it referred to.
    pub fn forget_import(&self, id: &SceneId) -> Result<(), StoreError> {
        let writing = lock(&self.limit.trimming);
        if self.importing.remove(id.0.as_bytes())?.is_some() {
            self.remove_orphans(&mut 0)?;
        }
        drop(writing);
        Ok(())
    }

    /// Forgets the imports a previous process left unfinished (it stopped while reading): at
    /// open, before any import of this process (sled's lock lets one process open the cache,
    /// and each opens it once).
    pub(super) fn forget_interrupted_imports(&self) -> Result<(), StoreError> {
        if self.importing.is_empty() {
            return Ok(());
        }
        let _writing = lock(&self.limit.trimming);
        let left = self.importing.len();
        self.importing.clear()?;
        self.remove_orphans(&mut 0)?;
        tracing::info!(left, "forgot imports the last process left unfinished");
        Ok(())
    }

    /// The scenes being imported, as listings.
    pub(super) fn importing_listings(&self) -> Result<Vec<SceneListing>, StoreError> {
        let mut out = Vec::new();
        for item in self.importing.iter() {
            let (_, bytes) = item?;
            let (s, state) = decode(&bytes)?;
            out.push(SceneListing {
                id: s.id,
                source_name: s.source_name,
                importing: Some(state),
                parts: s.prototypes.len(),
                nodes: s.nodes.len(),
                source_bytes: s.source_bytes,
                imported_at: s.imported_at,
            });
        }
        Ok(out)
    }

    /// The B-reps importing records refer to (live for orphan removal).
    pub(super) fn importing_breps(&self) -> Result<Vec<[u8; 32]>, StoreError> {
        let mut out = Vec::new();
        for item in self.importing.iter() {
            let (_, bytes) = item?;
            let (s, _) = decode(&bytes)?;
            out.extend(s.prototypes.iter().map(|p| p.brep.0));
        }
        Ok(out)
    }
}
