//! `cadmesh uv`: a part's charts and their quality; merge, split, repack; a picture of the atlas.

use crate::args::UvCmdArgs;
use crate::client::{Client, PartChange};
use crate::failure::{Failure, EXIT_OUTPUT, EXIT_USAGE};
use crate::ui::Ui;
use cadmesh_engine::engine::ChartEdit;
use cadmesh_engine::progress::Progress;
use cadmesh_engine::scene::Scene;
use cadmesh_engine::select::Selector;
use cadmesh_engine::uv::PartCharts;
use cadmesh_geometry::uv::raster;
use serde_json::{json, Value};
use std::path::{Path, PathBuf};

/// `cadmesh uv`: each selected part's charts, after the flags' options and edits.
pub fn run(c: &mut dyn Client, args: &UvCmdArgs, ui: &Ui, root: &Progress) -> Result<(), Failure> {
    let options = args.import.options()?;
    let (spinner, progress) = ui.import(&args.input.display().to_string(), root);
    let imported = c.import(&args.input, &options, &progress);
    spinner.finish_and_clear();
    let scene = imported?.scene;
    let selected = select(&scene, &args.parts, &args.input)?;
    let editing = edits_one_part(args, &selected)?;
    // Asking for a part's UVs turns them on, whatever an earlier `convert --no-uv` chose.
    let mut uv = args.uv.change();
    uv.enabled = Some(true);
    let change = PartChange {
        part_triangles: None,
        params: args.mesh.any().then(|| args.mesh.params()).transpose()?,
        uv: Some(uv),
    };
    let ids: Vec<String> = selected
        .iter()
        .map(|&p| scene.prototypes[p].id.0.clone())
        .collect();
    let bar = ui.parts(selected.len(), "unwrapping");
    let meshed = c.tessellate(&scene, &Selector::Parts(ids), &change, root, &|done, _| {
        bar.set_position(done as u64)
    });
    bar.finish_and_clear();
    let meshed = meshed?;
    for w in meshed.warnings.iter().chain(&meshed.failures) {
        ui.warn(w);
    }

    let meshed_parts: std::collections::HashSet<usize> = meshed
        .stats
        .per_part
        .iter()
        .filter(|s| s.triangles > 0)
        .map(|s| s.prototype)
        .collect();
    let mut parts = Vec::new();
    for (k, &p) in selected.iter().enumerate() {
        if !meshed_parts.contains(&p) {
            // No triangles (a part without faces, or one that failed, reported above): no
            // charts.
            continue;
        }
        let mut edits = Vec::new();
        if args.reset {
            edits.push(ChartEdit::Reset);
        }
        if editing && k == 0 {
            if !args.merge.is_empty() {
                edits.push(ChartEdit::Merge(args.merge.clone()));
            }
            if !args.split.is_empty() {
                edits.push(ChartEdit::Split(args.split.clone()));
            }
        }
        let mut charts = None;
        for edit in &edits {
            charts = Some(c.charts(&scene, p, None, Some(edit), root)?);
        }
        let charts = match charts {
            Some(charts) => charts,
            None => c.charts(&scene, p, None, None, root)?,
        };
        if let Some(png) = &args.png {
            let proto = &scene.prototypes[p];
            let path = if selected.len() == 1 {
                png.clone()
            } else {
                per_part(png, &proto.id.0)
            };
            let mesh = c.mesh(&scene, p, root)?;
            let size = args.png_size.unwrap_or(mesh.uv_resolution.clamp(64, 2048));
            write_png(&path, size, &raster::picture(&mesh, size))?;
            ui.note(&format!("wrote {}", path.display()));
        }
        parts.push(charts);
    }
    report(&scene, &parts, args.json);
    Ok(())
}

fn report(scene: &Scene, parts: &[PartCharts], json: bool) {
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
fn part_json(scene: &Scene, p: &PartCharts) -> Value {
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
