//! Inputs besides STEP: IGES through OCCT's IGESCAFControl_Reader and OCCT's own BREP, told
//! apart by content, checked against the counts an independent reader (OCP 8.0) gave in
//! `../shared/fixtures/MANIFEST.md`.

use cadmesh_tests::{inspect, path, run, shared, stderr};
use serde_json::Value;

/// Faces and solids over every occurrence of every part.
fn totals(report: &Value) -> (u64, u64) {
    let parts = report["parts"].as_array().unwrap();
    parts.iter().fold((0, 0), |(f, s), p| {
        let n = p["instances"].as_u64().unwrap();
        (
            f + n * p["faces"].as_u64().unwrap(),
            s + n * p["solids"].as_u64().unwrap(),
        )
    })
}

#[test]
fn brep_files_import_as_one_part_with_the_manifests_faces_and_solids() {
    let test = "brep_files_import_as_one_part_with_the_manifests_faces_and_solids";
    // (file, solids, faces) from ../shared/fixtures/MANIFEST.md.
    let expected = [
        ("Axis_of_bearing.brep", 18, 63),
        ("CrankArm.brep", 2, 53),
        ("MODERN_Sink_1.brep", 3, 170),
        ("Motor-c.brep", 17, 223),
        ("Pump_Nut.brep", 1, 25),
        ("bottle.brep", 1, 71),
    ];
    let dir = tempfile::tempdir().unwrap();
    for (name, solids, faces) in expected {
        let Some(file) = shared(test, &format!("../brep/{name}")) else {
            return;
        };
        let report = inspect(&file, dir.path());
        assert_eq!(report["counts"]["prototypes"], 1, "{name}: {report}");
        assert_eq!(totals(&report), (faces, solids), "{name}");
        assert!(
            report["counts"]["triangles"].as_u64().unwrap() > 0,
            "{name}: meshed"
        );
        // Named after the file; millimetres, as OCCT writes BREP.
        let part = &report["parts"][0]["name"];
        assert_eq!(part, name.trim_end_matches(".brep"), "{name}");
        assert_eq!(report["unit_to_meter"], 0.001, "{name}");
    }
}

#[test]
fn iges_files_import_with_the_manifests_faces_and_colours() {
    let test = "iges_files_import_with_the_manifests_faces_and_colours";
    // (file, faces, colours) from ../shared/fixtures/MANIFEST.md.
    let expected = [
        ("bearing.iges", 213, 0),
        ("hammer.iges", 45, 0),
        ("as1_motor.igs", 383, 5),
        ("trj6_pm4-ec-203.igs", 840, 7),
    ];
    let dir = tempfile::tempdir().unwrap();
    for (name, faces, colours) in expected {
        let Some(file) = shared(test, &format!("../iges/{name}")) else {
            return;
        };
        let report = inspect(&file, dir.path());
        assert_eq!(totals(&report).0, faces, "{name}");
        assert!(
            report["counts"]["materials"].as_u64().unwrap() >= colours,
            "{name}: {}",
            report["materials"]
        );
        assert!(
            report["counts"]["triangles"].as_u64().unwrap() > 0,
            "{name}"
        );
    }
    // The motor as IGES and as STEP: the same faces (the IGES was written from the STEP).
    if let Some(step) = shared(test, "assemblies/as1_motor.step") {
        let from_step = inspect(&step, dir.path());
        assert_eq!(totals(&from_step).0, 383);
    }
}

#[test]
fn an_iges_file_of_curves_only_is_refused_as_having_no_geometry() {
    let test = "an_iges_file_of_curves_only_is_refused_as_having_no_geometry";
    let Some(file) = shared(test, "../iges/curve_geom_plate.igs") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let out = run(&[
        "--data-dir",
        path(dir.path()),
        "inspect",
        path(&file),
        "--json",
    ]);
    assert_eq!(out.status.code(), Some(3), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("curve_geom_plate.igs"),
        "{}",
        stderr(&out)
    );
}

#[test]
fn a_truncated_brep_is_an_input_error_naming_the_file() {
    let test = "a_truncated_brep_is_an_input_error_naming_the_file";
    let Some(file) = shared(test, "../brep/bottle.brep") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let bytes = std::fs::read(&file).unwrap();
    let cut = dir.path().join("cut.brep");
    std::fs::write(&cut, &bytes[..bytes.len() / 3]).unwrap();
    let out = run(&[
        "--data-dir",
        path(&dir.path().join("data")),
        "inspect",
        path(&cut),
    ]);
    assert_eq!(out.status.code(), Some(3), "{}", stderr(&out));
    assert!(stderr(&out).contains("cut.brep"), "{}", stderr(&out));
}
