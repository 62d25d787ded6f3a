//! One job's conversion on a node: import (from the node's cache when it has the content),
//! mesh every part at the job's settings, write each format under a temporary name, sync,
//! rename, sync the directory. Blocking: it runs on the blocking pool.

use cadmesh_engine::engine::Engine;
use cadmesh_engine::export::Format;
use cadmesh_engine::import::ImportOptions;
use cadmesh_engine::progress::Progress;
use cadmesh_engine::scene::{BrepKey, Scene};
use cadmesh_engine::source::{file_stem, StepSource};
use cadmesh_engine::store::records;
use cadmesh_engine::uv::UvChange;
use cadmesh_engine::Error;
use cadmesh_proto::convert;
use cadmesh_proto::v1 as pb;
use sha2::{Digest, Sha256};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// What a finished conversion reports into the job's record.
pub struct Converted {
    pub outputs: Vec<String>,
    pub parts: u32,
    pub triangles: u64,
    pub seconds: f64,
    pub import_cached: bool,
    /// The scene came from another node through the object store (no STEP read here).
    pub pulled: bool,
}

/// A failed conversion: the message (naming the file, and the part when one is to blame),
/// and whether trying again elsewhere could help.
pub struct Failed {
    pub message: String,
    pub retry: bool,
    pub cancelled: bool,
}

impl Failed {
    fn of(input: &str, e: Error) -> Failed {
        use cadmesh_engine::error::ErrorKind as K;
        let kind = e.kind();
        Failed {
            message: format!("{input}: {e}"),
            // The file or the request is at fault: the same on every node.
            retry: !matches!(kind, K::BadArgument | K::NotFound | K::Denied | K::BadInput),
            cancelled: kind == K::Cancelled,
        }
    }
}

/// `<stem>-<hash of content, settings and format>.<ext>`: a redelivered job writes the same
/// name, and jobs at other settings never overwrite each other.
fn output_name(job: &pb::Job, scene_id: &str, format: pb::Format) -> String {
    let mut h = Sha256::new();
    h.update(scene_id.as_bytes());
    h.update(prost::Message::encode_to_vec(
        &job.params.unwrap_or_default(),
    ));
    h.update(prost::Message::encode_to_vec(&job.uv.unwrap_or_default()));
    h.update([u8::from(job.uv.is_some()), u8::from(job.params.is_some())]);
    // Levels, hidden-geometry removal, the structure step and a budget change the file; a job without them names its
    // outputs as before.
    if job.lods > 1 || !job.lod_factors.is_empty() {
        h.update(job.lods.to_le_bytes());
        for f in &job.lod_factors {
            h.update(f.to_le_bytes());
        }
    }
    if !job.lod_triangles.is_empty() {
        h.update(b"lod triangles");
        for t in &job.lod_triangles {
            h.update(t.to_le_bytes());
        }
    }
    if let Some(hidden) = job.hidden.as_ref().filter(|h| h.mode != 0) {
        h.update(prost::Message::encode_to_vec(hidden));
    }
    if let Some(structure) = job.structure.as_ref().filter(|s| **s != Default::default()) {
        h.update(b"structure");
        h.update(prost::Message::encode_to_vec(structure));
    }
    if job.part_triangles > 0 {
        h.update(b"part triangles");
        h.update(job.part_triangles.to_le_bytes());
    }
    if job.target_triangles > 0 {
        h.update(b"budget");
        h.update(job.target_triangles.to_le_bytes());
    }
    h.update((format as i32).to_le_bytes());
    let hash: String = h.finalize()[..6]
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect();
    let ext = match format {
        pb::Format::Fbx => "fbx",
        _ => "glb",
    };
    format!("{}-{hash}.{ext}", file_stem(Path::new(&job.input)))
}

fn io_failure(path: &Path, e: std::io::Error) -> Failed {
    Failed {
        message: format!("cannot write {}: {e}", path.display()),
        retry: true,
        cancelled: false,
    }
}

/// Removes what dead nodes left of `final_path` (a node killed while writing it): the output
/// is in place now. Only partial files untouched for longer than the ack wait: a younger one
/// may be another node's, running the same job after a redelivery, which must be allowed to
/// finish (its rename then lands the same content).
fn remove_stale_partials(dir: &Path, final_path: &Path) {
    let Some(name) = final_path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
    else {
        return;
    };
    let prefix = format!(".{name}.partial-");
    if let Ok(entries) = std::fs::read_dir(dir) {
        for e in entries.flatten() {
            let stale = e
                .metadata()
                .and_then(|m| m.modified())
                .ok()
                .and_then(|t| t.elapsed().ok())
                .is_some_and(|age| age > super::ACK_WAIT);
            if stale && e.file_name().to_string_lossy().starts_with(&prefix) {
                let _ = std::fs::remove_file(e.path());
            }
        }
    }
}

/// How a conversion reaches the farm's object stores (blocking calls): the scenes other nodes
/// shared, uploaded inputs, outputs written to the store.
pub trait FarmStores {
    fn fetch_scene(&self, id: &str) -> Option<Vec<u8>>;
    fn publish_scene(&self, id: &str, bundle: Vec<u8>);
    /// Copies stored file `name` to `to`.
    fn fetch_file(&self, name: &str, to: &Path) -> Result<(), String>;
    /// Stores the file at `from` as `name`; returns once it is durable.
    fn store_file(&self, name: &str, from: &Path) -> Result<(), String>;
}

/// Where a job's input is read from: the path it names, or a private copy of its uploaded
/// file (removed when dropped).
struct Input {
    path: PathBuf,
    copy_dir: Option<PathBuf>,
}

impl Drop for Input {
    fn drop(&mut self) {
        if let Some(dir) = &self.copy_dir {
            let _ = std::fs::remove_dir_all(dir);
        }
    }
}

fn input(
    job: &pb::Job,
    node: &str,
    scratch: &Path,
    stores: &dyn FarmStores,
) -> Result<Input, Failed> {
    if job.input_object.is_empty() {
        return Ok(Input {
            path: PathBuf::from(&job.input),
            copy_dir: None,
        });
    }
    let file_name = crate::farm_files::file_name_of(&job.input_object).ok_or_else(|| Failed {
        message: format!("{}: not an uploaded input's name", job.input_object),
        retry: false,
        cancelled: false,
    })?;
    // One directory per job and node, so the file keeps its own name (the scene's name).
    let dir = scratch.join(format!("{}-{node}", job.job_id));
    std::fs::create_dir_all(&dir).map_err(|e| io_failure(&dir, e))?;
    let copy = Input {
        path: dir.join(file_name),
        copy_dir: Some(dir),
    };
    stores
        .fetch_file(&job.input_object, &copy.path)
        .map_err(|message| Failed {
            message,
            retry: true,
            cancelled: false,
        })?;
    Ok(copy)
}

/// A scene and its B-reps as one object: `u32` scene record length, the record, `u32` B-rep
/// count, then per B-rep its 32-byte key, `u64` length and bytes (little-endian).
fn bundle(engine: &Engine, scene: &Scene) -> Result<Vec<u8>, String> {
    let record = records::encode_scene(scene);
    let mut out = Vec::new();
    out.extend((record.len() as u32).to_le_bytes());
    out.extend(&record);
    let mut keys: Vec<BrepKey> = scene.prototypes.iter().map(|p| p.brep).collect();
    keys.sort_by_key(|k| k.0);
    keys.dedup();
    out.extend((keys.len() as u32).to_le_bytes());
    for key in keys {
        let bytes = engine
            .store()
            .brep(&key)
            .map_err(|e| e.to_string())?
            .ok_or("a B-rep of the scene is not in the cache")?;
        out.extend(key.0);
        out.extend((bytes.len() as u64).to_le_bytes());
        out.extend(bytes);
    }
    Ok(out)
}

/// A scene and the B-reps it refers to.
type SceneWithBreps = (Scene, Vec<(BrepKey, Vec<u8>)>);

/// The scene and B-reps of a bundle; None when it is not one.
fn unbundle(b: &[u8]) -> Option<SceneWithBreps> {
    let mut at = 0usize;
    let mut take = |n: usize| -> Option<&[u8]> {
        let s = b.get(at..at.checked_add(n)?)?;
        at += n;
        Some(s)
    };
    let len = u32::from_le_bytes(take(4)?.try_into().ok()?) as usize;
    let scene = records::decode_scene(take(len)?).ok()?;
    let count = u32::from_le_bytes(take(4)?.try_into().ok()?) as usize;
    let mut breps = Vec::with_capacity(count.min(1 << 16));
    for _ in 0..count {
        let key = BrepKey(take(32)?.try_into().ok()?);
        let n = u64::from_le_bytes(take(8)?.try_into().ok()?) as usize;
        breps.push((key, take(n)?.to_vec()));
    }
    Some((scene, breps))
}

/// Runs `job` on `engine`; `node` names the temporary files (two nodes never share one),
/// which are kept in `scratch` when the input or the outputs are in the farm's store.
pub fn run(
    engine: &Engine,
    job: &pb::Job,
    node: &str,
    progress: &Progress,
    stores: &dyn FarmStores,
    scratch: &Path,
) -> Result<Converted, Failed> {
    let started = Instant::now();
    let input = input(job, node, scratch, stores)?;
    let source = StepSource::read(&input.path).map_err(|e| Failed::of(&job.input, e.into()))?;
    let options = ImportOptions::default();
    let id = options.scene_id(&source.hash);
    // Another node may have imported this content: take its scene and B-reps rather than
    // read the STEP file again.
    let mut pulled = false;
    let local = engine
        .store()
        .scene(&id)
        .map_err(|e| Failed::of(&job.input, e.into()))?;
    if local.is_none() {
        if let Some((scene, breps)) = stores.fetch_scene(&id.0).and_then(|b| unbundle(&b)) {
            if scene.id == id {
                engine
                    .store()
                    .put_scene(&scene, &breps)
                    .map_err(|e| Failed::of(&job.input, e.into()))?;
                pulled = true;
            }
        }
    }
    let imported = engine
        .import_source(source, &options, progress)
        .map_err(|e| Failed::of(&job.input, e))?;
    if !imported.cached {
        // Read here first: share it (best effort; a failure only costs others a re-read).
        match bundle(engine, &imported.scene) {
            Ok(b) => stores.publish_scene(&imported.scene.id.0, b),
            Err(e) => tracing::warn!("sharing scene {}: {e}", imported.scene.id),
        }
    }
    let mut scene = imported.scene;
    let params = match &job.params {
        Some(p) => Some(convert::params_from_pb(Some(p)).map_err(|e| Failed {
            message: format!("params: {e}"),
            retry: false,
            cancelled: false,
        })?),
        None => None,
    };
    let options = convert::export_options_from_pb(
        job.lods,
        &job.lod_factors,
        &job.lod_triangles,
        job.hidden.as_ref(),
        job.structure.as_ref(),
        job.target_triangles,
    )
    .map_err(|e| Failed {
        message: e.to_string(),
        retry: false,
        cancelled: false,
    })?;
    let uv = match &job.uv {
        Some(o) => convert::uv_change_from_pb(o),
        None => UvChange {
            enabled: Some(true),
            ..Default::default()
        },
    };
    let all: Vec<usize> = (0..scene.prototypes.len()).collect();
    let (_, report) = match job.part_triangles {
        0 => engine.tessellate(&mut scene, &all, params, Some(&uv), progress, &|_, _, _| {}),
        triangles => engine.tessellate_to_triangles(
            &mut scene,
            &all,
            &cadmesh_engine::budget::PartCount {
                triangles,
                base: params,
            },
            Some(&uv),
            progress,
            &|_, _, _| {},
        ),
    }
    .map_err(|e| Failed::of(&job.input, e))?;
    for f in &report.failures {
        tracing::warn!(job = %job.job_id, "skipped {f}");
    }
    let counts = engine
        .stats(&scene, &all)
        .map_err(|e| Failed::of(&job.input, e))?;

    // Outputs for the store are written here first, then stored.
    let dir = if job.out_to_farm {
        let dir = scratch.join(format!("{}-{node}-out", job.job_id));
        std::fs::create_dir_all(&dir).map_err(|e| io_failure(&dir, e))?;
        dir
    } else {
        PathBuf::from(&job.out_dir)
    };
    let mut written = Vec::new();
    for &f in &job.formats {
        let format = pb::Format::try_from(f).unwrap_or(pb::Format::Glb);
        let final_path = dir.join(output_name(job, &scene.id.0, format));
        let partial = dir.join(format!(
            ".{}.partial-{node}",
            final_path
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default()
        ));
        let engine_format = match format {
            pb::Format::Fbx => Format::Fbx,
            _ => Format::Glb,
        };
        let result = (|| {
            let file = std::fs::File::create(&partial).map_err(|e| io_failure(&partial, e))?;
            let mut out = std::io::BufWriter::new(file);
            engine
                .export_scene(
                    &scene,
                    engine_format,
                    &options,
                    &mut out,
                    progress,
                    &|_, _, _| {},
                )
                .map_err(|e| Failed::of(&job.input, e))?;
            let file = out
                .into_inner()
                .map_err(|e| io_failure(&partial, e.into_error()))?;
            file.sync_all().map_err(|e| io_failure(&partial, e))?;
            std::fs::rename(&partial, &final_path).map_err(|e| io_failure(&final_path, e))
        })();
        if let Err(e) = result {
            let _ = std::fs::remove_file(&partial);
            return Err(e);
        }
        if job.out_to_farm {
            let name = crate::farm_files::output_name(&output_name(job, &scene.id.0, format));
            let stored = stores.store_file(&name, &final_path);
            let _ = std::fs::remove_file(&final_path);
            stored.map_err(|message| Failed {
                message,
                retry: true,
                cancelled: false,
            })?;
            written.push(name);
            continue;
        }
        remove_stale_partials(&dir, &final_path);
        written.push(final_path.display().to_string());
    }
    if job.out_to_farm {
        let _ = std::fs::remove_dir_all(&dir);
    }
    // The renames are durable before the job is acknowledged.
    if let Ok(d) = std::fs::File::open(&dir) {
        let _ = d.sync_all();
    }
    Ok(Converted {
        outputs: written,
        parts: scene.prototypes.len() as u32,
        triangles: counts.triangles,
        seconds: started.elapsed().as_secs_f64(),
        import_cached: imported.cached,
        pulled,
    })
}
