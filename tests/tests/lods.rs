//! Levels of detail (`--lods`): every level meshed from the B-rep, watertight, coarser level by
//! level, with LOD0's UVs; written as glTF `MSFT_lod` and FBX `LodGroup`, read back by the
//! Khronos validator, the `gltf` crate and ufbx.

use cadmesh_tests::readers::{self, glb_json};
use cadmesh_tests::{assert_convert_refuses, convert, convert_report, fixture, shared, stderr};
use serde_json::Value;
use std::collections::HashMap;
use std::path::Path;

/// One glTF mesh's triangles: positions (metres), the first UV set, corner indices.
struct Level {
    positions: Vec<[f32; 3]>,
    uvs: Vec<[f32; 2]>,
    triangles: Vec<[u32; 3]>,
}

fn levels_of(file: &Path) -> Vec<Level> {
    let (doc, buffers, _) = gltf::import(file).expect("gltf crate imports the file");
    doc.meshes()
        .map(|m| {
            let mut level = Level {
                positions: Vec::new(),
                uvs: Vec::new(),
                triangles: Vec::new(),
            };
            for p in m.primitives() {
                let r = p.reader(|b| Some(&buffers[b.index()]));
                let base = level.positions.len() as u32;
                level
                    .positions
                    .extend(r.read_positions().expect("positions"));
                level.uvs.extend(
                    r.read_tex_coords(0)
                        .expect("TEXCOORD_0 on every level")
                        .into_f32(),
                );
                let idx: Vec<u32> = r.read_indices().expect("indices").into_u32().collect();
                level.triangles.extend(
                    idx.chunks(3)
                        .map(|c| [c[0] + base, c[1] + base, c[2] + base]),
                );
            }
            level
        })
        .collect()
}

/// A position rounded to a micrometre, to weld by.
fn key(p: [f32; 3]) -> [i64; 3] {
    p.map(|c| (c as f64 * 1e6).round() as i64)
}

/// Edges (welded by position) used by one triangle only: 0 for a closed surface.
fn open_edges(level: &Level) -> usize {
    let mut uses: HashMap<([i64; 3], [i64; 3]), i32> = HashMap::new();
    for t in &level.triangles {
        for k in 0..3 {
            let (a, b) = (
                key(level.positions[t[k] as usize]),
                key(level.positions[t[(k + 1) % 3] as usize]),
            );
            if a != b {
                *uses.entry((a.min(b), a.max(b))).or_default() += 1;
            }
        }
    }
    uses.values().filter(|&&n| n == 1).count()
}

#[test]
fn glb_levels_are_coarser_closed_and_keep_lod0_s_uvs() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("lods.glb");
    let step = fixture("cross_drilled_pin.step");
    let o = convert(tmp.path(), &step, &out, &["--lods", "3"]);
    assert!(o.status.success(), "{}", stderr(&o));

    let json = glb_json(&out);
    assert_eq!(json["extensionsUsed"], serde_json::json!(["MSFT_lod"]));
    let nodes = json["nodes"].as_array().unwrap();
    let meshes = json["meshes"].as_array().unwrap();
    let levels = levels_of(&out);
    let with_lods: Vec<&Value> = nodes
        .iter()
        .filter(|n| n["extensions"]["MSFT_lod"].is_object())
        .collect();
    assert!(!with_lods.is_empty(), "no node has MSFT_lod");
    let mut worst_uv = 0f64;
    let mut compared = 0usize;
    for node in with_lods {
        let ids: Vec<usize> = node["extensions"]["MSFT_lod"]["ids"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_u64().unwrap() as usize)
            .collect();
        assert_eq!(ids.len(), 2, "{node}");
        let coverage: Vec<f64> = node["extras"]["MSFT_screencoverage"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        assert_eq!(coverage.len(), 3, "{node}");
        assert!(
            coverage[0] > coverage[1] && coverage[1] > coverage[2] && coverage[2] == 0.0,
            "{coverage:?}"
        );
        // The level nodes are outside the scene's tree, named after the node, placed like it.
        let mut chain = vec![node["mesh"].as_u64().unwrap() as usize];
        for (k, &id) in ids.iter().enumerate() {
            let lod = &nodes[id];
            assert_eq!(
                lod["name"].as_str().unwrap(),
                format!("{}_LOD{}", node["name"].as_str().unwrap(), k + 1)
            );
            assert_eq!(lod["translation"], node["translation"]);
            assert_eq!(lod["rotation"], node["rotation"]);
            let roots = json["scenes"][0]["nodes"].as_array().unwrap();
            assert!(!roots.iter().any(|r| r.as_u64() == Some(id as u64)));
            chain.push(lod["mesh"].as_u64().unwrap() as usize);
        }
        // Coarser level by level, each closed; the same materials on every level.
        let count = |m: usize| levels[m].triangles.len();
        assert!(
            count(chain[0]) > count(chain[1]) && count(chain[1]) > count(chain[2]),
            "triangles per level: {:?}",
            chain.iter().map(|&m| count(m)).collect::<Vec<_>>()
        );
        let materials = |m: usize| -> Vec<Value> {
            meshes[m]["primitives"]
                .as_array()
                .unwrap()
                .iter()
                .map(|p| p["material"].clone())
                .collect()
        };
        for &m in &chain {
            assert_eq!(open_edges(&levels[m]), 0, "level mesh {m} is not closed");
            assert_eq!(materials(m), materials(chain[0]));
        }
        // Where a level has a node at the very place LOD0 has one (the B-rep's vertices, the
        // nodes both meshes share), it has LOD0's UV there: one texture fits every level.
        let fine = &levels[chain[0]];
        let mut at: HashMap<[i64; 3], Vec<[f32; 2]>> = HashMap::new();
        for (p, uv) in fine.positions.iter().zip(&fine.uvs) {
            at.entry(key(*p)).or_default().push(*uv);
        }
        for &m in &chain[1..] {
            let coarse = &levels[m];
            for (p, uv) in coarse.positions.iter().zip(&coarse.uvs) {
                if let Some(candidates) = at.get(&key(*p)) {
                    let d = candidates
                        .iter()
                        .map(|c| ((c[0] - uv[0]) as f64).hypot((c[1] - uv[1]) as f64))
                        .fold(f64::INFINITY, f64::min);
                    worst_uv = worst_uv.max(d);
                    compared += 1;
                }
            }
        }
    }
    assert!(compared > 20, "only {compared} shared nodes compared");
    // A tenth of a texel of the 1024² atlas.
    assert!(
        worst_uv < 0.1 / 1024.0,
        "UVs differ by {worst_uv} between levels at shared nodes"
    );

    if let Some(report) = readers::gltf_validator("glb_levels", &out) {
        assert_eq!(report["errors"], 0, "{report}");
    }
}

#[test]
fn fbx_levels_are_lod_groups_that_ufbx_reads() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("lods.fbx");
    let step = fixture("bracket_assembly.step");
    let o = convert(tmp.path(), &step, &out, &["--lods", "3"]);
    assert!(o.status.success(), "{}", stderr(&o));

    // fbxcel-dom: every mesh model is a level, named <occurrence>_LOD<k>, under a Null.
    let read = readers::fbx(&out);
    let levels: Vec<_> = read.models.iter().filter(|m| m.kind == "Mesh").collect();
    assert!(!levels.is_empty());
    for m in &levels {
        let parent = m
            .parent
            .as_deref()
            .expect("a level has its group as parent");
        assert!(
            ["_LOD0", "_LOD1", "_LOD2"]
                .iter()
                .any(|s| m.name == format!("{parent}{s}")),
            "{} under {parent}",
            m.name
        );
    }
    let Some(ufbx) = readers::ufbx("fbx_levels", &out) else {
        return;
    };
    let groups = ufbx["lod_groups"].as_array().expect("lod_groups");
    assert_eq!(groups.len() * 3, levels.len(), "{groups:?}");
    for g in groups {
        assert_eq!(g["relative_distances"], true, "{g}");
        let thresholds: Vec<f64> = g["levels"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        assert_eq!(thresholds.len(), 3, "{g}");
        assert!(thresholds[1] > thresholds[2], "{g}");
        let children = &g["children"][0];
        let names: Vec<&str> = children
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_str().unwrap())
            .collect();
        assert_eq!(names.len(), 3, "{g}");
        assert!(
            names[0].ends_with("_LOD0") && names[2].ends_with("_LOD2"),
            "{g}"
        );
    }
    // Each level is a mesh ufbx triangulates, coarser than the one before.
    let meshes = ufbx["meshes"].as_array().unwrap();
    let triangles = |suffix: &str| -> u64 {
        meshes
            .iter()
            .filter(|m| m["name"].as_str().unwrap().ends_with(suffix))
            .map(|m| m["triangles"].as_u64().unwrap())
            .sum()
    };
    assert!(triangles("_LOD1") > triangles("_LOD2"), "{meshes:?}");
}

#[test]
fn bad_level_options_name_the_flag() {
    assert_convert_refuses(&[
        (vec!["--lods", "9"], "--lods"),
        (vec!["--lods", "0"], "--lods"),
        (vec!["--lod-factors", "2,1.5"], "--lod-factors"),
        (vec!["--lods", "4", "--lod-factors", "2"], "--lods"),
        (vec!["--lod-triangles", "500,900"], "--lod-triangles"),
        (
            vec!["--lod-triangles", "500", "--lod-factors", "2"],
            "--lod-triangles",
        ),
        (vec!["--lods", "4", "--lod-triangles", "500"], "--lods"),
    ]);
}

/// Per level (LOD0 first), the triangles the .glb draws: each scene node's mesh, and for a
/// node with `MSFT_lod` each level node's mesh in its place.
fn drawn_per_level(glb: &Path) -> Vec<u64> {
    let json = glb_json(glb);
    let triangles = |m: &Value| readers::glb_mesh_triangles(&json, m.as_u64().unwrap() as usize);
    let nodes = json["nodes"].as_array().unwrap();
    let level_nodes: Vec<u64> = nodes
        .iter()
        .flat_map(|n| n["extensions"]["MSFT_lod"]["ids"].as_array().cloned())
        .flatten()
        .map(|v| v.as_u64().unwrap())
        .collect();
    let mut per_level = Vec::new();
    for (i, n) in nodes.iter().enumerate() {
        if level_nodes.contains(&(i as u64)) || n["mesh"].is_null() {
            continue;
        }
        let ids = n["extensions"]["MSFT_lod"]["ids"].as_array().cloned();
        let chain: Vec<&Value> = std::iter::once(&n["mesh"])
            .chain(
                ids.iter()
                    .flatten()
                    .map(|id| &nodes[id.as_u64().unwrap() as usize]["mesh"]),
            )
            .collect();
        if per_level.len() < chain.len() {
            per_level.resize(chain.len(), 0);
        }
        for (k, m) in chain.into_iter().enumerate() {
            per_level[k] += triangles(m);
        }
    }
    per_level
}

#[test]
fn levels_given_as_triangle_counts_draw_them_within_five_percent() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("counted.glb");
    let step = fixture("bracket_assembly.step");
    // LOD0 draws about 2,950 at the defaults; the B-rep's coarsest chord about 930.
    let r = convert_report(tmp.path(), &step, &out, &["--lod-triangles", "2000,1200"]);
    let levels = r["export"]["lod_levels"].as_array().unwrap();
    assert_eq!(levels.len(), 2, "{r}");
    let drawn = drawn_per_level(&out);
    assert_eq!(drawn.len(), 3, "{drawn:?}");
    let mut chords = Vec::new();
    for (k, target) in [(1, 2000u64), (2, 1200)] {
        let b = &levels[k - 1]["budget"];
        assert_eq!(b["target"], target, "{b}");
        assert_eq!(b["reached"], true, "LOD{k}: {b}");
        let miss = (drawn[k] as f64 / target as f64 - 1.0).abs();
        assert!(miss <= 0.05, "LOD{k} draws {} for {target}: {b}", drawn[k]);
        chords.push(b["relative_chord"].as_f64().unwrap());
    }
    assert!(
        chords[0] < chords[1],
        "fewer triangles, coarser chord: {chords:?}"
    );
    assert!(drawn[0] > drawn[1], "{drawn:?}");
    // Every level closed, with UVs.
    for (m, level) in levels_of(&out).iter().enumerate() {
        assert_eq!(open_edges(level), 0, "mesh {m} is open");
        assert_eq!(level.uvs.len(), level.positions.len());
    }
    if let Some(report) = readers::gltf_validator("lod_triangles", &out) {
        assert_eq!(report["errors"], 0, "{report}");
    }
}

#[test]
fn a_count_the_coarsest_chord_cannot_reach_is_met_by_simplifying() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("simplified.glb");
    let step = fixture("bracket_assembly.step");
    let r = convert_report(tmp.path(), &step, &out, &["--lod-triangles", "600"]);
    let level = &r["export"]["lod_levels"][0];
    assert_eq!(level["budget"]["reached"], false, "{level}");
    let coarsest = level["budget"]["triangles"].as_u64().unwrap();
    assert!(coarsest > 630, "the B-rep alone would reach it: {level}");
    assert!(level["simplified"].as_u64().unwrap() > 0, "{level}");
    let drawn = drawn_per_level(&out);
    assert_eq!(
        level["drawn"], drawn[1],
        "the report says what the file draws: {level}"
    );
    assert!(
        (drawn[1] as f64) < coarsest as f64 * 0.8 && drawn[1] as f64 <= 600.0 * 1.25,
        "LOD1 draws {} (the coarsest chord gave {coarsest}): {level}",
        drawn[1]
    );
    // Edge collapse keeps both sides of every edge together: still closed.
    for (m, l) in levels_of(&out).iter().enumerate() {
        assert_eq!(open_edges(l), 0, "mesh {m} is open");
    }
    if let Some(report) = readers::gltf_validator("lod_simplified", &out) {
        assert_eq!(report["errors"], 0, "{report}");
    }
}

#[test]
fn a_level_at_the_chord_cap_is_simplified_instead_of_repeated() {
    // LOD0 at the coarsest chord and angle already: LOD1 asks the same of the B-rep, which
    // cannot give fewer triangles; it is simplified instead, within the same chord.
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("capped.glb");
    let step = fixture("bracket_assembly.step");
    let flags = [
        "--relative",
        "0.2",
        "--angular-tolerance",
        "60",
        "--lods",
        "2",
    ];
    let r = convert_report(tmp.path(), &step, &out, &flags);
    let levels = r["export"]["lod_levels"].as_array().unwrap();
    let per_level = r["export"]["lod_triangles"].as_array().unwrap();
    assert!(levels[0]["simplified"].as_u64().unwrap() > 0, "{r}");
    let (l0, l1) = (
        per_level[0].as_u64().unwrap(),
        per_level[1].as_u64().unwrap(),
    );
    assert!((l1 as f64) < 0.8 * l0 as f64, "LOD0 {l0}, LOD1 {l1}");
    for (m, l) in levels_of(&out).iter().enumerate() {
        assert_eq!(open_edges(l), 0, "mesh {m} is open");
    }
}

#[test]
fn merged_levels_leave_out_parts_too_small_to_see() {
    // One mesh for the whole assembly: its nuts are an eighth of the plate's size, below the
    // coarsest levels' chord of the whole (the plate's), so they leave those levels.
    let Some(step) = shared("lod_dropped", "assemblies/as1-oc-214.stp") else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("merged.glb");
    let r = convert_report(tmp.path(), &step, &out, &["--lods", "8", "--merge", "all"]);
    let dropped: Vec<u64> = r["export"]["structure"]["dropped"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_u64().unwrap())
        .collect();
    assert_eq!(dropped.len(), 7, "{r}");
    assert!(dropped.windows(2).all(|w| w[0] <= w[1]), "{dropped:?}");
    assert!(*dropped.last().unwrap() > 0, "{dropped:?}");
    assert_eq!(dropped[0], 0, "nothing is that small at LOD1: {dropped:?}");
    if let Some(report) = readers::gltf_validator("merged_levels", &out) {
        assert_eq!(report["errors"], 0, "{report}");
    }
}
