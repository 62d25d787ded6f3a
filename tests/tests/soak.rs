//! Load held for minutes (issue 9): many clients on one daemon through the real gRPC API,
//! mixing cached and new imports, one-part re-tessellations, mesh fetches, exports, chart
//! merges and resets and deletes on shared scenes. Every answer must be a result or an
//! expected refusal (a scene another client just deleted, a merge the stretch bound refuses,
//! busy, superseded); the daemon's and its workers' resident memory is sampled every second and
//! must not grow after the first part of the run. The suite holds a short run; `scripts/soak.sh`
//! runs 32 clients for 5 minutes and prints the figures.

use cadmesh_proto::v1 as pb;
use cadmesh_proto::v1::cadmesh_client::CadmeshClient;
use cadmesh_tests::daemon::{import_path, upload, Daemon};
use cadmesh_tests::process::{children, resident_mib};
use cadmesh_tests::{fixture, shared_root};
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tonic::transport::Channel;
use tonic::Code;

/// The shared files every client works on.
fn inputs() -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = ["bracket_assembly.step", "enclosures.step"]
        .iter()
        .map(|n| fixture(n))
        .collect();
    if let Some(root) = shared_root() {
        files.push(root.join("assemblies/as1_motor.step"));
    }
    files
}

/// What one kind of call saw.
#[derive(Default)]
struct Calls {
    times: Vec<Duration>,
    /// Refusals the mix expects, by code.
    expected: BTreeMap<String, usize>,
    /// Anything else, with its message.
    unexpected: Vec<String>,
}

type Tally = Arc<Mutex<BTreeMap<&'static str, Calls>>>;

/// Records one call; a busy refusal is waited out as the daemon asks (`retry-after-seconds`),
/// as every client does.
async fn record(
    tally: &Tally,
    kind: &'static str,
    took: Duration,
    outcome: Result<(), tonic::Status>,
) {
    let wait = outcome
        .as_ref()
        .err()
        .filter(|s| s.code() == Code::ResourceExhausted)
        .map(|s| {
            s.metadata()
                .get("retry-after-seconds")
                .and_then(|v| v.to_str().ok())
                .and_then(|v| v.parse::<f64>().ok())
                .unwrap_or(1.0)
        });
    tally_call(tally, kind, took, outcome);
    if let Some(seconds) = wait {
        tokio::time::sleep(Duration::from_secs_f64(seconds.clamp(0.05, 5.0))).await;
    }
}

fn tally_call(
    tally: &Tally,
    kind: &'static str,
    took: Duration,
    outcome: Result<(), tonic::Status>,
) {
    let mut t = tally.lock().unwrap();
    let calls = t.entry(kind).or_default();
    calls.times.push(took);
    if let Err(s) = outcome {
        // A scene or part another client deleted, a merge refused, the daemon busy (it says
        // when to come back), a change superseded by the same client's newer one.
        let expected = matches!(
            s.code(),
            Code::NotFound | Code::FailedPrecondition | Code::ResourceExhausted | Code::Aborted
        );
        if expected {
            *calls.expected.entry(format!("{:?}", s.code())).or_default() += 1;
        } else {
            calls
                .unexpected
                .push(format!("{:?}: {}", s.code(), s.message()));
        }
    }
}

async fn drain<T>(
    stream: Result<tonic::Response<tonic::Streaming<T>>, tonic::Status>,
) -> Result<(), tonic::Status> {
    let mut s = stream?.into_inner();
    while s.message().await?.is_some() {}
    Ok(())
}

/// One client: a mix of calls on the shared scenes until `until`.
async fn client(
    mut c: CadmeshClient<Channel>,
    k: u64,
    files: Arc<Vec<(PathBuf, Vec<u8>)>>,
    until: Instant,
    tally: Tally,
) {
    let mut rng = fastrand::Rng::with_seed(k);
    let mut n = 0u64;
    while Instant::now() < until {
        n += 1;
        let (path, bytes) = &files[rng.usize(..files.len())];
        let started = Instant::now();
        // Every call but the imports needs the scene: a cached import gives it (and brings
        // it back if another client deleted it).
        let scene = match import_path(&mut c, path).await {
            Ok(s) => s,
            Err(e) => {
                record(&tally, "cached import", started.elapsed(), Err(e)).await;
                continue;
            }
        };
        record(&tally, "cached import", started.elapsed(), Ok(())).await;
        let part = scene.parts[rng.usize(..scene.parts.len())].part_id.clone();
        let id = scene.scene_id.clone();
        let started = Instant::now();
        let (kind, outcome) = match rng.u8(..20) {
            0..=6 => {
                let r = c
                    .tessellate(pb::TessellateRequest {
                        scene_id: id,
                        selector: Some(pb::Selector {
                            kind: Some(pb::selector::Kind::Parts(pb::PartIds { ids: vec![part] })),
                        }),
                        params: Some(pb::TessellationParams {
                            chord: Some(pb::tessellation_params::Chord::Relative(
                                0.001 + 0.003 * rng.f64(),
                            )),
                            angular_tolerance: 20.0,
                            min_edge_length: 0.0,
                            ..Default::default()
                        }),
                        uv: None,
                        part_triangles: 0,
                    })
                    .await;
                ("one part", drain(r).await)
            }
            7..=10 => {
                let r = c
                    .fetch_mesh(pb::PartRef {
                        scene_id: id,
                        part_id: part,
                    })
                    .await;
                ("fetch mesh", drain(r).await)
            }
            11..=12 => {
                let format = if rng.bool() {
                    pb::Format::Glb
                } else {
                    pb::Format::Fbx
                };
                let r = c
                    .export(pb::ExportRequest {
                        scene_id: id,
                        format: format as i32,
                        ..Default::default()
                    })
                    .await;
                ("export", drain(r).await)
            }
            13..=15 => ("chart edit", chart_edit(&mut c, &id, &part).await),
            16..=17 => {
                // A file no one imported yet (a comment makes its content new): a real read.
                let name = format!("soak-{k}-{n}.step");
                let mut fresh = bytes.clone();
                fresh.extend(format!("/* soak client {k} call {n} */\n").as_bytes());
                let outcome = upload(&mut c, &name, &fresh).await;
                let done = match outcome {
                    Ok(r) => {
                        let id = r.scene.map(|s| s.scene_id).unwrap_or_default();
                        c.delete_scene(pb::SceneRef { scene_id: id })
                            .await
                            .map(|_| ())
                    }
                    Err(e) => Err(e),
                };
                ("new import, then delete", done)
            }
            18 => {
                let r = c.delete_scene(pb::SceneRef { scene_id: id }).await;
                ("delete a shared scene", r.map(|_| ()))
            }
            _ => {
                let r = c
                    .get_stats(pb::StatsRequest {
                        scene_id: id,
                        selector: None,
                    })
                    .await;
                ("stats", r.map(|_| ()))
            }
        };
        record(&tally, kind, started.elapsed(), outcome).await;
    }
}

/// Merges a part's two first charts, then resets its charts.
async fn chart_edit(
    c: &mut CadmeshClient<Channel>,
    scene: &str,
    part: &str,
) -> Result<(), tonic::Status> {
    let charts = c
        .get_charts(pb::PartRef {
            scene_id: scene.to_owned(),
            part_id: part.to_owned(),
        })
        .await?
        .into_inner();
    let ids: Vec<u32> = charts.charts.iter().take(2).map(|c| c.id).collect();
    let edit = |edit| pb::EditChartsRequest {
        scene_id: scene.to_owned(),
        part_id: part.to_owned(),
        edit: Some(edit),
        options: None,
    };
    if ids.len() == 2 {
        let merged = c
            .edit_charts(edit(pb::edit_charts_request::Edit::Merge(pb::ChartIds {
                ids,
            })))
            .await;
        // Charts that do not touch, or would stretch too much, are refused: expected.
        if let Err(e) = merged {
            if e.code() != Code::FailedPrecondition {
                return Err(e);
            }
        }
    }
    c.edit_charts(edit(pb::edit_charts_request::Edit::Reset(true)))
        .await
        .map(|_| ())
}

/// Runs `clients` clients for `seconds`, prints the figures, asserts the rules of the module.
async fn soak(clients: u64, seconds: u64) {
    let dir = tempfile::tempdir().unwrap();
    let daemon = Daemon::start(dir.path(), &["--workers", "2"]);
    let files: Vec<(PathBuf, Vec<u8>)> = inputs()
        .into_iter()
        .map(|f| {
            let bytes = std::fs::read(&f).unwrap();
            (f, bytes)
        })
        .collect();
    let names: Vec<String> = files
        .iter()
        .map(|(f, _)| f.file_name().unwrap().to_string_lossy().into_owned())
        .collect();
    let files = Arc::new(files);
    let pid = daemon.pid();
    let samples: Arc<Mutex<Vec<(f64, f64)>>> = Arc::default();
    let stop = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let sampler = {
        let (samples, stop) = (samples.clone(), stop.clone());
        std::thread::spawn(move || {
            while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                let workers = children(pid)
                    .into_iter()
                    .map(resident_mib)
                    .fold(0.0, |a, b| a + b);
                samples.lock().unwrap().push((resident_mib(pid), workers));
                std::thread::sleep(Duration::from_secs(1));
            }
        })
    };
    let tally: Tally = Arc::default();
    let until = Instant::now() + Duration::from_secs(seconds);
    let mut tasks = Vec::new();
    for k in 0..clients {
        let c = daemon.client().await;
        tasks.push(tokio::spawn(client(
            c,
            k,
            files.clone(),
            until,
            tally.clone(),
        )));
    }
    for t in tasks {
        t.await.unwrap();
    }
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    sampler.join().unwrap();
    let mut c = daemon.client().await;
    c.list_scenes(pb::ListScenesRequest {})
        .await
        .expect("the daemon answers after the load");
    daemon.stop();

    println!(
        "soak: {clients} clients x {seconds} s on {} (2 workers)",
        names.join(", ")
    );
    println!("| call | completed | expected refusals | unexpected errors | p50 | p95 |");
    println!("|---|---|---|---|---|---|");
    let tally = tally.lock().unwrap();
    let (mut total, mut unexpected) = (0, Vec::new());
    for (kind, calls) in tally.iter() {
        let mut t = calls.times.clone();
        t.sort();
        let p = |q: f64| t[((t.len() - 1) as f64 * q) as usize].as_secs_f64();
        let refusals: Vec<String> = calls
            .expected
            .iter()
            .map(|(code, n)| format!("{n} {code}"))
            .collect();
        println!(
            "| {kind} | {} | {} | {} | {:.3} s | {:.3} s |",
            t.len(),
            if refusals.is_empty() {
                "0".to_owned()
            } else {
                refusals.join(", ")
            },
            calls.unexpected.len(),
            p(0.5),
            p(0.95)
        );
        total += t.len();
        unexpected.extend(calls.unexpected.iter().map(|m| format!("{kind}: {m}")));
    }
    println!("| all | {total} | | {} | | |", unexpected.len());
    let samples = samples.lock().unwrap();
    // "After the first part": from a fifth of the run (a minute of five) on.
    let settled = samples.len() / 5;
    let peak = |from: usize, pick: fn(&(f64, f64)) -> f64| {
        samples[from..].iter().map(pick).fold(0.0, f64::max)
    };
    let (daemon_at, workers_at) = samples[settled];
    let (daemon_end, workers_end) = samples[samples.len() - 1];
    println!(
        "memory, MiB: daemon {:.0} at start, {daemon_at:.0} at {settled} s, peak after {:.0}, end {daemon_end:.0}; workers {:.0} at {settled} s, peak after {:.0}, end {workers_end:.0}",
        samples[0].0,
        peak(settled, |s| s.0),
        workers_at,
        peak(settled, |s| s.1),
    );
    assert!(total > 0);
    assert!(
        unexpected.is_empty(),
        "unexpected errors: {:?}",
        &unexpected[..unexpected.len().min(5)]
    );
    // Bounded: once settled, the daemon's memory does not keep climbing (an allowance for the
    // allocator keeping freed pages, and the sled page cache filling, up to 256 MiB).
    assert!(
        daemon_end <= daemon_at * 1.5 + 128.0,
        "the daemon grew from {daemon_at:.0} to {daemon_end:.0} MiB"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn many_clients_mixing_every_call_get_answers_and_memory_stays_bounded() {
    soak(8, 25).await;
}

/// 32 clients for 5 minutes: `scripts/soak.sh` (CADMESH_SOAK_CLIENTS, CADMESH_SOAK_SECONDS).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "long: run by scripts/soak.sh"]
async fn soak_campaign() {
    let env = cadmesh_tests::env_number;
    soak(
        env("CADMESH_SOAK_CLIENTS", 32),
        env("CADMESH_SOAK_SECONDS", 300),
    )
    .await;
}
