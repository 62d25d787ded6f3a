//! CAD metadata from real STEP files: product data, user-defined attributes, material names,
//! layers and validation properties, in `inspect --json`, in glTF node extras (the file passing
//! the Khronos validator) and in FBX user properties (read by ufbx).

use cadmesh_tests::readers::{glb_json, gltf_validator, ufbx};
use cadmesh_tests::{convert, inspect, shared};
use serde_json::Value;

/// The metadata of the first part named `name`.
fn part<'a>(report: &'a Value, name: &str) -> &'a Value {
    let parts = report["parts"].as_array().unwrap();
    &parts
        .iter()
        .find(|p| p["name"] == name)
        .unwrap_or_else(|| panic!("no part {name}: {report}"))["metadata"]
}

fn validation_warnings(report: &Value) -> Vec<String> {
    report["warnings"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(Value::as_str)
        .filter(|w| w.contains("the file states its"))
        .map(str::to_owned)
        .collect()
}

#[test]
fn product_data_layers_and_validation_properties_come_from_the_file() {
    let test = "product_data_layers_and_validation_properties_come_from_the_file";
    let (Some(oc), Some(tu), Some(alias)) = (
        shared(test, "assemblies/as1-oc-214.stp"),
        shared(test, "assemblies/as1-tu-203.stp"),
        shared(test, "parts/trj3_s1-al-214.stp"),
    ) else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let report = inspect(&oc, &dir.path().join("oc"));
    let nut = part(&report, "nut");
    assert_eq!(nut["product id"], "nut", "{nut}");
    assert_eq!(nut["layers"], "256", "{nut}");
    let volume: f64 = nut["validation volume"].as_str().unwrap().parse().unwrap();
    assert!((volume - 664.37).abs() < 0.01, "{nut}");
    // The assembly's own product data is on its node.
    assert_eq!(report["tree"][0]["metadata"]["product id"], "as1");
    assert!(validation_warnings(&report).is_empty(), "{report}");
    // The same assembly from another system agrees with its B-rep once healed (before
    // healing, missing pcurves made the integration 14-95 % off on every part).
    let report = inspect(&tu, &dir.path().join("tu"));
    assert!(validation_warnings(&report).is_empty(), "{report}");
    assert!(part(&report, "plate")["validation volume"].is_string());
    // Alias: product description, definition description, layers of the sub-shapes.
    let report = inspect(&alias, &dir.path().join("alias"));
    let ship = part(&report, "space_ship");
    assert_eq!(ship["product description"], "The Alias Stage", "{ship}");
    assert_eq!(ship["definition description"], "A Studio part", "{ship}");
    assert_eq!(ship["layers"], "main_body, tail_middle, feet", "{ship}");
}

/// A stated centroid is checked against the B-rep's, like volume and area: as1's rod, its
/// centroid moved 50 mm along its axis in a copy of the file, is named in a warning; the
/// unchanged file has none.
#[test]
fn a_stated_centroid_away_from_the_b_rep_s_is_reported() {
    let test = "a_stated_centroid_away_from_the_b_rep_s_is_reported";
    let Some(oc) = shared(test, "assemblies/as1-oc-214.stp") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(&oc).unwrap();
    let stated = "CARTESIAN_POINT('centre point',(0.E+000,0.E+000,99.997966412822)";
    assert_eq!(
        text.matches(stated).count(),
        1,
        "the rod's centroid moved in the fixture"
    );
    let moved = dir.path().join("as1-moved-centroid.stp");
    let edited = text.replace(
        stated,
        "CARTESIAN_POINT('centre point',(0.E+000,0.E+000,149.997966412822)",
    );
    std::fs::write(&moved, edited).unwrap();
    let report = inspect(&moved, &dir.path().join("moved"));
    let warnings = validation_warnings(&report);
    assert_eq!(warnings.len(), 1, "{warnings:?}");
    assert!(
        warnings[0].contains("part 'rod'") && warnings[0].contains("centroid"),
        "{warnings:?}"
    );
    assert!(warnings[0].contains(": 50.0000"), "{warnings:?}");
}

/// An assembly's stated validation properties are checked against its parts' B-reps, summed
/// over every occurrence and placed in its frame. as1's three assemblies agree (from two
/// systems). I-DEAS's dm1 states an assembly centroid that its own parts do not give: the
/// volume-weighted mean of the occurrence centroids and part volumes the same file states is
/// (33.26, 16.95, 50.0) mm — the B-reps' (33.28, 16.97, 50.0) — not the stated
/// (31.91, 14.83, 50.0). And dm1's assembly volume made 10 % larger in a copy of the file is
/// reported too.
#[test]
fn an_assembly_s_validation_properties_are_checked_against_its_parts() {
    let test = "an_assembly_s_validation_properties_are_checked_against_its_parts";
    let (Some(oc), Some(tu), Some(dm1)) = (
        shared(test, "assemblies/as1-oc-214.stp"),
        shared(test, "assemblies/as1-tu-203.stp"),
        shared(test, "assemblies/dm1-id-214.stp"),
    ) else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    for (name, file) in [("oc", &oc), ("tu", &tu)] {
        let report = inspect(file, &dir.path().join(name));
        assert!(
            report["tree"][0]["metadata"]["validation volume"].is_string(),
            "{report}"
        );
        assert!(validation_warnings(&report).is_empty(), "{report}");
    }
    let report = inspect(&dm1, &dir.path().join("dm1"));
    let warnings = validation_warnings(&report);
    assert_eq!(warnings.len(), 1, "{warnings:?}");
    assert!(
        warnings[0].starts_with("assembly 'dm1'")
            && warnings[0].contains("centroid as (31.90526297 14.82546297 50.00001033)")
            && warnings[0].contains("(33.27"),
        "{warnings:?}"
    );
    assert!(!warnings[0].contains("volume"), "{warnings:?}");

    let text = std::fs::read_to_string(&dm1).unwrap();
    let stated = "6.661344319766239),#590";
    assert_eq!(
        text.matches(stated).count(),
        1,
        "dm1's assembly volume in the fixture"
    );
    let larger = dir.path().join("dm1-larger.stp");
    std::fs::write(&larger, text.replace(stated, "7.327478751742863),#590")).unwrap();
    let report = inspect(&larger, &dir.path().join("larger"));
    let warnings = validation_warnings(&report);
    assert!(
        warnings.iter().any(|w| w.starts_with("assembly 'dm1'")
            && w.contains("volume as 120075")
            && w.contains("9.16")),
        "{warnings:?}"
    );
}

#[test]
fn user_attributes_and_materials_of_ap242_files() {
    let test = "user_attributes_and_materials_of_ap242_files";
    let (Some(nist), Some(hotend), Some(creo)) = (
        shared(test, "parts/nist_ftc_08_asme1_ap242-e1-tg.stp"),
        shared(test, "assemblies/FS_Hotend_Mount_Bambu_X1C.step"),
        shared(test, "parts/bug33569_creo_ap242.stp"),
    ) else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let report = inspect(&nist, &dir.path().join("nist"));
    let root = &report["tree"][0]["metadata"];
    assert_eq!(root["PartNumber"], "NIST PMI FTC 08 ASME1", "{root}");
    assert_eq!(root["Revision"], "C", "{root}");
    // Empty values say nothing and are left out.
    assert!(root.get("definition description").is_none(), "{root}");
    let report = inspect(&hotend, &dir.path().join("hotend"));
    let screw = part(&report, "M3x25 BHCS");
    assert_eq!(screw["material"], "Steel", "{screw}");
    assert_eq!(screw["density measure"], "7850", "{screw}");
    // Creo: a multi-body part's material comes through its bodies' shape aspects; its
    // validation properties describe the whole part, not the first body OCCT also puts them on.
    let report = inspect(&creo, &dir.path().join("creo"));
    let multi = &report["tree"][0]["metadata"];
    assert_eq!(multi["product id"], "MULTI", "{multi}");
    assert_eq!(multi["material"], "STAHL_ALLGEMEIN", "{multi}");
    // Creo writes the part's parameters onto the shape-less material product the part is made
    // from (MAKE_FROM_USAGE_OPTION): they are the part's.
    assert_eq!(
        multi["PTC_COMMON_NAME"], "prozessschritte_quader.prt",
        "{multi}"
    );
    assert_eq!(multi["STANDARD_TOL_CLASS"], "ISO 2768-mK", "{multi}");
    assert_eq!(multi["PTC_MASTER_MATERIAL"], "STAHL_ALLGEMEIN", "{multi}");
    assert!(multi["validation volume"].is_string(), "{multi}");
    for p in report["parts"].as_array().unwrap() {
        assert!(p["metadata"].get("validation volume").is_none(), "{p}");
    }
    assert!(validation_warnings(&report).is_empty(), "{report}");
}

#[test]
fn metadata_reaches_gltf_extras_and_fbx_user_properties() {
    let test = "metadata_reaches_gltf_extras_and_fbx_user_properties";
    let Some(oc) = shared(test, "assemblies/as1-oc-214.stp") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let glb = dir.path().join("as1.glb");
    let out = convert(&data, &oc, &glb, &[]);
    assert!(out.status.success(), "{}", cadmesh_tests::stderr(&out));
    let json = glb_json(&glb);
    let nodes = json["nodes"].as_array().unwrap();
    let nut = nodes.iter().find(|n| n["name"] == "nut").unwrap();
    assert_eq!(nut["extras"]["product id"], "nut", "{nut}");
    assert_eq!(nut["extras"]["layers"], "256", "{nut}");
    let root = nodes.iter().find(|n| n["name"] == "as1").unwrap();
    assert_eq!(root["extras"]["product id"], "as1", "{root}");
    if let Some(report) = gltf_validator(test, &glb) {
        assert_eq!(report["errors"], 0, "{report}");
    }
    let fbx = dir.path().join("as1.fbx");
    let out = convert(&data, &oc, &fbx, &[]);
    assert!(out.status.success(), "{}", cadmesh_tests::stderr(&out));
    let Some(read) = ufbx(test, &fbx) else {
        return;
    };
    let nodes = read["nodes"].as_array().unwrap();
    let nut = nodes.iter().find(|n| n["name"] == "nut").unwrap();
    assert_eq!(nut["user_strings"]["product id"], "nut", "{nut}");
    let volume: f64 = nut["user_strings"]["validation volume"]
        .as_str()
        .unwrap()
        .parse()
        .unwrap();
    assert!((volume - 664.37).abs() < 0.01, "{nut}");
}
