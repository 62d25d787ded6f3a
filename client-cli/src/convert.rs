//! `cadmesh convert`: STEP in, FBX or GLB out, through the cache (several inputs into a
//! directory: `batch.rs`).

use crate::args::ConvertArgs;
use crate::client::{Client, PartChange};
use crate::failure::{Failure, EXIT_CONVERT, EXIT_OUTPUT, EXIT_USAGE};
use crate::ui::Ui;
use cadmesh_engine::export::structure::StructureReport;
use cadmesh_engine::export::Format;
use cadmesh_engine::hidden::{HiddenMode, HiddenReport};
use cadmesh_engine::progress::Progress;
use cadmesh_engine::select::Selector;
use std::fs::File;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// The output is written here first and renamed at the end, so that a failed conversion never
/// leaves a half-written file under the requested name.
pub(crate) fn partial_path(output: &Path) -> PathBuf {
    let mut name = output
        .file_name()
        .map(|n| n.to_os_string())
        .unwrap_or_default();
    name.push(format!(".partial-{}", std::process::id()));
    output.with_file_name(name)
}

/// The process's peak resident memory so far (Linux `VmHWM`), for `--json` reports.
fn peak_rss_bytes() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

pub(crate) fn cannot_write(output: &Path, e: impl std::fmt::Display) -> Failure {
    Failure::new(
        EXIT_OUTPUT,
        format!("cannot write {}: {e}", output.display()),
    )
}

/// Creates the partial file first (an unwritable output fails before any work), hands it to
/// `body`, and renames it to `output` on success or removes it on failure.
fn write_atomically(
    output: &Path,
    body: impl FnOnce(File) -> Result<(), Failure>,
) -> Result<(), Failure> {
    let partial = partial_path(output);
    let file = File::create(&partial).map_err(|e| cannot_write(output, e))?;
    let result = body(file)
        .and_then(|()| std::fs::rename(&partial, output).map_err(|e| cannot_write(output, e)));
    if result.is_err() {
        let _ = std::fs::remove_file(&partial);
    }
    result
}

/// The format `--output`'s extension asks for.
fn output_format(args: &ConvertArgs) -> Result<Format, Failure> {
    Format::from_path(&args.output).ok_or_else(|| {
        Failure::new(
            EXIT_USAGE,
            format!(
                "--output {}: unknown format; use a .fbx or .glb file name",
                args.output.display()
            ),
        )
    })
}

/// Warns about each part that could not be tessellated; with --strict, any is a failure.
fn report_failures(ui: &Ui, failures: &[String], strict: bool) -> Result<(), Failure> {
    for f in failures {
        ui.warn(&format!("skipped {f}"));
    }
    if strict && !failures.is_empty() {
        return Err(Failure::new(
            EXIT_CONVERT,
            format!(
                "{} part(s) could not be tessellated (--strict)",
                failures.len()
            ),
        ));
    }
    Ok(())
}

/// `cadmesh convert`: import, give every part the flags' settings, mesh, export, through any
/// [`Client`]; the output appears only when all of it worked.
pub fn run(
    c: &mut dyn Client,
    args: &ConvertArgs,
    ui: &Ui,
    root: &Progress,
) -> Result<(), Failure> {
    if args.writes_directory() {
        return crate::batch::run(c, args, ui, root);
    }
    let input = &args.inputs[0];
    let format = output_format(args)?;
    let options = args.import.options()?;
    // The flags are checked before any work; a profile's options come once the scene is in.
    args.export.profile()?;
    refuse_chord_beside_budget(&args.export.options()?, args)?;
    let base_params = args.mesh.params()?;
    let part_triangles = args.count.get(&args.mesh)?;
    let mut change = PartChange {
        part_triangles,
        // With a count per part, the flags give the rest of the parameters.
        params: (args.mesh.any() || part_triangles.is_some())
            .then(|| args.mesh.params())
            .transpose()?,
        // UVs are on unless this command says --no-uv (an earlier --no-uv does not stick);
        // the other UV options stay with each part unless given.
        uv: Some(args.uv.change()),
    };
    write_atomically(&args.output, |mut file| {
        let shown = input.display().to_string();
        let (spinner, progress) = ui.import(&shown, root);
        let imported = c.import(input, &options, &progress);
        spinner.finish_and_clear();
        let imported = imported?;
        let import_peak = peak_rss_bytes();
        let scene = &imported.scene;
        for w in &scene.warnings {
            ui.warn(w);
        }
        let mut export = crate::client::export_options(c, &args.export, &scene.id.0)?;
        refuse_chord_beside_budget(&export, args)?;
        if part_triangles.is_some() && export.target_triangles.is_some() {
            return Err(Failure::new(
                EXIT_USAGE,
                "--part-triangles and --target-triangles both choose the chords; give one",
            ));
        }
        // A budget is fitted here, once the scene is in, and its chord given to every part like
        // --relative would be: the parts are meshed once, at that chord, and keep it.
        let budget_target = export.target_triangles.take();

        let budget = match budget_target {
            Some(target) => {
                let b = c.fit_budget(scene, target, Some(&base_params), root)?;
                // --chord-tolerance is refused beside a budget: the base chord is relative and
                // no part's size is needed.
                change.params = Some(cadmesh_engine::budget::params_at(
                    &base_params,
                    0.0,
                    b.relative_chord,
                ));
                Some(b)
            }
            None => None,
        };
        let bar = ui.parts(scene.prototypes.len(), "tessellating");
        let meshed = c.tessellate(scene, &Selector::All, &change, root, &|done, _| {
            bar.set_position(done as u64)
        });
        bar.finish_and_clear();
        let meshed = meshed?;
        let tessellation_peak = peak_rss_bytes();
        for w in &meshed.warnings {
            ui.warn(w);
        }
        report_failures(ui, &meshed.failures, args.strict)?;

        let started = Instant::now();
        let mut exported = c.export(scene, format, &export, &mut file, root)?;
        exported.budget = budget.or(exported.budget);
        let lod_triangles = &exported.lod_triangles;
        file.sync_all().map_err(|e| cannot_write(&args.output, e))?;
        let export_time = started.elapsed();

        let stats = &meshed.stats;
        let meshes = stats.parts - stats.untessellated;
        if args.json {
            let phases: serde_json::Map<String, serde_json::Value> = imported
                .phases
                .iter()
                .map(|(k, v)| (k.clone(), serde_json::json!(v)))
                .collect();
            let summary = serde_json::json!({
                "output": args.output.display().to_string(),
                "scene_id": scene.id.0,
                "nodes": scene.nodes.len(),
                "parts": scene.prototypes.len(),
                "meshes": meshes,
                "triangles": stats.triangles,
                "failures": meshed.failures,
                "import": {
                    "seconds": imported.elapsed.as_secs_f64(),
                    "cached": imported.cached,
                    "kernel_phases": phases,
                    "peak_rss_bytes": import_peak,
                },
                "tessellation": {
                    "seconds": meshed.seconds,
                    "meshed": meshed.meshed,
                    "cached": meshed.cached,
                    "peak_rss_bytes": tessellation_peak,
                    "uv": uv_json(&meshed.uv),
                    "budget": meshed.budget.as_ref().map(budget_json),
                },
                "export": {
                    "seconds": export_time.as_secs_f64(),
                    "lod_triangles": lod_triangles,
                    "lod_levels": lod_levels_json(lod_triangles, &exported.lod_levels),
                    "hidden": exported.hidden.as_ref().map(hidden_json),
                    "structure": exported.structure.as_ref().map(structure_json),
                    "budget": exported.budget.as_ref().map(budget_json),
                    "peak_rss_bytes": peak_rss_bytes(),
                },
            });
            println!("{summary}");
        }
        if let Some(h) = &exported.hidden {
            ui.note(&hidden_summary(h));
        }
        if let Some(b) = &exported.budget {
            ui.note(&format!(
                "triangle budget {}: relative chord {:.3e} gives {} triangles drawn ({} counts, {:.2} s){}",
                b.target,
                b.relative_chord,
                b.triangles,
                b.evaluations,
                b.elapsed.as_secs_f64(),
                if b.reached {
                    String::new()
                } else {
                    "; not within 5 %: no chord in range comes closer".to_owned()
                }
            ));
        }
        if let Some(s) = &exported.structure {
            ui.note(&format!(
                "structure: draw calls {} -> {}, nodes {} -> {}, meshes {} -> {}, triangles drawn {} -> {}",
                s.draw_calls[0],
                s.draw_calls[1],
                s.nodes[0],
                s.nodes[1],
                s.meshes[0],
                s.meshes[1],
                s.triangles[0],
                s.triangles[1],
            ));
        }
        if !lod_triangles.is_empty() {
            let per_level: Vec<String> = lod_triangles.iter().map(u64::to_string).collect();
            ui.note(&format!(
                "levels of detail, triangles per level (each part once): {}",
                per_level.join(" / ")
            ));
            for (k, made) in exported.lod_levels.iter().enumerate() {
                if let Some(b) = &made.budget {
                    ui.note(&format!(
                        "LOD{}: {} triangles drawn asked, relative chord {:.3e} gives {}{}",
                        k + 1,
                        b.target,
                        b.relative_chord,
                        b.triangles,
                        if b.reached {
                            ""
                        } else {
                            " (the coarsest chord cannot reach it: simplified)"
                        }
                    ));
                }
                if made.simplified > 0 {
                    ui.note(&format!(
                        "LOD{}: {} part(s) simplified by edge collapse (the B-rep at the level's chord was not lighter)",
                        k + 1,
                        made.simplified
                    ));
                }
            }
            if let Some(s) = exported
                .structure
                .as_ref()
                .filter(|s| s.dropped.iter().any(|&d| d > 0))
            {
                let per_level: Vec<String> = s.dropped.iter().map(u64::to_string).collect();
                ui.note(&format!(
                    "merged levels leave out parts too small to see while they show, per level after LOD0: {}",
                    per_level.join(" / ")
                ));
            }
        }
        ui.note(&format!(
            "wrote {}: {} nodes, {} meshes, {} triangles in the scene (import {:.2} s{}, tessellation {:.2} s, {} part(s) from cache, export {:.2} s)",
            args.output.display(),
            scene.nodes.len(),
            meshes,
            stats.triangles,
            imported.elapsed.as_secs_f64(),
            if imported.cached { " from cache" } else { "" },
            meshed.seconds,
            meshed.cached,
            export_time.as_secs_f64(),
        ));
        Ok(())
    })
}

/// A budget chooses the chord itself: refused beside the flags that would give one.
fn refuse_chord_beside_budget(
    export: &cadmesh_engine::engine::ExportOptions,
    args: &ConvertArgs,
) -> Result<(), Failure> {
    if export.target_triangles.is_some()
        && (args.mesh.chord_tolerance.is_some() || args.mesh.relative.is_some())
    {
        return Err(Failure::new(
            EXIT_USAGE,
            "--target-triangles chooses the chord itself: leave out --chord-tolerance and --relative",
        ));
    }
    Ok(())
}

/// The triangle budget's report in the `--json` report.
pub(crate) fn budget_json(b: &cadmesh_engine::budget::BudgetReport) -> serde_json::Value {
    serde_json::json!({
        "target": b.target,
        "triangles": b.triangles,
        "relative_chord": b.relative_chord,
        "evaluations": b.evaluations,
        "reached": b.reached,
        "per_part": b.per_part,
        "seconds": b.elapsed.as_secs_f64(),
        "parts": b.parts.iter().map(|(id, name, chord)| serde_json::json!({
            "id": id, "name": name, "chord": chord,
        })).collect::<Vec<_>>(),
    })
}

/// The structure step's report in the `--json` report: each count before and after, and the
/// parts merged levels leave out.
fn structure_json(s: &StructureReport) -> serde_json::Value {
    serde_json::json!({
        "nodes": s.nodes,
        "meshes": s.meshes,
        "draw_calls": s.draw_calls,
        "triangles": s.triangles,
        "dropped": s.dropped,
    })
}

/// How each level after LOD0 was made, in the `--json` report.
fn lod_levels_json(
    triangles: &[u64],
    levels: &[cadmesh_engine::engine::LevelMade],
) -> serde_json::Value {
    levels
        .iter()
        .enumerate()
        .map(|(k, m)| {
            serde_json::json!({
                "level": k + 1,
                "triangles": triangles.get(k + 1),
                "budget": m.budget.as_ref().map(budget_json),
                "simplified": m.simplified,
                "drawn": m.drawn,
            })
        })
        .collect()
}

/// Hidden-geometry removal's report in the `--json` report.
fn hidden_json(h: &HiddenReport) -> serde_json::Value {
    serde_json::json!({
        "mode": match h.mode {
            HiddenMode::Off => "off",
            HiddenMode::Parts => "parts",
            HiddenMode::Faces => "faces",
        },
        "tagged_only": h.tag_only,
        "occurrences_before": h.occurrences_before,
        "hidden_occurrences": h.occurrences,
        "hidden_faces": h.faces,
        "triangles_before": h.triangles_before,
        "triangles_after": h.triangles_after,
        "rays": h.rays,
        "seconds": h.elapsed.as_secs_f64(),
    })
}

/// One line for the terminal: what was hidden, and the first few names.
fn hidden_summary(h: &HiddenReport) -> String {
    const SHOWN: usize = 5;
    let mut names: Vec<&str> = h
        .occurrences
        .iter()
        .take(SHOWN)
        .map(String::as_str)
        .collect();
    if h.occurrences.len() > SHOWN {
        names.push("…");
    }
    format!(
        "hidden geometry: {} of {} occurrence(s){}{} {} ({} rays, {:.2} s){}",
        h.occurrences.len(),
        h.occurrences_before,
        if h.mode == HiddenMode::Faces {
            format!(" and {} face(s)", h.faces)
        } else {
            String::new()
        },
        if h.tag_only { "," } else { ";" },
        if h.tag_only {
            "tagged cadmesh_hidden, kept".to_owned()
        } else {
            format!(
                "triangles drawn {} -> {}",
                h.triangles_before, h.triangles_after
            )
        },
        h.rays,
        h.elapsed.as_secs_f64(),
        if names.is_empty() {
            String::new()
        } else {
            format!(": {}", names.join(", "))
        },
    )
}

/// The UV step's profile in the `--json` report (summed over the parts meshed; times are CPU
/// time on the threads that ran them, so they can exceed the wall time).
fn uv_json(p: &cadmesh_geometry::uv::UnwrapProfile) -> serde_json::Value {
    serde_json::json!({
        "seconds": p.total_seconds(),
        "face_charts_seconds": p.face_charts_seconds,
        "user_merge_seconds": p.user_merge_seconds,
        "smooth_merge_seconds": p.smooth_merge_seconds,
        "pack_seconds": p.pack_seconds,
        "geometry_seconds": p.geometry_seconds,
        "validate_seconds": p.validate_seconds,
        "lscm_seconds": p.lscm_seconds,
        "lscm_solves": p.lscm_solves,
        "cg_iterations": p.cg_iterations,
        "merge_attempts": p.merge_attempts,
        "merged_aligned": p.merged_aligned,
        "merged_solved": p.merged_solved,
        "refused_misfit": p.refused_misfit,
        "refused_folded": p.refused_folded,
        "refused_stretch": p.refused_stretch,
        "refused_slender": p.refused_slender,
        "cut_charts": p.cut_charts,
        "relaid_charts": p.relaid_charts,
    })
}
