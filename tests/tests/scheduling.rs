//! Interactive work under load, with a real daemon: a one-part edit is answered while a
//! whole-scene export of a large assembly runs; a client's newer request for the same part
//! supersedes its older one that still waits; bulk requests beyond the limit are refused.

use cadmesh_proto::v1 as pb;
use cadmesh_proto::v1::cadmesh_client::CadmeshClient;
use cadmesh_tests::daemon::Daemon;
use cadmesh_tests::{fixture, shared};
use std::time::{Duration, Instant};
use tonic::transport::Channel;
use tonic::Code;

async fn import(c: &mut CadmeshClient<Channel>, file: &std::path::Path) -> pb::Scene {
    let request = pb::ImportPathRequest {
        path: file.display().to_string(),
        codepage: String::new(),
        allow_missing_refs: false,
    };
    let mut events = c.import_path(request).await.unwrap().into_inner();
    while let Some(e) = events.message().await.unwrap() {
        if let Some(pb::import_event::Body::Result(r)) = e.body {
            return r.scene.unwrap();
        }
    }
    panic!("the import ended without a result");
}

/// A Tessellate of one part at relative chord `relative`, as client `client`.
fn one_part(
    scene: &str,
    part: &str,
    relative: f64,
    client: &str,
) -> tonic::Request<pb::TessellateRequest> {
    let mut request = tonic::Request::new(pb::TessellateRequest {
        scene_id: scene.to_owned(),
        selector: Some(pb::Selector {
            kind: Some(pb::selector::Kind::Parts(pb::PartIds {
                ids: vec![part.to_owned()],
            })),
        }),
        params: Some(pb::TessellationParams {
            chord: Some(pb::tessellation_params::Chord::Relative(relative)),
            angular_tolerance: 20.0,
            min_edge_length: 0.0,
            ..Default::default()
        }),
        uv: None,
        part_triangles: 0,
    });
    request
        .metadata_mut()
        .insert("x-cadmesh-client", client.parse().unwrap());
    request
}

/// Reads a Tessellate stream to its result.
async fn result_of(
    c: &mut CadmeshClient<Channel>,
    request: tonic::Request<pb::TessellateRequest>,
) -> Result<pb::TessellateResult, tonic::Status> {
    let mut events = c.tessellate(request).await?.into_inner();
    while let Some(e) = events.message().await? {
        if let Some(pb::tessellate_event::Body::Result(r)) = e.body {
            return Ok(r);
        }
    }
    Err(tonic::Status::internal("no result"))
}

/// Starts an export of `scene` and returns its stream once it reports progress (it meshes).
async fn start_export(
    c: &mut CadmeshClient<Channel>,
    scene: &str,
) -> tonic::Streaming<pb::FileChunk> {
    let mut chunks = c
        .export(pb::ExportRequest {
            scene_id: scene.to_owned(),
            format: pb::Format::Glb as i32,
            ..Default::default()
        })
        .await
        .unwrap()
        .into_inner();
    let first = chunks.message().await.unwrap().expect("a first message");
    assert!(matches!(
        first.body,
        Some(pb::file_chunk::Body::Progress(_))
    ));
    chunks
}

/// Reads an export to its end; returns the file's size.
async fn finish_export(mut chunks: tonic::Streaming<pb::FileChunk>) -> usize {
    let mut bytes = 0;
    while let Some(c) = chunks.message().await.unwrap() {
        if let Some(pb::file_chunk::Body::Data(d)) = c.body {
            bytes += d.len();
        }
    }
    bytes
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_one_part_edit_is_answered_while_a_whole_scene_export_runs() {
    let test = "a_one_part_edit_is_answered_while_a_whole_scene_export_runs";
    let Some(big) = shared(test, "large/plant-215.step.gz") else {
        return;
    };
    let data = tempfile::tempdir().unwrap();
    let daemon = Daemon::start(data.path(), &[]);
    let mut c = daemon.client().await;
    let plant = import(&mut c, &big).await;
    let bracket = import(&mut c, &fixture("bracket_assembly.step")).await;
    let part = bracket.parts[0].part_id.clone();

    let export_started = Instant::now();
    let export = start_export(&mut c, &plant.scene_id).await;
    let exporting = tokio::spawn(async move {
        let bytes = finish_export(export).await;
        (bytes, Instant::now())
    });
    // The artist's edit, from another client, while the export meshes 71 parts cold.
    let mut artist = daemon.client().await;
    let asked = Instant::now();
    let edited = result_of(
        &mut artist,
        one_part(&bracket.scene_id, &part, 0.0007, "artist"),
    )
    .await
    .unwrap();
    let answered = Instant::now();
    assert_eq!(edited.parts.len(), 1);
    assert!(edited.parts[0].triangles > 0);
    let (bytes, export_done) = exporting.await.unwrap();
    assert!(bytes > 0);
    assert!(
        answered < export_done,
        "the one-part edit ({:.2} s) waited for the export ({:.2} s)",
        (answered - asked).as_secs_f64(),
        (export_done - export_started).as_secs_f64()
    );
    eprintln!(
        "{test}: one part {:.2} s, while the export took {:.2} s",
        (answered - asked).as_secs_f64(),
        (export_done - export_started).as_secs_f64()
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_newer_request_for_the_same_part_supersedes_the_waiting_one() {
    let test = "a_newer_request_for_the_same_part_supersedes_the_waiting_one";
    let Some(big) = shared(test, "large/plant-215.step.gz") else {
        return;
    };
    let data = tempfile::tempdir().unwrap();
    // One slot, held by the export's units, so that the first edit has to wait.
    let daemon = Daemon::start(data.path(), &["--workers", "1"]);
    let mut c = daemon.client().await;
    let plant = import(&mut c, &big).await;
    let bracket = import(&mut c, &fixture("bracket_assembly.step")).await;
    let part = bracket.parts[0].part_id.clone();
    let export = start_export(&mut c, &plant.scene_id).await;
    let exporting = tokio::spawn(finish_export(export));

    // A slider dragged: two requests of one client for one part, back to back. The first
    // waits for the slot; the second arrives while it waits and makes it moot. (A unit of the
    // export could end in the instant between them and let the first run: then try again.)
    let mut superseded = false;
    for attempt in 0..5 {
        let relative = 0.0009 - attempt as f64 * 1e-5;
        let (mut a, mut b) = (daemon.client().await, daemon.client().await);
        let first = tokio::spawn({
            let (scene, part) = (bracket.scene_id.clone(), part.clone());
            async move { result_of(&mut a, one_part(&scene, &part, relative, "slider")).await }
        });
        tokio::time::sleep(Duration::from_millis(20)).await;
        let second = result_of(
            &mut b,
            one_part(&bracket.scene_id, &part, relative / 2.0, "slider"),
        )
        .await
        .expect("the newer request runs");
        assert_eq!(second.parts.len(), 1);
        match first.await.unwrap() {
            Err(s) => {
                assert_eq!(s.code(), Code::Aborted, "{s:?}");
                assert!(s.message().contains("superseded"), "{s:?}");
                superseded = true;
                // The part keeps the newer parameters.
                let p = c
                    .get_part(pb::PartRef {
                        scene_id: bracket.scene_id.clone(),
                        part_id: part.clone(),
                    })
                    .await
                    .unwrap()
                    .into_inner();
                assert_eq!(
                    p.params.unwrap().chord,
                    Some(pb::tessellation_params::Chord::Relative(relative / 2.0))
                );
                break;
            }
            Ok(_) => eprintln!("{test}: attempt {attempt}: the first request got a slot first"),
        }
    }
    assert!(superseded, "no attempt was superseded");
    let status = c
        .get_server_status(pb::ServerStatusRequest {})
        .await
        .unwrap()
        .into_inner();
    assert!(status.superseded >= 1, "{status:?}");
    exporting.await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn bulk_requests_beyond_the_limit_are_refused_with_a_retry_hint() {
    let test = "bulk_requests_beyond_the_limit_are_refused_with_a_retry_hint";
    let Some(big) = shared(test, "large/plant-215.step.gz") else {
        return;
    };
    let data = tempfile::tempdir().unwrap();
    let daemon = Daemon::start(data.path(), &["--max-bulk-requests", "1"]);
    let mut c = daemon.client().await;
    let plant = import(&mut c, &big).await;
    let bracket = import(&mut c, &fixture("bracket_assembly.step")).await;
    let export = start_export(&mut c, &plant.scene_id).await;
    let refused = c
        .export(pb::ExportRequest {
            scene_id: bracket.scene_id.clone(),
            format: pb::Format::Glb as i32,
            ..Default::default()
        })
        .await
        .unwrap_err();
    assert_eq!(refused.code(), Code::ResourceExhausted, "{refused:?}");
    assert!(refused.message().contains("busy"), "{refused:?}");
    assert_eq!(
        refused
            .metadata()
            .get("retry-after-seconds")
            .and_then(|v| v.to_str().ok()),
        Some("5")
    );
    // Interactive work is still served meanwhile.
    let part = bracket.parts[0].part_id.clone();
    let mut artist = daemon.client().await;
    result_of(
        &mut artist,
        one_part(&bracket.scene_id, &part, 0.001, "artist"),
    )
    .await
    .unwrap();
    // Reopening a stored, unchanged file is answered from the cache, not refused as busy; a
    // file not yet stored waits like any bulk request.
    let reopened = import(&mut artist, &fixture("bracket_assembly.step")).await;
    assert_eq!(reopened.scene_id, bracket.scene_id);
    let new = artist
        .import_path(pb::ImportPathRequest {
            path: fixture("plate_with_holes.step").display().to_string(),
            codepage: String::new(),
            allow_missing_refs: false,
        })
        .await
        .map(|_| ())
        .unwrap_err();
    assert_eq!(new.code(), Code::ResourceExhausted, "{new:?}");
    finish_export(export).await;
    // With the first export done, the next is admitted.
    let again = start_export(&mut c, &bracket.scene_id).await;
    assert!(finish_export(again).await > 0);
}
