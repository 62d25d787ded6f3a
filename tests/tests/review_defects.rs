//! The defects a read of the code found (issue 9), each held by a test: one mapping of
//! failures to exit codes embedded and through the daemon, Ctrl-C on a `--server` command,
//! calls that mesh being cancelled when their client leaves, nothing written back for a
//! deleted scene or an invalid option, and the translator's messages reaching the report.

use cadmesh_proto::v1 as pb;
use cadmesh_proto::v1::cadmesh_client::CadmeshClient;
use cadmesh_tests::daemon::Daemon;
use cadmesh_tests::{cadmesh_bin, fixture, path, run, shared, stderr};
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

fn exit_code(o: &std::process::Output) -> i32 {
    o.status.code().expect("exited, not killed")
}

#[test]
fn the_same_failure_exits_the_same_embedded_and_through_the_daemon() {
    let data = tempfile::tempdir().unwrap();
    let daemon_data = tempfile::tempdir().unwrap();
    let daemon = Daemon::start(daemon_data.path(), &[]);
    let screws = fixture("bracket_assembly.step");
    let not_step = fixture("README.md");
    let scene = {
        let o = run(&[
            "--data-dir",
            path(data.path()),
            "import",
            path(&screws),
            "--json",
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        v["scene_id"].as_str().unwrap().to_owned()
    };
    // The daemon imports the same content: the same scene id.
    let o = run(&["--server", &daemon.url, "import", path(&screws)]);
    assert!(o.status.success(), "{}", stderr(&o));
    let part = {
        let o = run(&["--server", &daemon.url, "stats", &scene, "--json"]);
        assert!(o.status.success(), "{}", stderr(&o));
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        v["per_part"][0]["id"].as_str().unwrap().to_owned()
    };
    let cases: Vec<(&str, Vec<&str>, i32)> = vec![
        (
            "an unknown scene",
            vec!["stats", "0123456789abcdef0123456789abcdef"],
            3,
        ),
        (
            "an unknown part",
            vec![
                "retessellate",
                &scene,
                "--part",
                "ffffffffffffffff",
                "--relative",
                "0.01",
            ],
            3,
        ),
        (
            "an unknown chart",
            vec!["uv", path(&screws), "--part", &part, "--merge", "0,999"],
            3,
        ),
        (
            "a file that is not STEP",
            vec!["inspect", path(&not_step)],
            3,
        ),
        (
            "a tolerance out of range",
            vec!["retessellate", &scene, "--all", "--relative", "3"],
            2,
        ),
    ];
    for (what, args, expected) in cases {
        let mut embedded = vec!["--data-dir", path(data.path())];
        embedded.extend(&args);
        let mut remote = vec!["--server", daemon.url.as_str()];
        remote.extend(&args);
        let (e, r) = (run(&embedded), run(&remote));
        assert_eq!(exit_code(&e), expected, "{what}, embedded: {}", stderr(&e));
        assert_eq!(
            exit_code(&r),
            expected,
            "{what}, through the daemon: {}",
            stderr(&r)
        );
    }
}

#[test]
fn ctrl_c_stops_a_server_command_and_the_daemon_cancels_its_work() {
    let test = "ctrl_c_stops_a_server_command_and_the_daemon_cancels_its_work";
    let Some(big) = shared(test, "large/plant-215.step.gz") else {
        return;
    };
    let data = tempfile::tempdir().unwrap();
    let out = tempfile::tempdir().unwrap();
    let daemon = Daemon::start(data.path(), &[]);
    let glb = out.path().join("plant.glb");
    let mut child = std::process::Command::new(cadmesh_bin())
        .args([
            "--quiet",
            "--server",
            &daemon.url,
            "convert",
            path(&big),
            "-o",
        ])
        .arg(&glb)
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // The upload of 5 MB takes milliseconds; the import, seconds: interrupt it mid-way.
    std::thread::sleep(Duration::from_millis(1500));
    let interrupted = Instant::now();
    let pid = child.id().to_string();
    std::process::Command::new("kill")
        .args(["-INT", &pid])
        .status()
        .unwrap();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        assert!(
            interrupted.elapsed() < Duration::from_secs(5),
            "cadmesh did not stop within 5 s of Ctrl-C"
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    assert_eq!(status.code(), Some(130));
    assert!(!glb.exists(), "no output after an interruption");
    let line = daemon.wait_for_log(&["Cancelled"], Duration::from_secs(20));
    assert!(
        line.is_some(),
        "the daemon went on with the work:\n{}",
        std::fs::read_to_string(&daemon.log).unwrap()
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_client_that_leaves_an_export_cancels_its_meshing() {
    let test = "a_client_that_leaves_an_export_cancels_its_meshing";
    let Some(big) = shared(test, "large/plant-215.step.gz") else {
        return;
    };
    let data = tempfile::tempdir().unwrap();
    let daemon = Daemon::start(data.path(), &[]);
    let mut c = daemon.client().await;
    let scene = import(&mut c, &big).await;
    {
        let mut chunks = c
            .export(pb::ExportRequest {
                scene_id: scene.scene_id.clone(),
                format: pb::Format::Glb as i32,
                ..Default::default()
            })
            .await
            .unwrap()
            .into_inner();
        let first = chunks.message().await.unwrap().expect("a first message");
        assert!(
            matches!(first.body, Some(pb::file_chunk::Body::Progress(_))),
            "the export reports progress while it meshes: {first:?}"
        );
        // Dropped here, with 71 parts still to mesh.
    }
    let line = daemon.wait_for_log(&["Cancelled"], Duration::from_secs(30));
    assert!(
        line.is_some(),
        "no cancelled export in the log:\n{}",
        std::fs::read_to_string(&daemon.log).unwrap()
    );
    // Nothing of it runs or waits any more.
    let status = c
        .get_server_status(pb::ServerStatusRequest {})
        .await
        .unwrap()
        .into_inner();
    assert_eq!(
        (status.busy, status.queued_bulk, status.bulk_requests),
        (0, 0, 0),
        "{status:?}"
    );
    // The daemon serves the next call at once.
    let stats = c
        .get_stats(pb::StatsRequest {
            scene_id: scene.scene_id.clone(),
            selector: None,
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(stats.parts, scene.parts.len() as u32);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_deleted_scene_stays_deleted_and_bad_options_change_nothing() {
    let data = tempfile::tempdir().unwrap();
    let daemon = Daemon::start(data.path(), &[]);
    let mut c = daemon.client().await;
    let scene = import(&mut c, &fixture("bracket_assembly.step")).await;
    let part = scene.parts[0].part_id.clone();

    // An invalid option is refused and nothing of the request is kept.
    let before = c
        .get_charts(pb::PartRef {
            scene_id: scene.scene_id.clone(),
            part_id: part.clone(),
        })
        .await
        .unwrap()
        .into_inner();
    let bad = c
        .edit_charts(pb::EditChartsRequest {
            scene_id: scene.scene_id.clone(),
            part_id: part.clone(),
            edit: None,
            options: Some(pb::UvOptions {
                resolution: 2048,
                padding: Some(1000),
                ..Default::default()
            }),
        })
        .await
        .unwrap_err();
    assert_eq!(bad.code(), Code::InvalidArgument, "{bad:?}");
    let after = c
        .get_charts(pb::PartRef {
            scene_id: scene.scene_id.clone(),
            part_id: part.clone(),
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(
        after.resolution, before.resolution,
        "the resolution was not kept"
    );

    // Changes to a deleted scene fail and do not bring it back.
    c.delete_scene(pb::SceneRef {
        scene_id: scene.scene_id.clone(),
    })
    .await
    .unwrap();
    let request = pb::TessellateRequest {
        scene_id: scene.scene_id.clone(),
        selector: Some(pb::Selector {
            kind: Some(pb::selector::Kind::All(true)),
        }),
        params: Some(pb::TessellationParams {
            chord: Some(pb::tessellation_params::Chord::Relative(0.01)),
            angular_tolerance: 20.0,
            min_edge_length: 0.0,
            ..Default::default()
        }),
        uv: None,
        part_triangles: 0,
    };
    let gone = match c.tessellate(request).await {
        Err(s) => s,
        Ok(r) => r.into_inner().message().await.unwrap_err(),
    };
    assert_eq!(gone.code(), Code::NotFound, "{gone:?}");
    let edit = c
        .edit_charts(pb::EditChartsRequest {
            scene_id: scene.scene_id.clone(),
            part_id: part.clone(),
            edit: Some(pb::edit_charts_request::Edit::Reset(true)),
            options: None,
        })
        .await
        .unwrap_err();
    assert_eq!(edit.code(), Code::NotFound, "{edit:?}");
    let listed = c
        .list_scenes(pb::ListScenesRequest {})
        .await
        .unwrap()
        .into_inner();
    assert!(listed.scenes.is_empty(), "{listed:?}");
}

#[test]
fn the_translators_messages_reach_the_report_with_their_entities() {
    let test = "the_translators_messages_reach_the_report_with_their_entities";
    let Some(file) = shared(test, "defects/trj10_ch1-id-chs.stp") else {
        return;
    };
    let data = tempfile::tempdir().unwrap();
    let report = cadmesh_tests::inspect(&file, data.path());
    let warnings: Vec<&str> = report["warnings"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|w| w.as_str())
        .collect();
    assert!(
        warnings.iter().any(|w| w.contains("#645")),
        "the translator's complaint about entity #645: {warnings:?}"
    );
    // The same through the daemon (the scene record keeps them).
    let daemon = Daemon::start(tempfile::tempdir().unwrap().path(), &[]);
    let o = run(&["--server", &daemon.url, "inspect", path(&file), "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let remote: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(remote["warnings"], report["warnings"]);
}
