//! The cache: scenes, exact B-reps and meshes in one sled database inside the data directory.
//!
//! Trees and keys:
//! - `scenes`: scene id → scene record ([`records`]);
//! - `breps`: B-rep key (content hash) → the kernel's B-rep bytes;
//! - `meshes`: mesh revision ‖ B-rep key ‖ tessellation params ‖ UV settings → mesh record;
//! - `mesh_counts`: the same key → the mesh's triangle and vertex counts (16 bytes), so that
//!   statistics never decode meshes;
//! - `uv_plans`: B-rep key ‖ UV settings → the chart merges its last full unwrap made and how
//!   it packed them (cut rounds, density), so that another tessellation of the part replays
//!   them instead of searching again;
//! - `profiles`: scene id ‖ 0 ‖ name → export profile record, written only while the scene
//!   is stored and removed with it;
//! - `used`: kind ‖ key → last use (ms since the epoch), kept only under a size limit
//!   ([`limit`]);
//! - `importing`: scene id → the parts of a file read so far, while it is read part by part
//!   ([`importing`]): never in `scenes`, so that every scene there is whole.
//!
//! **Invariant**: a scene is written only after all its B-reps, so a scene in the store can
//! always be tessellated; so is an importing record. Records are explicit versioned
//! encodings, never engine structs.
//! Every handle of one process shares one `sled::Db` (sled allows one process per directory).

pub mod codec;
mod importing;
mod limit;
pub mod records;
mod room;

pub use importing::ImportState;
pub use limit::Trimmed;
use limit::{used_key, Kind};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

use crate::profile::ExportProfile;
use crate::scene::{BrepKey, Scene, SceneId};
use crate::stats::MeshCounts;
use crate::tessellation::TessellationParams;
use crate::uv::UvSettings;
use cadmesh_geometry::mesh::Mesh;
use cadmesh_geometry::uv::Plan;
use std::path::{Path, PathBuf};

/// Bumped whenever welding or meshing changes what a mesh holds for the same parameters
/// (3: meshes are measured and refined to their chord tolerance; 4: faces BRepMesh leaves
/// empty are filled).
const MESH_REVISION: u8 = 4;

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
    /// The disk holding the cache is (nearly) full: nothing was written.
    #[error("the cache's disk is full: {} MiB free in {}, {} MiB needed to write safely; nothing was written (free some space, or set --cache-size-limit)", available >> 20, dir.display(), needed.div_ceil(1 << 20))]
    DiskFull {
        /// The cache's directory.
        dir: PathBuf,
        /// Bytes free for the daemon's user.
        available: u64,
        /// Bytes the write needs, with the reserve.
        needed: u64,
    },
}

impl StoreError {
    /// Whether the disk is full (refused before writing, or as the OS said it).
    pub fn is_disk_full(&self) -> bool {
        match self {
            StoreError::DiskFull { .. } => true,
            StoreError::Io(sled::Error::Io(e))
            | StoreError::Open {
                source: sled::Error::Io(e),
                ..
            } => e.kind() == std::io::ErrorKind::StorageFull,
            _ => false,
        }
    }
}

/// The sled-backed cache.
#[derive(Clone)]
pub struct Store {
    db: sled::Db,
    scenes: sled::Tree,
    breps: sled::Tree,
    meshes: sled::Tree,
    mesh_counts: sled::Tree,
    uv_plans: sled::Tree,
    profiles: sled::Tree,
    used: sled::Tree,
    importing: sled::Tree,
    limit: Arc<SizeLimit>,
    dir: PathBuf,
}

struct SizeLimit {
    max_bytes: Option<u64>,
    /// Stored bytes (keys and values of scenes, B-reps and meshes), counted only under a limit.
    size: AtomicU64,
    trimming: Mutex<()>,
}

/// A scene's listing entry.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneListing {
    /// Its id.
    pub id: SceneId,
    /// The file it came from.
    pub source_name: String,
    /// While it is being imported: how far (its parts so far are listed).
    pub importing: Option<ImportState>,
    /// Number of distinct parts.
    pub parts: usize,
    /// Number of nodes.
    pub nodes: usize,
    /// The source file's size, bytes (0 when not known).
    pub source_bytes: u64,
    /// When it was imported, seconds since the Unix epoch (0 when not known).
    pub imported_at: u64,
}

impl Store {
    /// Opens (creating if needed) the cache in `dir`, without a size limit.
    pub fn open(dir: &Path) -> Result<Store, StoreError> {
        Store::open_with_limit(dir, None)
    }

    /// Opens the cache in `dir`; with `max_bytes`, least recently used records are evicted to
    /// keep it below that size (see [`limit`](self::limit) for the order).
    pub fn open_with_limit(dir: &Path, max_bytes: Option<u64>) -> Result<Store, StoreError> {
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
        let store = Store {
            scenes: db.open_tree("scenes")?,
            breps: db.open_tree("breps")?,
            meshes: db.open_tree("meshes")?,
            mesh_counts: db.open_tree("mesh_counts")?,
            uv_plans: db.open_tree("uv_plans")?,
            profiles: db.open_tree("profiles")?,
            used: db.open_tree("used")?,
            importing: db.open_tree("importing")?,
            db,
            limit: Arc::new(SizeLimit {
                max_bytes,
                size: AtomicU64::new(0),
                trimming: Mutex::new(()),
            }),
            dir: dir.to_owned(),
        };
        store.forget_interrupted_imports()?;
        if max_bytes.is_some() {
            let mut size = 0;
            for tree in [&store.scenes, &store.breps, &store.meshes] {
                for item in tree.iter() {
                    let (k, v) = item?;
                    size += (k.len() + v.len()) as u64;
                }
            }
            store.limit.size.store(size, Ordering::Relaxed);
            store.enforce_limit(None)?;
        }
        Ok(store)
    }

    /// Stored bytes (keys and values), counted only when the store has a size limit.
    pub fn size(&self) -> u64 {
        self.limit.size.load(Ordering::Relaxed)
    }

    /// The size limit, if any.
    pub fn size_limit(&self) -> Option<u64> {
        self.limit.max_bytes
    }

    fn grow(&self, bytes: usize) {
        self.limit.size.fetch_add(bytes as u64, Ordering::Relaxed);
    }

    fn shrink(&self, bytes: u64) {
        let _ = self
            .limit
            .size
            .fetch_update(Ordering::Relaxed, Ordering::Relaxed, |s| {
                Some(s.saturating_sub(bytes))
            });
    }

    /// Refuses a write of about `bytes` when the disk would be left too full for sled (see
    /// [`room`]).
    fn room(&self, bytes: usize) -> Result<(), StoreError> {
        room::check(&self.dir, bytes)
    }

    /// Inserts into `tree`, keeping the size count.
    fn insert(&self, tree: &sled::Tree, key: &[u8], value: &[u8]) -> Result<(), StoreError> {
        if let Some(old) = tree.insert(key, value)? {
            self.shrink((key.len() + old.len()) as u64);
        }
        self.grow(key.len() + value.len());
        Ok(())
    }

    /// Records a use of a scene or mesh, for least-recently-used eviction.
    fn touch(&self, kind: Kind, key: &[u8]) -> Result<(), StoreError> {
        if self.limit.max_bytes.is_some() {
            let now = std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| d.as_millis() as u64);
            self.used.insert(used_key(kind, key), &now.to_be_bytes())?;
        }
        Ok(())
    }

    /// The data directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The scene with `id`, if stored.
    pub fn scene(&self, id: &SceneId) -> Result<Option<Scene>, StoreError> {
        match self.scenes.get(id.0.as_bytes())? {
            Some(bytes) => {
                let scene = records::decode_scene(&bytes)?;
                self.touch(Kind::Scene, id.0.as_bytes())?;
                Ok(Some(scene))
            }
            None => Ok(None),
        }
    }

    /// Whether a scene with `id` is stored (its record is not read).
    pub fn has_scene(&self, id: &SceneId) -> Result<bool, StoreError> {
        Ok(self.scenes.contains_key(id.0.as_bytes())?)
    }

    /// Stores a scene and its B-reps (B-reps first). B-reps are content-addressed: those
    /// already stored (shared with another scene) are not written again. The scene's
    /// importing record, if any, goes (the scene is whole now).
    pub fn put_scene(&self, scene: &Scene, breps: &[(BrepKey, Vec<u8>)]) -> Result<(), StoreError> {
        // Trimming must not see the new B-reps before the scene that refers to them.
        let writing = lock(&self.limit.trimming);
        let record = records::encode_scene(scene);
        self.room(record.len() + breps.iter().map(|(_, b)| b.len()).sum::<usize>())?;
        self.put_breps(breps)?;
        self.insert(&self.scenes, scene.id.0.as_bytes(), &record)?;
        self.importing.remove(scene.id.0.as_bytes())?;
        self.touch(Kind::Scene, scene.id.0.as_bytes())?;
        drop(writing);
        self.enforce_limit(Some(scene.id.0.as_bytes()))?;
        Ok(())
    }

    /// Writes the B-reps not stored yet, and flushes them (callers hold the trimming lock).
    fn put_breps(&self, breps: &[(BrepKey, Vec<u8>)]) -> Result<(), StoreError> {
        let mut batch = sled::Batch::default();
        for (key, bytes) in breps {
            if !self.breps.contains_key(key.0)? {
                batch.insert(&key.0[..], bytes.as_slice());
                self.grow(key.0.len() + bytes.len());
            }
        }
        self.breps.apply_batch(batch)?;
        self.breps.flush()?;
        Ok(())
    }

    /// Replaces a stored scene's record (e.g. after per-part parameters changed). Returns
    /// false, writing nothing, when the scene is not stored (deleted or evicted meanwhile: its
    /// B-reps may be gone, so it must not come back). Holds the same lock as [`Store::put_scene`]
    /// and [`Store::delete_scene`].
    pub fn update_scene(&self, scene: &Scene) -> Result<bool, StoreError> {
        let _writing = lock(&self.limit.trimming);
        let key = scene.id.0.as_bytes();
        if !self.scenes.contains_key(key)? {
            return Ok(false);
        }
        let record = records::encode_scene(scene);
        self.room(record.len())?;
        self.insert(&self.scenes, key, &record)?;
        self.touch(Kind::Scene, key)?;
        Ok(true)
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
                importing: None,
                parts: s.prototypes.len(),
                nodes: s.nodes.len(),
                source_bytes: s.source_bytes,
                imported_at: s.imported_at,
            });
        }
        out.extend(self.importing_listings()?);
        Ok(out)
    }

    /// Removes a scene, and the B-reps and meshes that no other scene shares.
    pub fn delete_scene(&self, id: &SceneId) -> Result<bool, StoreError> {
        let _writing = lock(&self.limit.trimming);
        let Some(old) = self.scenes.remove(id.0.as_bytes())? else {
            return Ok(false);
        };
        self.shrink((id.0.len() + old.len()) as u64);
        self.used.remove(used_key(Kind::Scene, id.0.as_bytes()))?;
        self.remove_orphans(&mut 0)?;
        Ok(true)
    }

    /// Saves `profile` for scene `id`, replacing one of the same name. Returns false, writing
    /// nothing, when the scene is not stored (a profile never outlives its scene). Holds the
    /// lock [`Store::delete_scene`] holds.
    pub fn put_profile(&self, id: &SceneId, profile: &ExportProfile) -> Result<bool, StoreError> {
        let _writing = lock(&self.limit.trimming);
        if !self.scenes.contains_key(id.0.as_bytes())? {
            return Ok(false);
        }
        let record = records::encode_profile(profile);
        self.room(record.len())?;
        self.profiles
            .insert(profile_key(id, &profile.name), record)?;
        Ok(true)
    }

    /// Scene `id`'s profiles, by name.
    pub fn profiles(&self, id: &SceneId) -> Result<Vec<ExportProfile>, StoreError> {
        let mut out = Vec::new();
        for item in self.profiles.scan_prefix(profile_key(id, "")) {
            let (_, bytes) = item?;
            out.push(records::decode_profile(&bytes)?);
        }
        Ok(out)
    }

    /// Scene `id`'s profile `name`.
    pub fn profile(&self, id: &SceneId, name: &str) -> Result<Option<ExportProfile>, StoreError> {
        match self.profiles.get(profile_key(id, name))? {
            Some(bytes) => Ok(Some(records::decode_profile(&bytes)?)),
            None => Ok(None),
        }
    }

    /// Removes scene `id`'s profile `name`; false when there was none.
    pub fn delete_profile(&self, id: &SceneId, name: &str) -> Result<bool, StoreError> {
        Ok(self.profiles.remove(profile_key(id, name))?.is_some())
    }

    /// A B-rep's bytes.
    pub fn brep(&self, key: &BrepKey) -> Result<Option<Vec<u8>>, StoreError> {
        Ok(self.breps.get(key.0)?.map(|v| v.to_vec()))
    }

    /// A short name for the mesh B-rep `key` gets at `params` with `uv`: it changes exactly
    /// when that mesh would, so clients may cache meshes under it.
    pub fn mesh_revision(key: &BrepKey, params: &TessellationParams, uv: &UvSettings) -> String {
        let digest = blake3::hash(&Store::mesh_key(key, params, uv));
        digest.to_hex()[..16].to_owned()
    }

    fn mesh_key(key: &BrepKey, params: &TessellationParams, uv: &UvSettings) -> Vec<u8> {
        let mut k = vec![MESH_REVISION];
        k.extend_from_slice(&key.0);
        k.extend(params.cache_key());
        k.extend(uv.cache_key());
        k
    }

    /// The key of a level of detail: meshed at `level`, with the UVs of the mesh at `base`
    /// (so never the key of a mesh unwrapped at `level` itself).
    fn lod_key(
        key: &BrepKey,
        base: &TessellationParams,
        level: &TessellationParams,
        uv: &UvSettings,
    ) -> Vec<u8> {
        let mut k = Store::mesh_key(key, level, uv);
        k.extend_from_slice(b"lod-of");
        k.extend(base.cache_key());
        k
    }

    /// A level of detail of B-rep `key` (see [`crate::lod`]): meshed at `level`, UVs from the
    /// mesh at `base` with `uv`; if cached.
    pub fn lod_mesh(
        &self,
        key: &BrepKey,
        base: &TessellationParams,
        level: &TessellationParams,
        uv: &UvSettings,
    ) -> Result<Option<Mesh>, StoreError> {
        let key = Store::lod_key(key, base, level, uv);
        match self.meshes.get(&key)? {
            Some(bytes) => {
                let mesh = records::decode_mesh(&bytes)?;
                self.touch(Kind::Mesh, &key)?;
                Ok(Some(mesh))
            }
            None => Ok(None),
        }
    }

    /// Stores a level of detail (see [`Store::lod_mesh`]).
    pub fn put_lod_mesh(
        &self,
        key: &BrepKey,
        base: &TessellationParams,
        level: &TessellationParams,
        uv: &UvSettings,
        mesh: &Mesh,
    ) -> Result<(), StoreError> {
        let key = Store::lod_key(key, base, level, uv);
        self.insert(&self.meshes, &key, &records::encode_mesh(mesh))?;
        self.touch(Kind::Mesh, &key)?;
        self.enforce_limit(None)?;
        Ok(())
    }

    /// The mesh of B-rep `key` at `params` with `uv`, if cached.
    pub fn mesh(
        &self,
        key: &BrepKey,
        params: &TessellationParams,
        uv: &UvSettings,
    ) -> Result<Option<Mesh>, StoreError> {
        let key = Store::mesh_key(key, params, uv);
        match self.meshes.get(&key)? {
            Some(bytes) => {
                let mesh = records::decode_mesh(&bytes)?;
                self.touch(Kind::Mesh, &key)?;
                Ok(Some(mesh))
            }
            None => Ok(None),
        }
    }

    /// The triangle and vertex counts of the cached mesh of B-rep `key` at `params` with `uv`.
    /// A mesh cached before counts were kept is decoded once and its counts recorded.
    pub fn mesh_counts(
        &self,
        key: &BrepKey,
        params: &TessellationParams,
        uv: &UvSettings,
    ) -> Result<Option<MeshCounts>, StoreError> {
        let k = Store::mesh_key(key, params, uv);
        if let Some(bytes) = self.mesh_counts.get(&k)? {
            return Ok(records::decode_counts(&bytes).ok());
        }
        let Some(mesh) = self.mesh(key, params, uv)? else {
            return Ok(None);
        };
        let counts = MeshCounts::of(&mesh);
        self.mesh_counts
            .insert(&k, records::encode_counts(&counts))?;
        Ok(Some(counts))
    }

    fn plan_key(key: &BrepKey, uv: &UvSettings) -> Vec<u8> {
        let mut k = key.0.to_vec();
        k.extend(uv.cache_key());
        k
    }

    /// The chart plan (merges, in order, and the packing) an earlier unwrap of B-rep `key`
    /// with `uv` made, if any. A record that does not decode reads as none: a plan only saves
    /// time.
    pub fn uv_plan(&self, key: &BrepKey, uv: &UvSettings) -> Result<Option<Plan>, StoreError> {
        Ok(self
            .uv_plans
            .get(Store::plan_key(key, uv))?
            .and_then(|bytes| records::decode_plan(&bytes).ok()))
    }

    /// Keeps the chart plan of B-rep `key` with `uv`.
    pub fn put_uv_plan(
        &self,
        key: &BrepKey,
        uv: &UvSettings,
        plan: &Plan,
    ) -> Result<(), StoreError> {
        let record = records::encode_plan(plan);
        self.room(record.len())?;
        self.uv_plans.insert(Store::plan_key(key, uv), record)?;
        Ok(())
    }

    /// Caches a mesh.
    pub fn put_mesh(
        &self,
        key: &BrepKey,
        params: &TessellationParams,
        uv: &UvSettings,
        mesh: &Mesh,
    ) -> Result<(), StoreError> {
        let key = Store::mesh_key(key, params, uv);
        let record = records::encode_mesh(mesh);
        self.room(record.len())?;
        self.insert(&self.meshes, &key, &record)?;
        self.mesh_counts
            .insert(&key, records::encode_counts(&MeshCounts::of(mesh)))?;
        self.touch(Kind::Mesh, &key)?;
        self.enforce_limit(None)?;
        Ok(())
    }

    /// The cache's size on disk, bytes (sled's figure, which follows deletions with some lag).
    pub fn disk_bytes(&self) -> u64 {
        self.db.size_on_disk().unwrap_or(0)
    }

    /// Writes everything to disk.
    pub fn flush(&self) -> Result<(), StoreError> {
        self.db.flush()?;
        Ok(())
    }
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

/// A profile's key: scene id ‖ 0 ‖ name (ids hold no 0 byte, so one scene's profiles are one
/// prefix).
fn profile_key(id: &SceneId, name: &str) -> Vec<u8> {
    let mut key = Vec::with_capacity(id.0.len() + 1 + name.len());
    key.extend_from_slice(id.0.as_bytes());
    key.push(0);
    key.extend_from_slice(name.as_bytes());
    key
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
                metadata: vec![("product id".into(), "ASM-1".into())],
            }],
            prototypes: vec![Prototype {
                id: PartId("0123456789abcdef".into()),
                name: "Винт".into(),
                brep: BrepKey([9; 32]),
                shape: Default::default(),
                material: Some(0),
                face_materials: vec![None, Some(0)],
                // Not the defaults, so the round trip shows every field is kept.
                params: crate::tessellation::TessellationParams {
                    max_edge: 2.5,
                    planar: crate::tessellation::PlanarFaces::Minimal,
                    min_edge: 0.1,
                    ..Default::default()
                },
                uv: Default::default(),
                metadata: vec![
                    ("product id".into(), "Винт-42".into()),
                    ("validation volume".into(), "664.37".into()),
                ],
            }],
            materials: vec![Material {
                name: "Color_FF0000".into(),
                srgba: [1.0, 0.0, 0.0, 1.0],
            }],
            warnings: vec!["w".into()],
            source_bytes: 1234,
            imported_at: 1_700_000_000,
            reader: "split into 1 parts, read 1 at once".into(),
        }
    }

    #[test]
    fn an_import_under_way_is_listed_apart_keeps_its_breps_and_ends_in_its_scene() {
        let dir = tempfile::tempdir().unwrap();
        let full = scene();
        let brep = (full.prototypes[0].brep, b"brep".to_vec());
        let state = ImportState {
            parts_read: 1,
            parts_total: 3,
        };
        {
            let store = Store::open(dir.path()).unwrap();
            store
                .put_importing(&full, state, std::slice::from_ref(&brep))
                .unwrap();
            // Not a scene: readers of whole scenes do not see it; the listing marks it.
            assert_eq!(store.scene(&full.id).unwrap(), None);
            let (partial, read) = store.importing_scene(&full.id).unwrap().unwrap();
            assert_eq!((partial, read), (full.clone(), state));
            let listed = store.scenes().unwrap();
            assert_eq!(listed.len(), 1);
            assert_eq!(listed[0].importing, Some(state));
            // Another scene's deletion sweeps orphans: the import's B-rep is not one.
            let mut other = scene();
            other.id = SceneId("other".into());
            other.prototypes[0].brep = BrepKey([7; 32]);
            store
                .put_scene(&other, &[(BrepKey([7; 32]), b"x".to_vec())])
                .unwrap();
            assert!(store.delete_scene(&other.id).unwrap());
            assert_eq!(store.brep(&brep.0).unwrap().as_deref(), Some(&b"brep"[..]));
            // The whole scene replaces the record; a late partial write changes nothing.
            store.put_scene(&full, std::slice::from_ref(&brep)).unwrap();
            assert_eq!(store.importing_scene(&full.id).unwrap(), None);
            store.put_importing(&full, state, &[]).unwrap();
            assert_eq!(store.importing_scene(&full.id).unwrap(), None);
            assert!(store.delete_scene(&full.id).unwrap());
            // An import left unfinished by a process that stopped is forgotten at the next
            // open, with the B-reps only it held.
            store
                .put_importing(&full, state, std::slice::from_ref(&brep))
                .unwrap();
            store.flush().unwrap();
        }
        let store = Store::open(dir.path()).unwrap();
        assert_eq!(store.importing_scene(&full.id).unwrap(), None);
        assert!(store.scenes().unwrap().is_empty());
        assert_eq!(store.brep(&brep.0).unwrap(), None);
        // A failed import is forgotten the same way.
        store
            .put_importing(&full, state, std::slice::from_ref(&brep))
            .unwrap();
        store.forget_import(&full.id).unwrap();
        assert_eq!(store.importing_scene(&full.id).unwrap(), None);
        assert_eq!(store.brep(&brep.0).unwrap(), None);
    }

    #[test]
    fn records_round_trip_and_survive_reopen() {
        let dir = tempfile::tempdir().unwrap();
        let mesh = Mesh::unit_tetrahedron();
        {
            let store = Store::open(dir.path()).unwrap();
            store
                .put_scene(&scene(), &[(BrepKey([9; 32]), vec![1, 2, 3])])
                .unwrap();
            store
                .put_mesh(
                    &BrepKey([9; 32]),
                    &Default::default(),
                    &Default::default(),
                    &mesh,
                )
                .unwrap();
            store.flush().unwrap();
        }
        let store = Store::open(dir.path()).unwrap();
        assert_eq!(store.scene(&SceneId("abc".into())).unwrap(), Some(scene()));
        assert_eq!(store.brep(&BrepKey([9; 32])).unwrap(), Some(vec![1, 2, 3]));
        assert_eq!(
            store
                .mesh(&BrepKey([9; 32]), &Default::default(), &Default::default())
                .unwrap(),
            Some(mesh)
        );
        assert_eq!(store.scenes().unwrap().len(), 1);
        assert_eq!(
            store
                .mesh_counts(&BrepKey([9; 32]), &Default::default(), &Default::default())
                .unwrap(),
            Some(MeshCounts {
                triangles: 4,
                vertices: 4,
                holes: 0,
                faces_over_tolerance: 0,
            }),
            "counts come from their own record"
        );
        // A cache written before counts were kept: they are made from the mesh, once.
        store.mesh_counts.clear().unwrap();
        assert_eq!(
            store
                .mesh_counts(&BrepKey([9; 32]), &Default::default(), &Default::default())
                .unwrap()
                .map(|c| c.triangles),
            Some(4)
        );
        assert_eq!(store.mesh_counts.len(), 1);
    }

    fn scene_with(id: &str, brep: u8) -> Scene {
        let mut s = scene();
        s.id = SceneId(id.into());
        s.prototypes[0].brep = BrepKey([brep; 32]);
        s
    }

    #[test]
    fn the_size_limit_evicts_meshes_then_the_least_recently_used_scene() {
        let dir = tempfile::tempdir().unwrap();
        let mesh = Mesh::unit_tetrahedron();
        let limit = 10_000;
        let store = Store::open_with_limit(dir.path(), Some(limit)).unwrap();
        let tick = || std::thread::sleep(std::time::Duration::from_millis(3));
        for (id, b) in [("a", 1), ("b", 2)] {
            store
                .put_scene(&scene_with(id, b), &[(BrepKey([b; 32]), vec![b; 3000])])
                .unwrap();
            store
                .put_mesh(
                    &BrepKey([b; 32]),
                    &Default::default(),
                    &Default::default(),
                    &mesh,
                )
                .unwrap();
            tick();
        }
        // `a` used after `b`: `b` is now the least recently used scene.
        store.scene(&SceneId("a".into())).unwrap().unwrap();
        tick();
        assert!(store.size() < limit, "{}", store.size());
        store
            .put_scene(&scene_with("c", 3), &[(BrepKey([3; 32]), vec![3; 3000])])
            .unwrap();
        assert!(store.size() <= limit, "{}", store.size());
        let present = |id: &str| store.scenes.contains_key(id).unwrap();
        assert!(present("a") && present("c") && !present("b"));
        assert_eq!(
            store.brep(&BrepKey([2; 32])).unwrap(),
            None,
            "b's B-rep went with it"
        );
        assert_eq!(store.meshes.len(), 0, "meshes go before any scene");
        assert_eq!(store.mesh_counts.len(), 0, "and their counts with them");

        // Reopening counts the same size; deleting frees what only that scene held.
        let size = store.size();
        drop(store);
        let store = Store::open_with_limit(dir.path(), Some(limit)).unwrap();
        assert_eq!(store.size(), size);
        assert!(store.delete_scene(&SceneId("c".into())).unwrap());
        assert_eq!(store.brep(&BrepKey([3; 32])).unwrap(), None);
        assert!(store.brep(&BrepKey([1; 32])).unwrap().is_some());
        assert!(store.size() < size - 3000);
    }

    #[test]
    fn a_deleted_scene_is_not_written_back_by_an_update() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(dir.path()).unwrap();
        let s = scene();
        store
            .put_scene(&s, &[(BrepKey([9; 32]), vec![1, 2, 3])])
            .unwrap();
        assert!(store.update_scene(&s).unwrap());
        assert!(store.delete_scene(&s.id).unwrap());
        assert_eq!(
            store.brep(&BrepKey([9; 32])).unwrap(),
            None,
            "orphan removed"
        );
        assert!(!store.update_scene(&s).unwrap(), "refused");
        assert_eq!(store.scene(&s.id).unwrap(), None, "still deleted");
        assert!(store.scenes().unwrap().is_empty());
    }

    #[test]
    fn profiles_round_trip_and_go_with_their_scene() {
        use crate::engine::ExportOptions;
        use crate::export::structure::{Merge, StructureOptions};
        use crate::hidden::{HiddenMode, HiddenOptions};
        use crate::lod::LodChain;
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(dir.path()).unwrap();
        let s = scene();
        let profile = ExportProfile {
            name: "unreal lod3".into(),
            options: ExportOptions {
                lods: Some(LodChain::from_triangles(vec![5000, 900]).unwrap()),
                hidden: HiddenOptions {
                    mode: HiddenMode::Faces,
                    tag_only: true,
                    directions: 77,
                    rays_across: 300,
                },
                structure: StructureOptions {
                    merge: Merge::ByMaterial,
                    merge_depth: 2,
                    flatten: false,
                    split_by_face_colour: true,
                },
                target_triangles: Some(20_000),
            },
        };
        assert!(!store.put_profile(&s.id, &profile).unwrap(), "no scene yet");
        store
            .put_scene(&s, &[(BrepKey([9; 32]), vec![1, 2, 3])])
            .unwrap();
        assert!(store.put_profile(&s.id, &profile).unwrap());
        let factors = ExportProfile {
            name: "doubling".into(),
            options: ExportOptions {
                lods: Some(LodChain::doubling(3).unwrap()),
                ..Default::default()
            },
        };
        assert!(store.put_profile(&s.id, &factors).unwrap());
        assert_eq!(
            store.profiles(&s.id).unwrap(),
            vec![factors, profile.clone()]
        );
        assert_eq!(store.profile(&s.id, "unreal lod3").unwrap(), Some(profile));
        // Another scene whose id starts the same has none of them.
        assert!(store.profiles(&SceneId("ab".into())).unwrap().is_empty());
        assert!(store.delete_profile(&s.id, "doubling").unwrap());
        assert!(!store.delete_profile(&s.id, "doubling").unwrap());
        assert!(store.delete_scene(&s.id).unwrap());
        assert!(
            store.profiles(&s.id).unwrap().is_empty(),
            "gone with the scene"
        );
        assert!(store.profiles.is_empty());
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

    /// Every record decoder on a few thousand damaged copies of a valid record (bytes flipped,
    /// cut, repeated, lengths and counts set huge): each is decoded or refused as corrupt,
    /// never a panic or a huge allocation, and what decodes keeps every index in range.
    #[test]
    fn damaged_records_decode_or_are_refused() {
        let mut mesh = Mesh::unit_tetrahedron();
        mesh.uvs = Some(vec![[0.5, 0.5]; mesh.vertex_points.len()]);
        mesh.lightmap_uvs = mesh.uvs.clone();
        mesh.triangle_charts = Some(vec![0; mesh.triangles.len()]);
        // (record type, a valid record, whether a decode of damaged bytes is sound)
        type Case = (&'static str, Vec<u8>, fn(&[u8]) -> bool);
        let profile = records::encode_profile(&ExportProfile {
            name: "unreal".into(),
            options: crate::engine::ExportOptions {
                lods: Some(crate::lod::LodChain::from_triangles(vec![5000, 900]).unwrap()),
                ..Default::default()
            },
        });
        let records: [Case; 5] = [
            ("scene", records::encode_scene(&scene()), |b| {
                records::decode_scene(b).is_ok_and(|s| {
                    s.nodes.iter().all(|n| {
                        n.prototype
                            .is_none_or(|p| (p as usize) < s.prototypes.len())
                    })
                })
            }),
            ("mesh", records::encode_mesh(&mesh), |b| {
                records::decode_mesh(b).is_ok_and(|m| {
                    m.triangles
                        .iter()
                        .flatten()
                        .all(|&v| (v as usize) < m.vertex_points.len())
                })
            }),
            (
                "counts",
                records::encode_counts(&MeshCounts::of(&mesh)),
                |b| records::decode_counts(b).is_ok(),
            ),
            (
                "plan",
                records::encode_plan(&Plan {
                    merges: vec![[1, 2], [3, 4]],
                    packing: Some(cadmesh_geometry::uv::PackingPlan {
                        cut_rounds: 2,
                        texels_per_unit: 12.5,
                    }),
                }),
                |b| records::decode_plan(b).is_ok(),
            ),
            ("profile", profile, |b| {
                records::decode_profile(b).is_ok_and(|p| p.options.validate().is_ok())
            }),
        ];
        // xorshift: the same damage every run.
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = |n: usize| {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state % n.max(1) as u64) as usize
        };
        for (what, good, decodes) in &records {
            assert!(decodes(good), "the valid {what} record decodes");
            let mut refused = 0;
            for round in 0..1500 {
                let mut bad = good.clone();
                match round % 5 {
                    0 => {
                        let i = next(bad.len());
                        bad[i] ^= 1 << next(8);
                    }
                    1 => bad.truncate(next(bad.len())),
                    2 => {
                        let (i, len) = (next(bad.len()), next(16));
                        let piece: Vec<u8> = bad[i..(i + len).min(bad.len())].to_vec();
                        bad.splice(i..i, piece);
                    }
                    // A length or count set huge: four bytes of 0xff somewhere.
                    3 => {
                        let i = next(bad.len().saturating_sub(4));
                        bad[i..i + 4].copy_from_slice(&[0xff; 4]);
                    }
                    _ => {
                        for _ in 0..1 + next(6) {
                            let i = next(bad.len());
                            bad[i] = next(256) as u8;
                        }
                    }
                }
                if !decodes(&bad) {
                    refused += 1;
                }
            }
            assert!(refused > 0, "no damaged {what} record was refused");
        }
    }

    #[test]
    fn truncated_records_are_errors_not_panics() {
        let bytes = records::encode_scene(&scene());
        for cut in [0, 3, 10, bytes.len() - 1] {
            assert!(records::decode_scene(&bytes[..cut]).is_err());
        }
        let mesh = records::encode_mesh(&Mesh::unit_tetrahedron());
        assert!(records::decode_mesh(&mesh[..mesh.len() - 2]).is_err());
    }
}
