//! `cadmesh uv`: a part's charts and their quality; merge, split, repack; a picture of the atlas.

use crate::args::UvCmdArgs;
use crate::backend::Remote;
use crate::failure::{Failure, EXIT_OUTPUT, EXIT_USAGE};
use crate::ui::Ui;
use cadmesh_engine::engine::ChartEdit;
use cadmesh_engine::progress::Progress;
use cadmesh_engine::scene::Scene;
use cadmesh_engine::select::Selector;
use cadmesh_engine::Engine;
use cadmesh_geometry::mesh::Mesh;
use cadmesh_geometry::uv::metrics::{self, ChartSummary, UvMetrics};
use cadmesh_geometry::uv::raster;
use cadmesh_geometry::uv::UvEdits;
use cadmesh_proto::v1 as pb;
use serde_json::{json, Value};
use std::path::{Path, PathBuf};
use std::sync::Arc;

pub fn run(engine: &Engine, args: &UvCmdArgs, ui: &Ui, root: &Progress) -> Result<(), Failure> {
    let options = args.import.options()?;
    let (bar, progress) = ui.import(&args.input.display().to_string(), root);
    let imported = engine.import_file(&args.input, &options, &progress);
    bar.finish_and_clear();
    let mut scene = imported?.scene;
    let selected = select(&scene, &args.parts, &args.input)?;
    let editing = edits_one_part(args, &selected)?;
    if args.mesh.any() {
        engine.set_params(&mut scene, Some(&selected), args.mesh.params()?)?;
    }
    // Asking for a part's UVs turns them on, whatever an earlier `convert --no-uv` chose.
    if args.uv.any() || selected.iter().any(|&p| !scene.prototypes[p].uv.enabled) {
        engine.set_uv(&mut scene, Some(&selected), |s| args.uv.apply(s))?;
    }
    if args.reset {
        engine.set_uv(&mut scene, Some(&selected), |s| {
            s.edits = Default::default()
        })?;
    }
    let mut meshes = mesh(engine, &scene, &selected, ui, root)?;
    if editing {
        let p = selected[0];
        if !args.merge.is_empty() {
            let edit = ChartEdit::Merge(args.merge.clone());
            meshes[p] = Some(engine.edit_charts(&mut scene, p, &edit, root)?);
        }
        if !args.split.is_empty() {
            let edit = ChartEdit::Split(args.split.clone());
            meshes[p] = Some(engine.edit_charts(&mut scene, p, &edit, root)?);
        }
    }

    let mut parts = Vec::new();
    for &p in &selected {
        let proto = &scene.prototypes[p];
        let Some(mesh) = meshes[p].as_deref() else {
            continue;
        };
        if let Some(png) = &args.png {
            let path = if selected.len() == 1 {
                png.clone()
            } else {
                per_part(png, &proto.id.0)
            };
            let size = args.png_size.unwrap_or(mesh.uv_resolution.clamp(64, 2048));
            write_png(&path, size, &raster::picture(mesh, size))?;
            ui.note(&format!("wrote {}", path.display()));
        }
        parts.push(PartUv {
            part: p,
            resolution: mesh.uv_resolution,
            charts: metrics::charts(mesh),
            metrics: metrics::measure(mesh, mesh.uv_resolution),
            triangle_charts: mesh.triangle_charts.clone().unwrap_or_default(),
            edits: proto.uv.edits.clone(),
        });
    }
    report(&scene, &parts, args.json);
    Ok(())
}

/// `cadmesh uv --server`: the same, done by the daemon (`EditCharts`, `GetCharts`).
pub fn run_remote(remote: &mut Remote, args: &UvCmdArgs) -> Result<(), Failure> {
    if args.png.is_some() {
        return Err(Failure::new(
            EXIT_USAGE,
            "--png draws from the part's mesh and works embedded; run `cadmesh uv` without --server for the picture",
        ));
    }
    let codepage = args.import.codepage.clone().unwrap_or_default();
    let imported = remote.upload(&args.input, &codepage)?;
    let scene = cadmesh_proto::convert::scene_from_pb(&imported.scene.unwrap_or_default());
    let selected = select(&scene, &args.parts, &args.input)?;
    edits_one_part(args, &selected)?;
    let ids: Vec<String> = selected
        .iter()
        .map(|&p| scene.prototypes[p].id.0.clone())
        .collect();
    if args.mesh.any() {
        let params = args.mesh.params()?;
        remote.tessellate(&scene.id.0, &Selector::Parts(ids.clone()), Some(&params))?;
    }
    use pb::edit_charts_request::Edit;
    let request =
        |part: &str, edit: Option<Edit>, options: Option<pb::UvOptions>| pb::EditChartsRequest {
            scene_id: scene.id.0.clone(),
            part_id: part.to_owned(),
            edit,
            options,
        };
    let mut answers = Vec::new();
    for (k, id) in ids.iter().enumerate() {
        // As embedded: asking for a part's UVs turns them on; other options only when given.
        let options = Some(crate::convert::uv_options_pb(&args.uv));
        let reset = args.reset.then_some(Edit::Reset(true));
        let mut charts = remote.edit_charts(request(id, reset, options))?;
        if k == 0 && !args.merge.is_empty() {
            let merge = Edit::Merge(pb::ChartIds {
                ids: args.merge.clone(),
            });
            charts = remote.edit_charts(request(id, Some(merge), None))?;
        }
        if k == 0 && !args.split.is_empty() {
            let split = Edit::Split(pb::ChartIds {
                ids: args.split.clone(),
            });
            charts = remote.edit_charts(request(id, Some(split), None))?;
        }
        answers.push((selected[k], charts));
    }
    let parts: Vec<PartUv> = answers
        .into_iter()
        .map(|(p, c)| PartUv {
            part: p,
            resolution: c.resolution,
            charts: c
                .charts
                .iter()
                .map(|x| ChartSummary {
                    id: x.id,
                    faces: x.faces.clone(),
                    triangles: x.triangles,
                    stretch: x.stretch,
                    area: x.area,
                })
                .collect(),
            metrics: c
                .metrics
                .as_ref()
                .map(cadmesh_proto::convert::uv_metrics_from_pb)
                .unwrap_or_default(),
            triangle_charts: c.triangle_charts,
            edits: UvEdits {
                merges: c.merges.into_iter().map(|g| g.faces).collect(),
                isolated: c.isolated,
            },
        })
        .collect();
    report(&scene, &parts, args.json);
    Ok(())
}

/// One part's UVs as reported, from an embedded mesh or the daemon's answer.
struct PartUv {
    part: usize,
    resolution: u32,
    charts: Vec<ChartSummary>,
    metrics: UvMetrics,
    triangle_charts: Vec<u32>,
    edits: UvEdits,
}

fn report(scene: &Scene, parts: &[PartUv], json: bool) {
    if json {
        let out: Vec<Value> = parts.iter().map(|p| part_json(scene, p)).collect();
        println!(
            "{}",
            json!({ "file": scene.source_name, "scene_id": scene.id.0, "parts": out })
        );
        return;
    }
    for p in parts {
        let proto = &scene.prototypes[p.part];
        let m = &p.metrics;
        println!(
            "{} [{}]: {} charts, stretch {:.3} (max {:.2}), angle error {:.2}° (max {:.1}°), utilization {:.0}%, seams {:.2}·√area, {} flipped, {} overlapping, {} mirrored",
            proto.name, proto.id, m.charts, m.stretch_l2, m.stretch_max, m.angle_mean_deg, m.angle_max_deg,
            m.utilization * 100.0, m.seam_ratio, m.flipped, m.overlapping_pairs, m.mirrored
        );
        for c in &p.charts {
            println!(
                "  chart {:>3}: {:>6} triangles, stretch {:.3}, faces {:?}",
                c.id, c.triangles, c.stretch, c.faces
            );
        }
    }
}

/// Whether the command edits charts; chart ids belong to one part, so an edit needs exactly one.
fn edits_one_part(args: &UvCmdArgs, selected: &[usize]) -> Result<bool, Failure> {
    let editing = !args.merge.is_empty() || !args.split.is_empty();
    if editing && selected.len() != 1 {
        return Err(Failure::new(
            EXIT_USAGE,
            "--merge and --split change one part's charts: give exactly one --part",
        ));
    }
    Ok(editing)
}

fn select(scene: &Scene, ids: &[String], input: &Path) -> Result<Vec<usize>, Failure> {
    if ids.is_empty() {
        return Ok((0..scene.prototypes.len()).collect());
    }
    ids.iter()
        .map(|id| {
            scene
                .prototypes
                .iter()
                .position(|p| p.id.0 == *id)
                .ok_or_else(|| {
                    Failure::new(
                        EXIT_USAGE,
                        format!(
                            "--part {id}: no such part in {} (see `cadmesh inspect {}`)",
                            input.display(),
                            input.display()
                        ),
                    )
                })
        })
        .collect()
}

fn mesh(
    engine: &Engine,
    scene: &Scene,
    selected: &[usize],
    ui: &Ui,
    root: &Progress,
) -> Result<Vec<Option<Arc<Mesh>>>, Failure> {
    let bar = ui.parts(selected.len(), "unwrapping");
    let on_part = |done: usize, _: usize| bar.set_position(done as u64);
    let meshed = engine.meshes_of(scene, Some(selected), root, &on_part);
    bar.finish_and_clear();
    let (meshes, report) = meshed?;
    for w in report.warnings.iter().chain(&report.failures) {
        ui.warn(w);
    }
    Ok(meshes)
}

fn per_part(png: &Path, part: &str) -> PathBuf {
    let stem = png
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "atlas".into());
    png.with_file_name(format!("{stem}.{part}.png"))
}

fn write_png(path: &Path, size: u32, rgb: &[u8]) -> Result<(), Failure> {
    let fail = |e: &dyn std::fmt::Display| {
        Failure::new(EXIT_OUTPUT, format!("cannot write {}: {e}", path.display()))
    };
    let file = std::fs::File::create(path).map_err(|e| fail(&e))?;
    let mut encoder = png::Encoder::new(std::io::BufWriter::new(file), size, size);
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    let mut writer = encoder.write_header().map_err(|e| fail(&e))?;
    writer.write_image_data(rgb).map_err(|e| fail(&e))?;
    writer.finish().map_err(|e| fail(&e))
}

/// The JSON report of one part.
fn part_json(scene: &Scene, p: &PartUv) -> Value {
    let proto = &scene.prototypes[p.part];
    let mut face_charts: Vec<Vec<u32>> = vec![Vec::new(); proto.shape.faces() as usize];
    for c in &p.charts {
        for &f in &c.faces {
            if let Some(list) = face_charts.get_mut(f as usize) {
                list.push(c.id);
            }
        }
    }
    let m = &p.metrics;
    json!({
        "id": proto.id.0,
        "name": proto.name,
        "resolution": p.resolution,
        "metrics": {
            "charts": m.charts,
            "stretch_l2": m.stretch_l2,
            "stretch_max": m.stretch_max,
            "angle_mean_deg": m.angle_mean_deg,
            "angle_max_deg": m.angle_max_deg,
            "utilization": m.utilization,
            "seam_ratio": m.seam_ratio,
            "flipped": m.flipped,
            "overlapping_pairs": m.overlapping_pairs,
            "mirrored": m.mirrored,
        },
        "charts": p.charts.iter().map(|c| json!({
            "id": c.id, "faces": c.faces, "triangles": c.triangles, "stretch": c.stretch, "area": c.area,
        })).collect::<Vec<_>>(),
        "face_charts": face_charts,
        "triangle_charts": p.triangle_charts,
        "uv_edits": {
            "merges": p.edits.merges,
            "isolated": p.edits.isolated,
        },
    })
}
