//! End-to-end tests on the STEP files the project generates itself (`fixtures/`): they need
//! nothing outside the checkout.

use cadmesh_engine::engine::{Engine, Limits};
use cadmesh_engine::import::ImportOptions;
use cadmesh_engine::kernel::{
    ImportedDocument, Kernel, KernelError, KernelMeshParams, RawPartMesh,
};
use cadmesh_engine::progress::Progress;
use cadmesh_engine::store::Store;
use cadmesh_occt::OcctKernel;
use cadmesh_tests::{convert, find, fixture, inspect, path, readers, run, stderr};
use serde_json::Value;
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;

fn names(tree: &Value, out: &mut Vec<String>) {
    for n in tree.as_array().into_iter().flatten() {
        out.push(n["name"].as_str().unwrap_or_default().to_owned());
        names(&n["children"], out);
    }
}

#[test]
fn bracket_assembly_inspects_with_names_instances_and_colours() {
    let data = tempfile::tempdir().unwrap();
    let j = inspect(&fixture("bracket_assembly.step"), data.path());
    assert_eq!(j["counts"]["nodes"], 9);
    assert_eq!(j["counts"]["leaves"], 7);
    assert_eq!(j["counts"]["prototypes"], 4);
    assert_eq!(
        j["counts"]["materials"], 5,
        "4 part colours and the block's red top face"
    );
    let mut all = Vec::new();
    names(&j["tree"], &mut all);
    assert_eq!(all.iter().filter(|n| *n == "Screw M8x20").count(), 4);
    assert!(
        all.contains(&cadmesh_occt::fixtures::UNICODE_NAME.to_owned()),
        "{all:?}"
    );
    assert!(all.contains(&"Fasteners".to_owned()));
    let screw = find(&j["parts"], "name", "Screw M8x20");
    assert_eq!(screw["instances"], 4);
    let block = find(&j["parts"], "name", "Bearing block");
    assert_eq!(
        block["face_colors"],
        serde_json::json!(["#CC1A1A"]),
        "the red top face"
    );
    assert_eq!(block["color"], "#F28C1A");
    assert_eq!(j["unit_to_meter"], 0.001);
}

#[test]
fn fbx_and_glb_read_back_with_the_same_tree_meshes_and_counts() {
    let data = tempfile::tempdir().unwrap();
    let out = tempfile::tempdir().unwrap();
    let input = fixture("bracket_assembly.step");
    let j = inspect(&input, data.path());
    let tris: BTreeMap<String, u64> = j["parts"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| {
            (
                p["name"].as_str().unwrap().to_owned(),
                p["triangles"].as_u64().unwrap(),
            )
        })
        .collect();

    let fbx = out.path().join("bracket.fbx");
    let o = convert(data.path(), &input, &fbx, &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    let f = readers::fbx(&fbx);
    assert_eq!(f.models.len(), 9);
    assert_eq!(f.geometries.len(), 4, "one Geometry per prototype");
    assert_eq!(f.unit_scale, 1.0, "centimetres");
    assert_eq!(f.up_axis, 1, "Y up");
    let screws: Vec<_> = f
        .models
        .iter()
        .filter(|m| m.name == "Screw M8x20")
        .collect();
    assert_eq!(screws.len(), 4);
    assert!(screws
        .iter()
        .all(|m| m.geometry == screws[0].geometry && m.parent.as_deref() == Some("Fasteners")));
    for m in f.models.iter().filter(|m| m.kind == "Mesh") {
        let g = m.geometry.expect("mesh model has a geometry");
        assert_eq!(f.geometries[&g] as u64, tris[&m.name], "{}", m.name);
    }
    let block = f.models.iter().find(|m| m.name == "Bearing block").unwrap();
    assert_eq!(block.materials.len(), 2, "body and red top face");

    let glb = out.path().join("bracket.glb");
    let o = convert(data.path(), &input, &glb, &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    let g = readers::glb(&glb);
    assert_eq!(g.nodes.len(), 9);
    assert_eq!(g.mesh_triangles.len(), 4, "one mesh per prototype");
    assert!(g.all_normals);
    let screw_meshes: Vec<_> = g
        .nodes
        .iter()
        .filter(|n| n.0 == "Screw M8x20")
        .map(|n| n.1)
        .collect();
    assert_eq!(screw_meshes.len(), 4);
    assert!(screw_meshes
        .iter()
        .all(|m| m.is_some() && *m == screw_meshes[0]));
    for (name, mesh, _) in &g.nodes {
        if let Some(m) = mesh {
            assert_eq!(g.mesh_triangles[*m] as u64, tris[name], "{name}");
        }
    }
}

/// World position of a glTF node's origin, composing its ancestors' transforms.
fn world_origin(doc: &gltf::Document, index: usize) -> [f32; 3] {
    let mut parent = std::collections::HashMap::new();
    for n in doc.nodes() {
        for c in n.children() {
            parent.insert(c.index(), n.index());
        }
    }
    let mut chain = vec![index];
    while let Some(&p) = parent.get(chain.last().unwrap()) {
        chain.push(p);
    }
    let mut p = [0.0f32, 0.0, 0.0, 1.0];
    for &i in &chain {
        let m = doc.nodes().nth(i).unwrap().transform().matrix();
        let mut q = [0.0f32; 4];
        for (r, qr) in q.iter_mut().enumerate() {
            *qr = (0..4).map(|c| m[c][r] * p[c]).sum();
        }
        p = q;
    }
    [p[0], p[1], p[2]]
}

#[test]
fn glb_places_instances_in_metres_with_y_up() {
    let data = tempfile::tempdir().unwrap();
    let out = tempfile::tempdir().unwrap();
    let glb = out.path().join("bracket.glb");
    let o = convert(data.path(), &fixture("bracket_assembly.step"), &glb, &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    let (doc, _, _) = gltf::import(&glb).unwrap();
    let origins: Vec<[f32; 3]> = doc
        .nodes()
        .filter(|n| n.name() == Some("Screw M8x20"))
        .map(|n| world_origin(&doc, n.index()))
        .collect();
    assert_eq!(origins.len(), 4);
    // Screws stand at (20|100, 20|60, 8) mm in the Z-up CAD frame: (x, z, -y) in metres.
    let expected = [
        [0.02, 0.008, -0.06],
        [0.02, 0.008, -0.02],
        [0.1, 0.008, -0.06],
        [0.1, 0.008, -0.02],
    ];
    for e in expected {
        let found = origins
            .iter()
            .any(|o| (0..3).all(|k| (o[k] - e[k]).abs() < 1e-6));
        assert!(found, "no screw at {e:?}: {origins:?}");
    }
}

#[test]
fn independent_readers_accept_every_generated_fixture() {
    let data = tempfile::tempdir().unwrap();
    let out = tempfile::tempdir().unwrap();
    for name in [
        "bracket_assembly",
        "plate_with_holes",
        "filleted_block",
        "cross_drilled_pin",
        "cp1251_named_part",
    ] {
        let input = fixture(&format!("{name}.step"));
        let glb = out.path().join(format!("{name}.glb"));
        let fbx = out.path().join(format!("{name}.fbx"));
        for o in [&glb, &fbx] {
            let r = convert(data.path(), &input, o, &[]);
            assert!(r.status.success(), "{name}: {}", stderr(&r));
        }
        if let Some(report) =
            readers::gltf_validator("independent_readers_accept_every_generated_fixture", &glb)
        {
            assert_eq!(report["errors"], 0, "{name}: {report}");
            assert_eq!(report["warnings"], 0, "{name}: {report}");
        }
        if let Some(t) =
            readers::trimesh("independent_readers_accept_every_generated_fixture", &glb)
        {
            for (mesh, m) in t["meshes"].as_object().unwrap() {
                assert_eq!(m["watertight"], true, "{name}/{mesh}: {t}");
                assert_eq!(m["winding_consistent"], true, "{name}/{mesh}");
                assert!(
                    m["volume"].as_f64().unwrap() > 0.0,
                    "{name}/{mesh}: outward"
                );
            }
        }
        if let Some(u) = readers::ufbx("independent_readers_accept_every_generated_fixture", &fbx) {
            assert_eq!(u["unit_meters"], 0.01, "{name}");
            assert!(u["meshes"]
                .as_array()
                .unwrap()
                .iter()
                .all(|m| m["has_normals"] == true));
            if name == "bracket_assembly" {
                assert_eq!(u["nodes"].as_array().unwrap().len(), 9);
                let screw = find(&u["meshes"], "name", "Screw M8x20");
                assert_eq!(screw["instances"], 4);
                let block = find(&u["nodes"], "name", "Bearing block");
                assert_eq!(block["materials"].as_array().unwrap().len(), 2);
            }
        }
    }
}

fn engine(dir: &std::path::Path, kernel: Arc<dyn Kernel>) -> Engine {
    Engine::new(kernel, Store::open(dir).unwrap(), Limits::default())
}

#[test]
fn closed_solids_mesh_watertight_outward_and_true_to_volume() {
    let data = tempfile::tempdir().unwrap();
    let e = engine(data.path(), Arc::new(OcctKernel::default()));
    for name in [
        "bracket_assembly",
        "plate_with_holes",
        "filleted_block",
        "cross_drilled_pin",
    ] {
        let imported = e
            .import_file(
                &fixture(&format!("{name}.step")),
                &ImportOptions::default(),
                &Progress::silent(),
            )
            .unwrap();
        let (meshes, report) = e
            .meshes(&imported.scene, &Progress::silent(), &|_, _, _| {})
            .unwrap();
        assert!(report.failures.is_empty(), "{:?}", report.failures);
        for (proto, mesh) in imported.scene.prototypes.iter().zip(&meshes) {
            let mesh = mesh.as_ref().unwrap();
            let check = mesh.check();
            assert_eq!(
                check.boundary_edges, 0,
                "{name}/{}: welded solid has no boundary",
                proto.name
            );
            assert_eq!(check.non_manifold_edges, 0, "{name}/{}", proto.name);
            assert_eq!(check.inconsistent_edges, 0, "{name}/{}", proto.name);
            assert_eq!(check.degenerate_triangles, 0, "{name}/{}", proto.name);
            let exact = proto.shape.volume;
            assert!(check.signed_volume > 0.0, "{name}/{}: outward", proto.name);
            assert!(
                (check.signed_volume - exact).abs() / exact < 0.02,
                "{name}/{}: mesh volume {} vs B-rep {exact}",
                proto.name,
                check.signed_volume
            );
        }
    }
}

/// A kernel that counts calls, around the real one.
#[derive(Default)]
struct Counting {
    reads: AtomicUsize,
    meshes: AtomicUsize,
    /// Per meshing call, a hash of the B-rep and the chord asked for.
    meshings: std::sync::Mutex<Vec<(u64, u64)>>,
}

impl Kernel for Counting {
    fn read_step(
        &self,
        data: &[u8],
        name: &str,
        references: &[cadmesh_engine::kernel::Reference],
        p: &Progress,
    ) -> Result<ImportedDocument, KernelError> {
        self.reads.fetch_add(1, Ordering::SeqCst);
        OcctKernel::default().read_step(data, name, references, p)
    }
    fn tessellate(
        &self,
        brep: &[u8],
        params: &KernelMeshParams,
        p: &Progress,
    ) -> Result<RawPartMesh, KernelError> {
        self.meshes.fetch_add(1, Ordering::SeqCst);
        let hash = {
            use std::hash::{Hash, Hasher};
            let mut h = std::collections::hash_map::DefaultHasher::new();
            brep.hash(&mut h);
            h.finish()
        };
        let call = (hash, params.deflection.to_bits());
        self.meshings.lock().unwrap().push(call);
        OcctKernel::default().tessellate(brep, params, p)
    }
    fn version(&self) -> String {
        OcctKernel::default().version()
    }
}

#[test]
fn a_second_conversion_reads_nothing_but_the_cache() {
    let data = tempfile::tempdir().unwrap();
    let file = fixture("bracket_assembly.step");
    let counting = Arc::new(Counting::default());
    let first_scene = {
        let e = engine(data.path(), counting.clone());
        let a = e
            .import_file(&file, &ImportOptions::default(), &Progress::silent())
            .unwrap();
        assert!(!a.cached);
        e.meshes(&a.scene, &Progress::silent(), &|_, _, _| {})
            .unwrap();
        e.store().flush().unwrap();
        a.scene
    };
    assert_eq!(counting.reads.load(Ordering::SeqCst), 1);
    let meshed = counting.meshes.load(Ordering::SeqCst);
    assert!((1..=4).contains(&meshed));
    // A new engine over the same data dir: what a second `cadmesh convert` does.
    let e = engine(data.path(), counting.clone());
    let b = e
        .import_file(&file, &ImportOptions::default(), &Progress::silent())
        .unwrap();
    assert!(b.cached);
    assert_eq!(b.scene, first_scene, "same file, same ids");
    let (_, report) = e
        .meshes(&b.scene, &Progress::silent(), &|_, _, _| {})
        .unwrap();
    assert_eq!(report.cached, 4);
    assert_eq!(
        counting.reads.load(Ordering::SeqCst),
        1,
        "the STEP reader did not run again"
    );
    assert_eq!(
        counting.meshes.load(Ordering::SeqCst),
        meshed,
        "nor the mesher"
    );
}

#[test]
fn cp1251_names_are_detected_and_the_codepage_can_be_forced() {
    let data = tempfile::tempdir().unwrap();
    let file = fixture("cp1251_named_part.step");
    let auto = inspect(&file, data.path());
    assert_eq!(auto["codepage"], "windows-1251");
    assert_eq!(
        auto["parts"][0]["name"],
        cadmesh_occt::fixtures::CP1251_NAME
    );
    let o = run(&[
        "--data-dir",
        path(data.path()),
        "inspect",
        path(&file),
        "--json",
        "--codepage",
        "cp1252",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let forced: Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(forced["codepage"], "windows-1252");
    assert_ne!(forced["parts"][0]["name"], auto["parts"][0]["name"]);
    assert_ne!(
        forced["scene_id"], auto["scene_id"],
        "the code page is part of the scene's identity"
    );
}

#[test]
fn utf8_names_survive_into_both_formats() {
    let data = tempfile::tempdir().unwrap();
    let out = tempfile::tempdir().unwrap();
    let fbx = out.path().join("a.fbx");
    let glb = out.path().join("a.glb");
    for o in [&fbx, &glb] {
        let r = convert(data.path(), &fixture("bracket_assembly.step"), o, &[]);
        assert!(r.status.success(), "{}", stderr(&r));
    }
    let name = cadmesh_occt::fixtures::UNICODE_NAME;
    assert!(readers::fbx(&fbx).models.iter().any(|m| m.name == name));
    assert!(readers::glb(&glb).nodes.iter().any(|n| n.0 == name));
}

#[test]
fn a_uv_layer_reaches_both_formats() {
    use cadmesh_engine::export::Format;
    // UVs come from the UV pipeline (a later issue); here a planar projection stands in for
    // them so that the writers' UV layer is read back by independent readers.
    let data = tempfile::tempdir().unwrap();
    let out = tempfile::tempdir().unwrap();
    let e = engine(data.path(), Arc::new(OcctKernel::default()));
    let imported = e
        .import_file(
            &fixture("bracket_assembly.step"),
            &ImportOptions::default(),
            &Progress::silent(),
        )
        .unwrap();
    let (meshes, _) = e
        .meshes(&imported.scene, &Progress::silent(), &|_, _, _| {})
        .unwrap();
    let with_uv: Vec<_> = meshes
        .iter()
        .map(|m| {
            m.as_ref().map(|m| {
                let mut m = (**m).clone();
                let (lo, hi) = m.bounds();
                let uvs = m
                    .vertex_points
                    .iter()
                    .map(|&p| {
                        let p = m.points[p as usize];
                        [
                            (p[0] - lo[0]) / (hi[0] - lo[0]).max(1e-6),
                            (p[1] - lo[1]) / (hi[1] - lo[1]).max(1e-6),
                        ]
                    })
                    .collect();
                m.uvs = Some(uvs);
                Arc::new(m)
            })
        })
        .collect();
    let fbx = out.path().join("uv.fbx");
    let glb = out.path().join("uv.glb");
    for (path, format) in [(&fbx, Format::Fbx), (&glb, Format::Glb)] {
        let mut file = std::fs::File::create(path).unwrap();
        e.export(
            &imported.scene,
            &with_uv,
            None,
            &Default::default(),
            format,
            &mut file,
        )
        .unwrap();
    }
    let (doc, buffers, _) = gltf::import(&glb).unwrap();
    for mesh in doc.meshes() {
        for p in mesh.primitives() {
            let uvs: Vec<[f32; 2]> = p
                .reader(|b| Some(&buffers[b.index()]))
                .read_tex_coords(0)
                .expect("TEXCOORD_0")
                .into_f32()
                .collect();
            assert!(uvs
                .iter()
                .all(|uv| (0.0..=1.0).contains(&uv[0]) && (0.0..=1.0).contains(&uv[1])));
        }
    }
    if let Some(report) = readers::gltf_validator("a_uv_layer_reaches_both_formats", &glb) {
        assert_eq!(report["errors"], 0, "{report}");
    }
    if let Some(u) = readers::ufbx("a_uv_layer_reaches_both_formats", &fbx) {
        assert!(
            u["meshes"]
                .as_array()
                .unwrap()
                .iter()
                .all(|m| m["has_uv"] == true),
            "{u}"
        );
    }
}

#[test]
fn isolate_runs_occt_in_workers_with_the_same_output() {
    let out = tempfile::tempdir().unwrap();
    let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let input = fixture("bracket_assembly.step");
    let plain = out.path().join("plain.glb");
    let isolated = out.path().join("isolated.glb");
    let o = convert(a.path(), &input, &plain, &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = run(&[
        "--isolate",
        "--data-dir",
        path(b.path()),
        "convert",
        path(&input),
        "-o",
        path(&isolated),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(
        std::fs::read(&plain).unwrap(),
        std::fs::read(&isolated).unwrap(),
        "byte-identical output"
    );
}

#[test]
fn two_clients_tuning_different_parts_keep_both_changes() {
    use cadmesh_engine::tessellation::{Chord, TessellationParams};
    let data = tempfile::tempdir().unwrap();
    let e = engine(data.path(), Arc::new(OcctKernel::default()));
    let scene = e
        .import_file(
            &fixture("bracket_assembly.step"),
            &ImportOptions::default(),
            &Progress::silent(),
        )
        .unwrap()
        .scene;
    let index = |name: &str| {
        scene
            .prototypes
            .iter()
            .position(|p| p.name == name)
            .unwrap()
    };
    let (plate, screw) = (index("Base plate"), index("Screw M8x20"));
    let fine = TessellationParams {
        chord: Chord::Relative(0.0005),
        ..Default::default()
    };
    let coarse = TessellationParams {
        chord: Chord::Absolute(0.5),
        ..Default::default()
    };
    // Both read the scene before either writes, as two daemon requests would.
    let (mut a, mut b) = (scene.clone(), scene.clone());
    e.set_params(&mut a, Some(&[plate]), fine).unwrap();
    e.set_params(&mut b, Some(&[screw]), coarse).unwrap();
    let stored = e.scene(&scene.id).unwrap();
    assert_eq!(stored.prototypes[plate].params, fine);
    assert_eq!(stored.prototypes[screw].params, coarse);
}

#[test]
fn identical_parts_are_meshed_once_and_share_the_mesh() {
    // enclosures.step has six parts, two of them copies of others (same B-rep, other names).
    let data = tempfile::tempdir().unwrap();
    let counting = Arc::new(Counting::default());
    let e = engine(data.path(), counting.clone());
    let imported = e
        .import_file(
            &fixture("enclosures.step"),
            &ImportOptions::default(),
            &Progress::silent(),
        )
        .unwrap();
    let scene = &imported.scene;
    let distinct: std::collections::BTreeSet<_> =
        scene.prototypes.iter().map(|p| p.brep.0).collect();
    assert_eq!((scene.prototypes.len(), distinct.len()), (6, 4));
    let announced = std::sync::Mutex::new(Vec::new());
    let (meshes, report) = e
        .meshes(scene, &Progress::silent(), &|done, total, part| {
            announced.lock().unwrap().push((done, total, part));
        })
        .unwrap();
    assert_eq!((report.meshed, report.cached), (4, 2), "{report:?}");
    // No B-rep meshed twice at one chord (a refinement round is another chord).
    let calls = counting.meshings.lock().unwrap().clone();
    let unique: std::collections::BTreeSet<_> = calls.iter().collect();
    assert_eq!(unique.len(), calls.len(), "{calls:?}");
    // Every part announced once, the count running to the total; copies have their
    // original's mesh.
    let mut announced = announced.into_inner().unwrap();
    announced.sort_unstable();
    let parts: std::collections::BTreeSet<usize> = announced.iter().map(|a| a.2).collect();
    assert_eq!(parts.len(), 6);
    assert_eq!(
        announced.iter().map(|a| (a.0, a.1)).collect::<Vec<_>>(),
        (1..=6).map(|d| (d, 6)).collect::<Vec<_>>()
    );
    for (a, pa) in scene.prototypes.iter().enumerate() {
        for (b, pb) in scene.prototypes.iter().enumerate() {
            if pa.brep == pb.brep {
                assert_eq!(meshes[a], meshes[b], "{} and {}", pa.name, pb.name);
            }
        }
    }
}
