//! kill -9 at random moments: a daemon importing, re-tessellating, exporting, evicting (a
//! small cache limit) and deleting, killed with SIGKILL, then started again on the same cache.
//! After every restart the store must open, every listed scene must export (or be refused as
//! not meshable, naming it), and no listed scene may miss a B-rep. The suite runs a few rounds;
//! `scripts/crash.sh` runs 50 and prints the figures.

use cadmesh_proto::v1 as pb;
use cadmesh_proto::v1::cadmesh_client::CadmeshClient;
use cadmesh_tests::daemon::Daemon;
use cadmesh_tests::{fixture, shared_root};
use std::path::{Path, PathBuf};
use std::time::Duration;
use tonic::transport::Channel;
use tonic::Code;

fn daemon(data: &Path) -> Daemon {
    Daemon::start(data, &["--workers", "2", "--cache-size-limit", "6M"])
}

fn inputs() -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = [
        "bracket_assembly.step",
        "plate_with_holes.step",
        "filleted_block.step",
        "cross_drilled_pin.step",
    ]
    .iter()
    .map(|n| fixture(n))
    .collect();
    if let Some(root) = shared_root() {
        for rel in ["assemblies/as1-oc-214.stp", "assemblies/as1_motor.step"] {
            files.push(root.join(rel));
        }
    }
    files
}

async fn drain<T>(stream: Result<tonic::Response<tonic::Streaming<T>>, tonic::Status>) {
    if let Ok(r) = stream {
        let mut s = r.into_inner();
        while let Ok(Some(_)) = s.message().await {}
    }
}

/// Work of every kind on `c` until the daemon goes away: the calls fail then, and that ends it.
async fn churn(mut c: CadmeshClient<Channel>, files: Vec<PathBuf>, seed: u64) {
    let mut rng = fastrand::Rng::with_seed(seed);
    loop {
        let scenes = match c.list_scenes(pb::ListScenesRequest {}).await {
            Ok(r) => r.into_inner().scenes,
            Err(_) => return,
        };
        match rng.u8(..5) {
            0 | 1 => {
                let f = &files[rng.usize(..files.len())];
                let import = c
                    .import_path(pb::ImportPathRequest {
                        path: f.display().to_string(),
                        codepage: String::new(),
                        allow_missing_refs: false,
                    })
                    .await;
                drain(import).await;
            }
            2 if !scenes.is_empty() => {
                let s = &scenes[rng.usize(..scenes.len())];
                let retessellate = c
                    .tessellate(pb::TessellateRequest {
                        scene_id: s.scene_id.clone(),
                        selector: Some(pb::Selector {
                            kind: Some(pb::selector::Kind::All(true)),
                        }),
                        params: Some(pb::TessellationParams {
                            chord: Some(pb::tessellation_params::Chord::Relative(
                                0.001 + rng.f64() * 0.004,
                            )),
                            angular_tolerance: 20.0,
                            min_edge_length: 0.0,
                            ..Default::default()
                        }),
                        uv: None,
                        part_triangles: 0,
                    })
                    .await;
                drain(retessellate).await;
            }
            3 if !scenes.is_empty() => {
                let s = &scenes[rng.usize(..scenes.len())];
                let export = c
                    .export(pb::ExportRequest {
                        scene_id: s.scene_id.clone(),
                        format: pb::Format::Glb as i32,
                        ..Default::default()
                    })
                    .await;
                drain(export).await;
            }
            _ if !scenes.is_empty() => {
                let s = &scenes[rng.usize(..scenes.len())];
                let _ = c
                    .delete_scene(pb::SceneRef {
                        scene_id: s.scene_id.clone(),
                    })
                    .await;
            }
            _ => {}
        }
    }
}

/// What a restart found: scenes listed, exported, refused as not meshable.
#[derive(Default, Debug)]
struct Found {
    scenes: usize,
    exported: usize,
    not_meshable: usize,
}

async fn verify(c: &mut CadmeshClient<Channel>, round: usize) -> Found {
    let scenes = c
        .list_scenes(pb::ListScenesRequest {})
        .await
        .unwrap_or_else(|e| panic!("round {round}: the restarted daemon cannot list: {e:?}"))
        .into_inner()
        .scenes;
    let mut found = Found {
        scenes: scenes.len(),
        ..Found::default()
    };
    for s in &scenes {
        let what = format!("round {round}: {}", s.source_name);
        let scene = c
            .get_scene(pb::SceneRef {
                scene_id: s.scene_id.clone(),
            })
            .await
            .unwrap_or_else(|e| panic!("{what}: listed but unreadable: {e:?}"));
        assert!(!scene.into_inner().parts.is_empty(), "{what}: no parts");
        let export = c
            .export(pb::ExportRequest {
                scene_id: s.scene_id.clone(),
                format: pb::Format::Glb as i32,
                ..Default::default()
            })
            .await;
        let mut stream = match export {
            Ok(r) => r.into_inner(),
            Err(e) => panic!("{what}: export refused: {e:?}"),
        };
        let mut bytes = 0;
        loop {
            match stream.message().await {
                Ok(Some(m)) => {
                    if let Some(pb::file_chunk::Body::Data(d)) = m.body {
                        bytes += d.len();
                    }
                }
                Ok(None) => break,
                // A B-rep missing for a listed scene would be DATA_LOSS or INTERNAL here.
                Err(e) if e.code() == Code::FailedPrecondition => {
                    assert!(e.message().contains(&s.source_name), "{what}: {e:?}");
                    found.not_meshable += 1;
                    bytes = usize::MAX;
                    break;
                }
                Err(e) => panic!("{what}: export failed after the restart: {e:?}"),
            }
        }
        assert!(bytes > 0, "{what}: empty export");
        if bytes != usize::MAX {
            found.exported += 1;
        }
    }
    found
}

/// `rounds` kills at random moments (seeded), each followed by a restart and a check.
async fn rounds(rounds: usize, seed: u64) {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let files = inputs();
    let mut rng = fastrand::Rng::with_seed(seed);
    let mut totals = Found::default();
    for round in 0..rounds {
        let d = daemon(&data);
        let clients: Vec<_> = (0..3)
            .map(|k| {
                let url = d.url.clone();
                let files = files.clone();
                let seed = seed * 1000 + (round * 10 + k) as u64;
                tokio::spawn(async move {
                    if let Ok(c) = CadmeshClient::connect(url).await {
                        churn(c, files, seed).await;
                    }
                })
            })
            .collect();
        tokio::time::sleep(Duration::from_millis(200 + rng.u64(..2500))).await;
        d.kill();
        for c in clients {
            let _ = tokio::time::timeout(Duration::from_secs(10), c).await;
        }
        let d = daemon(&data);
        let mut c = d.client().await;
        let found = verify(&mut c, round).await;
        totals.scenes += found.scenes;
        totals.exported += found.exported;
        totals.not_meshable += found.not_meshable;
        drop(d);
    }
    println!(
        "kill -9 campaign (seed {seed}): {rounds} kills at random moments, after each restart {} \
         listed scenes checked, {} exported, {} refused as not meshable, 0 with a missing record",
        totals.scenes, totals.exported, totals.not_meshable
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn killed_at_random_moments_the_daemon_restarts_on_a_whole_cache() {
    rounds(6, 1).await;
}

/// `scripts/crash.sh`: CADMESH_CRASH_ROUNDS rounds (50), seed CADMESH_CRASH_SEED.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
#[ignore = "long: run by scripts/crash.sh"]
async fn crash_campaign() {
    let env = cadmesh_tests::env_number;
    rounds(
        env("CADMESH_CRASH_ROUNDS", 50) as usize,
        env("CADMESH_CRASH_SEED", 1),
    )
    .await;
}
