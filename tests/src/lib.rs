//! Helpers for cadmesh's end-to-end tests: where the fixtures and the binary are, running the
//! CLI, and reading its outputs back with readers that share no code with our writers
//! (fbxcel-dom and the `gltf` crate in-process; ufbx, trimesh and the Khronos validator as
//! subprocesses installed by `scripts/setup.sh`).

pub mod daemon;
pub mod mutate;
pub mod nats;
pub mod process;
pub mod readers;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::Duration;

/// A number from the environment (a campaign's size, its seed), or `default`.
pub fn env_number(key: &str, default: u64) -> u64 {
    std::env::var(key)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

/// The workspace root.
pub fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ has a parent")
        .to_owned()
}

/// A STEP file the project generates itself (committed in `fixtures/`).
pub fn fixture(name: &str) -> PathBuf {
    workspace().join("fixtures").join(name)
}

/// `../shared/fixtures/step`, or `$CADMESH_SHARED_FIXTURES`, when present.
pub fn shared_root() -> Option<PathBuf> {
    let dir = std::env::var_os("CADMESH_SHARED_FIXTURES")
        .map(PathBuf::from)
        .unwrap_or_else(|| workspace().join("../shared/fixtures/step"));
    dir.join("MANIFEST.md").is_file().then_some(dir)
}

/// A file under the shared fixtures, or `None` after printing that `test` is skipped. On CI
/// (`CI=true`) the shared fixtures are part of the job, so their absence fails instead.
pub fn shared(test: &str, rel: &str) -> Option<PathBuf> {
    match shared_root() {
        Some(root) => Some(root.join(rel)),
        None if std::env::var("CI").is_ok_and(|v| v == "true") => {
            panic!("{test}: ../shared/fixtures/step is missing on CI")
        }
        None => {
            skipped(test, "../shared/fixtures/step not found");
            None
        }
    }
}

/// Reports `test` as skipped on the real stderr: libtest captures `eprintln!`, not writes to
/// the stream itself, so the line shows in every run (and `scripts/test.sh` counts it).
pub fn skipped(test: &str, why: &str) {
    use std::io::Write;
    let _ = writeln!(std::io::stderr(), "SKIPPED {test}: {why}");
}

/// The `cadmesh` binary next to the test executable (built by `cargo build` before the tests).
pub fn cadmesh_bin() -> PathBuf {
    if let Some(bin) = std::env::var_os("CADMESH_BIN") {
        return PathBuf::from(bin);
    }
    let exe = std::env::current_exe().expect("test executable path");
    // target/<profile>/deps/<test> → target/<profile>/cadmesh
    let bin = exe
        .parent()
        .and_then(Path::parent)
        .expect("target dir")
        .join("cadmesh");
    assert!(
        bin.is_file(),
        "{} not built: run `cargo build -p cadmesh-cli` first",
        bin.display()
    );
    bin
}

/// Runs `cadmesh ARGS` with a time limit; returns its output. Output is drained while the
/// command runs: a report larger than a pipe's buffer would otherwise block it forever.
pub fn cadmesh(args: &[&std::ffi::OsStr], limit: Duration) -> Output {
    use std::io::Read;
    let mut child = Command::new(cadmesh_bin())
        .args(args)
        .arg("--quiet")
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("spawn cadmesh");
    let drain = |mut pipe: Box<dyn Read + Send>| {
        std::thread::spawn(move || {
            let mut buf = Vec::new();
            let _ = pipe.read_to_end(&mut buf);
            buf
        })
    };
    let stdout = drain(Box::new(child.stdout.take().expect("piped stdout")));
    let stderr = drain(Box::new(child.stderr.take().expect("piped stderr")));
    let started = std::time::Instant::now();
    let status = loop {
        match child.try_wait().expect("wait for cadmesh") {
            Some(status) => break status,
            None if started.elapsed() > limit => {
                let _ = child.kill();
                panic!("cadmesh {args:?} still running after {limit:?}");
            }
            None => std::thread::sleep(Duration::from_millis(20)),
        }
    };
    Output {
        status,
        stdout: stdout.join().unwrap_or_default(),
        stderr: stderr.join().unwrap_or_default(),
    }
}

/// `cadmesh` with string arguments.
pub fn run(args: &[&str]) -> Output {
    let os: Vec<&std::ffi::OsStr> = args.iter().map(std::ffi::OsStr::new).collect();
    cadmesh(&os, Duration::from_secs(600))
}

/// `cadmesh --data-dir DATA convert INPUT -o OUTPUT EXTRA...`.
pub fn convert(data: &Path, input: &Path, output: &Path, extra: &[&str]) -> Output {
    let mut args = vec![
        "--data-dir",
        path(data),
        "convert",
        path(input),
        "-o",
        path(output),
    ];
    args.extend_from_slice(extra);
    run(&args)
}

/// [`convert`] with `--json`, which must succeed: its report.
pub fn convert_report(
    data: &Path,
    input: &Path,
    output: &Path,
    extra: &[&str],
) -> serde_json::Value {
    let mut args = vec!["--json"];
    args.extend_from_slice(extra);
    let o = convert(data, input, output, &args);
    assert!(o.status.success(), "{}", stderr(&o));
    serde_json::from_slice(&o.stdout).expect("--json prints JSON")
}

/// `cadmesh convert` of a generated fixture with each of `cases`' extra arguments must be
/// refused as bad usage (exit 2), the message naming the case's flag, and write nothing.
pub fn assert_convert_refuses(cases: &[(Vec<&str>, &str)]) {
    let tmp = tempfile::tempdir().expect("temp dir");
    let step = fixture("plate_with_holes.step");
    let out = tmp.path().join("x.glb");
    for (args, flag) in cases {
        let mut all = vec!["--data-dir", path(tmp.path()), "convert", path(&step)];
        all.extend(["-o", path(&out)]);
        all.extend(args);
        let o = run(&all);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", stderr(&o));
        assert!(stderr(&o).contains(flag), "{args:?}: {}", stderr(&o));
        assert!(!out.exists());
    }
}

/// The element of JSON array `items` whose `key` equals `name`.
pub fn find<'a>(items: &'a serde_json::Value, key: &str, name: &str) -> &'a serde_json::Value {
    items
        .as_array()
        .and_then(|a| a.iter().find(|v| v[key] == name))
        .unwrap_or_else(|| panic!("no element with {key} = {name:?} in {items}"))
}

/// Stderr as text.
pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// `cadmesh inspect FILE --json` parsed, with a fresh cache in `data`.
pub fn inspect(file: &Path, data: &Path) -> serde_json::Value {
    let out = run(&["--data-dir", path(data), "inspect", path(file), "--json"]);
    assert!(
        out.status.success(),
        "inspect {} failed: {}",
        file.display(),
        stderr(&out)
    );
    serde_json::from_slice(&out.stdout).expect("inspect --json prints JSON")
}

/// Copies every file of directory `from` into `to` (which exists): a multi-file assembly moved
/// where a test wants it.
pub fn copy_files(from: &Path, to: &Path) {
    for entry in std::fs::read_dir(from).expect("a directory to copy") {
        let entry = entry.expect("a directory entry");
        std::fs::copy(entry.path(), to.join(entry.file_name())).expect("a copied file");
    }
}

/// A path as &str (test paths are UTF-8).
pub fn path(p: &Path) -> &str {
    p.to_str().expect("UTF-8 path")
}

/// Counts from `MANIFEST.md` for one file: (leaves, protos, colours).
pub fn manifest_counts(file_name: &str) -> Option<(u64, u64, u64)> {
    let text = std::fs::read_to_string(shared_root()?.join("MANIFEST.md")).ok()?;
    for line in text.lines() {
        let cells: Vec<&str> = line.split('|').map(str::trim).collect();
        if cells.len() > 7 && cells[1] == file_name {
            let n = |s: &str| s.parse::<u64>().ok();
            return Some((n(cells[5])?, n(cells[6])?, n(cells[7])?));
        }
    }
    None
}
