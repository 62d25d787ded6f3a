//! Files imported by path, remembered by what they were then (canonical path, size,
//! modification time, code page): asking for the same unchanged file again is answered from the
//! cache without reading and hashing it, and without waiting for a bulk slot — an editor that
//! reopens a stored scene while exports run is not told the daemon is busy (the load soak saw
//! 1,504 such refusals in 5 minutes). A changed file has another key and is imported as usual;
//! the content hash stays what names a scene.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::SystemTime;

/// Entries kept before the memory is forgotten wholesale (it only saves work).
const MAX_ENTRIES: usize = 4096;

/// What a file was when it was imported.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct FileKey {
    path: PathBuf,
    len: u64,
    modified: SystemTime,
    codepage: String,
}

impl FileKey {
    /// The key of `path` (canonical) as it is now, read with `codepage`; None when its
    /// metadata cannot be read.
    pub fn of(path: &Path, codepage: &str) -> Option<FileKey> {
        let meta = std::fs::metadata(path).ok()?;
        Some(FileKey {
            path: path.to_owned(),
            len: meta.len(),
            modified: meta.modified().ok()?,
            codepage: codepage.to_owned(),
        })
    }
}

/// The scenes files were imported as.
#[derive(Default)]
pub struct KnownFiles(Mutex<HashMap<FileKey, String>>);

impl KnownFiles {
    fn lock(&self) -> std::sync::MutexGuard<'_, HashMap<FileKey, String>> {
        self.0.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// The scene id `key`'s file was imported as, if remembered.
    pub fn scene_of(&self, key: &FileKey) -> Option<String> {
        self.lock().get(key).cloned()
    }

    /// Remembers that `key`'s file is scene `scene_id`.
    pub fn remember(&self, key: FileKey, scene_id: String) {
        let mut known = self.lock();
        if known.len() >= MAX_ENTRIES {
            known.clear();
        }
        known.insert(key, scene_id);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_changed_file_is_another_key() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("a.step");
        std::fs::write(&file, "one").unwrap();
        let known = KnownFiles::default();
        let key = FileKey::of(&file, "").unwrap();
        known.remember(key.clone(), "s1".into());
        assert_eq!(known.scene_of(&key).as_deref(), Some("s1"));
        assert_eq!(known.scene_of(&FileKey::of(&file, "cp1251").unwrap()), None);
        std::fs::write(&file, "other").unwrap();
        assert_eq!(known.scene_of(&FileKey::of(&file, "").unwrap()), None);
        assert!(FileKey::of(&dir.path().join("missing.step"), "").is_none());
    }
}
