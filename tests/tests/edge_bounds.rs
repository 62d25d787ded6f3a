//! Triangles with a largest edge (`--max-edge-length`) and planar faces from their boundary
//! alone (`--planar minimal`): read back by trimesh, closed, the bound kept, the same through
//! the daemon as embedded.

use cadmesh_tests::daemon::Daemon;
use cadmesh_tests::{convert, fixture, path, readers, run, stderr};
use serde_json::Value;
use std::path::Path;

/// trimesh's reading of `input` converted with `extra` (no UVs), or None without trimesh.
fn converted(test: &str, data: &Path, input: &Path, out: &Path, extra: &[&str]) -> Option<Value> {
    let mut args = vec!["--no-uv"];
    args.extend_from_slice(extra);
    let result = convert(data, input, out, &args);
    assert!(result.status.success(), "{}", stderr(&result));
    readers::trimesh(test, out)
}

fn triangles(read: &Value) -> u64 {
    read["meshes"]
        .as_object()
        .unwrap()
        .values()
        .map(|m| m["triangles"].as_u64().unwrap())
        .sum()
}

#[test]
fn a_largest_edge_is_kept_on_every_part_and_the_parts_stay_closed() {
    let test = "a_largest_edge_is_kept_on_every_part_and_the_parts_stay_closed";
    let dir = tempfile::tempdir().unwrap();
    let bracket = fixture("bracket_assembly.step");
    let data = dir.path().join("data");
    let Some(plain) = converted(test, &data, &bracket, &dir.path().join("plain.glb"), &[]) else {
        return;
    };
    let bounded = converted(
        test,
        &data,
        &bracket,
        &dir.path().join("bounded.glb"),
        &["--max-edge-length", "5"],
    )
    .unwrap();
    for (name, m) in bounded["meshes"].as_object().unwrap() {
        // The fixture is in mm, the glTF in metres.
        let longest = m["longest_edge"].as_f64().unwrap() * 1000.0;
        assert!(longest <= 5.0 + 1e-3, "{name}: longest edge {longest} mm");
        assert_eq!(m["open_edges"], 0, "{name}: {m}");
        assert_eq!(m["watertight"], true, "{name}: {m}");
        assert_eq!(m["winding_consistent"], true, "{name}: {m}");
        let before = &plain["meshes"][name];
        assert!(
            before["longest_edge"].as_f64().unwrap() * 1000.0 > 5.0,
            "{name}: the plain mesh already kept the bound, the test would prove nothing"
        );
        // The same solid: its volume within the chord error's reach.
        let (v0, v1) = (
            before["volume"].as_f64().unwrap(),
            m["volume"].as_f64().unwrap(),
        );
        assert!(
            (v1 - v0).abs() <= 0.01 * v0.abs(),
            "{name}: volume {v0} -> {v1}"
        );
    }
    assert!(triangles(&bounded) > 3 * triangles(&plain));

    // The measured chord error still holds, and a bound below the smallest edge is refused.
    let out = run(&[
        "--data-dir",
        path(&data),
        "check",
        path(&bracket),
        "--max-edge-length",
        "5",
        "--json",
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let report: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(report["faces_within_fraction"], 1.0, "{report}");
    let bad = run(&[
        "--data-dir",
        path(&data),
        "convert",
        path(&bracket),
        "-o",
        path(&dir.path().join("bad.glb")),
        "--min-edge-length",
        "2",
        "--max-edge-length",
        "1",
    ]);
    assert_eq!(bad.status.code(), Some(2), "{}", stderr(&bad));
    assert!(
        stderr(&bad).contains("--max-edge-length"),
        "{}",
        stderr(&bad)
    );
}

#[test]
fn bounds_and_planar_faces_travel_through_the_daemon() {
    let test = "bounds_and_planar_faces_travel_through_the_daemon";
    let dir = tempfile::tempdir().unwrap();
    let bracket = fixture("bracket_assembly.step");
    let data = dir.path().join("data");
    let flags = ["--max-edge-length", "8", "--planar", "minimal"];
    let Some(embedded) = converted(test, &data, &bracket, &dir.path().join("e.glb"), &flags) else {
        return;
    };
    let daemon = Daemon::start(&dir.path().join("daemon"), &[]);
    let remote_glb = dir.path().join("r.glb");
    let mut args = vec![
        "--server",
        daemon.url.as_str(),
        "convert",
        path(&bracket),
        "-o",
        path(&remote_glb),
        "--no-uv",
    ];
    args.extend_from_slice(&flags);
    let out = run(&args);
    assert!(out.status.success(), "{}", stderr(&out));
    let remote = readers::trimesh(test, &remote_glb).unwrap();
    assert_eq!(triangles(&remote), triangles(&embedded));
    for (name, m) in remote["meshes"].as_object().unwrap() {
        assert!(
            m["longest_edge"].as_f64().unwrap() * 1000.0 <= 8.0 + 1e-3,
            "{name}"
        );
        assert_eq!(m["watertight"], true, "{name}: {m}");
    }

    // Planar faces from their boundary alone never take more triangles than BRepMesh's.
    let plain = converted(test, &data, &bracket, &dir.path().join("p.glb"), &[]).unwrap();
    let minimal = converted(
        test,
        &data,
        &bracket,
        &dir.path().join("m.glb"),
        &["--planar", "minimal"],
    )
    .unwrap();
    assert!(triangles(&minimal) <= triangles(&plain));
    for m in minimal["meshes"].as_object().unwrap().values() {
        assert_eq!(m["watertight"], true, "{m}");
    }
}
