//! The daemon against hostile files, impossible requests and clients that leave: each fails
//! alone, with a precise status, and the next request on the same daemon succeeds. These use
//! the real files of `../shared/fixtures/step`.

use cadmesh_proto::v1 as pb;
use cadmesh_proto::v1::cadmesh_client::CadmeshClient;
use cadmesh_tests::daemon::Daemon;
use cadmesh_tests::{fixture, shared};
use std::path::Path;
use std::time::Duration;
use tonic::transport::Channel;
use tonic::Code;

async fn import(
    c: &mut CadmeshClient<Channel>,
    path: &Path,
) -> Result<pb::ImportResult, tonic::Status> {
    let request = pb::ImportPathRequest {
        path: path.display().to_string(),
        codepage: String::new(),
        allow_missing_refs: false,
    };
    let mut events = c.import_path(request).await?.into_inner();
    while let Some(e) = events.message().await? {
        if let Some(pb::import_event::Body::Result(r)) = e.body {
            return Ok(r);
        }
    }
    Err(tonic::Status::internal("the stream ended without a result"))
}

async fn tessellate_all(
    c: &mut CadmeshClient<Channel>,
    scene: &str,
    chord: pb::tessellation_params::Chord,
) -> Result<pb::TessellateResult, tonic::Status> {
    let request = pb::TessellateRequest {
        scene_id: scene.to_owned(),
        selector: Some(pb::Selector {
            kind: Some(pb::selector::Kind::All(true)),
        }),
        params: Some(pb::TessellationParams {
            chord: Some(chord),
            angular_tolerance: 20.0,
            min_edge_length: 0.0,
            ..Default::default()
        }),
        uv: None,
        part_triangles: 0,
    };
    let mut events = c.tessellate(request).await?.into_inner();
    while let Some(e) = events.message().await? {
        if let Some(pb::tessellate_event::Body::Result(r)) = e.body {
            return Ok(r);
        }
    }
    Err(tonic::Status::internal("the stream ended without a result"))
}

/// The daemon still serves: a generated fixture imports and meshes.
async fn still_serves(c: &mut CadmeshClient<Channel>, after: &str) {
    let r = import(c, &fixture("plate_with_holes.step"))
        .await
        .unwrap_or_else(|s| panic!("after {after}: {s:?}"));
    let scene = r.scene.expect("a scene");
    let t = tessellate_all(
        c,
        &scene.scene_id,
        pb::tessellation_params::Chord::Relative(0.001),
    )
    .await
    .unwrap_or_else(|s| panic!("after {after}: {s:?}"));
    assert!(t.parts.iter().all(|p| p.triangles > 0), "after {after}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn defective_files_fail_alone_and_the_daemon_goes_on() {
    let test = "defective_files_fail_alone_and_the_daemon_goes_on";
    let Some(defects) = shared(test, "defects") else {
        return;
    };
    let data = tempfile::tempdir().unwrap();
    let daemon = Daemon::start(data.path(), &["--part-time-budget", "20"]);
    let mut c = daemon.client().await;
    let mut files: Vec<_> = std::fs::read_dir(&defects)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "stp" || x == "step"))
        .collect();
    files.sort();
    assert!(files.len() >= 5, "{files:?}");
    for file in &files {
        let name = file.file_name().unwrap().to_string_lossy().into_owned();
        match import(&mut c, file).await {
            Ok(r) => {
                let scene = r.scene.expect("a scene");
                match tessellate_all(
                    &mut c,
                    &scene.scene_id,
                    pb::tessellation_params::Chord::Relative(0.002),
                )
                .await
                {
                    Ok(t) => assert!(
                        t.failures.iter().all(|f| !f.is_empty()),
                        "{name}: failures carry messages"
                    ),
                    Err(s) => assert!(
                        matches!(
                            s.code(),
                            Code::Internal
                                | Code::DeadlineExceeded
                                | Code::ResourceExhausted
                                | Code::FailedPrecondition
                        ),
                        "{name}: {s:?}"
                    ),
                }
            }
            Err(s) => {
                assert!(
                    matches!(
                        s.code(),
                        Code::FailedPrecondition | Code::DeadlineExceeded | Code::Internal
                    ),
                    "{name}: {s:?}"
                );
                assert!(
                    s.message().contains(&name),
                    "{name}: the message names the file: {s:?}"
                );
            }
        }
        still_serves(&mut c, &name).await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_far_too_fine_tolerance_is_stopped_and_the_daemon_goes_on() {
    let test = "a_far_too_fine_tolerance_is_stopped_and_the_daemon_goes_on";
    let Some(motor) = shared(test, "assemblies/as1_motor.step") else {
        return;
    };
    let data = tempfile::tempdir().unwrap();
    let daemon = Daemon::start(data.path(), &["--part-time-budget", "3"]);
    let mut c = daemon.client().await;
    let scene = import(&mut c, &motor).await.unwrap().scene.unwrap();
    // 1 µm on a motor sized in millimetres: the triangle estimate or the time budget stops it.
    let result = tessellate_all(
        &mut c,
        &scene.scene_id,
        pb::tessellation_params::Chord::Absolute(0.001),
    )
    .await;
    match result {
        Err(s) => assert!(
            matches!(s.code(), Code::ResourceExhausted | Code::DeadlineExceeded),
            "{s:?}"
        ),
        Ok(t) => {
            assert!(!t.failures.is_empty(), "some part must have been stopped");
            for f in &t.failures {
                assert!(f.contains("budget") || f.contains("time"), "{f}");
            }
        }
    }
    still_serves(&mut c, "as1_motor at 1 µm").await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_client_that_goes_away_cancels_its_import() {
    let test = "a_client_that_goes_away_cancels_its_import";
    let Some(big) = shared(test, "large/plant-215.step.gz") else {
        return;
    };
    let data = tempfile::tempdir().unwrap();
    let daemon = Daemon::start(data.path(), &[]);
    let mut c = daemon.client().await;
    {
        let request = pb::ImportPathRequest {
            path: big.display().to_string(),
            codepage: String::new(),
            allow_missing_refs: false,
        };
        let mut events = c.import_path(request).await.unwrap().into_inner();
        let first = events.message().await.unwrap().expect("a progress event");
        assert!(matches!(
            first.body,
            Some(pb::import_event::Body::Progress(_))
        ));
        // The stream is dropped here: the client is gone.
    }
    let line = daemon.wait_for_log(&["Cancelled"], Duration::from_secs(30));
    assert!(
        line.is_some(),
        "no cancellation in the log:\n{}",
        std::fs::read_to_string(&daemon.log).unwrap()
    );
    let scenes = c
        .list_scenes(pb::ListScenesRequest {})
        .await
        .unwrap()
        .into_inner();
    assert!(
        scenes.scenes.is_empty(),
        "a cancelled import stores nothing: {scenes:?}"
    );
    still_serves(&mut c, "a cancelled import").await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_worker_out_of_memory_fails_its_request_alone() {
    let test = "a_worker_out_of_memory_fails_its_request_alone";
    let Some(big) = shared(test, "large/plant-215.step.gz") else {
        return;
    };
    let data = tempfile::tempdir().unwrap();
    // Enough for the generated fixtures (a worker idles at ~60 MB), too little for the large
    // assembly read whole (~300 MB).
    let daemon = Daemon::start(
        data.path(),
        &["--worker-memory-limit", "200M", "--read-whole"],
    );
    let mut c = daemon.client().await;
    let s = import(&mut c, &big)
        .await
        .expect_err("200 MB cannot hold the large assembly");
    assert!(
        matches!(
            s.code(),
            Code::FailedPrecondition | Code::Internal | Code::ResourceExhausted
        ),
        "{s:?}"
    );
    let name = big.file_name().unwrap().to_string_lossy().into_owned();
    assert!(s.message().contains(&name), "{s:?}");
    still_serves(&mut c, "a worker out of memory").await;
    drop(c);
    drop(daemon);

    // Read part by part, the same file fits in the same limit: each worker holds one part.
    let data = tempfile::tempdir().unwrap();
    let daemon = Daemon::start(data.path(), &["--worker-memory-limit", "200M"]);
    let mut c = daemon.client().await;
    let imported = import(&mut c, &big)
        .await
        .expect("read by parts in 200 MB workers");
    let scene = imported.scene.expect("a scene");
    assert_eq!(scene.reader, "split into 71 parts, read 2 at once");
    assert!(
        scene
            .warnings
            .iter()
            .all(|w| !w.contains("could not be read")),
        "{:?}",
        scene.warnings
    );
    assert_eq!(scene.parts.len(), 71);
}
