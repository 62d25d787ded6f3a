//! Hidden-geometry removal (`--remove-hidden parts|faces`, `--hidden tag`): on the generated
//! enclosures (a sealed housing's block goes; a block behind a window, or seen only steeply
//! down through a slot, stays) and on a real assembly; in every case trimesh's depth images
//! from 26 directions are the same with and without the removal: nothing visible went.

use cadmesh_tests::daemon::Daemon;
use cadmesh_tests::readers::{self, glb_json};
use cadmesh_tests::{assert_convert_refuses, convert_report, fixture, path, run, shared, stderr};
use serde_json::Value;
use std::path::Path;

/// Converts with `--json` and answers the report's `export.hidden` (null without removal).
fn convert_json(data: &Path, step: &Path, out: &Path, extra: &[&str]) -> Value {
    convert_report(data, step, out, extra)["export"]["hidden"].clone()
}

fn names_of(glb: &Path) -> Vec<String> {
    readers::glb(glb).nodes.into_iter().map(|n| n.0).collect()
}

/// Asserts that `after` shows exactly what `before` shows, by trimesh's depth images.
fn nothing_visible_went(test: &str, before: &Path, after: &Path) -> Option<Value> {
    let depth = readers::visible_depth(test, before, after)?;
    assert_eq!(depth["differing"], 0, "{test}: {depth}");
    assert!(depth["rays"].as_u64().unwrap() > 20_000, "{depth}");
    Some(depth)
}

#[test]
fn the_sealed_block_goes_the_visible_blocks_stay() {
    let tmp = tempfile::tempdir().unwrap();
    let step = fixture("enclosures.step");
    let (whole, pruned) = (tmp.path().join("whole.glb"), tmp.path().join("pruned.glb"));
    assert_eq!(convert_json(tmp.path(), &step, &whole, &[]), Value::Null);
    let hidden = convert_json(tmp.path(), &step, &pruned, &["--remove-hidden", "parts"]);
    let gone: Vec<&str> = hidden["hidden_occurrences"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    assert_eq!(gone.len(), 1, "{hidden}");
    assert!(gone[0].ends_with("Hidden block"), "{hidden}");
    assert_eq!(hidden["occurrences_before"], 6, "{hidden}");
    let (before, after) = (
        hidden["triangles_before"].as_u64().unwrap(),
        hidden["triangles_after"].as_u64().unwrap(),
    );
    // A box has 12 triangles.
    assert_eq!(before - after, 12, "{hidden}");

    let names = names_of(&pruned);
    assert!(
        !names.iter().any(|n| n.contains("Hidden block")),
        "{names:?}"
    );
    for kept in ["Block behind window", "Block below slot", "Sealed housing"] {
        assert!(names.iter().any(|n| n.contains(kept)), "{kept}: {names:?}");
    }
    let triangles: usize = readers::glb(&pruned).mesh_triangles.iter().sum();
    let whole_triangles: usize = readers::glb(&whole).mesh_triangles.iter().sum();
    assert_eq!(whole_triangles - triangles, 12);
    if let Some(report) = readers::gltf_validator("hidden_parts", &pruned) {
        assert_eq!(report["errors"], 0, "{report}");
    }
    nothing_visible_went("hidden_parts", &whole, &pruned);
}

#[test]
fn faces_mode_drops_the_cavity_walls_no_one_sees() {
    let tmp = tempfile::tempdir().unwrap();
    let step = fixture("enclosures.step");
    let (whole, pruned) = (tmp.path().join("whole.glb"), tmp.path().join("faces.glb"));
    convert_json(tmp.path(), &step, &whole, &[]);
    let hidden = convert_json(tmp.path(), &step, &pruned, &["--remove-hidden", "faces"]);
    // At least the sealed housing's six cavity walls.
    assert!(hidden["hidden_faces"].as_u64().unwrap() >= 6, "{hidden}");
    assert_eq!(hidden["hidden_occurrences"].as_array().unwrap().len(), 1);
    let whole_read = readers::glb(&whole);
    let pruned_read = readers::glb(&pruned);
    let sealed = |r: &readers::GlbRead| -> usize {
        let mesh = r
            .nodes
            .iter()
            .find(|n| n.0.contains("Sealed housing"))
            .and_then(|n| n.1)
            .expect("the sealed housing has a mesh");
        r.mesh_triangles[mesh]
    };
    assert!(
        sealed(&pruned_read) < sealed(&whole_read),
        "{} -> {}",
        sealed(&whole_read),
        sealed(&pruned_read)
    );
    if let Some(report) = readers::gltf_validator("hidden_faces", &pruned) {
        assert_eq!(report["errors"], 0, "{report}");
    }
    nothing_visible_went("hidden_faces", &whole, &pruned);
}

#[test]
fn tagging_keeps_everything_and_marks_the_hidden_block() {
    let tmp = tempfile::tempdir().unwrap();
    let step = fixture("enclosures.step");
    let glb = tmp.path().join("tagged.glb");
    let hidden = convert_json(
        tmp.path(),
        &step,
        &glb,
        &["--remove-hidden", "parts", "--hidden", "tag"],
    );
    assert_eq!(hidden["tagged_only"], true);
    assert_eq!(hidden["triangles_before"], hidden["triangles_after"]);
    let json = glb_json(&glb);
    let tagged: Vec<&str> = json["nodes"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|n| n["extras"]["cadmesh_hidden"] == true)
        .map(|n| n["name"].as_str().unwrap())
        .collect();
    assert_eq!(tagged.len(), 1, "{tagged:?}");
    assert!(tagged[0].contains("Hidden block"), "{tagged:?}");

    let fbx = tmp.path().join("tagged.fbx");
    convert_json(
        tmp.path(),
        &step,
        &fbx,
        &["--remove-hidden", "parts", "--hidden", "tag"],
    );
    if let Some(read) = readers::ufbx("hidden_tag_fbx", &fbx) {
        let tagged: Vec<&str> = read["nodes"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|n| n["cadmesh_hidden"] == true)
            .map(|n| n["name"].as_str().unwrap())
            .collect();
        assert_eq!(tagged.len(), 1, "{tagged:?}");
        assert!(tagged[0].contains("Hidden block"), "{tagged:?}");
    }
}

#[test]
fn the_daemon_removes_the_same_as_the_embedded_engine() {
    let tmp = tempfile::tempdir().unwrap();
    let daemon = Daemon::start(&tmp.path().join("daemon"), &[]);
    let step = fixture("enclosures.step");
    let out = tmp.path().join("remote.glb");
    let o = run(&[
        "--server",
        daemon.url.as_str(),
        "convert",
        path(&step),
        "-o",
        path(&out),
        "--json",
        "--remove-hidden",
        "parts",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let report: Value = serde_json::from_slice(&o.stdout).unwrap();
    let gone = &report["export"]["hidden"]["hidden_occurrences"];
    assert_eq!(gone.as_array().map(Vec::len), Some(1), "{report}");
    assert!(gone[0].as_str().unwrap().ends_with("Hidden block"));
    assert!(!names_of(&out).iter().any(|n| n.contains("Hidden block")));
    daemon.stop();
}

#[test]
fn bad_hidden_options_name_the_flag() {
    assert_convert_refuses(&[
        (vec!["--hidden", "tag"], "--remove-hidden"),
        (vec!["--remove-hidden", "all"], "--remove-hidden"),
        (
            vec!["--remove-hidden", "parts", "--hidden-rays", "1"],
            "--hidden-rays",
        ),
        (
            vec!["--remove-hidden", "parts", "--hidden-directions", "0"],
            "--hidden-directions",
        ),
    ]);
}

/// A real motor assembly: what removal takes out is never visible, and it reports it.
#[test]
fn a_real_assembly_loses_nothing_visible() {
    let Some(step) = shared("hidden_real_assembly", "assemblies/as1_motor.step") else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let (whole, pruned) = (tmp.path().join("whole.glb"), tmp.path().join("pruned.glb"));
    convert_json(tmp.path(), &step, &whole, &[]);
    let hidden = convert_json(tmp.path(), &step, &pruned, &["--remove-hidden", "faces"]);
    let before = hidden["triangles_before"].as_u64().unwrap();
    let after = hidden["triangles_after"].as_u64().unwrap();
    assert!(after <= before, "{hidden}");
    eprintln!(
        "as1_motor: {} of {} occurrences and {} faces hidden, triangles {before} -> {after}",
        hidden["hidden_occurrences"].as_array().unwrap().len(),
        hidden["occurrences_before"],
        hidden["hidden_faces"],
    );
    nothing_visible_went("hidden_real_assembly", &whole, &pruned);
}
