//! End-to-end tests on real STEP files written by real CAD systems (`../shared/fixtures/step`,
//! see its MANIFEST.md). Each test reports itself as skipped, by name, when they are absent.

use cadmesh_engine::engine::{Engine, Limits};
use cadmesh_engine::import::ImportOptions;
use cadmesh_engine::progress::Progress;
use cadmesh_engine::store::Store;
use cadmesh_occt::OcctKernel;
use cadmesh_tests::{convert, inspect, manifest_counts, readers, shared, stderr};
use serde_json::Value;
use std::collections::BTreeMap;
use std::sync::Arc;

const FILES: &[&str] = &[
    "assemblies/as1-oc-214.stp",
    "assemblies/as1-tu-203.stp",
    "assemblies/as1_pe_203.stp",
    "assemblies/dm1-id-214.stp",
    "assemblies/as1_motor.step",
    "assemblies/mayo_issue332.stp",
    "assemblies/trj6_pm4-ec-203.stp",
    "assemblies/Hall_Effect_XY_Endstop.step",
    "assemblies/FS_Hotend_Mount_Bambu_X1C.step",
    "parts/STS3215_03a.step",
    "parts/bug27453_nx9_piattello.stp",
    "parts/bug32596_abc_0_13.step",
    "parts/bug33398_sw2012_valve.step",
    "parts/bug33569_creo_ap242.stp",
    "parts/nist_ftc_08_asme1_ap242-e1-tg.stp",
    "parts/rounded-cube.step",
    "parts/screw.step",
    "parts/trj3_s1-al-214.stp",
    "parts/trj8_k1-db-214.stp",
    "parts/upper_leg_module_shell_base.STEP",
];

fn tree_names(tree: &Value, out: &mut BTreeMap<String, usize>) {
    for n in tree.as_array().into_iter().flatten() {
        *out.entry(n["name"].as_str().unwrap_or_default().to_owned())
            .or_default() += 1;
        tree_names(&n["children"], out);
    }
}

fn count_meshed_leaves(tree: &Value, tris: &BTreeMap<String, u64>, out: &mut u64) {
    for n in tree.as_array().into_iter().flatten() {
        if let Some(part) = n["part"].as_str() {
            if tris[part] > 0 {
                *out += 1;
            }
        }
        count_meshed_leaves(&n["children"], tris, out);
    }
}

#[test]
fn counts_equal_the_xcaf_document_and_survive_export() {
    let test = "counts_equal_the_xcaf_document_and_survive_export";
    let data = tempfile::tempdir().unwrap();
    let out = tempfile::tempdir().unwrap();
    for rel in FILES {
        let Some(step) = shared(test, rel) else {
            return;
        };
        let file = rel.rsplit('/').next().unwrap();
        let (leaves, protos, colours) = manifest_counts(file).expect("file listed in MANIFEST.md");
        let j = inspect(&step, data.path());
        assert_eq!(j["counts"]["leaves"], leaves, "{file}: leaf occurrences");
        assert_eq!(j["counts"]["prototypes"], protos, "{file}: distinct parts");
        assert_eq!(j["counts"]["materials"], colours, "{file}: colours");
        let mut names = BTreeMap::new();
        tree_names(&j["tree"], &mut names);
        let part_tris: BTreeMap<String, u64> = j["parts"]
            .as_array()
            .unwrap()
            .iter()
            .map(|p| {
                (
                    p["id"].as_str().unwrap().to_owned(),
                    p["triangles"].as_u64().unwrap(),
                )
            })
            .collect();
        let meshed = part_tris.values().filter(|&&t| t > 0).count();
        // Leaves whose part has triangles: some CAD systems add empty bodies (Pro/E writes a
        // COMPOUND of construction geometry beside each solid), which stay as empty nodes.
        let mut meshed_leaves = 0u64;
        count_meshed_leaves(&j["tree"], &part_tris, &mut meshed_leaves);

        let fbx = out.path().join(format!("{file}.fbx"));
        let glb = out.path().join(format!("{file}.glb"));
        for o in [&fbx, &glb] {
            let r = convert(data.path(), &step, o, &[]);
            assert!(r.status.success(), "{file}: {}", stderr(&r));
        }

        let f = readers::fbx(&fbx);
        assert_eq!(
            f.models.len() as u64,
            j["counts"]["nodes"].as_u64().unwrap(),
            "{file}: FBX models"
        );
        let mesh_models = f.models.iter().filter(|m| m.geometry.is_some()).count() as u64;
        assert_eq!(
            mesh_models, meshed_leaves,
            "{file}: FBX models with geometry"
        );
        assert_eq!(
            f.geometries.len(),
            meshed,
            "{file}: one FBX geometry per prototype"
        );
        let mut fbx_names = BTreeMap::new();
        for m in &f.models {
            *fbx_names.entry(m.name.clone()).or_default() += 1;
        }
        assert_eq!(fbx_names, names, "{file}: FBX node names");

        let g = readers::glb(&glb);
        assert_eq!(
            g.nodes.len() as u64,
            j["counts"]["nodes"].as_u64().unwrap(),
            "{file}: glTF nodes"
        );
        assert_eq!(
            g.nodes.iter().filter(|n| n.1.is_some()).count() as u64,
            meshed_leaves,
            "{file}: glTF mesh nodes"
        );
        let mut glb_names = BTreeMap::new();
        for n in &g.nodes {
            *glb_names.entry(n.0.clone()).or_default() += 1;
        }
        assert_eq!(glb_names, names, "{file}: glTF node names");
        let total: u64 = g
            .nodes
            .iter()
            .filter_map(|n| n.1)
            .map(|m| g.mesh_triangles[m] as u64)
            .sum();
        assert_eq!(
            total,
            j["counts"]["triangles"].as_u64().unwrap(),
            "{file}: triangles in the scene"
        );

        if let Some(report) = readers::gltf_validator(test, &glb) {
            assert_eq!(report["errors"], 0, "{file}: {report}");
        }
        if let Some(u) = readers::ufbx(test, &fbx) {
            assert_eq!(
                u["nodes"].as_array().unwrap().len() as u64,
                j["counts"]["nodes"].as_u64().unwrap(),
                "{file}: ufbx nodes"
            );
            let instances: u64 = u["meshes"]
                .as_array()
                .unwrap()
                .iter()
                .map(|m| m["instances"].as_u64().unwrap())
                .sum();
            assert_eq!(instances, meshed_leaves, "{file}: ufbx mesh instances");
        }
    }
}

#[test]
fn raw_utf8_cyrillic_names_of_the_solidworks_valve_are_decoded() {
    let Some(step) = shared(
        "raw_utf8_cyrillic_names_of_the_solidworks_valve_are_decoded",
        "parts/bug33398_sw2012_valve.step",
    ) else {
        return;
    };
    let data = tempfile::tempdir().unwrap();
    let j = inspect(&step, data.path());
    let name = j["parts"][0]["name"].as_str().unwrap().to_owned();
    assert!(
        name.chars().any(|c| ('\u{0400}'..='\u{04FF}').contains(&c)),
        "Cyrillic expected: {name:?}"
    );
    assert!(
        !name.contains('\u{FFFD}') && !name.contains('Ð') && !name.contains('Ñ'),
        "no mojibake: {name:?}"
    );
    assert_eq!(j["codepage"], "utf-8");
}

#[test]
fn every_defective_file_fails_cleanly_or_converts() {
    let test = "every_defective_file_fails_cleanly_or_converts";
    let data = tempfile::tempdir().unwrap();
    let out = tempfile::tempdir().unwrap();
    for file in [
        "bug25169_box-openshell.stp",
        "bug28414_toroidal_surface.stp",
        "bug29715_slow.stp",
        "bug32314_corrupted.stp",
        "select_segfault_210e3.stp",
        "trj10_ch1-id-chs.stp",
    ] {
        let Some(step) = shared(test, &format!("defects/{file}")) else {
            return;
        };
        let glb = out.path().join(format!("{file}.glb"));
        let r = convert(data.path(), &step, &glb, &[]);
        match r.status.code() {
            Some(0) => {
                if let Some(report) = readers::gltf_validator(test, &glb) {
                    assert_eq!(report["errors"], 0, "{file}: {report}");
                }
            }
            Some(3) | Some(5) => {
                let err = stderr(&r);
                assert!(
                    err.starts_with("error: ") && err.contains(file),
                    "{file}: the message names the file: {err}"
                );
                assert!(!glb.exists());
            }
            other => panic!("{file}: exit {other:?} (a signal?): {}", stderr(&r)),
        }
    }
}

/// A real engine on a fresh store in `data`.
fn engine_at(data: &std::path::Path) -> Engine {
    Engine::new(
        Arc::new(OcctKernel::default()),
        Store::open(data).unwrap(),
        Limits::default(),
    )
}

/// Each prototype of `step` as `engine` imports it, with the check of its mesh.
fn checked_prototypes(
    engine: &Engine,
    step: &std::path::Path,
) -> Vec<(
    cadmesh_engine::scene::Prototype,
    cadmesh_geometry::mesh::MeshCheck,
)> {
    let imported = engine
        .import_file(step, &ImportOptions::default(), &Progress::silent())
        .unwrap();
    let (meshes, _) = engine
        .meshes(&imported.scene, &Progress::silent(), &|_, _, _| {})
        .unwrap();
    imported
        .scene
        .prototypes
        .into_iter()
        .zip(&meshes)
        .map(|(proto, mesh)| {
            let check = mesh.as_ref().expect("meshed").check();
            (proto, check)
        })
        .collect()
}

#[test]
fn faces_without_edges_weld_watertight_where_their_points_coincide() {
    // The NIST AP242 part's 272 faces come from the file's tessellated geometry: the kernel
    // reports no edges, so edge-based welding joined nothing and every face boundary was open.
    // (Its shell comes out inside out, signed volume < 0: a defect of its own, not asserted
    // here.)
    let test = "faces_without_edges_weld_watertight_where_their_points_coincide";
    let Some(step) = shared(test, "parts/nist_ftc_08_asme1_ap242-e1-tg.stp") else {
        return;
    };
    let data = tempfile::tempdir().unwrap();
    let checked = checked_prototypes(&engine_at(data.path()), &step);
    let (proto, c) = checked
        .iter()
        .find(|(p, _)| p.name == "SOLID")
        .expect("the SOLID part");
    assert_eq!(c.boundary_edges, 0, "{}: {c:?}", proto.name);
    assert_eq!(c.inconsistent_edges, 0, "{}: {c:?}", proto.name);
    assert_eq!(c.non_manifold_edges, 0, "{}: {c:?}", proto.name);
}

#[test]
fn real_closed_solids_weld_watertight_and_outward() {
    let test = "real_closed_solids_weld_watertight_and_outward";
    let data = tempfile::tempdir().unwrap();
    let engine = engine_at(data.path());
    for file in [
        "parts/screw.step",
        "parts/rounded-cube.step",
        "parts/bug27453_nx9_piattello.stp",
        "assemblies/as1-oc-214.stp",
        "assemblies/trj6_pm4-ec-203.stp",
        "assemblies/FS_Hotend_Mount_Bambu_X1C.step",
    ] {
        let Some(step) = shared(test, file) else {
            return;
        };
        for (proto, c) in checked_prototypes(&engine, &step) {
            if proto.shape.solids == 0 {
                continue;
            }
            assert_eq!(c.boundary_edges, 0, "{file}/{}: {c:?}", proto.name);
            assert_eq!(c.inconsistent_edges, 0, "{file}/{}: {c:?}", proto.name);
            assert!(c.signed_volume > 0.0, "{file}/{}: outward", proto.name);
            let rel = (c.signed_volume - proto.shape.volume).abs() / proto.shape.volume;
            // The summary's volume comes from a coarse triangulation (1 % of the part's size),
            // which falls short on small spheres and tori by a few percent.
            assert!(
                rel < 0.06,
                "{file}/{}: mesh volume {} vs B-rep {}",
                proto.name,
                c.signed_volume,
                proto.shape.volume
            );
        }
    }
}
