//! Free space on the cache's disk, checked before each write.
//!
//! sled turns a failed write (ENOSPC) into an error every later call returns, until the process
//! reopens the database: one full disk would leave the daemon unable to store anything even
//! after space is freed (seen on a 16 MiB tmpfs). So a write is refused while it would leave
//! less than a reserve free, before sled sees it; the records already stored are untouched.

use super::StoreError;
use std::path::Path;

/// The least the disk must keep free after a write: 5 % of the file system, between 1 MiB and
/// 64 MiB (sled's log grows in 512 KiB segments and rewrites pages as it compacts).
fn reserve(total: u64) -> u64 {
    (total / 20).clamp(1 << 20, 64 << 20)
}

/// Refuses a write of about `bytes` into the cache in `dir` when the disk would keep less than
/// its reserve (counting the write twice: sled may hold an old and a new copy).
pub fn check(dir: &Path, bytes: usize) -> Result<(), StoreError> {
    // A file system that cannot say (or a stat that fails) does not stop the write: sled's own
    // error then says what went wrong.
    let Ok(stat) = rustix::fs::statvfs(dir) else {
        return Ok(());
    };
    let block = stat.f_frsize.max(1);
    let (available, total) = (stat.f_bavail * block, stat.f_blocks * block);
    let needed = reserve(total) + 2 * bytes as u64;
    if available < needed {
        return Err(StoreError::DiskFull {
            dir: dir.to_owned(),
            available,
            needed,
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_reserve_scales_with_the_disk_within_bounds() {
        assert_eq!(reserve(16 << 20), 1 << 20);
        assert_eq!(reserve(400 << 20), 20 << 20);
        assert_eq!(reserve(1 << 40), 64 << 20);
        // This machine's temporary directory has room for a small write.
        let dir = tempfile::tempdir().unwrap();
        check(dir.path(), 1000).unwrap();
        assert!(matches!(
            check(dir.path(), usize::MAX / 4),
            Err(StoreError::DiskFull { .. })
        ));
    }
}
