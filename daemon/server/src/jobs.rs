//! The Jobs API (SubmitJob, GetJob, ListJobs, WatchJobs, CancelJob) over the farm's records:
//! check and translate, one farm call, translate back.

use crate::farm::{self, Farm, FarmError};
use crate::farm_files;
use crate::status;
use cadmesh_proto::convert;
use cadmesh_proto::v1 as pb;
use sha2::{Digest, Sha256};
use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use tonic::Status;

fn unavailable(e: FarmError) -> Status {
    status::unavailable(e.to_string())
}

/// The farm, or the status that says how to get one.
pub fn need(farm: &Option<Farm>) -> Result<&Farm, Status> {
    farm.as_ref().ok_or_else(|| {
        status::failed(
            "--nats: this daemon has no job queue; start it with --nats nats://HOST:4222 (and nodes with --farm)",
        )
    })
}

/// A fresh job id: 16 hex digits from the time, a counter and the input.
fn job_id(input: &str) -> String {
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let mut h = Sha256::new();
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos());
    h.update(nanos.to_le_bytes());
    h.update(COUNTER.fetch_add(1, Ordering::Relaxed).to_le_bytes());
    h.update(std::process::id().to_le_bytes());
    h.update(input.as_bytes());
    h.finalize()[..8]
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// The records `SubmitJob` creates, one per input, after checking everything: any bad field
/// refuses the whole request and queues nothing.
pub fn plan(
    r: &pb::SubmitJobRequest,
    allowed: impl Fn(&str) -> Result<PathBuf, Status>,
) -> Result<Vec<pb::Job>, Status> {
    if r.inputs.is_empty() && r.uploaded.is_empty() {
        return Err(status::invalid(
            "inputs: give at least one STEP file (a path, or an uploaded farm file)",
        ));
    }
    if r.formats.is_empty() {
        return Err(status::invalid(
            "formats: give at least one (FORMAT_GLB, FORMAT_FBX)",
        ));
    }
    for &f in &r.formats {
        if !matches!(
            pb::Format::try_from(f),
            Ok(pb::Format::Glb | pb::Format::Fbx)
        ) {
            return Err(status::invalid(format!(
                "formats: unknown format {f}; use FORMAT_GLB or FORMAT_FBX"
            )));
        }
    }
    // Jobs carry the options as the engine reads them (defaults filled in), so that equal
    // options — given directly or by a profile — name their outputs alike.
    let export = convert::export_options_to_pb(
        &convert::export_options_from_pb(
            r.lods,
            &r.lod_factors,
            &r.lod_triangles,
            r.hidden.as_ref(),
            r.structure.as_ref(),
            r.target_triangles,
        )
        .map_err(status::bad_field)?,
    );
    if r.part_triangles > 0 {
        cadmesh_engine::budget::validate(r.part_triangles)
            .map_err(|e| status::invalid(format!("part_triangles: {e}")))?;
        if r.params.as_ref().is_some_and(|p| p.chord.is_some()) || r.target_triangles > 0 {
            return Err(status::invalid(
                "part_triangles: it chooses each part's chord; leave params.chord and \
                 target_triangles unset beside it",
            ));
        }
    }
    if r.params.is_some() {
        let params = convert::params_from_pb(r.params.as_ref()).map_err(status::bad_field)?;
        params
            .validate()
            .map_err(|e| status::invalid(format!("params: {e}")))?;
    }
    let out_dir =
        match (r.out_to_farm, r.out_dir.is_empty()) {
            (true, true) => String::new(),
            (true, false) => {
                return Err(status::invalid(
                    "out_dir: give a directory or out_to_farm, not both",
                ))
            }
            (false, true) => return Err(status::invalid(
                "out_dir: empty (give a directory, or out_to_farm to write to the farm's store)",
            )),
            (false, false) => {
                let dir = allowed(&r.out_dir)?;
                if !dir.is_dir() {
                    return Err(status::invalid(format!(
                        "out_dir: {} is not a directory",
                        r.out_dir
                    )));
                }
                dir.display().to_string()
            }
        };
    let job = |input: String, input_object: String| pb::Job {
        job_id: job_id(&input),
        input,
        input_object,
        out_dir: out_dir.clone(),
        out_to_farm: r.out_to_farm,
        formats: r.formats.clone(),
        state: pb::JobState::Queued as i32,
        submitted_at: farm::now(),
        params: r.params,
        uv: r.uv,
        lods: export.lods,
        lod_factors: export.lod_factors.clone(),
        lod_triangles: export.lod_triangles.clone(),
        hidden: export.hidden,
        structure: export.structure,
        target_triangles: export.target_triangles,
        part_triangles: r.part_triangles,
        profile: r
            .profile
            .as_ref()
            .map(|p| format!("{}/{}", p.scene_id, p.name))
            .unwrap_or_default(),
        ..Default::default()
    };
    let mut jobs = Vec::new();
    for input in &r.inputs {
        let path = allowed(input)?;
        if !path.is_file() {
            return Err(status::invalid(format!("inputs: {input} is not a file")));
        }
        jobs.push(job(path.display().to_string(), String::new()));
    }
    for name in &r.uploaded {
        if !name.starts_with("inputs/") || farm_files::file_name_of(name).is_none() {
            return Err(status::invalid(format!(
                "uploaded: {name:?} is not an uploaded input's name (inputs/<sha256>/<name>, from PutFarmFile)"
            )));
        }
        jobs.push(job(name.clone(), name.clone()));
    }
    Ok(jobs)
}

/// Queues `jobs` (already checked), once every uploaded input is known to be in the store:
/// a missing one queues nothing.
pub async fn submit(farm: &Farm, jobs: Vec<pb::Job>) -> Result<pb::SubmitJobResponse, Status> {
    for job in jobs.iter().filter(|j| !j.input_object.is_empty()) {
        farm_files::size(farm, &job.input_object, "uploaded").await?;
    }
    for job in &jobs {
        farm.submit(job).await.map_err(unavailable)?;
        tracing::info!(job = %job.job_id, input = %job.input, "job queued");
    }
    Ok(pb::SubmitJobResponse { jobs })
}

/// Job ids are hex digits (so never a key-value wildcard or a path).
fn checked(id: &str) -> Result<&str, Status> {
    if id.is_empty() || id.len() > 64 || !id.bytes().all(|b| b.is_ascii_hexdigit()) {
        return Err(status::not_found(format!("job_id: no job {id:?}")));
    }
    Ok(id)
}

pub async fn get(farm: &Farm, id: &str) -> Result<pb::Job, Status> {
    let id = checked(id)?;
    farm.get(id)
        .await
        .map_err(unavailable)?
        .map(|(job, _)| job)
        .ok_or_else(|| status::not_found(format!("job_id: no job {id}")))
}

/// Whether `job` passes the filter (empty: every state).
pub fn wanted(states: &[i32], job: &pb::Job) -> bool {
    states.is_empty() || states.contains(&job.state)
}

pub async fn list(farm: &Farm, states: &[i32]) -> Result<pb::ListJobsResponse, Status> {
    let jobs = farm.list().await.map_err(unavailable)?;
    Ok(pb::ListJobsResponse {
        jobs: jobs.into_iter().filter(|j| wanted(states, j)).collect(),
    })
}

/// Cancels job `id`: a queued job is cancelled at once (its queue message is dropped when a
/// node receives it), a running one is asked to stop. Finished jobs stay as they are.
pub async fn cancel(farm: &Farm, id: &str) -> Result<pb::Job, Status> {
    let id = checked(id)?;
    let job = farm
        .update(id, |j| {
            if farm::finished(j.state) || j.cancel_requested {
                return false;
            }
            j.cancel_requested = true;
            if j.state == pb::JobState::Queued as i32 {
                j.state = pb::JobState::Cancelled as i32;
                j.error = "cancelled before it ran".to_owned();
                j.finished_at = farm::now();
            }
            true
        })
        .await
        .map_err(unavailable)?;
    job.ok_or_else(|| status::not_found(format!("job_id: no job {id}")))
}
