//! The output's structure (`--merge by-material|all`, `--merge-depth`, `--flatten`,
//! `--split-by-face-colour`): the file draws the same surface (trimesh's depth images from 26
//! directions, unchanged), with the draw calls, nodes and meshes the report gives, read back by
//! the Khronos validator, the `gltf` crate, ufbx and our UV measure (numpy).

use cadmesh_tests::readers::{self, glb_json};
use cadmesh_tests::{assert_convert_refuses, convert_report, fixture, shared};
use serde_json::Value;
use std::path::Path;

/// Converts with `--json` and answers the report's `export.structure` (null without a step).
fn convert_json(data: &Path, step: &Path, out: &Path, extra: &[&str]) -> Value {
    convert_report(data, step, out, extra)["export"]["structure"].clone()
}

/// Asserts that `after` draws exactly what `before` draws, by trimesh's depth images.
fn same_surface(test: &str, before: &Path, after: &Path) {
    if let Some(depth) = readers::visible_depth(test, before, after) {
        assert_eq!(depth["differing"], 0, "{test}: {depth}");
        assert!(depth["rays"].as_u64().unwrap() > 20_000, "{depth}");
    }
}

fn valid(test: &str, glb: &Path) {
    if let Some(report) = readers::gltf_validator(test, glb) {
        assert_eq!(report["errors"], 0, "{test}: {report}");
    }
}

/// Draw calls as the file has them at full detail: each node's mesh's primitives, the
/// coarser levels' nodes (`MSFT_lod` alternates) not counted.
fn draw_calls(json: &Value) -> u64 {
    let primitives = |m: &Value| {
        json["meshes"][m.as_u64().unwrap() as usize]["primitives"]
            .as_array()
            .unwrap()
            .len() as u64
    };
    let nodes = json["nodes"].as_array().unwrap();
    let alternates: Vec<u64> = nodes
        .iter()
        .filter_map(|n| n["extensions"]["MSFT_lod"]["ids"].as_array())
        .flatten()
        .filter_map(Value::as_u64)
        .collect();
    nodes
        .iter()
        .enumerate()
        .filter(|(i, _)| !alternates.contains(&(*i as u64)))
        .filter_map(|(_, n)| n.get("mesh"))
        .map(primitives)
        .sum()
}

#[test]
fn merging_by_material_draws_each_material_once_and_the_same_surface() {
    let tmp = tempfile::tempdir().unwrap();
    let step = fixture("bracket_assembly.step");
    let (plain, merged) = (tmp.path().join("plain.glb"), tmp.path().join("merged.glb"));
    assert_eq!(convert_json(tmp.path(), &step, &plain, &[]), Value::Null);
    let r = convert_json(tmp.path(), &step, &merged, &["--merge", "by-material"]);

    let (before, after) = (glb_json(&plain), glb_json(&merged));
    let materials = after["materials"].as_array().unwrap().len() as u64;
    assert_eq!(
        r["draw_calls"],
        serde_json::json!([draw_calls(&before), materials])
    );
    assert_eq!(draw_calls(&after), materials);
    assert!(materials >= 3 && materials < draw_calls(&before), "{r}");
    // One root, a child per material, each with one single-primitive mesh.
    assert_eq!(
        after["nodes"].as_array().unwrap().len() as u64,
        1 + materials
    );
    assert_eq!(r["triangles"][0], r["triangles"][1]);
    valid("merge_by_material", &merged);
    same_surface("merge_by_material", &plain, &merged);
}

#[test]
fn merging_all_keeps_uv_charts_apart_in_one_atlas() {
    let tmp = tempfile::tempdir().unwrap();
    let step = fixture("bracket_assembly.step");
    let (plain, merged) = (tmp.path().join("plain.glb"), tmp.path().join("all.glb"));
    assert_eq!(convert_json(tmp.path(), &step, &plain, &[]), Value::Null);
    let r = convert_json(tmp.path(), &step, &merged, &["--merge", "all"]);
    assert_eq!(r["meshes"][1], 1, "{r}");
    valid("merge_all", &merged);
    same_surface("merge_all", &plain, &merged);

    let Some(uv) = readers::uv_metrics("merge_all", &merged, 1024, "TEXCOORD_0") else {
        return;
    };
    let plain_uv = readers::uv_metrics("merge_all", &plain, 1024, "TEXCOORD_0").unwrap();
    let (_, m) = uv.as_object().unwrap().iter().next().unwrap();
    // Every occurrence's charts, each its own island: as many as the parts' charts summed over
    // the occurrences (the plain file holds each part once; the glTF says how often it shows).
    let json = glb_json(&plain);
    let mut expected = 0;
    for n in json["nodes"].as_array().unwrap() {
        if let Some(mesh) = n.get("mesh") {
            let name = json["meshes"][mesh.as_u64().unwrap() as usize]["name"]
                .as_str()
                .unwrap();
            expected += plain_uv[name]["charts"].as_u64().unwrap();
        }
    }
    assert_eq!(m["charts"].as_u64().unwrap(), expected, "{m}");
    assert_eq!(m["overlapping_pairs"], 0, "{m}");
    assert_eq!(m["flipped"], 0, "{m}");
    assert_eq!(m["mirrored"], 0, "{m}");
    let uv_max = m["uv_max"].as_array().unwrap();
    assert!(uv_max.iter().all(|x| x.as_f64().unwrap() <= 1.0), "{m}");
    // One density: the stretch stays what the parts had.
    assert!(m["stretch_l2"].as_f64().unwrap() < 1.1, "{m}");
}

#[test]
fn flattening_puts_every_occurrence_under_one_root() {
    let tmp = tempfile::tempdir().unwrap();
    let step = fixture("bracket_assembly.step");
    let (plain, flat) = (tmp.path().join("plain.glb"), tmp.path().join("flat.glb"));
    assert_eq!(convert_json(tmp.path(), &step, &plain, &[]), Value::Null);
    let r = convert_json(tmp.path(), &step, &flat, &["--flatten"]);
    let json = glb_json(&flat);
    let nodes = json["nodes"].as_array().unwrap();
    let roots = json["scenes"][0]["nodes"].as_array().unwrap();
    assert_eq!(roots.len(), 1);
    let root = &nodes[roots[0].as_u64().unwrap() as usize];
    let children = root["children"].as_array().unwrap();
    assert_eq!(
        children.len() + 1,
        nodes.len(),
        "only the root and the parts"
    );
    assert!(children
        .iter()
        .all(|c| nodes[c.as_u64().unwrap() as usize].get("mesh").is_some()));
    // Instancing kept: as many meshes as before.
    assert_eq!(r["meshes"][0], r["meshes"][1]);
    valid("flatten", &flat);
    same_surface("flatten", &plain, &flat);
}

#[test]
fn splitting_by_face_colour_gives_each_colour_its_own_mesh_in_fbx_too() {
    let tmp = tempfile::tempdir().unwrap();
    let step = fixture("bracket_assembly.step");
    let (plain, split) = (tmp.path().join("plain.glb"), tmp.path().join("split.glb"));
    assert_eq!(convert_json(tmp.path(), &step, &plain, &[]), Value::Null);
    let r = convert_json(tmp.path(), &step, &split, &["--split-by-face-colour"]);
    // The bearing block has a red face on an orange body: it becomes two meshes.
    assert_eq!(
        r["meshes"][1].as_u64(),
        r["meshes"][0].as_u64().map(|m| m + 1),
        "{r}"
    );
    assert_eq!(r["draw_calls"][0], r["draw_calls"][1]);
    let json = glb_json(&split);
    for m in json["meshes"].as_array().unwrap() {
        assert_eq!(m["primitives"].as_array().unwrap().len(), 1, "{m}");
    }
    valid("split_by_face_colour", &split);
    same_surface("split_by_face_colour", &plain, &split);

    let fbx = tmp.path().join("split.fbx");
    convert_json(tmp.path(), &step, &fbx, &["--split-by-face-colour"]);
    if let Some(read) = readers::ufbx("split_by_face_colour", &fbx) {
        let meshes = read["meshes"].as_array().unwrap();
        assert_eq!(
            meshes.len() as u64,
            r["meshes"][1].as_u64().unwrap(),
            "{read}"
        );
        let pieces: Vec<&Value> = read["nodes"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|n| n["name"].as_str().unwrap().starts_with("Bearing block_"))
            .collect();
        assert_eq!(pieces.len(), 2, "{read}");
        assert!(pieces
            .iter()
            .all(|n| n["materials"].as_array().unwrap().len() == 1));
    }
}

#[test]
fn a_real_assembly_merged_per_sub_assembly_draws_the_same() {
    let Some(step) = shared("merge_real", "assemblies/as1-oc-214.stp") else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let (plain, merged) = (tmp.path().join("plain.glb"), tmp.path().join("merged.glb"));
    assert_eq!(convert_json(tmp.path(), &step, &plain, &[]), Value::Null);
    let r = convert_json(
        tmp.path(),
        &step,
        &merged,
        &[
            "--merge",
            "by-material",
            "--merge-depth",
            "1",
            "--lods",
            "2",
        ],
    );
    let after = glb_json(&merged);
    assert_eq!(r["draw_calls"][1].as_u64(), Some(draw_calls(&after)), "{r}");
    assert!(
        r["draw_calls"][1].as_u64() < r["draw_calls"][0].as_u64(),
        "{r}"
    );
    assert_eq!(r["triangles"][0], r["triangles"][1]);
    valid("merge_real", &merged);
    same_surface("merge_real", &plain, &merged);
}

#[test]
fn structure_flags_that_cannot_apply_are_refused_by_name() {
    assert_convert_refuses(&[
        (vec!["--merge-depth", "1"], "--merge-depth"),
        (
            vec!["--merge", "all", "--merge-depth", "2", "--flatten"],
            "--merge-depth",
        ),
        (vec!["--merge", "some"], "--merge"),
    ]);
}
