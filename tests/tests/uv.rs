//! UVs on real parts: every part gets them, with no flipped triangles, no overlaps and no
//! mirrored charts; developable faces unroll without stretch; merging and repacking keep the
//! invariants. Checked by cadmesh's own report and by an independent measurer on the .glb.

use cadmesh_tests::{fixture, path, readers, run, shared, stderr};
use serde_json::Value;
use std::path::Path;

fn uv_json(data: &Path, file: &Path, extra: &[&str]) -> Value {
    let mut args = vec!["--data-dir", path(data), "uv", path(file), "--json"];
    args.extend_from_slice(extra);
    let o = run(&args);
    assert!(o.status.success(), "uv {}: {}", file.display(), stderr(&o));
    serde_json::from_slice(&o.stdout).expect("uv --json prints JSON")
}

/// `uv --json` of a file of `../shared/fixtures/step`, in a fresh cache; `None` (the test
/// skipped, and saying so) without `../shared`.
fn shared_uv_json(test: &str, file: &str) -> Option<Value> {
    let step = shared(test, file)?;
    let data = tempfile::tempdir().unwrap();
    Some(uv_json(data.path(), &step, &[]))
}

/// The part of a `uv --json` report named `name`.
fn part_named<'a>(report: &'a Value, name: &str) -> &'a Value {
    report["parts"]
        .as_array()
        .unwrap()
        .iter()
        .find(|p| p["name"] == name)
        .unwrap_or_else(|| panic!("no part {name}"))
}

/// The invariants every part's UVs must keep, by cadmesh's own measure.
fn assert_sound(file: &str, part: &Value) {
    let m = &part["metrics"];
    let name = &part["name"];
    assert!(
        m["charts"].as_u64().unwrap() > 0,
        "{file} {name}: no charts"
    );
    assert_eq!(m["flipped"], 0, "{file} {name}: {m}");
    assert_eq!(m["overlapping_pairs"], 0, "{file} {name}: {m}");
    assert_eq!(m["mirrored"], 0, "{file} {name}: {m}");
    assert!(
        m["utilization"].as_f64().unwrap() > 0.05,
        "{file} {name}: {m}"
    );
    let faces = part["face_charts"].as_array().unwrap();
    let triangles = part["triangle_charts"].as_array().unwrap();
    assert!(
        !triangles.is_empty(),
        "{file} {name}: no triangle has a chart"
    );
    let charts = m["charts"].as_u64().unwrap();
    assert!(triangles.iter().all(|c| c.as_u64().unwrap() < charts));
    assert!(faces.iter().any(|c| !c.as_array().unwrap().is_empty()));
}

#[test]
fn real_parts_get_uvs_without_flips_overlaps_or_mirrors() {
    let test = "real_parts_get_uvs_without_flips_overlaps_or_mirrors";
    let data = tempfile::tempdir().unwrap();
    let out = tempfile::tempdir().unwrap();
    for file in [
        "parts/screw.step",
        "parts/rounded-cube.step",
        "parts/bug27453_nx9_piattello.stp",
        "parts/bug32596_abc_0_13.step",
        // A B-spline face whose needle triangles flatten thousands of times too long.
        "parts/trj3_s1-al-214.stp",
        "assemblies/as1-oc-214.stp",
        "assemblies/trj6_pm4-ec-203.stp",
        "assemblies/FS_Hotend_Mount_Bambu_X1C.step",
    ] {
        let Some(step) = shared(test, file) else {
            return;
        };
        let report = uv_json(data.path(), &step, &[]);
        let parts = report["parts"].as_array().unwrap();
        assert!(!parts.is_empty(), "{file}");
        for part in parts {
            assert_sound(file, part);
        }
        // The exported file says the same to a reader that shares no code with us.
        let glb = out.path().join("out.glb");
        let o = cadmesh_tests::convert(data.path(), &step, &glb, &[]);
        assert!(o.status.success(), "{file}: {}", stderr(&o));
        if let Some(measured) = readers::uv_metrics(test, &glb, 1024, "TEXCOORD_0") {
            for (name, m) in measured.as_object().unwrap() {
                assert!(!m.is_null(), "{file} {name}: no TEXCOORD_0");
                assert_eq!(m["flipped"], 0, "{file} {name}: {m}");
                assert_eq!(m["overlapping_pairs"], 0, "{file} {name}: {m}");
                assert_eq!(m["mirrored"], 0, "{file} {name}: {m}");
                for k in 0..2 {
                    assert!(
                        m["uv_min"][k].as_f64().unwrap() >= 0.0,
                        "{file} {name}: {m}"
                    );
                    assert!(
                        m["uv_max"][k].as_f64().unwrap() <= 1.0,
                        "{file} {name}: {m}"
                    );
                }
            }
        }
        if let Some(report) = readers::gltf_validator(test, &glb) {
            assert_eq!(report["errors"], 0, "{file}: {report}");
        }
    }
}

#[test]
fn a_face_flattening_left_as_single_triangles_is_unfolded_into_few_charts() {
    // trj3's face 42: its (u, v) degenerates, flattening split it into 361 one-triangle
    // charts and no merge took them (508 charts in the part, xatlas 217). Unfolded across
    // their own edges they are a few stretch-free charts.
    let test = "a_face_flattening_left_as_single_triangles_is_unfolded_into_few_charts";
    let Some(report) = shared_uv_json(test, "parts/trj3_s1-al-214.stp") else {
        return;
    };
    let part = &report["parts"][0];
    assert_sound("trj3", part);
    let charts = part["charts"].as_array().unwrap();
    let singles = charts
        .iter()
        .filter(|c| c["faces"] == serde_json::json!([42]) && c["triangles"] == 1)
        .count();
    assert!(singles <= 40, "{singles} one-triangle charts of face 42");
    assert!(charts.len() <= 217, "{} charts", charts.len());
    assert!(part["metrics"]["utilization"].as_f64().unwrap() >= 0.6);
}

#[test]
fn faces_without_brep_edges_merge_where_their_triangles_meet() {
    // The NIST AP242 part's 272 faces come from the file's tessellated geometry, with no
    // B-rep edges: no two could merge, and it had 272 charts (xatlas 190).
    let test = "faces_without_brep_edges_merge_where_their_triangles_meet";
    let Some(report) = shared_uv_json(test, "parts/nist_ftc_08_asme1_ap242-e1-tg.stp") else {
        return;
    };
    let part = part_named(&report, "SOLID");
    assert_sound("nist", part);
    let charts = part["metrics"]["charts"].as_u64().unwrap();
    assert!(charts <= 190, "{charts} charts");
    assert!(part["metrics"]["utilization"].as_f64().unwrap() >= 0.5);
}

#[test]
fn strips_as_long_as_the_atlas_are_cut_so_rings_and_pulleys_pack_densely() {
    // trj6's glands, flange and pulleys: each has a cylinder's side unrolled into a strip
    // longer than anything else, which one texel density made span the atlas (23 %, 28 %, 22 %
    // and 17 % used before cuts; xatlas reaches 52 %, 53 %, 36 % and 27 %).
    let test = "strips_as_long_as_the_atlas_are_cut_so_rings_and_pulleys_pack_densely";
    let Some(report) = shared_uv_json(test, "assemblies/trj6_pm4-ec-203.stp") else {
        return;
    };
    for (name, at_least) in [
        ("Gland_2", 0.45),
        ("Flange", 0.5),
        ("Pulley_Up", 0.4),
        ("Pulley_Bottom", 0.3),
    ] {
        let part = part_named(&report, name);
        assert_sound("trj6", part);
        let m = &part["metrics"];
        assert!(
            m["utilization"].as_f64().unwrap() >= at_least,
            "{name}: {m}"
        );
        // Cut charts cover one face each, and a face is cut into a few pieces, not confetti.
        let faces = part["face_charts"].as_array().unwrap().len() as u64;
        assert!(
            m["charts"].as_u64().unwrap() <= 2 * faces + 4,
            "{name}: {m}"
        );
    }
}

#[test]
fn planes_and_cylinders_unroll_without_stretch() {
    let test = "planes_and_cylinders_unroll_without_stretch";
    let data = tempfile::tempdir().unwrap();
    let mut files = vec![
        fixture("plate_with_holes.step"),
        fixture("cross_drilled_pin.step"),
    ];
    if let Some(as1) = shared(test, "assemblies/as1-oc-214.stp") {
        files.push(as1);
    }
    let mut checked = 0;
    for file in &files {
        let inspected = cadmesh_tests::inspect(file, data.path());
        let report = uv_json(data.path(), file, &[]);
        for part in report["parts"].as_array().unwrap() {
            let info = cadmesh_tests::find(&inspected["parts"], "id", part["id"].as_str().unwrap());
            let types = info["surface_types"].as_object().unwrap();
            if !types.keys().all(|t| t == "plane" || t == "cylinder") {
                continue;
            }
            for chart in part["charts"].as_array().unwrap() {
                let s = chart["stretch"].as_f64().unwrap();
                assert!(
                    (s - 1.0).abs() < 1e-3,
                    "{}: {} chart {chart}",
                    file.display(),
                    part["name"]
                );
            }
            let m = &part["metrics"];
            assert!(
                (m["stretch_l2"].as_f64().unwrap() - 1.0).abs() < 1e-3,
                "{m}"
            );
            assert!(m["angle_max_deg"].as_f64().unwrap() < 0.5, "{m}");
            checked += 1;
        }
    }
    assert!(checked >= 2, "only {checked} plane/cylinder parts found");
}

#[test]
fn merging_two_adjacent_charts_gives_one_and_repacking_keeps_the_invariants() {
    let data = tempfile::tempdir().unwrap();
    let file = fixture("plate_with_holes.step");
    let before = uv_json(data.path(), &file, &[]);
    let part = &before["parts"][0];
    let id = part["id"].as_str().unwrap().to_owned();
    let charts = part["metrics"]["charts"].as_u64().unwrap();
    // Face 0 is a side of the plate and face 2 its top: they share an edge.
    let chart_of = |p: &Value, face: usize| p["face_charts"][face][0].as_u64().unwrap();
    let (a, b) = (chart_of(part, 0), chart_of(part, 2));
    assert_ne!(a, b);
    let merge = format!("{a},{b}");
    let after = uv_json(data.path(), &file, &["--part", &id, "--merge", &merge]);
    let merged = &after["parts"][0];
    assert_eq!(merged["metrics"]["charts"].as_u64().unwrap(), charts - 1);
    assert_eq!(chart_of(merged, 0), chart_of(merged, 2));
    assert_sound("plate_with_holes.step", merged);
    assert_eq!(merged["uv_edits"]["merges"][0], serde_json::json!([0, 2]));

    // Repack at another resolution and padding: the merge stays, the invariants hold.
    let repacked = uv_json(
        data.path(),
        &file,
        &["--part", &id, "--uv-resolution", "256", "--uv-padding", "6"],
    );
    let repacked = &repacked["parts"][0];
    assert_eq!(repacked["resolution"], 256);
    assert_eq!(repacked["metrics"]["charts"].as_u64().unwrap(), charts - 1);
    assert_sound("plate_with_holes.step", repacked);

    // A merge that cannot flatten (a hole's wall folded into the top) changes nothing.
    let hole = (0..part["face_charts"].as_array().unwrap().len())
        .find(|&f| part["charts"][chart_of(part, f) as usize]["triangles"] == 72)
        .expect("a hole's cylinder");
    let merged_chart = chart_of(repacked, 0);
    let bad = format!("{merged_chart},{}", chart_of(repacked, hole));
    let o = run(&[
        "--data-dir",
        path(data.path()),
        "uv",
        path(&file),
        "--part",
        &id,
        "--merge",
        &bad,
    ]);
    // A merge that would fold is an input that cannot be used as asked: exit 3 embedded, as
    // FAILED_PRECONDITION (also 3) through the daemon.
    assert_eq!(o.status.code(), Some(3), "{}", stderr(&o));
    assert!(stderr(&o).contains("nothing changed"), "{}", stderr(&o));
    let unchanged = uv_json(data.path(), &file, &["--part", &id]);
    assert_eq!(
        unchanged["parts"][0]["metrics"]["charts"].as_u64().unwrap(),
        charts - 1
    );

    // Splitting the merged chart gives the faces back.
    let split = uv_json(
        data.path(),
        &file,
        &[
            "--part",
            &id,
            "--split",
            &chart_of(&unchanged["parts"][0], 0).to_string(),
        ],
    );
    assert_eq!(
        split["parts"][0]["metrics"]["charts"].as_u64().unwrap(),
        charts
    );
    assert_sound("plate_with_holes.step", &split["parts"][0]);
}

#[test]
fn the_atlas_picture_and_the_lightmap_set_are_written() {
    let test = "the_atlas_picture_and_the_lightmap_set_are_written";
    let data = tempfile::tempdir().unwrap();
    let out = tempfile::tempdir().unwrap();
    let file = fixture("bracket_assembly.step");
    let png = out.path().join("atlas.png");
    let o = run(&[
        "--data-dir",
        path(data.path()),
        "uv",
        path(&file),
        "--png",
        path(&png),
        "--png-size",
        "256",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let pictures: Vec<_> = std::fs::read_dir(out.path())
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "png"))
        .collect();
    assert_eq!(pictures.len(), 4, "one picture per part: {pictures:?}");
    for p in &pictures {
        let decoder = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(p).unwrap()));
        let mut reader = decoder.read_info().unwrap();
        let mut buf = vec![0; reader.output_buffer_size()];
        let info = reader.next_frame(&mut buf).unwrap();
        assert_eq!((info.width, info.height), (256, 256));
        let pixels = &buf[..info.buffer_size()];
        let distinct: std::collections::HashSet<&[u8]> = pixels.chunks(3).collect();
        assert!(
            distinct.len() > 3,
            "{}: a picture, not a blank",
            p.display()
        );
    }

    let glb = out.path().join("lightmapped.glb");
    let fbx = out.path().join("lightmapped.fbx");
    for target in [&glb, &fbx] {
        let o = cadmesh_tests::convert(data.path(), &file, target, &["--lightmap", "256"]);
        assert!(o.status.success(), "{}", stderr(&o));
    }
    if let Some(m) = readers::uv_metrics(test, &glb, 256, "TEXCOORD_1") {
        for (name, m) in m.as_object().unwrap() {
            assert!(!m.is_null(), "{name}: no TEXCOORD_1");
            assert_eq!(m["overlapping_pairs"], 0, "{name}: {m}");
            assert_eq!(m["flipped"], 0, "{name}: {m}");
        }
    }
    if let Some(report) = readers::gltf_validator(test, &glb) {
        assert_eq!(report["errors"], 0, "{report}");
    }
    if let Some(fbx) = readers::ufbx(test, &fbx) {
        for mesh in fbx["meshes"].as_array().unwrap() {
            assert_eq!(
                mesh["uv_sets"],
                serde_json::json!(["UVMap", "Lightmap"]),
                "{mesh}"
            );
        }
    }
    // --no-uv writes none.
    let bare = out.path().join("bare.glb");
    let o = cadmesh_tests::convert(data.path(), &file, &bare, &["--no-uv"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let (doc, _, _) = gltf::import(&bare).unwrap();
    for mesh in doc.meshes() {
        for prim in mesh.primitives() {
            assert!(prim.get(&gltf::Semantic::TexCoords(0)).is_none());
        }
    }
}
