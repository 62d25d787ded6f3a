//! `cadmesh convert`: STEP in, FBX or GLB out, through the cache.

use crate::args::ConvertArgs;
use crate::failure::{Failure, EXIT_CONVERT, EXIT_OUTPUT, EXIT_USAGE};
use crate::ui::Ui;
use cadmesh_engine::export::Format;
use cadmesh_engine::progress::Progress;
use cadmesh_engine::Engine;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// The output is written here first and renamed at the end, so that a failed conversion never
/// leaves a half-written file under the requested name.
fn partial_path(output: &Path) -> PathBuf {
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

fn cannot_write(output: &Path, e: impl std::fmt::Display) -> Failure {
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

/// The UV flags as the API's options (unset fields keep the part's own).
pub(crate) fn uv_options_pb(a: &crate::args::UvArgs) -> cadmesh_proto::v1::UvOptions {
    cadmesh_proto::v1::UvOptions {
        max_stretch: a.max_stretch.unwrap_or(0.0),
        resolution: a.uv_resolution.unwrap_or(0),
        padding: a.uv_padding,
        texel_density: a.texel_density.unwrap_or(0.0),
        lightmap_resolution: a.lightmap.unwrap_or(0),
        disabled: a.no_uv,
    }
}

/// `convert --server`: upload, re-tessellate when asked, export on the daemon, write here.
pub fn run_remote(
    remote: &mut crate::backend::Remote,
    args: &ConvertArgs,
    ui: &Ui,
) -> Result<(), Failure> {
    use cadmesh_engine::select::Selector;
    use cadmesh_proto::v1::Format as PbFormat;
    let format = match output_format(args)? {
        Format::Fbx => PbFormat::Fbx,
        Format::Glb => PbFormat::Glb,
    };
    let params = if args.mesh.any() {
        Some(args.mesh.params()?)
    } else {
        None
    };
    write_atomically(&args.output, |mut file| {
        let codepage = args.import.codepage.clone().unwrap_or_default();
        let imported = remote.upload(&args.input, &codepage)?;
        let scene = imported.scene.unwrap_or_default();
        // As embedded: UVs on unless --no-uv, other UV flags kept by each part.
        let options = uv_options_pb(&args.uv);
        for part in &scene.parts {
            remote.edit_charts(cadmesh_proto::v1::EditChartsRequest {
                scene_id: scene.scene_id.clone(),
                part_id: part.part_id.clone(),
                edit: None,
                options: Some(options),
            })?;
        }
        let meshed = remote.tessellate(&scene.scene_id, &Selector::All, params.as_ref())?;
        report_failures(ui, &meshed.failures, args.strict)?;
        let bytes = remote.export(&scene.scene_id, format)?;
        std::io::Write::write_all(&mut file, &bytes)
            .and_then(|()| file.sync_all())
            .map_err(|e| cannot_write(&args.output, e))?;
        ui.note(&format!(
            "wrote {} ({} bytes, scene {})",
            args.output.display(),
            bytes.len(),
            scene.scene_id
        ));
        Ok(())
    })
}

pub fn run(engine: &Engine, args: &ConvertArgs, ui: &Ui, root: &Progress) -> Result<(), Failure> {
    let format = output_format(args)?;
    let params = args.mesh.params()?;
    let options = args.import.options()?;
    let user_params = args.mesh.any().then_some(params);
    write_atomically(&args.output, |file| {
        convert(engine, args, ui, root, format, user_params, &options, file)
    })
}

#[allow(clippy::too_many_arguments)]
fn convert(
    engine: &Engine,
    args: &ConvertArgs,
    ui: &Ui,
    root: &Progress,
    format: Format,
    user_params: Option<cadmesh_engine::tessellation::TessellationParams>,
    options: &cadmesh_engine::import::ImportOptions,
    file: File,
) -> Result<(), Failure> {
    let shown = args.input.display().to_string();
    let (bar, progress) = ui.import(&shown, root);
    let imported = engine.import_file(&args.input, options, &progress);
    bar.finish_and_clear();
    let imported = imported?;
    let import_peak = peak_rss_bytes();
    let mut scene = imported.scene;
    for w in &scene.warnings {
        ui.warn(w);
    }
    if let Some(params) = user_params {
        engine.set_params(&mut scene, None, params)?;
    }
    // UVs are on unless this command says --no-uv (an earlier --no-uv does not stick); the
    // other UV options stay with each part.
    let uv_off = scene
        .prototypes
        .iter()
        .any(|p| p.uv.enabled == args.uv.no_uv);
    if args.uv.any() || uv_off {
        engine.set_uv(&mut scene, None, |s| args.uv.apply(s))?;
    }

    let bar = ui.parts(scene.prototypes.len(), "tessellating");
    let on_part = |done: usize, _total: usize| bar.set_position(done as u64);
    let meshed = engine.meshes(&scene, root, &on_part);
    bar.finish_and_clear();
    let (meshes, report) = meshed?;
    let tessellation_peak = peak_rss_bytes();
    for w in &report.warnings {
        ui.warn(w);
    }
    report_failures(ui, &report.failures, args.strict)?;

    let started = Instant::now();
    let mut out = BufWriter::new(file);
    engine.export(&scene, &meshes, format, &mut out)?;
    out.into_inner()
        .map_err(|e| cannot_write(&args.output, e.error()))?
        .sync_all()
        .map_err(|e| cannot_write(&args.output, e))?;
    let export_time = started.elapsed();

    let counts = scene.instance_counts();
    let triangles: usize = report
        .triangles
        .iter()
        .zip(&counts)
        .map(|(t, &n)| t * n as usize)
        .sum();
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
            "meshes": meshes.iter().filter(|m| m.is_some()).count(),
            "triangles": triangles,
            "failures": report.failures,
            "import": {
                "seconds": imported.elapsed.as_secs_f64(),
                "cached": imported.cached,
                "kernel_phases": phases,
                "peak_rss_bytes": import_peak,
            },
            "tessellation": {
                "seconds": report.elapsed.as_secs_f64(),
                "meshed": report.meshed,
                "cached": report.cached,
                "peak_rss_bytes": tessellation_peak,
            },
            "export": {
                "seconds": export_time.as_secs_f64(),
                "peak_rss_bytes": peak_rss_bytes(),
            },
        });
        println!("{summary}");
    }
    ui.note(&format!(
        "wrote {}: {} nodes, {} meshes, {} triangles in the scene (import {:.2} s{}, tessellation {:.2} s, {} part(s) from cache, export {:.2} s)",
        args.output.display(),
        scene.nodes.len(),
        meshes.iter().filter(|m| m.is_some()).count(),
        triangles,
        imported.elapsed.as_secs_f64(),
        if imported.cached { " from cache" } else { "" },
        report.elapsed.as_secs_f64(),
        report.cached,
        export_time.as_secs_f64(),
    ));
    Ok(())
}
