//! Parts available before their file is read to the end (issue 15): a file read part by part
//! tells who watches its import each part as it is stored; the parts read so far are a scene
//! with `importing` set, whose parts GetPart and FetchMesh take at once, while exports and
//! edits of it wait for the import; the whole scene keeps the part ids the client saw.

use cadmesh_proto::v1 as pb;
use cadmesh_tests::daemon::Daemon;
use cadmesh_tests::shared;
use tonic::Code;

type Client = pb::cadmesh_client::CadmeshClient<tonic::transport::Channel>;

/// The scenes the daemon lists.
async fn listed(c: &mut Client) -> Vec<pb::SceneListing> {
    c.list_scenes(pb::ListScenesRequest {})
        .await
        .unwrap()
        .into_inner()
        .scenes
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn parts_are_listed_and_meshed_while_the_file_is_still_read() {
    let test = "parts_are_listed_and_meshed_while_the_file_is_still_read";
    // 71 parts, 24 MB: read part by part, for seconds.
    let Some(file) = shared(test, "large/plant-215.step.gz") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let d = Daemon::start(dir.path(), &["--workers", "2"]);
    let mut c = d.client().await;
    let mut watcher = d.client().await;
    let mut events = c
        .import_path(pb::ImportPathRequest {
            path: file.display().to_string(),
            ..Default::default()
        })
        .await
        .unwrap()
        .into_inner();
    // The first part announced, and what the scene held then.
    let mut seen: Option<(pb::Progress, pb::Scene, u64)> = None;
    let mut announced = 0;
    let result = loop {
        let event = events.message().await.unwrap().expect("a result");
        match event.body {
            Some(pb::import_event::Body::Progress(p)) if !p.scene_id.is_empty() => {
                announced += 1;
                assert!(
                    !p.part_id.is_empty() && p.done > 0 && p.done < p.total,
                    "{p:?}"
                );
                if seen.is_some() {
                    continue;
                }
                let scene_ref = pb::SceneRef {
                    scene_id: p.scene_id.clone(),
                };
                let partial = watcher
                    .get_scene(scene_ref.clone())
                    .await
                    .unwrap()
                    .into_inner();
                let state = partial.importing.expect("a scene still being imported");
                assert_eq!(state.parts_total, p.total, "{state:?}");
                assert!(state.parts_read >= p.done, "{state:?} {p:?}");
                assert!(
                    partial.parts.iter().any(|part| part.part_id == p.part_id),
                    "the announced part is in the scene"
                );
                assert!(
                    partial.reader.starts_with("importing:"),
                    "{}",
                    partial.reader
                );
                // Listed as importing.
                let listed = listed(&mut watcher).await;
                let entry = listed.iter().find(|s| s.scene_id == p.scene_id).unwrap();
                assert!(entry.importing.is_some(), "{entry:?}");
                // Meshable now.
                let part = pb::PartRef {
                    scene_id: p.scene_id.clone(),
                    part_id: p.part_id.clone(),
                };
                let mut mesh = watcher.fetch_mesh(part.clone()).await.unwrap().into_inner();
                let mut triangles = 0;
                while let Some(chunk) = mesh.message().await.unwrap() {
                    if let Some(pb::mesh_chunk::Body::Header(h)) = chunk.body {
                        triangles = h.triangles as u64;
                    }
                }
                assert!(triangles > 0, "{part:?}");
                let got = watcher.get_part(part).await.unwrap().into_inner();
                assert_eq!(got.triangles, triangles);
                // An export waits for the whole scene, and says so.
                let refused = watcher
                    .export(pb::ExportRequest {
                        scene_id: p.scene_id.clone(),
                        format: pb::Format::Glb as i32,
                        ..Default::default()
                    })
                    .await;
                let status = match refused {
                    Err(s) => s,
                    Ok(r) => r.into_inner().message().await.unwrap_err(),
                };
                assert_eq!(status.code(), Code::FailedPrecondition, "{status:?}");
                assert!(
                    status.message().contains("still being imported"),
                    "{status:?}"
                );
                seen = Some((p, partial, triangles));
            }
            Some(pb::import_event::Body::Result(r)) => break r,
            _ => {}
        }
    };
    let (first, partial, _) = seen.expect("a part announced before the import ended");
    let scene = result.scene.unwrap();
    assert_eq!(scene.scene_id, first.scene_id);
    assert_eq!(scene.importing, None);
    assert_eq!(scene.parts.len(), 71, "plant-215's distinct parts");
    // Every part seen early is in the whole scene under the same id and name.
    for early in &partial.parts {
        let whole = scene.parts.iter().find(|p| p.part_id == early.part_id);
        assert_eq!(
            whole.map(|p| (&p.name, p.faces)),
            Some((&early.name, early.faces)),
            "{}",
            early.name
        );
    }
    // A few records, not one per part.
    assert!((1..71).contains(&announced), "{announced} records");
    let listed = listed(&mut watcher).await;
    assert!(listed.iter().all(|s| s.importing.is_none()), "{listed:?}");
    println!(
        "first part available after {} of {} parts read; {announced} importing records",
        first.done, first.total
    );
    d.stop();
}
