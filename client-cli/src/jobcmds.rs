//! `submit`, `jobs`, `job`, `cancel`: the farm's queue over any [`Client`] (a daemon started
//! with --nats; embedded, these are usage errors).

use crate::args::{FetchArgs, JobArgs, JobsArgs, ProfileRef, SubmitArgs};
use crate::client::{Client, Job, JobRequest};
use crate::failure::{Failure, EXIT_USAGE};
use cadmesh_engine::progress::Progress;
use serde_json::{json, Value};

fn job_json(j: &Job) -> Value {
    json!({
        "id": j.id, "input": j.input, "out_dir": j.out_dir, "formats": j.formats,
        "state": j.state, "node": j.node, "attempts": j.attempts,
        "phase": j.phase, "fraction": j.fraction, "outputs": j.outputs,
        "parts": j.parts, "triangles": j.triangles, "seconds": j.seconds,
        "import_cached": j.import_cached, "error": j.error,
        "submitted_at": j.submitted_at, "finished_at": j.finished_at,
        "out_to_farm": j.out_to_farm, "profile": j.profile,
    })
}

/// One line a person reads.
fn job_line(j: &Job) -> String {
    let what = match j.state.as_str() {
        "running" => format!(
            "running on {} ({} {:.0} %, attempt {})",
            j.node,
            j.phase,
            j.fraction * 100.0,
            j.attempts
        ),
        "done" => format!(
            "done on {} in {:.1} s: {} parts, {} triangles -> {}",
            j.node,
            j.seconds,
            j.parts,
            j.triangles,
            j.outputs.join(", ")
        ),
        "failed" => format!("failed after {} attempt(s): {}", j.attempts, j.error),
        "cancelled" => format!("cancelled ({})", j.error),
        "queued" if j.attempts > 0 => format!("queued again after {} attempt(s)", j.attempts),
        other => other.to_owned(),
    };
    format!("{}  {}  {what}", j.id, j.input)
}

/// One job: a JSON object or a line.
fn print_job(j: &Job, as_json: bool) {
    if as_json {
        println!("{}", job_json(j));
    } else {
        println!("{}", job_line(j));
    }
}

/// Jobs: `{"jobs": [...]}` or a line each.
fn print_jobs(jobs: &[Job], as_json: bool) {
    if as_json {
        println!(
            "{}",
            json!({ "jobs": jobs.iter().map(job_json).collect::<Vec<_>>() })
        );
    } else {
        jobs.iter().for_each(|j| println!("{}", job_line(j)));
    }
}

pub fn submit(c: &mut dyn Client, a: &SubmitArgs, root: &Progress) -> Result<(), Failure> {
    let queue = c.job_queue()?;
    let mut uploaded = Vec::new();
    if a.upload {
        for input in &a.inputs {
            uploaded.push(queue.put_file(input, root)?);
        }
    }
    let request = JobRequest {
        inputs: if a.upload {
            Vec::new()
        } else {
            a.inputs.clone()
        },
        uploaded,
        out_dir: a.out.clone(),
        formats: crate::batch::formats(&a.format)?,
        params: a.mesh.any().then(|| a.mesh.params()).transpose()?,
        part_triangles: a.count.get(&a.mesh)?,
        uv: a.uv.change(),
        export: a.export.options()?,
        profile: match a.export.profile()? {
            Some(ProfileRef {
                scene: Some(scene),
                name,
            }) => Some((scene, name)),
            Some(ProfileRef { scene: None, name }) => {
                return Err(Failure::new(
                    EXIT_USAGE,
                    format!(
                        "--profile {name}: a job's scene is not known before it runs; name the \
                         profile's scene as SCENE/{name}"
                    ),
                ))
            }
            None => None,
        },
    };
    print_jobs(&queue.submit(&request)?, a.json);
    Ok(())
}

pub fn jobs(c: &mut dyn Client, a: &JobsArgs, root: &Progress) -> Result<(), Failure> {
    let queue = c.job_queue()?;
    if a.watch {
        return queue.watch_jobs(
            &a.states,
            &mut |j| {
                print_job(j, a.json);
                let _ = std::io::Write::flush(&mut std::io::stdout());
            },
            root,
        );
    }
    print_jobs(&queue.jobs(&a.states)?, a.json);
    Ok(())
}

pub fn job(c: &mut dyn Client, a: &JobArgs) -> Result<(), Failure> {
    print_job(&c.job_queue()?.job(&a.id)?, a.json);
    Ok(())
}

pub fn cancel(c: &mut dyn Client, a: &JobArgs) -> Result<(), Failure> {
    print_job(&c.job_queue()?.cancel(&a.id)?, a.json);
    Ok(())
}

/// Downloads a done job's outputs from the farm's store into `a.output`.
pub fn fetch(c: &mut dyn Client, a: &FetchArgs, root: &Progress) -> Result<(), Failure> {
    let queue = c.job_queue()?;
    let job = queue.job(&a.id)?;
    if job.state != "done" {
        return Err(Failure::new(
            crate::failure::EXIT_INPUT,
            format!(
                "job {} is {}: only a done job has outputs",
                job.id, job.state
            ),
        ));
    }
    if !job.out_to_farm {
        return Err(Failure::new(
            crate::failure::EXIT_USAGE,
            format!(
                "job {} wrote its outputs to the nodes' storage, not the farm's store: {}",
                job.id,
                job.outputs.join(", ")
            ),
        ));
    }
    let mut files = Vec::new();
    for name in &job.outputs {
        let file_name = name.rsplit('/').next().unwrap_or(name);
        let to = a.output.join(file_name);
        let bytes = queue.fetch_file(name, &to, root)?;
        if !a.json {
            println!("{} ({bytes} bytes)", to.display());
        }
        files.push(json!({ "path": to.display().to_string(), "bytes": bytes }));
    }
    if a.json {
        println!("{}", json!({ "job": job.id, "files": files }));
    }
    Ok(())
}
