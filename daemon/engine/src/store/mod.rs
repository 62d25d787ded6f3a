//! The cache: scenes, exact B-reps and meshes in one sled database inside the data directory.
//!
//! Trees and keys:
//! - `scenes`: scene id → scene record ([`records`]);
//! - `breps`: B-rep key (content hash) → the kernel's B-rep bytes;
//! - `meshes`: mesh revision ‖ B-rep key ‖ tessellation params → mesh record.
//!
//! **Invariant**: a scene is written only after all its B-reps, so a scene in the store can
//! always be tessellated. Records are explicit versioned encodings, never engine structs.
//! Every handle of one process shares one `sled::Db` (sled allows one process per directory).

pub mod codec;
pub mod records;

use crate::mesh::Mesh;
use crate::scene::{BrepKey, Scene, SceneId};
use crate::tessellation::TessellationParams;
use std::path::{Path, PathBuf};

/// Bumped whenever welding or meshing changes what a mesh holds for the same parameters.
const MESH_REVISION: u8 = 1;

/// A store failure.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    /// The database cannot be opened (held by another process, unreadable, …).
    #[error("cannot open the cache in {dir}: {source}{hint}")]
    Open {
        /// The data directory.
        dir: PathBuf,
        /// What sled said.
        source: sled::Error,
        /// A hint about the likely cause.
        hint: &'static str,
    },
    /// A read or write failed.
    #[error("cache I/O failed: {0}")]
    Io(#[from] sled::Error),
    /// A record does not decode.
    #[error(transparent)]
    Corrupt(#[from] codec::Corrupt),
}

/// The sled-backed cache.
#[derive(Clone)]
pub struct Store {
    db: sled::Db,
    scenes: sled::Tree,
    breps: sled::Tree,
    meshes: sled::Tree,
    dir: PathBuf,
}

/// A scene's listing entry.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneListing {
    /// Its id.
    pub id: SceneId,
    /// The file it came from.
    pub source_name: String,
    /// Number of distinct parts.
    pub parts: usize,
    /// Number of nodes.
    pub nodes: usize,
}

impl Store {
    /// Opens (creating if needed) the cache in `dir`.
    pub fn open(dir: &Path) -> Result<Store, StoreError> {
        let open_err = |source: sled::Error| {
            // sled reports a held lock as an I/O error whose text names the lock.
            let hint = if source.to_string().contains("acquire lock") {
                " (another cadmesh process, e.g. a running cadmeshd, is using it: wait for it, use --server, or pick another --data-dir)"
            } else {
                ""
            };
            StoreError::Open {
                dir: dir.to_owned(),
                source,
                hint,
            }
        };
        std::fs::create_dir_all(dir).map_err(|e| open_err(sled::Error::Io(e)))?;
        let db = sled::Config::new()
            .path(dir.join("cache.sled"))
            .cache_capacity(256 << 20)
            .open()
            .map_err(open_err)?;
        Ok(Store {
            scenes: db.open_tree("scenes")?,
            breps: db.open_tree("breps")?,
            meshes: db.open_tree("meshes")?,
            db,
            dir: dir.to_owned(),
        })
    }

    /// The data directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The scene with `id`, if stored.
    pub fn scene(&self, id: &SceneId) -> Result<Option<Scene>, StoreError> {
        match self.scenes.get(id.0.as_bytes())? {
            Some(bytes) => Ok(Some(records::decode_scene(&bytes)?)),
            None => Ok(None),
        }
    }

    /// Stores a scene and its B-reps (B-reps first).
    pub fn put_scene(&self, scene: &Scene, breps: &[(BrepKey, Vec<u8>)]) -> Result<(), StoreError> {
        let mut batch = sled::Batch::default();
        for (key, bytes) in breps {
            batch.insert(&key.0[..], bytes.as_slice());
        }
        self.breps.apply_batch(batch)?;
        self.breps.flush()?;
        self.scenes
            .insert(scene.id.0.as_bytes(), records::encode_scene(scene))?;
        Ok(())
    }

    /// Replaces a stored scene's record (e.g. after per-part parameters changed).
    pub fn update_scene(&self, scene: &Scene) -> Result<(), StoreError> {
        self.scenes
            .insert(scene.id.0.as_bytes(), records::encode_scene(scene))?;
        Ok(())
    }

    /// All stored scenes.
    pub fn scenes(&self) -> Result<Vec<SceneListing>, StoreError> {
        let mut out = Vec::new();
        for item in self.scenes.iter() {
            let (_, bytes) = item?;
            let s = records::decode_scene(&bytes)?;
            out.push(SceneListing {
                id: s.id,
                source_name: s.source_name,
                parts: s.prototypes.len(),
                nodes: s.nodes.len(),
            });
        }
        Ok(out)
    }

    /// Removes a scene (its B-reps and meshes stay: other scenes may share them).
    pub fn delete_scene(&self, id: &SceneId) -> Result<bool, StoreError> {
        Ok(self.scenes.remove(id.0.as_bytes())?.is_some())
    }

    /// A B-rep's bytes.
    pub fn brep(&self, key: &BrepKey) -> Result<Option<Vec<u8>>, StoreError> {
        Ok(self.breps.get(key.0)?.map(|v| v.to_vec()))
    }

    fn mesh_key(key: &BrepKey, params: &TessellationParams) -> Vec<u8> {
        let mut k = vec![MESH_REVISION];
        k.extend_from_slice(&key.0);
        k.extend(params.cache_key());
        k
    }

    /// The mesh of B-rep `key` at `params`, if cached.
    pub fn mesh(
        &self,
        key: &BrepKey,
        params: &TessellationParams,
    ) -> Result<Option<Mesh>, StoreError> {
        match self.meshes.get(Store::mesh_key(key, params))? {
            Some(bytes) => Ok(Some(records::decode_mesh(&bytes)?)),
            None => Ok(None),
        }
    }

    /// Caches a mesh.
    pub fn put_mesh(
        &self,
        key: &BrepKey,
        params: &TessellationParams,
        mesh: &Mesh,
    ) -> Result<(), StoreError> {
        self.meshes
            .insert(Store::mesh_key(key, params), records::encode_mesh(mesh))?;
        Ok(())
    }

    /// Writes everything to disk.
    pub fn flush(&self) -> Result<(), StoreError> {
        self.db.flush()?;
        Ok(())
    }
}

/// The default data directory: `$CADMESH_DATA_DIR`, else `$XDG_DATA_HOME/cadmesh`, else
/// `~/.local/share/cadmesh`.
pub fn default_data_dir() -> PathBuf {
    if let Some(dir) = std::env::var_os("CADMESH_DATA_DIR").filter(|d| !d.is_empty()) {
        return PathBuf::from(dir);
    }
    if let Some(dir) = std::env::var_os("XDG_DATA_HOME").filter(|d| !d.is_empty()) {
        return PathBuf::from(dir).join("cadmesh");
    }
    let home = std::env::var_os("HOME")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("."));
    home.join(".local/share/cadmesh")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::{Material, Node, PartId, Prototype, Transform};

    fn scene() -> Scene {
        Scene {
            id: SceneId("abc".into()),
            source_name: "Übung.step".into(),
            unit_to_meter: 0.001,
            file_unit: "MM".into(),
            codepage: "windows-1252".into(),
            nodes: vec![Node {
                name: "Винт".into(),
                instance_name: "NAUO1".into(),
                parent: None,
                transform: Transform::IDENTITY,
                prototype: Some(0),
                material: None,
            }],
            prototypes: vec![Prototype {
                id: PartId("0123456789abcdef".into()),
                name: "Винт".into(),
                brep: BrepKey([9; 32]),
                shape: Default::default(),
                material: Some(0),
                face_materials: vec![None, Some(0)],
                params: Default::default(),
            }],
            materials: vec![Material {
                name: "Color_FF0000".into(),
                srgba: [1.0, 0.0, 0.0, 1.0],
            }],
            warnings: vec!["w".into()],
        }
    }

    #[test]
    fn records_round_trip_and_survive_reopen() {
        let dir = tempfile::tempdir().unwrap();
        let mesh = crate::mesh::tests_support::tetrahedron();
        {
            let store = Store::open(dir.path()).unwrap();
            store
                .put_scene(&scene(), &[(BrepKey([9; 32]), vec![1, 2, 3])])
                .unwrap();
            store
                .put_mesh(&BrepKey([9; 32]), &Default::default(), &mesh)
                .unwrap();
            store.flush().unwrap();
        }
        let store = Store::open(dir.path()).unwrap();
        assert_eq!(store.scene(&SceneId("abc".into())).unwrap(), Some(scene()));
        assert_eq!(store.brep(&BrepKey([9; 32])).unwrap(), Some(vec![1, 2, 3]));
        assert_eq!(
            store.mesh(&BrepKey([9; 32]), &Default::default()).unwrap(),
            Some(mesh)
        );
        assert_eq!(store.scenes().unwrap().len(), 1);
    }

    #[test]
    fn out_of_range_indices_are_refused() {
        let mut s = scene();
        s.nodes[0].prototype = Some(5);
        assert!(records::decode_scene(&records::encode_scene(&s)).is_err());
        let mut s = scene();
        s.prototypes[0].face_materials[1] = Some(9);
        assert!(records::decode_scene(&records::encode_scene(&s)).is_err());
    }

    #[test]
    fn truncated_records_are_errors_not_panics() {
        let bytes = records::encode_scene(&scene());
        for cut in [0, 3, 10, bytes.len() - 1] {
            assert!(records::decode_scene(&bytes[..cut]).is_err());
        }
        let mesh = records::encode_mesh(&crate::mesh::tests_support::tetrahedron());
        assert!(records::decode_mesh(&mesh[..mesh.len() - 2]).is_err());
    }
}
