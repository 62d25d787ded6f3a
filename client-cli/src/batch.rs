//! `cadmesh convert IN... -o DIR/ --format glb,fbx`: several inputs into a directory, a few at
//! once, each output written atomically; a failing input is reported and the others go on.

use crate::args::{ConvertArgs, ExportArgs};
use crate::client::{Client, PartChange};
use crate::convert::{cannot_write, partial_path};
use crate::failure::{Failure, EXIT_CONVERT, EXIT_INTERRUPTED, EXIT_USAGE};
use crate::ui::Ui;
use cadmesh_engine::export::Format;
use cadmesh_engine::import::ImportOptions;
use cadmesh_engine::progress::Progress;
use cadmesh_engine::select::Selector;
use cadmesh_engine::source::file_stem;
use std::collections::HashMap;
use std::fs::File;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Instant;

/// One input's plan: where each format goes.
struct Planned {
    input: PathBuf,
    outputs: Vec<(Format, PathBuf)>,
}

/// What became of one input.
struct Outcome {
    input: PathBuf,
    result: Result<Converted, Failure>,
    seconds: f64,
}

struct Converted {
    outputs: Vec<PathBuf>,
    triangles: u64,
    parts: usize,
    skipped: Vec<String>,
}

/// The formats a `--format` list names, each once; .glb when it is empty.
pub(crate) fn formats(list: &[String]) -> Result<Vec<Format>, Failure> {
    if list.is_empty() {
        return Ok(vec![Format::Glb]);
    }
    let mut out = Vec::new();
    for f in list {
        let format = Format::from_path(Path::new(&format!("x.{}", f.trim()))).ok_or_else(|| {
            Failure::new(
                EXIT_USAGE,
                format!("--format {f}: unknown format; use glb, fbx or both (glb,fbx)"),
            )
        })?;
        if !out.contains(&format) {
            out.push(format);
        }
    }
    Ok(out)
}

/// Every input's outputs under `dir`; two inputs that would write the same file are refused
/// before anything runs.
fn plan(args: &ConvertArgs, formats: &[Format]) -> Result<Vec<Planned>, Failure> {
    let mut taken: HashMap<String, &Path> = HashMap::new();
    let mut planned = Vec::new();
    for input in &args.inputs {
        let stem = file_stem(input);
        if let Some(other) = taken.insert(stem.clone(), input) {
            return Err(Failure::new(
                EXIT_USAGE,
                format!(
                    "{} and {} would both be written as {}/{stem}.*: rename one or convert them separately",
                    other.display(),
                    input.display(),
                    args.output.display()
                ),
            ));
        }
        let outputs = formats
            .iter()
            .map(|&f| (f, args.output.join(format!("{stem}.{}", f.extension()))))
            .collect();
        planned.push(Planned {
            input: input.clone(),
            outputs,
        });
    }
    Ok(planned)
}

/// Converts one input into its outputs: every partial file is created first, all are renamed
/// only when every format was written.
fn convert_one(
    c: &mut dyn Client,
    job: &Planned,
    options: &ImportOptions,
    change: &PartChange,
    export: &ExportArgs,
    strict: bool,
    progress: &Progress,
) -> Result<Converted, Failure> {
    let mut partials = Vec::new();
    let result = (|| {
        for (_, output) in &job.outputs {
            let partial = partial_path(output);
            let file = File::create(&partial).map_err(|e| cannot_write(output, e))?;
            partials.push((partial, file));
        }
        let imported = c.import(&job.input, options, progress)?;
        let scene = &imported.scene;
        let export = crate::client::export_options(c, export, &scene.id.0)?;
        let meshed = c.tessellate(scene, &Selector::All, change, progress, &|_, _| {})?;
        if strict && !meshed.failures.is_empty() {
            return Err(Failure::new(
                EXIT_CONVERT,
                format!(
                    "{} part(s) could not be tessellated (--strict): {}",
                    meshed.failures.len(),
                    meshed.failures.join("; ")
                ),
            ));
        }
        for ((format, output), (_, file)) in job.outputs.iter().zip(partials.iter_mut()) {
            c.export(scene, *format, &export, file, progress)?;
            file.sync_all().map_err(|e| cannot_write(output, e))?;
        }
        for ((_, output), (partial, _)) in job.outputs.iter().zip(&partials) {
            std::fs::rename(partial, output).map_err(|e| cannot_write(output, e))?;
        }
        Ok(Converted {
            outputs: job.outputs.iter().map(|(_, o)| o.clone()).collect(),
            triangles: meshed.stats.triangles,
            parts: scene.prototypes.len(),
            skipped: meshed.failures.clone(),
        })
    })();
    if result.is_err() {
        for (partial, _) in &partials {
            let _ = std::fs::remove_file(partial);
        }
    }
    result
}

/// `cadmesh convert` into a directory.
pub fn run(
    c: &mut dyn Client,
    args: &ConvertArgs,
    ui: &Ui,
    root: &Progress,
) -> Result<(), Failure> {
    let formats = formats(&args.format)?;
    let options = args.import.options()?;
    // Checked before any work; each file's options are resolved once it is in (a profile
    // named without a scene is each file's own).
    args.export.profile()?;
    args.export.options()?;
    let export = &args.export;
    let change = PartChange {
        part_triangles: None,
        params: args.mesh.any().then(|| args.mesh.params()).transpose()?,
        uv: Some(args.uv.change()),
    };
    let jobs = plan(args, &formats)?;
    std::fs::create_dir_all(&args.output).map_err(|e| cannot_write(&args.output, e))?;
    let cores = std::thread::available_parallelism().map_or(2, |n| n.get());
    let threads = args.jobs.unwrap_or(cores).clamp(1, jobs.len().max(1));
    ui.note(&format!(
        "converting {} file(s) into {}, {} at a time",
        jobs.len(),
        args.output.display(),
        threads
    ));

    let next = AtomicUsize::new(0);
    let outcomes = Mutex::new(Vec::new());
    let run_worker = |mut client: Box<dyn Client + Send>| loop {
        let i = next.fetch_add(1, Ordering::SeqCst);
        let Some(job) = jobs.get(i) else { break };
        if root.should_stop() {
            break;
        }
        let started = Instant::now();
        let result = convert_one(
            client.as_mut(),
            job,
            &options,
            &change,
            export,
            args.strict,
            &root.child(None),
        );
        let seconds = started.elapsed().as_secs_f64();
        match &result {
            Ok(done) => {
                for s in &done.skipped {
                    ui.warn(&format!("{}: skipped {s}", job.input.display()));
                }
                ui.note(&format!(
                    "converted {} -> {} ({} parts, {} triangles, {seconds:.2} s)",
                    job.input.display(),
                    done.outputs
                        .iter()
                        .map(|o| o.display().to_string())
                        .collect::<Vec<_>>()
                        .join(", "),
                    done.parts,
                    done.triangles
                ))
            }
            Err(f) => ui.warn(&format!("failed {}: {}", job.input.display(), f.message)),
        }
        let mut all = outcomes.lock().unwrap_or_else(|p| p.into_inner());
        all.push(Outcome {
            input: job.input.clone(),
            result,
            seconds,
        });
    };
    let run_worker = &run_worker;
    std::thread::scope(|s| {
        for _ in 0..threads {
            let client = c.fork();
            s.spawn(move || run_worker(client));
        }
    });

    let mut outcomes = outcomes.into_inner().unwrap_or_else(|p| p.into_inner());
    let order: HashMap<&Path, usize> = args
        .inputs
        .iter()
        .enumerate()
        .map(|(i, p)| (p.as_path(), i))
        .collect();
    outcomes.sort_by_key(|o| order.get(o.input.as_path()).copied());
    let failed = outcomes.iter().filter(|o| o.result.is_err()).count();
    if args.json {
        let inputs: Vec<serde_json::Value> = outcomes
            .iter()
            .map(|o| match &o.result {
                Ok(d) => serde_json::json!({
                    "input": o.input.display().to_string(), "ok": true, "seconds": o.seconds,
                    "outputs": d.outputs.iter().map(|p| p.display().to_string()).collect::<Vec<_>>(),
                    "parts": d.parts, "triangles": d.triangles, "skipped_parts": d.skipped,
                }),
                Err(f) => serde_json::json!({
                    "input": o.input.display().to_string(), "ok": false, "seconds": o.seconds,
                    "error": f.message, "exit_code": f.code,
                }),
            })
            .collect();
        println!(
            "{}",
            serde_json::json!({
                "output_dir": args.output.display().to_string(),
                "converted": outcomes.len() - failed,
                "failed": failed,
                "not_started": jobs.len() - outcomes.len(),
                "inputs": inputs,
            })
        );
    }
    if outcomes.len() < jobs.len() {
        return Err(Failure::new(
            EXIT_INTERRUPTED,
            format!(
                "interrupted: {} of {} file(s) converted, the rest not started",
                outcomes.len() - failed,
                jobs.len()
            ),
        ));
    }
    if failed > 0 {
        return Err(Failure::new(
            EXIT_CONVERT,
            format!(
                "{failed} of {} file(s) failed (the others were written)",
                jobs.len()
            ),
        ));
    }
    Ok(())
}
