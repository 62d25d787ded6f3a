//! `cadmesh inspect`: the assembly tree, parts, colours and triangle counts of a STEP file.

use crate::args::InspectArgs;
use crate::client::{Client, PartChange};
use crate::failure::Failure;
use crate::ui::Ui;
use cadmesh_engine::kernel::SurfaceType;
use cadmesh_engine::progress::Progress;
use cadmesh_engine::scene::Scene;
use cadmesh_engine::select::Selector;
use serde_json::{json, Value};

/// `cadmesh inspect`: import, mesh every part (at the flags' parameters if given), report.
pub fn run(
    c: &mut dyn Client,
    args: &InspectArgs,
    ui: &Ui,
    root: &Progress,
) -> Result<(), Failure> {
    let options = args.import.options()?;
    let change = PartChange {
        part_triangles: None,
        params: args.mesh.any().then(|| args.mesh.params()).transpose()?,
        uv: None,
    };
    let (spinner, progress) = ui.import(&args.input.display().to_string(), root);
    let imported = c.import(&args.input, &options, &progress);
    spinner.finish_and_clear();
    let scene = imported?.scene;
    let bar = ui.parts(scene.prototypes.len(), "tessellating");
    let meshed = c.tessellate(&scene, &Selector::All, &change, root, &|done, _| {
        bar.set_position(done as u64)
    });
    bar.finish_and_clear();
    let meshed = meshed?;
    let mut triangles = vec![0usize; scene.prototypes.len()];
    for p in &meshed.stats.per_part {
        triangles[p.prototype] = p.triangles as usize;
    }
    report(
        &scene,
        &triangles,
        &meshed.warnings,
        &meshed.failures,
        args.json,
        ui,
    );
    Ok(())
}

fn report(
    scene: &Scene,
    triangles: &[usize],
    warnings: &[String],
    failures: &[String],
    json: bool,
    ui: &Ui,
) {
    if json {
        let mut summary = summarize(scene, triangles, failures);
        summary["mesh_warnings"] = serde_json::json!(warnings);
        println!(
            "{}",
            serde_json::to_string_pretty(&summary).unwrap_or_default()
        );
    } else {
        print_tree(scene, triangles);
        for w in warnings.iter().chain(failures) {
            ui.warn(w);
        }
    }
}

fn hex(srgba: [f32; 4]) -> String {
    let h = |v: f32| (v.clamp(0.0, 1.0) * 255.0).round() as u8;
    format!("#{:02X}{:02X}{:02X}", h(srgba[0]), h(srgba[1]), h(srgba[2]))
}

/// The JSON form of a scene: counts, materials, parts and the nested tree.
pub fn summarize(scene: &Scene, triangles: &[usize], failures: &[String]) -> Value {
    let counts = scene.instance_counts();
    let children = scene.children();
    let color = |m: Option<u32>| {
        m.and_then(|m| scene.materials.get(m as usize))
            .map(|m| hex(m.srgba))
    };
    fn node(
        scene: &Scene,
        children: &[Vec<u32>],
        i: u32,
        color: &dyn Fn(Option<u32>) -> Option<String>,
    ) -> Value {
        let n = &scene.nodes[i as usize];
        let mut v = json!({
            "name": n.display_name(),
            "product_name": n.name,
            "instance_name": n.instance_name,
            "color": color(n.material),
        });
        if let Some(p) = n.prototype {
            v["part"] = json!(scene.prototypes[p as usize].id.0);
        } else if !n.metadata.is_empty() {
            // A part's metadata is with the part; an assembly's is here.
            v["metadata"] = metadata_object(&n.metadata);
        }
        let kids: Vec<Value> = children[i as usize]
            .iter()
            .map(|&c| node(scene, children, c, color))
            .collect();
        if !kids.is_empty() {
            v["children"] = json!(kids);
        }
        v
    }
    let parts: Vec<Value> = scene
        .prototypes
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let mut types = serde_json::Map::new();
            for t in SurfaceType::ALL {
                let n = p.shape.surface_types[t as usize];
                if n > 0 {
                    types.insert(t.name().into(), json!(n));
                }
            }
            let face_colors: std::collections::BTreeSet<String> =
                p.face_materials.iter().filter_map(|&m| color(m)).collect();
            json!({
                "id": p.id.0,
                "name": p.name,
                "instances": counts[i],
                "faces": p.shape.faces(),
                "solids": p.shape.solids,
                "surface_types": types,
                "triangles": triangles.get(i).copied().unwrap_or(0),
                "color": color(p.material),
                "face_colors": face_colors,
                "size": p.shape.diagonal(),
                "metadata": metadata_object(&p.metadata),
            })
        })
        .collect();
    let leaves = scene.nodes.iter().filter(|n| n.prototype.is_some()).count();
    let total: usize = triangles
        .iter()
        .zip(&counts)
        .map(|(t, &n)| t * n as usize)
        .sum();
    json!({
        "file": scene.source_name,
        "scene_id": scene.id.0,
        "file_unit": scene.file_unit,
        "unit_to_meter": scene.unit_to_meter,
        "codepage": scene.codepage,
        "reader": scene.reader,
        "counts": {
            "nodes": scene.nodes.len(),
            "leaves": leaves,
            "prototypes": scene.prototypes.len(),
            "materials": scene.materials.len(),
            "triangles": total,
        },
        "materials": scene.materials.iter().map(|m| json!({"name": m.name, "srgba": m.srgba, "hex": hex(m.srgba)})).collect::<Vec<_>>(),
        "parts": parts,
        "tree": scene.roots().map(|r| node(scene, &children, r, &color)).collect::<Vec<_>>(),
        "warnings": scene.warnings,
        "failures": failures,
    })
}

/// " #RRGGBB" for a material, empty for none.
fn color_suffix(scene: &Scene, material: Option<u32>) -> String {
    material
        .and_then(|m| scene.materials.get(m as usize))
        .map(|m| format!(" {}", hex(m.srgba)))
        .unwrap_or_default()
}

fn print_tree(scene: &Scene, triangles: &[usize]) {
    let counts = scene.instance_counts();
    let children = scene.children();
    println!(
        "{}  ({} nodes, {} parts, {} colours, file unit {}, model unit {} m, names {})",
        scene.source_name,
        scene.nodes.len(),
        scene.prototypes.len(),
        scene.materials.len(),
        if scene.file_unit.is_empty() {
            "?"
        } else {
            &scene.file_unit
        },
        scene.unit_to_meter,
        scene.codepage
    );
    fn walk(
        scene: &Scene,
        children: &[Vec<u32>],
        counts: &[u32],
        triangles: &[usize],
        i: u32,
        depth: usize,
    ) {
        let n = &scene.nodes[i as usize];
        let color = color_suffix(scene, n.material);
        match n.prototype {
            Some(p) => {
                let proto = &scene.prototypes[p as usize];
                let pc = color_suffix(scene, proto.material);
                println!(
                    "{:indent$}{}  [part {} ×{}, {} faces, {} triangles{pc}{color}]",
                    "",
                    n.display_name(),
                    proto.id,
                    counts[p as usize],
                    proto.shape.faces(),
                    triangles.get(p as usize).copied().unwrap_or(0),
                    indent = depth * 2
                );
            }
            None => println!(
                "{:indent$}{}{color}",
                "",
                n.display_name(),
                indent = depth * 2
            ),
        }
        for &c in &children[i as usize] {
            walk(scene, children, counts, triangles, c, depth + 1);
        }
    }
    for r in scene.roots() {
        walk(scene, &children, &counts, triangles, r, 1);
    }
}

/// A part's metadata as a JSON object (keys sorted, as serde_json keeps them).
fn metadata_object(metadata: &[(String, String)]) -> Value {
    Value::Object(
        metadata
            .iter()
            .map(|(k, v)| (k.clone(), Value::String(v.clone())))
            .collect(),
    )
}
