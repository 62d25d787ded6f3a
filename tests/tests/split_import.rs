//! Import part by part, as a user runs it: `cadmesh --read parts` reads each part of the file
//! in a worker process and gives the scene `--read whole` gives; a part whose read crashes its
//! worker is left out by name and the rest is kept; a file that cannot be split says why.

use cadmesh_engine::part21::{self, Index};
use cadmesh_tests::{cadmesh_bin, fixture, path, run, shared, stderr};
use serde_json::Value;
use std::path::Path;
use std::process::Command;

fn inspect(file: &Path, mode: &str) -> Value {
    let data = tempfile::tempdir().unwrap();
    let out = run(&[
        "--data-dir",
        path(data.path()),
        "--read",
        mode,
        "inspect",
        path(file),
        "--json",
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    serde_json::from_slice(&out.stdout).unwrap()
}

/// What must be the same whichever way the file was read.
fn scene_view(v: &Value) -> Value {
    let mut v = v.clone();
    let o = v.as_object_mut().unwrap();
    // The reader, and the translator's messages (entities named alike, but each part's read
    // has its own).
    o.remove("reader");
    o.remove("warnings");
    // Part ids hash the kernel's label of the part ("0:1:1:3" whole, "#12" by parts).
    for part in o["parts"].as_array_mut().unwrap() {
        part.as_object_mut().unwrap().remove("id");
    }
    strip_ids(&mut o["tree"]);
    v
}

fn strip_ids(v: &mut Value) {
    match v {
        Value::Object(o) => {
            o.remove("part_id");
            o.remove("part");
            o.values_mut().for_each(strip_ids);
        }
        Value::Array(a) => a.iter_mut().for_each(strip_ids),
        _ => {}
    }
}

#[test]
fn a_file_read_by_parts_is_the_scene_read_whole() {
    for file in ["bracket_assembly.step", "enclosures.step"] {
        let parts = inspect(&fixture(file), "parts");
        let whole = inspect(&fixture(file), "whole");
        let reader = parts["reader"].as_str().unwrap();
        assert!(reader.starts_with("split into "), "{file}: {reader}");
        assert!(
            whole["reader"]
                .as_str()
                .unwrap()
                .starts_with("whole file: "),
            "{file}: {}",
            whole["reader"]
        );
        assert_eq!(scene_view(&parts), scene_view(&whole), "{file}");
    }
}

#[test]
fn a_part_that_crashes_its_worker_is_left_out_by_name() {
    let file = fixture("bracket_assembly.step");
    let data = std::fs::read(&file).unwrap();
    let index = Index::scan(&data).unwrap();
    let parts = part21::parts(&data, &index).unwrap();
    let tree = part21::tree(&data, &index).unwrap();
    let victim = parts[0].definition;
    let name = tree
        .iter()
        .find(|n| n.definition == victim)
        .map(|n| String::from_utf16_lossy(&n.product.name))
        .unwrap();
    let dir = tempfile::tempdir().unwrap();
    // The workers abort (SIGABRT, as a kernel crash ends them) reading that part's document.
    let out = Command::new(cadmesh_bin())
        .env("CADMESH_FAULT_CRASH_READING", format!("part #{victim}"))
        .args(["--data-dir", path(dir.path()), "--read", "parts", "--quiet"])
        .args(["inspect", path(&file), "--json"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    let scene: Value = serde_json::from_slice(&out.stdout).unwrap();
    let warnings: Vec<&str> = scene["warnings"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(Value::as_str)
        .collect();
    let expected = format!("part '{name}' (PRODUCT_DEFINITION #{victim}) could not be read");
    let said = warnings.iter().find(|w| w.starts_with(&expected));
    assert!(
        said.is_some_and(|w| w.contains("crashed (signal 6)")),
        "{warnings:#?}"
    );
    // Every other part is there.
    let whole = inspect(&file, "whole");
    let names = |v: &Value| -> Vec<String> {
        let mut n: Vec<String> = v["parts"]
            .as_array()
            .unwrap()
            .iter()
            .map(|p| p["name"].as_str().unwrap().to_owned())
            .collect();
        n.sort();
        n
    };
    let mut expected = names(&whole);
    let at = expected.iter().position(|n| *n == name).unwrap();
    expected.remove(at);
    assert_eq!(names(&scene), expected);
}

#[test]
fn a_file_that_cannot_be_split_says_why() {
    let Some(file) = shared(
        "a_file_that_cannot_be_split_says_why",
        "parts/nist_ftc_08_asme1_ap242-e1-tg.stp",
    ) else {
        return;
    };
    let scene = inspect(&file, "parts");
    assert_eq!(
        scene["reader"],
        "whole file: it holds tessellated geometry (COMPLEX_TRIANGULATED_FACE #141)"
    );
    // A small file with `auto` is read whole, and says so.
    let scene = inspect(&fixture("bracket_assembly.step"), "auto");
    let reader = scene["reader"].as_str().unwrap();
    assert!(reader.starts_with("whole file: smaller than"), "{reader}");
}
