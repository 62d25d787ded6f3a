//! A full disk under the cache (issue 9): a small tmpfs as the daemon's data directory, filled
//! by another file while the daemon works. Writes are refused with RESOURCE_EXHAUSTED naming
//! the directory, nothing stored is lost, and once space is freed the same daemon stores again
//! (sled alone would refuse every write until restarted). Mounting needs root, as the test
//! command runs here and in CI.

use cadmesh_tests::daemon::Daemon;
use cadmesh_tests::{fixture, path, run, stderr};
use std::path::{Path, PathBuf};
use std::process::Command;

/// A tmpfs mounted for the test, unmounted when dropped.
struct Tmpfs(PathBuf);

impl Tmpfs {
    fn mount(at: &Path, size: &str) -> Tmpfs {
        std::fs::create_dir_all(at).unwrap();
        let o = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs"])
            .arg(at)
            .output()
            .expect("run mount");
        assert!(
            o.status.success(),
            "this test mounts a small tmpfs and needs root: {}",
            stderr(&o)
        );
        Tmpfs(at.to_owned())
    }

    fn free_bytes(&self) -> u64 {
        let o = Command::new("df")
            .args(["-B1", "--output=avail"])
            .arg(&self.0)
            .output()
            .unwrap();
        String::from_utf8_lossy(&o.stdout)
            .lines()
            .last()
            .and_then(|l| l.trim().parse().ok())
            .expect("df prints the free bytes")
    }

    /// Fills the file system with `filler` until `left` bytes stay free.
    fn fill_to(&self, filler: &Path, left: u64) {
        let free = self.free_bytes();
        let size = free.saturating_sub(left) as usize;
        std::fs::write(filler, vec![0u8; size]).unwrap();
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg("-l").arg(&self.0).status();
    }
}

fn scene_ids(url: &str) -> Vec<(String, String)> {
    let o = run(&["--server", url, "scenes", "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    v["scenes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| {
            (
                s["file"].as_str().unwrap().to_owned(),
                s["scene_id"].as_str().unwrap().to_owned(),
            )
        })
        .collect()
}

#[test]
fn a_full_disk_refuses_writes_loses_nothing_and_recovers_once_freed() {
    let dir = tempfile::tempdir().unwrap();
    let disk = Tmpfs::mount(&dir.path().join("disk"), "16m");
    let data = disk.0.join("data");
    let filler = disk.0.join("filler");
    let out = dir.path().join("out.glb");
    let daemon = Daemon::start(&data, &[]);
    let url = daemon.url.clone();
    let convert = |file: &str| {
        run(&[
            "--server",
            &url,
            "convert",
            path(&fixture(file)),
            "-o",
            path(&out),
        ])
    };
    let o = convert("bracket_assembly.step");
    assert!(o.status.success(), "{}", stderr(&o));
    let before = scene_ids(&url);

    // Another program takes the disk, leaving less than the cache's reserve (1 MiB here).
    disk.fill_to(&filler, 600 << 10);
    let refused = |o: &std::process::Output, what: &str| {
        let err = stderr(o);
        assert!(!o.status.success(), "{what} succeeded on a full disk");
        assert!(
            err.contains("ResourceExhausted")
                && err.contains("disk is full")
                && err.contains(&data.display().to_string()),
            "{what}: {err}"
        );
    };
    refused(&convert("enclosures.step"), "a new import");
    let bracket = &before[0].1;
    let finer = || {
        run(&[
            "--server",
            &url,
            "retessellate",
            "--all",
            "--relative",
            "0.0002",
            bracket,
        ])
    };
    refused(&finer(), "a finer re-tessellation");
    // What was stored is all there, and still exports.
    assert_eq!(scene_ids(&url), before);
    let o = convert("bracket_assembly.step");
    assert!(o.status.success(), "{}", stderr(&o));

    // Space comes back: the same daemon, without a restart, stores again.
    std::fs::remove_file(&filler).unwrap();
    let o = convert("enclosures.step");
    assert!(o.status.success(), "{}", stderr(&o));
    let o = finer();
    assert!(o.status.success(), "{}", stderr(&o));
    let after = scene_ids(&url);
    assert_eq!(after.len(), 2, "{after:?}");
    daemon.stop();

    // And all of it is there after a restart.
    let daemon = Daemon::start(&data, &[]);
    let mut restarted = scene_ids(&daemon.url);
    let mut expected = after;
    restarted.sort();
    expected.sort();
    assert_eq!(restarted, expected);
    let o = run(&[
        "--server",
        &daemon.url,
        "convert",
        path(&fixture("enclosures.step")),
        "-o",
        path(&out),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    daemon.stop();
    drop(disk);
}
