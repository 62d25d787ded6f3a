//! A private directory holding the files a multi-file STEP assembly refers to, where OCCT's
//! reader looks for them; removed with everything in it when dropped.

use cadmesh_engine::kernel::Reference;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

/// The directory, while it lives.
pub(crate) struct Staged {
    path: PathBuf,
}

impl Staged {
    /// Creates the directory (a fresh one: `create_dir` fails on a name that exists, and the
    /// next name is tried) and writes each reference under its name.
    pub(crate) fn new(references: &[Reference]) -> std::io::Result<Staged> {
        static NEXT: AtomicU64 = AtomicU64::new(0);
        let base = std::env::temp_dir();
        let path = loop {
            let candidate = base.join(format!(
                "cadmesh-refs-{}-{}",
                std::process::id(),
                NEXT.fetch_add(1, Ordering::Relaxed)
            ));
            match std::fs::create_dir(&candidate) {
                Ok(()) => break candidate,
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
                Err(e) => return Err(e),
            }
        };
        let staged = Staged { path };
        for r in references {
            // Names were checked to stay inside (relative, no `..`) when they were read.
            let file = staged.path.join(&r.name);
            if let Some(parent) = file.parent() {
                std::fs::create_dir_all(parent)?;
            }
            std::fs::write(file, &r.data)?;
        }
        Ok(staged)
    }

    /// Where the files are.
    pub(crate) fn path(&self) -> &Path {
        &self.path
    }
}

impl Drop for Staged {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.path);
    }
}
