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

/// A part as two reads of one assembly must agree on it: name, instances, faces, triangles,
/// colour.
type PartFacts = (String, u64, u64, u64, String);

/// What must agree between two reads of one assembly: counts, the parts, the tree's names.
fn assembly(report: &Value) -> (Value, Vec<PartFacts>, Value) {
    let mut parts: Vec<_> = report["parts"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| {
            (
                p["name"].as_str().unwrap().to_owned(),
                p["instances"].as_u64().unwrap(),
                p["faces"].as_u64().unwrap(),
                p["triangles"].as_u64().unwrap(),
                p["color"].as_str().unwrap_or("").to_owned(),
            )
        })
        .collect();
    parts.sort();
    (report["counts"].clone(), parts, names_of(&report["tree"]))
}

/// The tree with only its names.
fn names_of(tree: &Value) -> Value {
    match tree {
        Value::Array(items) => Value::Array(items.iter().map(names_of).collect()),
        Value::Object(node) => {
            let mut kept = serde_json::Map::new();
            for key in ["name", "children"] {
                if let Some(v) = node.get(key) {
                    kept.insert(key.to_owned(), names_of(v));
                }
            }
            Value::Object(kept)
        }
        other => other.clone(),
    }
}

#[test]
fn a_multi_file_assembly_reads_as_its_single_file_twin_by_path_in_workers_and_zipped() {
    let test = "a_multi_file_assembly_reads_as_its_single_file_twin_by_path_in_workers_and_zipped";
    let (Some(main), Some(single)) = (
        shared(test, "multifile/as1/as1-main.stp"),
        shared(test, "assemblies/as1-oc-214.stp"),
    ) else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let twin = inspect(&single, &dir.path().join("single"));
    let multi = inspect(&main, &dir.path().join("multi"));
    // MANIFEST: 18 leaves, 5 parts, 5 colours, as the single-file as1.
    assert_eq!(multi["counts"]["leaves"], 18, "{multi}");
    assert_eq!(multi["counts"]["prototypes"], 5, "{multi}");
    assert_eq!(multi["counts"]["materials"], 5, "{multi}");
    assert_eq!(assembly(&multi), assembly(&twin));
    // In worker processes the part files travel with the main file.
    let out = run(&[
        "--data-dir",
        path(&dir.path().join("isolated")),
        "--isolate",
        "inspect",
        path(&main),
        "--json",
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let isolated: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(assembly(&isolated), assembly(&twin));
    assert_eq!(isolated["scene_id"], multi["scene_id"]);
    // Zipped by another writer (Python's zipfile), in a folder, beside a file no part names:
    // the same scene.
    let zip = dir.path().join("as1.zip");
    let folder = main.parent().unwrap();
    let script = "import sys, zipfile, pathlib\n\
        z = zipfile.ZipFile(sys.argv[1], 'w', zipfile.ZIP_DEFLATED)\n\
        for f in sorted(pathlib.Path(sys.argv[2]).iterdir()): z.write(f, 'as1/' + f.name)\n\
        z.writestr('as1/README.txt', 'the as1 assembly')\n\
        z.close()\n";
    let made = std::process::Command::new("python3")
        .args(["-c", script, path(&zip), path(folder)])
        .status()
        .unwrap();
    assert!(made.success());
    let zipped = inspect(&zip, &dir.path().join("zipped"));
    assert_eq!(zipped["scene_id"], multi["scene_id"], "{zipped}");
    assert_eq!(assembly(&zipped), assembly(&twin));
}

#[test]
fn a_multi_file_assembly_missing_part_files_names_them_or_imports_the_rest() {
    let test = "a_multi_file_assembly_missing_part_files_names_them_or_imports_the_rest";
    let Some(main) = shared(test, "multifile/as1/as1-main.stp") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let partial = dir.path().join("partial");
    std::fs::create_dir(&partial).unwrap();
    for f in [
        "as1-main.stp",
        "as1-nut.stp",
        "as1-rod.stp",
        "as1-plate.stp",
    ] {
        std::fs::copy(main.with_file_name(f), partial.join(f)).unwrap();
    }
    let partial_main = partial.join("as1-main.stp");
    let data = dir.path().join("data");
    let out = run(&["--data-dir", path(&data), "inspect", path(&partial_main)]);
    assert_eq!(out.status.code(), Some(3), "{}", stderr(&out));
    for name in ["as1-main.stp", "as1-bolt.stp", "as1-l-bracket.stp"] {
        assert!(stderr(&out).contains(name), "{name}: {}", stderr(&out));
    }
    assert!(!stderr(&out).contains("as1-nut.stp"), "{}", stderr(&out));
    let out = run(&[
        "--data-dir",
        path(&data),
        "inspect",
        "--allow-missing-refs",
        path(&partial_main),
        "--json",
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let report: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(report["counts"]["leaves"], 18, "{report}");
    let meshed: Vec<&str> = report["parts"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|p| p["faces"].as_u64().unwrap() > 0)
        .map(|p| p["name"].as_str().unwrap())
        .collect();
    assert_eq!(meshed.len(), 3, "nut, rod and plate: {report}");
    let warnings = report["warnings"].to_string();
    assert!(
        warnings.contains("as1-bolt.stp") && warnings.contains("as1-l-bracket.stp"),
        "{warnings}"
    );
    // The parts arriving later make another scene: the key covers every file.
    for f in ["as1-bolt.stp", "as1-l-bracket.stp"] {
        std::fs::copy(main.with_file_name(f), partial.join(f)).unwrap();
    }
    let whole = inspect(&partial_main, &data);
    assert_ne!(whole["scene_id"], report["scene_id"]);
    assert_eq!(whole["counts"]["prototypes"], 5);
}

#[test]
fn a_reference_out_of_its_directory_is_refused_naming_the_entity() {
    let test = "a_reference_out_of_its_directory_is_refused_naming_the_entity";
    let Some(main) = shared(test, "multifile/as1/as1-main.stp") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(&main).unwrap();
    let bad = dir.path().join("main.stp");
    std::fs::write(
        &bad,
        text.replace(
            "DOCUMENT_FILE('as1-nut.stp'",
            "DOCUMENT_FILE('../as1-nut.stp'",
        ),
    )
    .unwrap();
    let out = run(&[
        "--data-dir",
        path(&dir.path().join("data")),
        "inspect",
        path(&bad),
    ]);
    assert_eq!(out.status.code(), Some(3), "{}", stderr(&out));
    let message = stderr(&out);
    assert!(
        message.contains("main.stp")
            && message.contains("#259")
            && message.contains("../as1-nut.stp"),
        "{message}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_daemon_reads_a_multi_file_assembly_by_path_and_from_the_clis_upload_alike() {
    use cadmesh_tests::daemon::{import_path, Daemon};
    let test = "the_daemon_reads_a_multi_file_assembly_by_path_and_from_the_clis_upload_alike";
    let Some(main) = shared(test, "multifile/as1/as1-main.stp") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().canonicalize().unwrap();
    let allowed = root.join("allowed");
    std::fs::create_dir(&allowed).unwrap();
    cadmesh_tests::copy_files(main.parent().unwrap(), &allowed);
    let daemon = Daemon::start(&root.join("data"), &["--allow-dir", path(&allowed)]);
    let mut c = daemon.client().await;
    let by_path = import_path(&mut c, &allowed.join("as1-main.stp"))
        .await
        .unwrap();
    assert_eq!(by_path.parts.len(), 5);
    // The parts' metadata over the API (from the part files and the main file).
    let nut = by_path.parts.iter().find(|p| p.name == "nut").unwrap();
    let entry = |key: &str| {
        nut.metadata
            .iter()
            .find(|m| m.key == key)
            .map(|m| m.value.clone())
    };
    assert_eq!(entry("product id").as_deref(), Some("nut"), "{nut:?}");
    assert!(entry("validation volume").is_some(), "{nut:?}");
    let top = &by_path.nodes[0];
    assert!(
        top.metadata
            .iter()
            .any(|m| m.key == "product id" && m.value == "as1"),
        "{top:?}"
    );
    // The CLI uploads the main file and its part files as one zip (the daemon may not read
    // where the CLI's files are): the same content, so the same scene.
    let elsewhere = root.join("elsewhere");
    std::fs::create_dir(&elsewhere).unwrap();
    cadmesh_tests::copy_files(&allowed, &elsewhere);
    let elsewhere_main = elsewhere.join("as1-main.stp");
    let out = run(&["--server", &daemon.url, "import", path(&elsewhere_main)]);
    assert!(out.status.success(), "{}", stderr(&out));
    let printed = String::from_utf8_lossy(&out.stdout);
    assert!(
        printed.contains(&format!("scene {}", by_path.scene_id)),
        "{printed}"
    );
    // A part file missing by path is NOT_FOUND naming it; a part file that is a hard link
    // (perhaps to a file outside the allowed directory) is refused.
    std::fs::remove_file(allowed.join("as1-bolt.stp")).unwrap();
    let e = import_path(&mut c, &allowed.join("as1-main.stp"))
        .await
        .unwrap_err();
    assert_eq!(e.code(), tonic::Code::NotFound, "{e:?}");
    assert!(e.message().contains("as1-bolt.stp"), "{e:?}");
    std::fs::hard_link(elsewhere.join("as1-bolt.stp"), allowed.join("as1-bolt.stp")).unwrap();
    let e = import_path(&mut c, &allowed.join("as1-main.stp"))
        .await
        .unwrap_err();
    assert_eq!(e.code(), tonic::Code::PermissionDenied, "{e:?}");
    assert!(
        e.message().contains("as1-bolt.stp") && e.message().contains("hard link"),
        "{e:?}"
    );
}
