//! The farm against real components: Debian's nats-server with JetStream on a loopback port
//! and a temporary store, real `cadmeshd` processes as the API daemon and the farm nodes.

use cadmesh_proto::v1 as pb;
use cadmesh_proto::v1::cadmesh_client::CadmeshClient;
use cadmesh_tests::daemon::Daemon;
use cadmesh_tests::nats::Nats;
use cadmesh_tests::{fixture, readers, run, shared, stderr};
use std::collections::HashSet;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};
use tonic::transport::Channel;
use tonic::Code;

const GENERATED: [&str; 4] = [
    "bracket_assembly.step",
    "plate_with_holes.step",
    "filleted_block.step",
    "cross_drilled_pin.step",
];

/// A temporary root (canonical, as the daemons see it), a NATS server with JetStream on it,
/// and an empty `out` directory in it. Keep the first value alive: it removes the root.
fn cluster() -> (tempfile::TempDir, PathBuf, Nats, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().canonicalize().unwrap();
    let nats = Nats::start(&root);
    let out = root.join("out");
    std::fs::create_dir_all(&out).unwrap();
    (dir, root, nats, out)
}

fn node(dir: &Path, name: &str, nats: &Nats, workers: &str) -> Daemon {
    node_with(dir, name, nats, workers, &[])
}

fn node_with(dir: &Path, name: &str, nats: &Nats, workers: &str, extra: &[&str]) -> Daemon {
    node_env(dir, name, nats, workers, extra, &[])
}

/// A farm node with `env` set for it and its workers.
fn node_env(
    dir: &Path,
    name: &str,
    nats: &Nats,
    workers: &str,
    extra: &[&str],
    env: &[(&str, &str)],
) -> Daemon {
    let allow = dir.display().to_string();
    let url = nats.url();
    let mut args = vec![
        "--nats",
        url.as_str(),
        "--farm",
        "--node-name",
        name,
        "--workers",
        workers,
        "--allow-dir",
        allow.as_str(),
    ];
    args.extend_from_slice(extra);
    Daemon::start_with_env(&dir.join(name), &args, env)
}

fn api(dir: &Path, nats: &Nats) -> Daemon {
    let allow = dir.display().to_string();
    Daemon::start(
        &dir.join("api"),
        &["--nats", &nats.url(), "--allow-dir", &allow],
    )
}

async fn submit(
    c: &mut CadmeshClient<Channel>,
    inputs: &[String],
    out: &Path,
    relative: Option<f64>,
) -> Result<Vec<pb::Job>, tonic::Status> {
    let r = c
        .submit_job(pb::SubmitJobRequest {
            inputs: inputs.to_vec(),
            out_dir: out.display().to_string(),
            formats: vec![pb::Format::Glb as i32, pb::Format::Fbx as i32],
            params: relative.map(|r| pb::TessellationParams {
                chord: Some(pb::tessellation_params::Chord::Relative(r)),
                angular_tolerance: 20.0,
                min_edge_length: 0.0,
                ..Default::default()
            }),
            uv: None,
            ..Default::default()
        })
        .await?;
    Ok(r.into_inner().jobs)
}

async fn job(c: &mut CadmeshClient<Channel>, id: &str) -> pb::Job {
    c.get_job(pb::JobRef {
        job_id: id.to_owned(),
    })
    .await
    .expect("GetJob")
    .into_inner()
}

/// Waits until `pred` holds for job `id`.
async fn wait_for(
    c: &mut CadmeshClient<Channel>,
    id: &str,
    limit: Duration,
    pred: impl Fn(&pb::Job) -> bool,
) -> pb::Job {
    let started = Instant::now();
    loop {
        let j = job(c, id).await;
        if pred(&j) {
            return j;
        }
        assert!(started.elapsed() < limit, "job {id} still {j:?}");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

fn finished(j: &pb::Job) -> bool {
    matches!(
        pb::JobState::try_from(j.state),
        Ok(pb::JobState::Done | pb::JobState::Failed | pb::JobState::Cancelled)
    )
}

fn done(j: &pb::Job) -> bool {
    j.state == pb::JobState::Done as i32
}

/// Files in `dir` whose name says they are partial.
fn partials(dir: &Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains("partial"))
        .collect()
}

/// Copies `files` into `dir` (the farm's allowed directory) and returns their paths.
fn stage(dir: &Path, files: &[std::path::PathBuf]) -> Vec<String> {
    let inputs = dir.join("in");
    std::fs::create_dir_all(&inputs).unwrap();
    files
        .iter()
        .map(|f| {
            let to = inputs.join(f.file_name().unwrap());
            std::fs::copy(f, &to).unwrap();
            to.display().to_string()
        })
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn jobs_run_once_across_two_nodes_and_survive_a_nats_restart() {
    let (_dir, root, mut nats, out) = cluster();
    let mut files: Vec<_> = GENERATED.iter().map(|n| fixture(n)).collect();
    let test = "jobs_run_once_across_two_nodes_and_survive_a_nats_restart";
    // With ../shared: 10 inputs at three tolerances, 30 jobs.
    for rel in [
        "assemblies/as1-oc-214.stp",
        "assemblies/as1_motor.step",
        "assemblies/trj6_pm4-ec-203.stp",
        "assemblies/as1-tu-203.stp",
        "assemblies/dm1-id-214.stp",
        "assemblies/Hall_Effect_XY_Endstop.step",
    ] {
        files.extend(shared(test, rel));
    }
    let inputs = stage(&root, &files);
    let front = api(&root, &nats);
    // One job at a time each, and both pulling before anything is queued: the queue hands
    // jobs to both (with more room one node can take them all before the other asks).
    let b = node(&root, "B", &nats, "1");
    let c_node = node(&root, "C", &nats, "1");
    tokio::time::sleep(Duration::from_secs(1)).await;
    let mut c = front.client().await;

    // Every input at three tolerances: jobs of one content at other settings never collide.
    let mut jobs = submit(&mut c, &inputs, &out, Some(0.002)).await.unwrap();
    // NATS goes away and comes back (JetStream on file storage) while jobs are queued.
    nats.restart();
    tokio::time::sleep(Duration::from_millis(500)).await;
    let mut again = None;
    for _ in 0..100 {
        match submit(&mut c, &inputs, &out, Some(0.004)).await {
            Ok(j) => {
                again = Some(j);
                break;
            }
            Err(_) => tokio::time::sleep(Duration::from_millis(200)).await,
        }
    }
    jobs.extend(again.expect("the API works again once NATS is back"));
    jobs.extend(submit(&mut c, &inputs, &out, Some(0.003)).await.unwrap());
    assert_eq!(jobs.len(), inputs.len() * 3);

    let mut nodes = HashSet::new();
    let mut outputs = HashSet::new();
    for j in &jobs {
        let j = wait_for(&mut c, &j.job_id, Duration::from_secs(300), finished).await;
        assert!(done(&j), "{j:?}");
        // A job running while NATS restarted may be delivered again (at least once); its
        // effect is once: one record, its outputs written by rename.
        assert!((1..=2).contains(&j.attempts), "{j:?}");
        assert_eq!(j.outputs.len(), 2, "{j:?}");
        nodes.insert(j.node.clone());
        for o in &j.outputs {
            assert!(outputs.insert(o.clone()), "{o} written by two jobs");
            assert!(Path::new(o).is_file(), "{o}");
        }
        // The record's counts are the file's.
        let glb = j.outputs.iter().find(|o| o.ends_with(".glb")).unwrap();
        let read = readers::glb(Path::new(glb));
        let triangles: usize = read
            .nodes
            .iter()
            .filter_map(|(_, m, _)| m.map(|m| read.mesh_triangles[m]))
            .sum();
        assert_eq!(triangles as u64, j.triangles, "{glb}");
    }
    // Which node takes which job is the queue's business (after the NATS restart one node
    // may reconnect first and take them all); every job was run by one of the two.
    assert!(nodes.iter().all(|n| n == "B" || n == "C"), "{nodes:?}");
    assert!(partials(&out).is_empty(), "{:?}", partials(&out));
    // Independent readers on one output of each kind.
    let any_glb = outputs.iter().find(|o| o.ends_with(".glb")).unwrap();
    if let Some(report) = readers::gltf_validator(test, Path::new(any_glb)) {
        assert_eq!(report["errors"], 0, "{report}");
    }
    let any_fbx = outputs.iter().find(|o| o.ends_with(".fbx")).unwrap();
    if let Some(u) = readers::ufbx(test, Path::new(any_fbx)) {
        assert!(
            !u["meshes"].as_array().unwrap().is_empty(),
            "{any_fbx}: {u}"
        );
        assert!(u["meshes"]
            .as_array()
            .unwrap()
            .iter()
            .all(|m| m["has_normals"] == true));
    }
    // A finished job's record is what ListJobs and the filter show.
    let listed = c
        .list_jobs(pb::ListJobsRequest {
            states: vec![pb::JobState::Done as i32],
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(listed.jobs.len(), jobs.len());
    drop((b, c_node));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_node_killed_mid_job_loses_nothing() {
    let test = "a_node_killed_mid_job_loses_nothing";
    let Some(slow) = shared(test, "assemblies/trj6_pm4-ec-203.stp") else {
        return;
    };
    let (_dir, root, nats, out) = cluster();
    let inputs = stage(&root, &[slow]);
    let front = api(&root, &nats);
    let mut c = front.client().await;
    // Only B runs at first, so the job lands there.
    let b = node(&root, "B", &nats, "1");
    let jobs = submit(&mut c, &inputs, &out, None).await.unwrap();
    let id = jobs[0].job_id.clone();
    let running = wait_for(&mut c, &id, Duration::from_secs(60), |j| {
        j.state == pb::JobState::Running as i32
    })
    .await;
    assert_eq!(running.node, "B");
    tokio::time::sleep(Duration::from_millis(300)).await;
    b.kill();
    let c_node = node(&root, "C", &nats, "1");
    let j = wait_for(&mut c, &id, Duration::from_secs(120), finished).await;
    assert!(done(&j), "{j:?}");
    assert_eq!(j.node, "C");
    assert_eq!(j.attempts, 2, "the second delivery finished it");
    assert!(partials(&out).is_empty(), "{:?}", partials(&out));
    drop(c_node);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn bad_files_fail_with_their_reason_cancel_works_and_bad_requests_get_codes() {
    let (_dir, root, nats, out) = cluster();
    let junk = root.join("notes.step");
    std::fs::write(&junk, "not ISO 10303-21\n").unwrap();
    let good = stage(&root, &[fixture("bracket_assembly.step")]);
    let front = api(&root, &nats);
    let mut c = front.client().await;

    // Queued with no node running: cancelled before it runs, and it never does.
    let queued = submit(&mut c, &good, &out, Some(0.003)).await.unwrap();
    let cancelled = c
        .cancel_job(pb::JobRef {
            job_id: queued[0].job_id.clone(),
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(cancelled.state, pb::JobState::Cancelled as i32);

    let b = node(&root, "B", &nats, "1");
    let bad = submit(&mut c, &[junk.display().to_string()], &out, None)
        .await
        .unwrap();
    let ok = submit(&mut c, &good, &out, None).await.unwrap();
    let failed = wait_for(&mut c, &bad[0].job_id, Duration::from_secs(60), finished).await;
    assert_eq!(failed.state, pb::JobState::Failed as i32, "{failed:?}");
    assert!(failed.error.contains("notes.step"), "{failed:?}");
    assert!(failed.error.contains("not a STEP file"), "{failed:?}");
    assert_eq!(failed.attempts, 1, "a bad file is not retried");
    let fine = wait_for(&mut c, &ok[0].job_id, Duration::from_secs(60), finished).await;
    assert!(done(&fine), "{fine:?}");
    // A real hostile file from defects/ (it crashed a STEP parser): its reason, named.
    let test = "bad_files_fail_with_their_reason_cancel_works_and_bad_requests_get_codes";
    if let Some(defect) = shared(test, "defects/select_segfault_210e3.stp") {
        let staged = stage(&root, &[defect]);
        let hostile = submit(&mut c, &staged, &out, None).await.unwrap();
        let j = wait_for(
            &mut c,
            &hostile[0].job_id,
            Duration::from_secs(120),
            finished,
        )
        .await;
        assert_eq!(j.state, pb::JobState::Failed as i32, "{j:?}");
        assert!(j.error.contains("select_segfault_210e3.stp"), "{j:?}");
    }
    let never = job(&mut c, &queued[0].job_id).await;
    assert_eq!(never.state, pb::JobState::Cancelled as i32);
    assert!(never.outputs.is_empty());

    // Bad requests, each with its code.
    let inputs = good.clone();
    let e = submit(&mut c, &[], &out, None).await.unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument, "{e:?}");
    let e = submit(&mut c, &["/etc/passwd".into()], &out, None)
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::PermissionDenied, "{e:?}");
    let e = submit(&mut c, &inputs, Path::new("/tmp"), None)
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::PermissionDenied, "{e:?}");
    let e = c
        .submit_job(pb::SubmitJobRequest {
            inputs: inputs.clone(),
            out_dir: out.display().to_string(),
            formats: vec![77],
            ..Default::default()
        })
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument, "{e:?}");
    let e = c
        .get_job(pb::JobRef {
            job_id: "0000000000000000".into(),
        })
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::NotFound, "{e:?}");
    let e = c
        .cancel_job(pb::JobRef { job_id: "*".into() })
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::NotFound, "not a wildcard: {e:?}");
    // A daemon without --nats says which flag it needs.
    let plain = Daemon::start(&root.join("plain"), &[]);
    let mut p = plain.client().await;
    let e = p
        .list_jobs(pb::ListJobsRequest::default())
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::FailedPrecondition, "{e:?}");
    assert!(e.message().contains("--nats"), "{e:?}");
    drop(b);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_running_job_stops_when_cancelled() {
    let test = "a_running_job_stops_when_cancelled";
    let Some(slow) = shared(test, "assemblies/trj6_pm4-ec-203.stp") else {
        return;
    };
    let (_dir, root, nats, out) = cluster();
    let inputs = stage(&root, &[slow]);
    let front = api(&root, &nats);
    let mut c = front.client().await;
    let b = node(&root, "B", &nats, "1");
    let jobs = submit(&mut c, &inputs, &out, None).await.unwrap();
    let id = jobs[0].job_id.clone();
    wait_for(&mut c, &id, Duration::from_secs(60), |j| {
        j.state == pb::JobState::Running as i32
    })
    .await;
    c.cancel_job(pb::JobRef { job_id: id.clone() })
        .await
        .unwrap();
    // Cancelled, not done: the conversion (seconds long) stopped part-way.
    let j = wait_for(&mut c, &id, Duration::from_secs(30), finished).await;
    assert_eq!(j.state, pb::JobState::Cancelled as i32, "{j:?}");
    assert!(j.outputs.is_empty());
    assert!(partials(&out).is_empty(), "{:?}", partials(&out));
    drop(b);
}

/// A job asks for levels of detail and hidden-geometry removal; the node's outputs have both,
/// and its output names differ from a plain job's on the same file.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_job_with_levels_and_hidden_removal_writes_both() {
    let (_dir, root, nats, out) = cluster();
    let inputs = stage(&root, &[fixture("enclosures.step")]);
    let front = api(&root, &nats);
    let _node = node(&root, "A", &nats, "1");
    let mut c = front.client().await;
    let plain = submit(&mut c, &inputs, &out, None).await.unwrap();
    let asked = c
        .submit_job(pb::SubmitJobRequest {
            inputs: inputs.clone(),
            out_dir: out.display().to_string(),
            formats: vec![pb::Format::Glb as i32],
            lods: 2,
            hidden: Some(pb::HiddenOptions {
                mode: pb::HiddenMode::Parts as i32,
                ..Default::default()
            }),
            ..Default::default()
        })
        .await
        .expect("SubmitJob")
        .into_inner()
        .jobs;
    let plain = wait_for(&mut c, &plain[0].job_id, Duration::from_secs(120), finished).await;
    let asked = wait_for(&mut c, &asked[0].job_id, Duration::from_secs(120), finished).await;
    assert!(done(&plain) && done(&asked), "{plain:?} {asked:?}");
    let glb = |j: &pb::Job| {
        j.outputs
            .iter()
            .find(|o| o.ends_with(".glb"))
            .unwrap()
            .clone()
    };
    assert_ne!(glb(&plain), glb(&asked));
    let json = readers::glb_json(Path::new(&glb(&asked)));
    assert_eq!(json["extensionsUsed"], serde_json::json!(["MSFT_lod"]));
    let names: Vec<&str> = json["nodes"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|n| n["name"].as_str())
        .collect();
    assert!(
        !names.iter().any(|n| n.contains("Hidden block")),
        "{names:?}"
    );
    assert!(
        names.iter().any(|n| n.contains("Block behind window")),
        "{names:?}"
    );
    // The same options saved as an export profile of a scene the front daemon holds, and
    // named at submission: the job carries them (the same output) and says where from.
    let mut events = c
        .import_path(pb::ImportPathRequest {
            path: inputs[0].clone(),
            codepage: String::new(),
            allow_missing_refs: false,
        })
        .await
        .unwrap()
        .into_inner();
    let mut scene = String::new();
    while let Some(e) = events.message().await.unwrap() {
        if let Some(pb::import_event::Body::Result(r)) = e.body {
            scene = r.scene.unwrap().scene_id;
        }
    }
    c.save_export_profile(pb::SaveExportProfileRequest {
        scene_id: scene.clone(),
        profile: Some(pb::ExportProfile {
            name: "review".into(),
            options: Some(pb::ExportOptions {
                lods: 2,
                hidden: Some(pb::HiddenOptions {
                    mode: pb::HiddenMode::Parts as i32,
                    ..Default::default()
                }),
                ..Default::default()
            }),
        }),
    })
    .await
    .unwrap();
    let by_profile = |lods: u32| pb::SubmitJobRequest {
        inputs: inputs.clone(),
        out_dir: out.display().to_string(),
        formats: vec![pb::Format::Glb as i32],
        lods,
        profile: Some(pb::ExportProfileRef {
            scene_id: scene.clone(),
            name: "review".into(),
        }),
        ..Default::default()
    };
    let profiled = c.submit_job(by_profile(0)).await.unwrap().into_inner().jobs;
    assert_eq!(profiled[0].profile, format!("{scene}/review"));
    let profiled = wait_for(
        &mut c,
        &profiled[0].job_id,
        Duration::from_secs(120),
        finished,
    )
    .await;
    assert!(done(&profiled), "{profiled:?}");
    assert_eq!(
        glb(&profiled),
        glb(&asked),
        "the profile's options are the job's"
    );
    // A count per part goes with the job and meshes every part to it on the node.
    let counted = c
        .submit_job(pb::SubmitJobRequest {
            inputs: inputs.clone(),
            out_dir: out.display().to_string(),
            formats: vec![pb::Format::Glb as i32],
            part_triangles: 200,
            ..Default::default()
        })
        .await
        .unwrap()
        .into_inner()
        .jobs;
    let counted = wait_for(
        &mut c,
        &counted[0].job_id,
        Duration::from_secs(120),
        finished,
    )
    .await;
    assert!(
        done(&counted) && counted.part_triangles == 200,
        "{counted:?}"
    );
    assert_ne!(glb(&counted), glb(&plain));
    let both = c.submit_job(by_profile(3)).await.unwrap_err();
    assert_eq!(both.code(), Code::InvalidArgument, "{both:?}");
    assert!(both.message().contains("review"), "{both:?}");

    // A bad option is refused at submission, naming the field.
    let bad = c
        .submit_job(pb::SubmitJobRequest {
            inputs,
            out_dir: out.display().to_string(),
            formats: vec![pb::Format::Glb as i32],
            hidden: Some(pb::HiddenOptions {
                mode: pb::HiddenMode::Parts as i32,
                rays_across: 1,
                ..Default::default()
            }),
            ..Default::default()
        })
        .await
        .unwrap_err();
    assert_eq!(bad.code(), Code::InvalidArgument, "{bad:?}");
    assert!(bad.message().contains("hidden"), "{bad:?}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_node_takes_the_scene_another_node_imported() {
    let (_dir, root, nats, out) = cluster();
    let inputs = stage(&root, &[fixture("bracket_assembly.step")]);
    let front = api(&root, &nats);
    let mut c = front.client().await;
    // Node B reads the STEP file and shares what it imported.
    let b = node(&root, "B", &nats, "1");
    let first = submit(&mut c, &inputs, &out, Some(0.002)).await.unwrap();
    let first = wait_for(&mut c, &first[0].job_id, Duration::from_secs(60), finished).await;
    assert!(done(&first), "{first:?}");
    assert!(!first.import_cached && !first.scene_from_farm, "{first:?}");
    b.stop();
    // Node C, with an empty cache of its own, gets the same file at another tolerance.
    let c_node = node(&root, "C", &nats, "1");
    let second = submit(&mut c, &inputs, &out, Some(0.001)).await.unwrap();
    let second = wait_for(&mut c, &second[0].job_id, Duration::from_secs(60), finished).await;
    assert!(done(&second), "{second:?}");
    assert_eq!(second.node, "C");
    assert!(second.scene_from_farm, "no STEP read on C: {second:?}");
    assert!(second.import_cached, "{second:?}");
    assert!(
        second.triangles > first.triangles,
        "finer: {second:?} vs {first:?}"
    );
    drop(c_node);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_file_that_overruns_every_time_fails_after_the_attempt_limit() {
    let test = "a_file_that_overruns_every_time_fails_after_the_attempt_limit";
    // plant-215's read takes about 6 s here, the bracket's a tenth of one. Under a 10 s import
    // budget their shares are 1.4 s and 0.5 s (1/20 of it plus 1/300 per MB): room of about
    // 4x on both sides, also on a loaded machine (with 1.5 s the bracket had 76 ms, and a
    // CI run that read it slower failed).
    let Some(slow) = shared(test, "large/plant-215.step.gz") else {
        return;
    };
    let (_dir, root, nats, out) = cluster();
    let inputs = stage(&root, &[slow, fixture("bracket_assembly.step")]);
    let front = api(&root, &nats);
    let mut c = front.client().await;
    // Nodes whose import budget the big file overruns on every attempt (as a file that hangs
    // the kernel would), while the small one fits.
    let b = node_with(&root, "B", &nats, "1", &["--import-time-budget", "10"]);
    let c_node = node_with(&root, "C", &nats, "1", &["--import-time-budget", "10"]);
    let jobs = submit(&mut c, &inputs, &out, None).await.unwrap();
    let poison = wait_for(&mut c, &jobs[0].job_id, Duration::from_secs(120), finished).await;
    assert_eq!(poison.state, pb::JobState::Failed as i32, "{poison:?}");
    assert_eq!(poison.attempts, 3, "{poison:?}");
    assert!(
        poison.error.contains("gave up after 3 attempts"),
        "{poison:?}"
    );
    assert!(
        poison.error.contains("plant-215.step.gz"),
        "names the file: {poison:?}"
    );
    let fine = wait_for(&mut c, &jobs[1].job_id, Duration::from_secs(60), finished).await;
    assert!(done(&fine), "the other job is not held up: {fine:?}");
    assert!(partials(&out).is_empty());
    drop((b, c_node));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn uploaded_inputs_and_stored_outputs_need_no_shared_filesystem() {
    let test = "uploaded_inputs_and_stored_outputs_need_no_shared_filesystem";
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().canonicalize().unwrap();
    let nats = Nats::start(&root);
    // The client's files live where no daemon may read: they reach the nodes only through
    // the farm's store, and come back the same way.
    let client_side = tempfile::tempdir().unwrap();
    let input = client_side.path().join("bracket_assembly.step");
    std::fs::copy(fixture("bracket_assembly.step"), &input).unwrap();
    let front = api(&root, &nats);
    let b = node(&root, "B", &nats, "1");
    let url = front.url.clone();
    let input_arg = input.display().to_string();
    let submitted = tokio::task::spawn_blocking(move || {
        run(&[
            "--server", &url, "submit", &input_arg, "--upload", "--format", "glb,fbx", "--json",
        ])
    })
    .await
    .unwrap();
    assert!(submitted.status.success(), "{}", stderr(&submitted));
    let listed: serde_json::Value = serde_json::from_slice(&submitted.stdout).unwrap();
    let id = listed["jobs"][0]["id"].as_str().unwrap().to_owned();
    assert!(listed["jobs"][0]["out_to_farm"].as_bool().unwrap());
    let mut c = front.client().await;
    let j = wait_for(&mut c, &id, Duration::from_secs(60), finished).await;
    assert!(done(&j), "{j:?}");
    assert!(j.input.starts_with("inputs/") && j.input.ends_with("/bracket_assembly.step"));
    assert_eq!(j.outputs.len(), 2, "{j:?}");
    assert!(j
        .outputs
        .iter()
        .all(|o| o.starts_with("outputs/bracket_assembly-")));

    let fetched_dir = client_side.path().join("fetched");
    std::fs::create_dir_all(&fetched_dir).unwrap();
    let (url, to) = (front.url.clone(), fetched_dir.display().to_string());
    let fetched = tokio::task::spawn_blocking(move || {
        run(&["--server", &url, "fetch", &id, "-o", &to, "--json"])
    })
    .await
    .unwrap();
    assert!(fetched.status.success(), "{}", stderr(&fetched));
    let files: serde_json::Value = serde_json::from_slice(&fetched.stdout).unwrap();
    assert_eq!(files["files"].as_array().unwrap().len(), 2, "{files}");
    let fetched_path = |ext: &str| {
        let name = j.outputs.iter().find(|o| o.ends_with(ext)).unwrap();
        fetched_dir.join(name.trim_start_matches("outputs/"))
    };
    let glb = fetched_path(".glb");
    let read = readers::glb(&glb);
    let triangles: usize = read
        .nodes
        .iter()
        .filter_map(|(_, m, _)| m.map(|m| read.mesh_triangles[m]))
        .sum();
    assert_eq!(triangles as u64, j.triangles, "{}", glb.display());
    if let Some(report) = readers::gltf_validator(test, &glb) {
        assert_eq!(report["errors"], 0, "{report}");
    }
    let fbx = fetched_path(".fbx");
    assert!(fbx.is_file(), "{}", fbx.display());
    if let Some(u) = readers::ufbx(test, &fbx) {
        assert!(!u["meshes"].as_array().unwrap().is_empty(), "{u}");
    }
    assert!(
        !std::fs::read_dir(&fetched_dir).unwrap().any(|e| e
            .unwrap()
            .file_name()
            .to_string_lossy()
            .contains("partial")),
        "no partial file left"
    );
    // The node kept nothing of the job in its scratch directory.
    let scratch = root.join("B").join("farm");
    let left: Vec<_> = std::fs::read_dir(&scratch)
        .map(|d| d.map(|e| e.unwrap().file_name()).collect())
        .unwrap_or_default();
    assert!(left.is_empty(), "{left:?}");

    // An upload whose bytes do not hash as announced stores nothing; unknown names are
    // NOT_FOUND; a directory and the store at once is refused.
    let header = |sha256: &str| pb::UploadChunk {
        body: Some(pb::upload_chunk::Body::Header(pb::UploadHeader {
            file_name: "lies.step".into(),
            size: 4,
            sha256: sha256.into(),
            ..Default::default()
        })),
    };
    let data = pb::UploadChunk {
        body: Some(pb::upload_chunk::Body::Data(b"ISO-".to_vec())),
    };
    let wrong = "0".repeat(64);
    let e = c
        .put_farm_file(tokio_stream::iter(vec![header(&wrong), data.clone()]))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::DataLoss, "{e:?}");
    let e = c
        .put_farm_file(tokio_stream::iter(vec![header("abc"), data]))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument, "{e:?}");
    let lies = format!("inputs/{wrong}/lies.step");
    let e = c
        .fetch_farm_file(pb::FarmFile {
            name: lies.clone(),
            ..Default::default()
        })
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::NotFound, "nothing was stored: {e:?}");
    let request = |uploaded: Vec<String>, out_dir: &str, out_to_farm: bool| pb::SubmitJobRequest {
        uploaded,
        out_dir: out_dir.into(),
        out_to_farm,
        formats: vec![pb::Format::Glb as i32],
        ..Default::default()
    };
    let e = c
        .submit_job(request(vec![lies], "", true))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::NotFound, "{e:?}");
    let e = c
        .submit_job(request(vec!["../../etc/passwd".into()], "", true))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument, "{e:?}");
    let e = c
        .submit_job(request(
            j.outputs.clone(),
            &root.display().to_string(),
            true,
        ))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument, "{e:?}");
    drop(b);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_file_that_crashes_the_worker_every_time_fails_after_the_attempt_limit() {
    let (_dir, root, nats, out) = cluster();
    let inputs = stage(&root, &[fixture("bracket_assembly.step")]);
    let poison = root.join("in").join("crashes-the-kernel.step");
    std::fs::copy(fixture("plate_with_holes.step"), &poison).unwrap();
    let front = api(&root, &nats);
    let mut c = front.client().await;
    // The nodes' workers abort (SIGABRT) reading that file, as a kernel crash would.
    let crash = [("CADMESH_FAULT_CRASH_READING", "crashes-the-kernel")];
    let nodes: Vec<Daemon> = ["B", "C"]
        .iter()
        .map(|name| node_env(&root, name, &nats, "1", &[], &crash))
        .collect();
    let jobs = submit(
        &mut c,
        &[poison.display().to_string(), inputs[0].clone()],
        &out,
        None,
    )
    .await
    .unwrap();
    let failed = wait_for(&mut c, &jobs[0].job_id, Duration::from_secs(120), finished).await;
    assert_eq!(failed.state, pb::JobState::Failed as i32, "{failed:?}");
    assert_eq!(failed.attempts, 3, "{failed:?}");
    assert!(
        failed.error.contains("gave up after 3 attempts"),
        "{failed:?}"
    );
    assert!(
        failed.error.contains("crashes-the-kernel.step"),
        "{failed:?}"
    );
    assert!(failed.error.contains("crashed (signal 6)"), "{failed:?}");
    let fine = wait_for(&mut c, &jobs[1].job_id, Duration::from_secs(60), finished).await;
    assert!(done(&fine), "the other job is not held up: {fine:?}");
    // The nodes live on and take new work.
    let again = submit(&mut c, &inputs, &out, Some(0.002)).await.unwrap();
    let again = wait_for(&mut c, &again[0].job_id, Duration::from_secs(60), finished).await;
    assert!(done(&again), "{again:?}");
    assert!(partials(&out).is_empty());
    drop(nodes);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_multi_file_assembly_submitted_from_the_client_reaches_a_node_whole() {
    let test = "a_multi_file_assembly_submitted_from_the_client_reaches_a_node_whole";
    let Some(main) = shared(test, "multifile/as1/as1-main.stp") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().canonicalize().unwrap();
    let nats = Nats::start(&root);
    // The assembly's files are only on the client: the CLI stores main file and part files
    // as one zip in the farm's store, the node unpacks it.
    let client_side = tempfile::tempdir().unwrap();
    cadmesh_tests::copy_files(main.parent().unwrap(), client_side.path());
    let input = client_side.path().join("as1-main.stp");
    let front = api(&root, &nats);
    let b = node(&root, "B", &nats, "1");
    let (url, input_arg) = (front.url.clone(), input.display().to_string());
    let submitted = tokio::task::spawn_blocking(move || {
        run(&[
            "--server", &url, "submit", &input_arg, "--upload", "--format", "glb", "--json",
        ])
    })
    .await
    .unwrap();
    assert!(submitted.status.success(), "{}", stderr(&submitted));
    let listed: serde_json::Value = serde_json::from_slice(&submitted.stdout).unwrap();
    let id = listed["jobs"][0]["id"].as_str().unwrap().to_owned();
    let mut c = front.client().await;
    let j = wait_for(&mut c, &id, Duration::from_secs(60), finished).await;
    assert!(done(&j), "{j:?}");
    assert!(j.input.ends_with("/as1-main.stp.zip"), "{j:?}");
    // The 5 parts, 18 occurrences of the single-file as1 (6,544 triangles at the defaults).
    assert_eq!(j.parts, 5, "{j:?}");
    assert_eq!(j.triangles, 6544, "{j:?}");
    assert!(
        j.outputs.iter().all(|o| o.starts_with("outputs/as1-main-")),
        "{j:?}"
    );
    drop(b);
}
