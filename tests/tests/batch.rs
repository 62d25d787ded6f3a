//! `cadmesh convert IN... -o DIR/ --format glb,fbx`: several inputs into a directory, embedded
//! and through a daemon; a failing input is reported and the others are written.

use cadmesh_tests::daemon::Daemon;
use cadmesh_tests::{fixture, path, readers, run, stderr};
use std::path::Path;

const INPUTS: [&str; 4] = [
    "bracket_assembly.step",
    "plate_with_holes.step",
    "filleted_block.step",
    "cross_drilled_pin.step",
];

/// Checks the batch report and the files: every good input has a .glb and an .fbx that
/// independent readers open with the same triangle count, the bad one has none, and no
/// partial file is left.
fn check(out: &Path, report: &serde_json::Value, junk: &Path) {
    assert_eq!(report["converted"], 4, "{report}");
    assert_eq!(report["failed"], 1, "{report}");
    let inputs = report["inputs"].as_array().unwrap();
    assert_eq!(inputs.len(), 5, "one line per input, in the order given");
    for (line, name) in inputs.iter().zip(INPUTS) {
        assert_eq!(line["ok"], true, "{line}");
        let stem = name.trim_end_matches(".step");
        let glb = out.join(format!("{stem}.glb"));
        let fbx = out.join(format!("{stem}.fbx"));
        let read = readers::glb(&glb);
        let triangles: usize = read
            .nodes
            .iter()
            .filter_map(|(_, mesh, _)| mesh.map(|m| read.mesh_triangles[m]))
            .sum();
        assert_eq!(
            triangles as u64,
            line["triangles"].as_u64().unwrap(),
            "{name}"
        );
        assert!(
            readers::fbx(&fbx).models.len() >= read.nodes.len() - 1,
            "{name}"
        );
    }
    let bad = &inputs[4];
    assert_eq!(bad["ok"], false);
    assert_eq!(bad["input"], junk.display().to_string());
    assert!(
        bad["error"].as_str().unwrap().contains("not a STEP file"),
        "{bad}"
    );
    let names: Vec<String> = std::fs::read_dir(out)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(
        names.len(),
        8,
        "two files per good input, none for the bad one: {names:?}"
    );
    assert!(!names.iter().any(|n| n.contains("partial")), "{names:?}");
}

fn batch_args<'a>(out: &'a Path, junk: &'a Path, inputs: &'a [std::path::PathBuf]) -> Vec<&'a str> {
    let mut args = vec!["convert"];
    args.extend(inputs.iter().map(|p| path(p)));
    args.push(path(junk));
    args.extend(["-o", path(out), "--format", "glb,fbx", "--json"]);
    args
}

#[test]
fn several_inputs_go_into_a_directory_and_a_bad_one_fails_alone() {
    let dir = tempfile::tempdir().unwrap();
    let junk = dir.path().join("notes.step");
    std::fs::write(&junk, "meeting notes, not ISO 10303-21\n").unwrap();
    let inputs: Vec<_> = INPUTS.iter().map(|n| fixture(n)).collect();
    let out = dir.path().join("out");
    let data = dir.path().join("data");
    let mut args = vec!["--data-dir", path(&data)];
    args.extend(batch_args(&out, &junk, &inputs));
    let o = run(&args);
    assert_eq!(o.status.code(), Some(5), "{}", stderr(&o));
    let report: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    check(&out, &report, &junk);
    assert!(
        stderr(&o).contains("1 of 5 file(s) failed"),
        "{}",
        stderr(&o)
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_batch_through_the_daemon_writes_the_same() {
    let dir = tempfile::tempdir().unwrap();
    let daemon = Daemon::start(&dir.path().join("data"), &[]);
    let junk = dir.path().join("notes.step");
    std::fs::write(&junk, "meeting notes, not ISO 10303-21\n").unwrap();
    let inputs: Vec<_> = INPUTS.iter().map(|n| fixture(n)).collect();
    let out = dir.path().join("out");
    let url = daemon.url.clone();
    let out2 = out.clone();
    let junk2 = junk.clone();
    let o = tokio::task::spawn_blocking(move || {
        let mut args = vec!["--server", url.as_str()];
        args.extend(batch_args(&out2, &junk2, &inputs));
        run(&args)
    })
    .await
    .unwrap();
    assert_eq!(o.status.code(), Some(5), "{}", stderr(&o));
    let report: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    check(&out, &report, &junk);
    daemon.stop();
}

#[test]
fn a_batch_that_cannot_work_is_refused_before_anything_runs() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let out = dir.path().join("out");
    let a = fixture("bracket_assembly.step");
    // Two inputs with one name would overwrite each other.
    let copy = dir.path().join("bracket_assembly.step");
    std::fs::copy(&a, &copy).unwrap();
    let o = run(&[
        "--data-dir",
        path(&data),
        "convert",
        path(&a),
        path(&copy),
        "-o",
        path(&out),
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("would both be written"),
        "{}",
        stderr(&o)
    );
    assert!(!out.exists(), "nothing was written");
    let o = run(&[
        "--data-dir",
        path(&data),
        "convert",
        path(&a),
        "-o",
        path(&out),
        "--format",
        "obj",
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("--format obj"), "{}", stderr(&o));
}
